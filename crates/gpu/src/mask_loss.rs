//! The mask loss on the device, twin of `splat::mask_loss::mask_loss`: the binary cross-entropy
//! of the render's alpha against the view's object mask, averaged over the pixels, with
//! `weight dL/d alpha` ADDED into the alpha plane of the render backward's upstream buffer (the
//! layout of [`crate::render_backward_device`]; [`crate::depth_normal::GpuImageLosses::encode`]
//! clears that plane first), so it composes with the other image losses. The value stays on the
//! device in [`GpuMaskLoss::result`]. Two dispatches: the per-pixel terms and gradient with one
//! tree sum per workgroup, then one workgroup over the partials (deterministic, no float
//! atomics); the value differs from the CPU's by summation order and the device's `log`.

use crate::backward::upstream_len;
use crate::buffers::{check_len, read_back, storage_output, uniform_from};
use crate::composite::ALPHA_PLANE;
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::{ShaderConst, IMAGE_PLANES};
use crate::wgsl_types::shader_struct;
use splat::mask_loss::ALPHA_CLAMP;

const WORKGROUP: u32 = 256;
/// f32 values of [`GpuMaskLoss::result`]: `[L_mask]`.
pub const RESULT_LEN: usize = 1;

static HEADER: [ShaderConst; 2] = [
    ShaderConst::u32("WG", WORKGROUP),
    ShaderConst::f32("ALPHA_CLAMP", ALPHA_CLAMP as f32),
];

pub(crate) static MASK_LOSS: KernelSpec = KernelSpec {
    label: "mask_loss",
    constants: &[&IMAGE_PLANES, &HEADER],
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/mask_loss.wgsl")
    ),
    entry_points: &["partials", "finish"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct Params {
        pixels: u32,
        n_partials: u32,
        weight: f32,
        inv: f32,
    }
}

/// The scratch of the mask loss for renders of one size.
#[derive(Debug)]
pub struct GpuMaskLoss {
    pixels: u32,
    n_partials: u32,
    partial_sums: wgpu::Buffer,
    /// [`RESULT_LEN`] f32: `L_mask` of the last run, unweighted.
    pub result: wgpu::Buffer,
}

impl GpuMaskLoss {
    /// Allocates the scratch for renders of `pixels` pixels.
    pub fn new(ctx: &GpuContext, pixels: usize) -> Result<Self, GpuError> {
        let pixels_u32 = u32::try_from(pixels)
            .ok()
            .filter(|&p| p > 0 && upstream_len(pixels) <= u32::MAX as usize)
            .ok_or_else(|| GpuError::Invalid {
                what: "mask loss",
                reason: format!("{pixels} pixels (1 to a u32-indexable image supported)"),
            })?;
        let n_partials = pixels_u32.div_ceil(WORKGROUP);
        Ok(Self {
            pixels: pixels_u32,
            n_partials,
            partial_sums: storage_output::<f32>(ctx, "mask loss sums", n_partials as usize)?,
            result: storage_output::<f32>(ctx, "mask loss result", RESULT_LEN)?,
        })
    }

    /// Records the loss of the render `planes` ([`crate::composite::GpuImages::pixels`]) against
    /// `mask` (one f32 per pixel) into `encoder`: `weight dL/d alpha` is added into the alpha
    /// plane of `upstream` (at least [`upstream_len`] f32), the value written to
    /// [`Self::result`].
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        planes: &wgpu::Buffer,
        mask: &wgpu::Buffer,
        weight: f32,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let n = self.pixels as usize;
        check_len("mask loss render planes", planes, (ALPHA_PLANE + 1) * n)?;
        check_len("mask loss mask", mask, n)?;
        check_len("mask loss upstream", upstream, upstream_len(n))?;
        let params = Params {
            pixels: self.pixels,
            n_partials: self.n_partials,
            weight,
            inv: 1.0 / self.pixels as f32,
        };
        let kernel = ctx.kernel(&MASK_LOSS)?;
        // A fresh uniform per call, so two encodes before one submit keep their own weight.
        let uniform = uniform_from(ctx, "mask loss params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                planes,
                mask,
                upstream,
                &self.partial_sums,
                &self.result,
            ],
        )?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("mask loss"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 0, &bind, self.n_partials);
        dispatch(ctx, &mut pass, &kernel, 1, &bind, 1);
        Ok(())
    }

    /// [`Self::encode`], submitted, waiting for the device.
    pub fn run(
        &self,
        ctx: &GpuContext,
        planes: &wgpu::Buffer,
        mask: &wgpu::Buffer,
        weight: f32,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_mask_loss", pixels = self.pixels).entered();
        let mut encoder = ctx.encoder("mask loss");
        self.encode(ctx, &mut encoder, planes, mask, weight, upstream)?;
        ctx.submit_and_wait("mask loss", encoder)
    }

    /// `L_mask` of the last run.
    pub fn read(&self, ctx: &GpuContext) -> Result<f32, GpuError> {
        let r: Vec<f32> = read_back(ctx, "mask loss result", &self.result, RESULT_LEN)?;
        Ok(r[0])
    }
}
