//! Adam on the GPU: the same step as `splat::adam::adam_step` (torch semantics, bias correction
//! computed on the host in f64, eps 1e-15 by default) over device buffers, so parameters and
//! moments can stay on the device for the whole of training.

use crate::buffers::uniform_from;
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::shader_struct;
use splat::adam::AdamSettings;

const WORKGROUP: u32 = 256;

pub(crate) static ADAM: KernelSpec = KernelSpec {
    label: "adam",
    constants: &[&[ShaderConst::u32("WG", WORKGROUP)]],
    source: include_str!("shaders/adam.wgsl"),
    entry_points: &["adam_step"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageReadWrite,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

/// One parameter buffer with its gradient and moments, all `len` f32 values.
#[derive(Debug)]
pub struct AdamBuffers {
    pub params: wgpu::Buffer,
    pub grads: wgpu::Buffer,
    pub m: wgpu::Buffer,
    pub v: wgpu::Buffer,
    pub len: usize,
}

impl AdamBuffers {
    /// Uploads `params` and `grads` with zero moments.
    pub fn new(ctx: &GpuContext, params: &[f32], grads: &[f32]) -> Result<Self, GpuError> {
        if grads.len() != params.len() {
            return Err(GpuError::LengthMismatch {
                what: "adam grads",
                expected: params.len(),
                got: grads.len(),
            });
        }
        Ok(Self {
            params: crate::buffers::storage_from(ctx, "adam params", params)?,
            grads: crate::buffers::storage_from(ctx, "adam grads", grads)?,
            m: crate::buffers::storage_zeroed::<f32>(ctx, "adam m", params.len())?,
            v: crate::buffers::storage_zeroed::<f32>(ctx, "adam v", params.len())?,
            len: params.len(),
        })
    }
}

/// Learning rate per value: `head` for `i % period < head_len`, `tail` otherwise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamLr {
    pub head: f32,
    pub tail: f32,
    pub period: u32,
    pub head_len: u32,
}

impl AdamLr {
    /// The same rate for every value.
    pub fn uniform(lr: f32) -> Self {
        Self {
            head: lr,
            tail: lr,
            period: 1,
            head_len: 1,
        }
    }
}

/// Where the gradient of each value sits in the gradient buffer: value `i` reads
/// `grads[(i / width) * stride + offset + i % width]`. [`GradLayout::DENSE`] is a buffer aligned
/// with the values; [`GradLayout::packed`] a group of a per-surfel record (as
/// [`crate::GpuSurfelGrads::grads`], 64 floats per surfel).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GradLayout {
    pub width: u32,
    pub stride: u32,
    pub offset: u32,
}

impl GradLayout {
    /// Gradients aligned with the values.
    pub const DENSE: Self = Self {
        width: 1,
        stride: 1,
        offset: 0,
    };

    /// `width` values per record of `stride` floats, starting `offset` floats into each record.
    pub fn packed(width: u32, stride: u32, offset: u32) -> Self {
        Self {
            width,
            stride,
            offset,
        }
    }

    /// Floats the gradient buffer needs for `len` values.
    fn needed(&self, len: u32) -> u64 {
        let records = u64::from(len.div_ceil(self.width.max(1)));
        if records == 0 {
            return 0;
        }
        (records - 1) * u64::from(self.stride) + u64::from(self.offset) + u64::from(self.width)
    }
}

shader_struct! {
    pub(crate) struct Params {
        len: u32,
        period: u32,
        head_len: u32,
        lr_head: f32,
        lr_tail: f32,
        step_scale: f32,
        sqrt_bc2: f32,
        beta1: f32,
        beta2: f32,
        eps: f32,
        g_width: u32,
        g_stride: u32,
        g_offset: u32,
    }
}

/// The device buffers of one Adam update: `len` values with their moments, and the gradients
/// at `layout` in `grads`.
#[derive(Clone, Copy, Debug)]
pub struct AdamGroup<'a> {
    pub params: &'a wgpu::Buffer,
    pub grads: &'a wgpu::Buffer,
    pub layout: GradLayout,
    pub m: &'a wgpu::Buffer,
    pub v: &'a wgpu::Buffer,
    pub len: usize,
}

impl<'a> From<&'a AdamBuffers> for AdamGroup<'a> {
    fn from(b: &'a AdamBuffers) -> Self {
        Self {
            params: &b.params,
            grads: &b.grads,
            layout: GradLayout::DENSE,
            m: &b.m,
            v: &b.v,
            len: b.len,
        }
    }
}

/// Records one Adam step at 1-based `step` of `group` into `encoder` (params and moments are
/// updated in place once it is submitted). Checks the buffer sizes against `group.len`.
pub fn encode_adam_step(
    ctx: &GpuContext,
    encoder: &mut wgpu::CommandEncoder,
    group: &AdamGroup<'_>,
    step: u64,
    settings: &AdamSettings,
    lr: AdamLr,
) -> Result<(), GpuError> {
    if group.len == 0 {
        return Ok(());
    }
    let invalid = |reason: String| GpuError::Invalid {
        what: "adam",
        reason,
    };
    let len = u32::try_from(group.len)
        .map_err(|_| invalid(format!("{} values exceed u32 indexing", group.len)))?;
    if lr.period == 0 {
        return Err(invalid("learning-rate period must be at least 1".into()));
    }
    let layout = group.layout;
    if layout.width == 0 || layout.stride < layout.width.saturating_add(layout.offset) {
        return Err(invalid(format!("bad gradient layout {layout:?}")));
    }
    let floats = |b: &wgpu::Buffer| (b.size() / 4) as usize;
    for (what, buffer, need) in [
        ("adam params", group.params, group.len),
        ("adam m", group.m, group.len),
        ("adam v", group.v, group.len),
        (
            "adam grads",
            group.grads,
            usize::try_from(layout.needed(len)).unwrap_or(usize::MAX),
        ),
    ] {
        if floats(buffer) < need {
            return Err(GpuError::LengthMismatch {
                what,
                expected: need,
                got: floats(buffer),
            });
        }
    }
    // Same host arithmetic as the CPU step, so both see identical f32 constants.
    let t = i32::try_from(step.max(1)).unwrap_or(i32::MAX);
    let bc1 = 1.0 - f64::from(settings.beta1).powi(t);
    let bc2 = 1.0 - f64::from(settings.beta2).powi(t);
    let params = Params {
        len,
        period: lr.period,
        head_len: lr.head_len,
        lr_head: lr.head,
        lr_tail: lr.tail,
        step_scale: (1.0 / bc1) as f32,
        sqrt_bc2: bc2.sqrt() as f32,
        beta1: settings.beta1,
        beta2: settings.beta2,
        eps: settings.eps,
        g_width: layout.width,
        g_stride: layout.stride,
        g_offset: layout.offset,
    };
    let kernel = ctx.kernel(&ADAM)?;
    let uniform = uniform_from(ctx, "adam params", &params)?;
    let bind = kernel.bind(
        ctx,
        &[&uniform, group.params, group.grads, group.m, group.v],
    )?;
    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: Some("adam"),
        timestamp_writes: None,
    });
    dispatch(ctx, &mut pass, &kernel, 0, &bind, len.div_ceil(WORKGROUP));
    Ok(())
}

/// One Adam step at 1-based `step` on `bufs` (params and moments updated in place), waiting for
/// the device to finish.
pub fn adam_step(
    ctx: &GpuContext,
    bufs: &AdamBuffers,
    step: u64,
    settings: &AdamSettings,
    lr: AdamLr,
) -> Result<(), GpuError> {
    let _span = tracing::trace_span!("gpu_adam_step").entered();
    if bufs.len == 0 {
        return Ok(());
    }
    let mut encoder = ctx.encoder("adam");
    encode_adam_step(ctx, &mut encoder, &bufs.into(), step, settings, lr)?;
    ctx.submit_and_wait("adam", encoder)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::read_back;
    use crate::testing::test_context;
    use scene::rng::SplitMix64;

    #[test]
    fn adam_reads_packed_gradients_like_dense_ones() {
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(9);
        let n: usize = 1001; // values, 3 per record of 8 floats at offset 2
        let p: Vec<f32> = (0..n).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let packed: Vec<f32> = (0..8 * n.div_ceil(3))
            .map(|_| rng.range_f32(-1.0, 1.0))
            .collect();
        let dense: Vec<f32> = (0..n).map(|i| packed[(i / 3) * 8 + 2 + i % 3]).collect();
        let a = AdamBuffers::new(&ctx, &p, &dense).expect("upload");
        let b = AdamBuffers::new(&ctx, &p, &p).expect("upload");
        let packed_buf = crate::buffers::storage_from(&ctx, "packed", &packed).expect("upload");
        let settings = AdamSettings::default();
        let lr = AdamLr::uniform(0.01);
        for step in 1..=2 {
            adam_step(&ctx, &a, step, &settings, lr).expect("dense");
            let group = AdamGroup {
                grads: &packed_buf,
                layout: GradLayout::packed(3, 8, 2),
                ..AdamGroup::from(&b)
            };
            let mut encoder = ctx.encoder("packed adam");
            encode_adam_step(&ctx, &mut encoder, &group, step, &settings, lr).expect("packed");
            ctx.submit_and_wait("packed adam", encoder).expect("submit");
        }
        let pa: Vec<f32> = read_back(&ctx, "a", &a.params, n).expect("read");
        let pb: Vec<f32> = read_back(&ctx, "b", &b.params, n).expect("read");
        assert_eq!(pa, pb);
        // A gradient buffer too short for the layout, and a layout wider than its stride.
        let short = AdamGroup {
            layout: GradLayout::packed(3, 9, 2),
            ..AdamGroup::from(&b)
        };
        let bad = AdamGroup {
            layout: GradLayout::packed(3, 4, 2),
            ..AdamGroup::from(&b)
        };
        for g in [short, bad] {
            let mut encoder = ctx.encoder("bad adam");
            assert!(encode_adam_step(&ctx, &mut encoder, &g, 1, &settings, lr).is_err());
        }
    }

    #[test]
    fn adam_on_an_empty_buffer_is_a_no_op() {
        let Some(ctx) = test_context() else { return };
        let bufs = AdamBuffers::new(&ctx, &[], &[]).expect("upload");
        adam_step(
            &ctx,
            &bufs,
            1,
            &AdamSettings::default(),
            AdamLr::uniform(0.1),
        )
        .expect("step");
        assert!(AdamBuffers::new(&ctx, &[1.0], &[]).is_err());
    }
}
