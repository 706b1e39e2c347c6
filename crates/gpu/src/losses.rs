//! The photometric loss of training on the GPU, forward and backward:
//! `L_rgb = (1 - lambda) L1(exp(a) render + b, gt) + lambda (1 - SSIM(render, gt))` and
//! `d L_rgb / d render`, as `train::losses::photometric::{rgb_loss, rgb_loss_exposed}` with the
//! 3DGS SSIM of `train::losses::ssim` (11-tap Gaussian window, sigma 1.5, zero-padded "same"
//! convolution per channel, C1 = 0.01^2, C2 = 0.03^2, mean over every pixel and channel).
//! Exposure `a = b = 0` is the plain `rgb_loss` (the compensated image is then the render, bit
//! for bit), so one set of kernels serves both.
//!
//! Images are HWC f32 device buffers (the first `width * height * channels` values are used, so
//! the RGB plane at the start of [`crate::composite::GpuImages::pixels`] can be passed as is).
//! The gradient and the scalars stay on the device ([`GpuRgbLoss::grad`],
//! [`GpuRgbLoss::result`]) so the renderer's backward can consume them without a download;
//! [`GpuRgbLoss::read`] brings the scalars back when the caller wants them.
//!
//! Five dispatches (see `shaders/ssim_loss.wgsl`): the five local moments by a separable blur
//! (two passes), the SSIM map with its per-pixel partials and per-workgroup sums fused into the
//! vertical pass, a one-workgroup final sum, then the backward's two blur passes of the
//! partials. Sums are fixed-order trees, so the result is deterministic.
//!
//! Memory: 8 f32 scratch values per image value (five moment planes, reused for the backward's
//! three, and three partial planes) plus the gradient: about 220 MB for a 1080p RGB image.

use crate::buffers::{read_back, storage_from, storage_output, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::{shader_struct, Vec4};
use splat::ssim_window::{taps, C1, C2, RADIUS};

const WORKGROUP: u32 = 256;
/// Scalars in [`GpuRgbLoss::result`]: total, l1, ssim, dL/da, dL/db (padded to 8).
pub const RESULT_LEN: usize = 8;
/// vec4s of the `2 RADIUS + 1` window taps in the uniform (zero-padded: a uniform array's
/// elements are 16 bytes apart).
const TAP_VEC4S: usize = (2 * RADIUS + 1).div_ceil(4);

pub(crate) static SSIM_LOSS: KernelSpec = KernelSpec {
    label: "ssim_loss",
    constants: &[&[
        ShaderConst::u32("WG", WORKGROUP),
        ShaderConst::signed_count("RADIUS", RADIUS),
        ShaderConst::count("TAP_VEC4S", TAP_VEC4S),
    ]],
    source: include_str!("shaders/ssim_loss.wgsl"),
    entry_points: &[
        "blur_h_moments",
        "blur_v_moments",
        "finish",
        "blur_h_grad",
        "blur_v_grad",
    ],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct Params {
        width: u32,
        height: u32,
        channels: u32,
        len: u32,
        n_partials: u32,
        lambda: f32,
        inv_n: f32,
        k_l1: f32,
        exp_a: f32,
        exp_b: f32,
        c1: f32,
        c2: f32,
        taps: [Vec4; TAP_VEC4S],
    }
}

/// The CPU's normalised Gaussian taps (`splat::ssim_window::taps::<f32>`, as the CPU's SSIM), zero-padded.
fn padded_taps() -> [Vec4; TAP_VEC4S] {
    let mut out = [Vec4::default(); TAP_VEC4S];
    for (i, t) in taps::<f32>().into_iter().enumerate() {
        out[i / 4].0[i % 4] = t;
    }
    out
}

/// The parts of the photometric loss of one view (the fields of `train::losses::RgbLoss`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RgbLossValue {
    /// L1 of the (exposure-compensated) render against the ground truth.
    pub l1: f32,
    /// Mean SSIM of the raw render against the ground truth.
    pub ssim: f32,
    /// `(1 - lambda) l1 + lambda (1 - ssim)`.
    pub total: f32,
    /// `[dL/da, dL/db]` of the exposure (zero-exposure values for the plain loss).
    pub d_exposure: [f32; 2],
}

/// Device scratch and outputs of the photometric loss for one image size, reused across steps.
#[derive(Debug)]
pub struct GpuRgbLoss {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    len: u32,
    n_partials: u32,
    tmp: wgpu::Buffer,
    terms: wgpu::Buffer,
    partials: wgpu::Buffer,
    /// `d L_rgb / d render`, `width * height * channels` f32 (HWC), overwritten by each run.
    pub grad: wgpu::Buffer,
    /// [`RESULT_LEN`] f32: `[total, l1, ssim, dL/da, dL/db]` and three unspecified pad values.
    pub result: wgpu::Buffer,
}

impl GpuRgbLoss {
    /// Allocates the scratch for `width x height` images of `channels` channels.
    pub fn new(
        ctx: &GpuContext,
        width: usize,
        height: usize,
        channels: usize,
    ) -> Result<Self, GpuError> {
        let n = width
            .checked_mul(height)
            .and_then(|v| v.checked_mul(channels))
            .unwrap_or(usize::MAX);
        if n == 0 {
            return Err(GpuError::Invalid {
                what: "rgb loss",
                reason: format!("empty image {width} x {height} x {channels}"),
            });
        }
        // 5 n values are indexed in u32 by the shader.
        let len = u32::try_from(n)
            .ok()
            .filter(|&v| v.checked_mul(5).is_some())
            .ok_or_else(|| GpuError::Invalid {
                what: "rgb loss",
                reason: format!("{n} values exceed u32 indexing"),
            })?;
        let n_partials = len.div_ceil(WORKGROUP);
        Ok(Self {
            width,
            height,
            channels,
            len,
            n_partials,
            tmp: storage_output::<f32>(ctx, "rgb loss moments", 5 * n)?,
            terms: storage_output::<f32>(ctx, "rgb loss partials", 3 * n)?,
            partials: storage_output::<[f32; 4]>(
                ctx,
                "rgb loss workgroup sums",
                n_partials as usize,
            )?,
            grad: storage_output::<f32>(ctx, "rgb loss gradient", n)?,
            result: storage_output::<f32>(ctx, "rgb loss result", RESULT_LEN)?,
        })
    }

    /// Number of image values, `width * height * channels`.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// Always false: [`GpuRgbLoss::new`] refuses empty images.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Records the loss of `render` against `gt` (HWC f32 buffers of at least [`Self::len`]
    /// values) with weight `lambda_dssim` and exposure `[a, b]` (`[0, 0]`: the plain loss) into
    /// `encoder`; [`Self::grad`] and [`Self::result`] hold the outputs once it is submitted.
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        render: &wgpu::Buffer,
        gt: &wgpu::Buffer,
        lambda_dssim: f32,
        exposure: [f32; 2],
    ) -> Result<(), GpuError> {
        let need = u64::from(self.len) * 4;
        for (what, buffer) in [("rgb loss render", render), ("rgb loss gt", gt)] {
            if buffer.size() < need {
                return Err(GpuError::LengthMismatch {
                    what,
                    expected: self.len as usize,
                    got: (buffer.size() / 4) as usize,
                });
            }
        }
        let dims = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
        // Same host arithmetic as the CPU (f32 for these three, f64 for 1 / n).
        let n_f32 = self.len as f32;
        let params = Params {
            width: dims(self.width),
            height: dims(self.height),
            channels: dims(self.channels),
            len: self.len,
            n_partials: self.n_partials,
            lambda: lambda_dssim,
            inv_n: (1.0 / f64::from(self.len)) as f32,
            k_l1: (1.0 - lambda_dssim) / n_f32,
            exp_a: exposure[0].exp(),
            exp_b: exposure[1],
            c1: C1 as f32,
            c2: C2 as f32,
            taps: padded_taps(),
        };
        let kernel = ctx.kernel(&SSIM_LOSS)?;
        // A fresh uniform per call, so two encodes before one submit keep their own settings.
        let uniform = uniform_from(ctx, "rgb loss params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                render,
                gt,
                &self.tmp,
                &self.terms,
                &self.partials,
                &self.result,
                &self.grad,
            ],
        )?;
        let groups = self.len.div_ceil(WORKGROUP);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("rgb loss"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 0, &bind, groups);
        dispatch(ctx, &mut pass, &kernel, 1, &bind, groups);
        dispatch(ctx, &mut pass, &kernel, 2, &bind, 1);
        dispatch(ctx, &mut pass, &kernel, 3, &bind, groups);
        dispatch(ctx, &mut pass, &kernel, 4, &bind, groups);
        Ok(())
    }

    /// [`Self::encode`], submitted, waiting for the device (the outputs stay on the device).
    pub fn run(
        &self,
        ctx: &GpuContext,
        render: &wgpu::Buffer,
        gt: &wgpu::Buffer,
        lambda_dssim: f32,
        exposure: [f32; 2],
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_rgb_loss", values = self.len).entered();
        let mut encoder = ctx.encoder("rgb loss");
        self.encode(ctx, &mut encoder, render, gt, lambda_dssim, exposure)?;
        ctx.submit_and_wait("rgb loss", encoder)
    }

    /// Reads the scalars of the last run back.
    pub fn read(&self, ctx: &GpuContext) -> Result<RgbLossValue, GpuError> {
        let r: Vec<f32> = read_back(ctx, "rgb loss result", &self.result, RESULT_LEN)?;
        Ok(RgbLossValue {
            total: r[0],
            l1: r[1],
            ssim: r[2],
            d_exposure: [r[3], r[4]],
        })
    }
}

/// `L_rgb` of HWC host images (uploads, runs, reads back): the loss and `d L_rgb / d render`.
/// A convenience for tests and one-off evaluation; training keeps a [`GpuRgbLoss`] and device
/// buffers. Sizes must agree with `width * height * channels`, otherwise a [`GpuError`].
#[allow(clippy::too_many_arguments)]
pub fn rgb_loss_host(
    ctx: &GpuContext,
    render: &[f32],
    gt: &[f32],
    width: usize,
    height: usize,
    channels: usize,
    lambda_dssim: f32,
    exposure: [f32; 2],
) -> Result<(RgbLossValue, Vec<f32>), GpuError> {
    let loss = GpuRgbLoss::new(ctx, width, height, channels)?;
    for (what, got) in [("rgb loss render", render.len()), ("rgb loss gt", gt.len())] {
        if got != loss.len() {
            return Err(GpuError::LengthMismatch {
                what,
                expected: loss.len(),
                got,
            });
        }
    }
    let rb = storage_from(ctx, "rgb loss render", render)?;
    let gb = storage_from(ctx, "rgb loss gt", gt)?;
    loss.run(ctx, &rb, &gb, lambda_dssim, exposure)?;
    let value = loss.read(ctx)?;
    let grad = read_back(ctx, "rgb loss gradient", &loss.grad, loss.len())?;
    Ok((value, grad))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{noisy_image_pair, test_context};

    const LAMBDA: f32 = 0.2;

    #[test]
    fn losses_of_identical_images_and_determinism() {
        let Some(ctx) = test_context() else { return };
        let (render, gt) = noisy_image_pair(40, 33, 3, 6);
        let (same, _) = rgb_loss_host(&ctx, &gt, &gt, 40, 33, 3, LAMBDA, [0.0, 0.0]).expect("run");
        assert!(same.l1 == 0.0 && (same.ssim - 1.0).abs() < 1e-6 && same.total.abs() < 1e-6);
        let a = rgb_loss_host(&ctx, &render, &gt, 40, 33, 3, LAMBDA, [0.0, 0.0]).expect("run");
        let b = rgb_loss_host(&ctx, &render, &gt, 40, 33, 3, LAMBDA, [0.0, 0.0]).expect("run");
        assert_eq!(a.0, b.0);
        assert!(a
            .1
            .iter()
            .zip(&b.1)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
    }

    #[test]
    fn losses_mismatched_sizes_are_errors() {
        let Some(ctx) = test_context() else { return };
        let a = vec![0.5f32; 4 * 3 * 3];
        let err = rgb_loss_host(&ctx, &a, &a[..30], 4, 3, 3, LAMBDA, [0.0, 0.0]);
        assert!(
            matches!(err, Err(GpuError::LengthMismatch { .. })),
            "{err:?}"
        );
        let err = rgb_loss_host(&ctx, &a, &a, 5, 3, 3, LAMBDA, [0.0, 0.0]);
        assert!(
            matches!(err, Err(GpuError::LengthMismatch { .. })),
            "{err:?}"
        );
        assert!(GpuRgbLoss::new(&ctx, 0, 3, 3).is_err());
        // Device buffers smaller than the prepared size.
        let loss = GpuRgbLoss::new(&ctx, 8, 8, 3).expect("scratch");
        let small = storage_from(&ctx, "small", &a).expect("upload");
        let big = storage_from(&ctx, "big", &vec![0.5f32; 8 * 8 * 3]).expect("upload");
        let err = loss.run(&ctx, &big, &small, LAMBDA, [0.0, 0.0]);
        assert!(
            matches!(err, Err(GpuError::LengthMismatch { .. })),
            "{err:?}"
        );
        loss.run(&ctx, &big, &big, LAMBDA, [0.0, 0.0])
            .expect("matching sizes");
    }
}
