//! Adam on the GPU: the same step as `train::adam::adam_step` (torch semantics, bias correction
//! computed on the host in f64, eps 1e-15 by default) over device buffers, so parameters and
//! moments can stay on the device for the whole of training.

use crate::buffers::uniform_from;
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};

const WORKGROUP: u32 = 256;

static ADAM: KernelSpec = KernelSpec {
    label: "adam",
    source: include_str!("shaders/adam.wgsl"),
    entry_points: &["adam_step"],
    bindings: &[
        Binding::Uniform,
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

/// Adam hyper-parameters (the fields of `train::adam::AdamSettings`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamSettings {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamSettings {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-15,
        }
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

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    len: u32,
    period: u32,
    head_len: u32,
    _pad: u32,
    lr_head: f32,
    lr_tail: f32,
    step_scale: f32,
    sqrt_bc2: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    _pad2: f32,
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
    let len = u32::try_from(bufs.len).map_err(|_| GpuError::Invalid {
        what: "adam",
        reason: format!("{} values exceed u32 indexing", bufs.len),
    })?;
    if lr.period == 0 {
        return Err(GpuError::Invalid {
            what: "adam",
            reason: "learning-rate period must be at least 1".into(),
        });
    }
    // Same host arithmetic as the CPU step, so both see identical f32 constants.
    let t = i32::try_from(step.max(1)).unwrap_or(i32::MAX);
    let bc1 = 1.0 - f64::from(settings.beta1).powi(t);
    let bc2 = 1.0 - f64::from(settings.beta2).powi(t);
    let params = Params {
        len,
        period: lr.period,
        head_len: lr.head_len,
        _pad: 0,
        lr_head: lr.head,
        lr_tail: lr.tail,
        step_scale: (1.0 / bc1) as f32,
        sqrt_bc2: bc2.sqrt() as f32,
        beta1: settings.beta1,
        beta2: settings.beta2,
        eps: settings.eps,
        _pad2: 0.0,
    };
    let kernel = ctx.kernel(&ADAM)?;
    let uniform = uniform_from(ctx, "adam params", &params);
    let bind = kernel.bind(
        ctx,
        &[&uniform, &bufs.params, &bufs.grads, &bufs.m, &bufs.v],
    )?;
    let mut encoder = ctx.encoder("adam");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("adam"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 0, &bind, len.div_ceil(WORKGROUP));
    }
    ctx.submit_and_wait("adam", encoder)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::read_back;
    use crate::testing::{test_context, Rng};

    fn max_rel(a: &[f32], b: &[f32]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| {
                let (x, y) = (f64::from(x), f64::from(y));
                (x - y).abs() / y.abs().max(1e-6)
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn adam_matches_the_cpu_step_on_random_values() {
        let Some(ctx) = test_context() else { return };
        let n = 100_003;
        let mut rng = Rng(7);
        let mut p: Vec<f32> = (0..n).map(|_| rng.uniform(-2.0, 2.0)).collect();
        let settings = train::adam::AdamSettings::default();
        let gpu_settings = AdamSettings {
            beta1: settings.beta1,
            beta2: settings.beta2,
            eps: settings.eps,
        };
        // SH-like grouping: 3 of every 48 values at one rate, the rest at a twentieth of it.
        let lr = AdamLr {
            head: 2.5e-3,
            tail: 1.25e-4,
            period: 48,
            head_len: 3,
        };
        let grads0: Vec<f32> = (0..n).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let bufs = AdamBuffers::new(&ctx, &p, &grads0).expect("upload");
        let mut moments = train::adam::Moments::zeros(n);
        let (mut worst_p, mut worst_m, mut worst_v) = (0.0f64, 0.0f64, 0.0f64);
        for step in 1..=5u64 {
            // Fresh gradients every step, some exactly zero (v = 0 exercises eps).
            let g: Vec<f32> = if step == 1 {
                grads0.clone()
            } else {
                (0..n)
                    .map(|i| {
                        if i % 97 == 0 {
                            0.0
                        } else {
                            rng.uniform(-1.0, 1.0)
                        }
                    })
                    .collect()
            };
            ctx.queue
                .write_buffer(&bufs.grads, 0, bytemuck::cast_slice(&g));
            train::adam::adam_step(&mut p, &g, &mut moments, step, &settings, |i| {
                if i % 48 < 3 {
                    lr.head
                } else {
                    lr.tail
                }
            });
            adam_step(&ctx, &bufs, step, &gpu_settings, lr).expect("gpu adam");
            let gp: Vec<f32> = read_back(&ctx, "p", &bufs.params, n).expect("read p");
            let gm: Vec<f32> = read_back(&ctx, "m", &bufs.m, n).expect("read m");
            let gv: Vec<f32> = read_back(&ctx, "v", &bufs.v, n).expect("read v");
            worst_p = worst_p.max(max_rel(&gp, &p));
            worst_m = worst_m.max(max_rel(&gm, &moments.m));
            worst_v = worst_v.max(max_rel(&gv, &moments.v));
            // Keep both sides on identical state so errors do not compound across steps.
            ctx.queue
                .write_buffer(&bufs.params, 0, bytemuck::cast_slice(&p));
            ctx.queue
                .write_buffer(&bufs.m, 0, bytemuck::cast_slice(&moments.m));
            ctx.queue
                .write_buffer(&bufs.v, 0, bytemuck::cast_slice(&moments.v));
        }
        eprintln!("adam max relative error: params {worst_p:e}, m {worst_m:e}, v {worst_v:e}");
        assert!(worst_p < 1e-6 && worst_m < 1e-6 && worst_v < 1e-6);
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
