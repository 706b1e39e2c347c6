//! Three small per-iteration terms of the CPU backend (`train::cpu_backend::CpuBackend::step`) on
//! the device, so a GPU step can keep them there without reading gradients back:
//!
//! - [`GpuDensityStats`]: the densification accumulators, twin of
//!   `train::step::accumulate_density_stats` (3DGS `add_densification_stats` with AbsGS): for
//!   every surfel with a nonzero screen radius, the norms of its mean2D and AbsGS gradients are
//!   added up, its view count incremented and its largest radius kept.
//! - [`GpuScaleLoss`]: PGSR's flattening loss, twin of `train::losses::scale::scale_loss` as
//!   `train::step::add_scale_loss` calls it (visible = radius > 0): the value and `weight *
//!   dL_s/ds` added into the log-scale slots of the packed gradients.
//! - [`GpuImageError`]: the sum of squared errors of a render against its ground truth, the
//!   numerator of `train::losses::psnr`; [`psnr_of`] finishes it on the host with the CPU's
//!   formula.
//!
//! All three read the per-surfel radii of the forward pass ([`crate::project::GpuSplats::radii`],
//! one `u32` per surfel, 0 when culled) and the packed gradient records of the backward pass
//! ([`crate::GpuSurfelGrads::grads`], [`GRAD_STRIDE`] f32 per surfel in the
//! [`crate::backward::GRAD_OFFSETS`] layout). Sums are fixed-order trees (one per workgroup, then
//! one workgroup over the partials) and the visible count is an integer, so every result is
//! deterministic without float atomics; they differ from the CPU's by summation order and the
//! device's `exp` / `sqrt` rounding (see the tests for the measured differences).

use crate::backward::GRAD_STRIDE;
use crate::buffers::{check_len, read_back, storage_from, storage_output, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::{ShaderConst, GRAD_LAYOUT};
use crate::wgsl_types::shader_struct;

const WORKGROUP: u32 = 256;
/// f32 values of [`GpuScaleLoss::result`]: `[L_s, visible count]`.
pub const SCALE_RESULT_LEN: usize = 2;
/// f32 values of [`GpuImageError::result`]: `[sum of squared errors]`.
pub const IMAGE_ERROR_RESULT_LEN: usize = 1;

static WG_HEADER: [ShaderConst; 1] = [ShaderConst::u32("WG", WORKGROUP)];
/// The header of the two shaders that read the packed gradient records.
static GRADS_HEADER: &[&[ShaderConst]] = &[&GRAD_LAYOUT, &WG_HEADER];

pub(crate) static DENSITY_STATS: KernelSpec = KernelSpec {
    label: "density_stats",
    constants: GRADS_HEADER,
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/density_stats.wgsl")
    ),
    entry_points: &["accumulate"],
    bindings: &[
        Binding::uniform::<DensityParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

/// Entry points of `shaders/scale_loss.wgsl`, in [`SCALE_LOSS`] order.
const SCALE_PARTIALS: usize = 0;
const SCALE_FINISH: usize = 1;
const SCALE_GRAD: usize = 2;

pub(crate) static SCALE_LOSS: KernelSpec = KernelSpec {
    label: "scale_loss",
    constants: GRADS_HEADER,
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/scale_loss.wgsl")
    ),
    entry_points: &["scale_partials", "scale_finish", "scale_grad"],
    bindings: &[
        Binding::uniform::<ScaleLossParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static IMAGE_ERROR: KernelSpec = KernelSpec {
    label: "image_error",
    constants: &[&WG_HEADER],
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/image_error.wgsl")
    ),
    entry_points: &["partials", "finish"],
    bindings: &[
        Binding::uniform::<ImageErrorParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    /// The uniform of `density_stats.wgsl`.
    pub(crate) struct DensityParams {
        count: u32,
    }
}

shader_struct! {
    /// The uniform of `scale_loss.wgsl`.
    pub(crate) struct ScaleLossParams {
        count: u32,
        n_partials: u32,
        weight: f32,
    }
}

shader_struct! {
    /// The uniform of `image_error.wgsl`.
    pub(crate) struct ImageErrorParams {
        len: u32,
        n_partials: u32,
    }
}

/// `count` surfels as the shaders' u32, refusing counts whose packed records (`GRAD_STRIDE`
/// f32 each) could not be indexed in u32.
fn surfel_count(what: &'static str, count: usize) -> Result<u32, GpuError> {
    count
        .checked_mul(GRAD_STRIDE)
        .and_then(|v| u32::try_from(v).ok())
        .map(|_| count as u32)
        .ok_or_else(|| GpuError::Invalid {
            what,
            reason: format!("{count} surfels exceed u32 indexing of the packed gradients"),
        })
}

/// The densification accumulators on the host, as `train::Model` keeps them (one entry per
/// surfel in each).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DensityStatsHost {
    /// Sum over views of `|dL/d mean2D|` (`Model::grad_accum`).
    pub grad_accum: Vec<f32>,
    /// Sum over views of the AbsGS norm (`Model::abs_grad_accum`).
    pub abs_grad_accum: Vec<f32>,
    /// Views in which the surfel was visible (`Model::denom`).
    pub denom: Vec<u32>,
    /// Largest screen radius (`Model::max_radii`).
    pub max_radii: Vec<f32>,
}

impl DensityStatsHost {
    /// Zeroed accumulators for `count` surfels (what densification resets them to).
    pub fn zeros(count: usize) -> Self {
        Self {
            grad_accum: vec![0.0; count],
            abs_grad_accum: vec![0.0; count],
            denom: vec![0; count],
            max_radii: vec![0.0; count],
        }
    }
}

/// The densification accumulators on the device, one value per surfel in each buffer.
#[derive(Debug)]
pub struct GpuDensityStats {
    /// f32 per surfel: sum of `|dL/d mean2D|`.
    pub grad_accum: wgpu::Buffer,
    /// f32 per surfel: sum of the AbsGS norms.
    pub abs_grad_accum: wgpu::Buffer,
    /// u32 per surfel: views in which it was visible.
    pub denom: wgpu::Buffer,
    /// f32 per surfel: largest screen radius.
    pub max_radii: wgpu::Buffer,
    /// Number of surfels.
    pub count: usize,
}

impl GpuDensityStats {
    /// Uploads `stats`, whose four buffers must have the same length.
    pub fn upload(ctx: &GpuContext, stats: &DensityStatsHost) -> Result<Self, GpuError> {
        let count = stats.grad_accum.len();
        for (what, len) in [
            ("density abs_grad_accum", stats.abs_grad_accum.len()),
            ("density denom", stats.denom.len()),
            ("density max_radii", stats.max_radii.len()),
        ] {
            if len != count {
                return Err(GpuError::LengthMismatch {
                    what,
                    expected: count,
                    got: len,
                });
            }
        }
        surfel_count("density stats", count)?;
        Ok(Self {
            grad_accum: storage_from(ctx, "density grad_accum", &stats.grad_accum)?,
            abs_grad_accum: storage_from(ctx, "density abs_grad_accum", &stats.abs_grad_accum)?,
            denom: storage_from(ctx, "density denom", &stats.denom)?,
            max_radii: storage_from(ctx, "density max_radii", &stats.max_radii)?,
            count,
        })
    }

    /// Reads the accumulators back.
    pub fn download(&self, ctx: &GpuContext) -> Result<DensityStatsHost, GpuError> {
        let n = self.count;
        Ok(DensityStatsHost {
            grad_accum: read_back(ctx, "density grad_accum", &self.grad_accum, n)?,
            abs_grad_accum: read_back(ctx, "density abs_grad_accum", &self.abs_grad_accum, n)?,
            denom: read_back(ctx, "density denom", &self.denom, n)?,
            max_radii: read_back(ctx, "density max_radii", &self.max_radii, n)?,
        })
    }

    /// Records the accumulation of one view into `encoder`: `radii` is the forward's per-surfel
    /// radius (at least [`Self::count`] u32, [`crate::project::GpuSplats::radii`]), `grads`
    /// the backward's packed records (at least `GRAD_STRIDE * count` f32,
    /// [`crate::GpuSurfelGrads::grads`]). Surfels with radius 0 are left alone.
    pub fn encode_accumulate(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        radii: &wgpu::Buffer,
        grads: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let count = surfel_count("density stats", self.count)?;
        check_len("density radii", radii, self.count)?;
        check_len("density packed grads", grads, GRAD_STRIDE * self.count)?;
        if count == 0 {
            return Ok(());
        }
        let params = DensityParams { count };
        let kernel = ctx.kernel(&DENSITY_STATS)?;
        let uniform = uniform_from(ctx, "density params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                radii,
                grads,
                &self.grad_accum,
                &self.abs_grad_accum,
                &self.denom,
                &self.max_radii,
            ],
        )?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("density stats"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 0, &bind, count.div_ceil(WORKGROUP));
        Ok(())
    }

    /// [`Self::encode_accumulate`], submitted, waiting for the device.
    pub fn accumulate(
        &self,
        ctx: &GpuContext,
        radii: &wgpu::Buffer,
        grads: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_density_stats", count = self.count).entered();
        let mut encoder = ctx.encoder("density stats");
        self.encode_accumulate(ctx, &mut encoder, radii, grads)?;
        ctx.submit_and_wait("density stats", encoder)
    }
}

/// Device scratch and result of the scale loss for a fixed surfel count, reused across steps
/// (make a new one when densification changes the count).
#[derive(Debug)]
pub struct GpuScaleLoss {
    /// Number of surfels.
    pub count: usize,
    n_partials: u32,
    partial_sums: wgpu::Buffer,
    partial_counts: wgpu::Buffer,
    /// `[visible count]` (u32) of the last run, read by the gradient pass.
    total: wgpu::Buffer,
    /// [`SCALE_RESULT_LEN`] f32: `[L_s, visible count]` of the last run (unweighted, as the
    /// CPU's `add_scale_loss` returns it; the count as f32, exact below 2^24).
    pub result: wgpu::Buffer,
}

impl GpuScaleLoss {
    /// Allocates the scratch for `count` surfels.
    pub fn new(ctx: &GpuContext, count: usize) -> Result<Self, GpuError> {
        let n_partials = surfel_count("scale loss", count)?.div_ceil(WORKGROUP);
        Ok(Self {
            count,
            n_partials,
            partial_sums: storage_output::<f32>(ctx, "scale loss sums", n_partials as usize)?,
            partial_counts: storage_output::<u32>(ctx, "scale loss counts", n_partials as usize)?,
            total: storage_output::<u32>(ctx, "scale loss count", 1)?,
            result: storage_output::<f32>(ctx, "scale loss result", SCALE_RESULT_LEN)?,
        })
    }

    /// Records the scale loss into `encoder`: `log_scales` is 3 f32 per surfel
    /// ([`crate::project::GpuSurfels::log_scales`]), `radii` the forward's radius per surfel
    /// (visible: radius > 0), `grads` the packed records the gradient `weight * dL_s/ds` is
    /// ADDED into (log-scale slots only). `weight <= 0` (the CPU skips the loss) records only a
    /// clear of [`Self::result`], so it reads 0, as the CPU's value.
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        log_scales: &wgpu::Buffer,
        radii: &wgpu::Buffer,
        grads: &wgpu::Buffer,
        weight: f32,
    ) -> Result<(), GpuError> {
        let count = surfel_count("scale loss", self.count)?;
        check_len("scale loss log_scales", log_scales, 3 * self.count)?;
        check_len("scale loss radii", radii, self.count)?;
        check_len("scale loss packed grads", grads, GRAD_STRIDE * self.count)?;
        if weight <= 0.0 {
            encoder.clear_buffer(&self.result, 0, None);
            return Ok(());
        }
        let params = ScaleLossParams {
            count,
            n_partials: self.n_partials,
            weight,
        };
        let kernel = ctx.kernel(&SCALE_LOSS)?;
        // A fresh uniform per call, so two encodes before one submit keep their own weight.
        let uniform = uniform_from(ctx, "scale loss params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                radii,
                log_scales,
                grads,
                &self.partial_sums,
                &self.partial_counts,
                &self.total,
                &self.result,
            ],
        )?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("scale loss"),
            timestamp_writes: None,
        });
        dispatch(
            ctx,
            &mut pass,
            &kernel,
            SCALE_PARTIALS,
            &bind,
            self.n_partials,
        );
        // Always one workgroup, so zero surfels still write a zero value and count.
        dispatch(ctx, &mut pass, &kernel, SCALE_FINISH, &bind, 1);
        dispatch(ctx, &mut pass, &kernel, SCALE_GRAD, &bind, self.n_partials);
        Ok(())
    }

    /// [`Self::encode`], submitted, waiting for the device (the outputs stay on the device).
    pub fn run(
        &self,
        ctx: &GpuContext,
        log_scales: &wgpu::Buffer,
        radii: &wgpu::Buffer,
        grads: &wgpu::Buffer,
        weight: f32,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_scale_loss", count = self.count).entered();
        let mut encoder = ctx.encoder("scale loss");
        self.encode(ctx, &mut encoder, log_scales, radii, grads, weight)?;
        ctx.submit_and_wait("scale loss", encoder)
    }

    /// Reads the value `L_s` of the last run back.
    pub fn read(&self, ctx: &GpuContext) -> Result<f32, GpuError> {
        let r: Vec<f32> = read_back(ctx, "scale loss result", &self.result, SCALE_RESULT_LEN)?;
        Ok(r[0])
    }

    /// Reads the number of visible surfels of the last run back (0 after a skipped run).
    pub fn read_visible(&self, ctx: &GpuContext) -> Result<usize, GpuError> {
        let r: Vec<f32> = read_back(ctx, "scale loss result", &self.result, SCALE_RESULT_LEN)?;
        Ok(r[1] as usize)
    }
}

/// Device scratch and result of the squared image error for a fixed number of values.
#[derive(Debug)]
pub struct GpuImageError {
    len: u32,
    n_partials: u32,
    partial_sums: wgpu::Buffer,
    /// [`IMAGE_ERROR_RESULT_LEN`] f32: the sum of squared errors of the last run.
    pub result: wgpu::Buffer,
}

impl GpuImageError {
    /// Allocates the scratch for images of `len` values (`3 * width * height` for RGB).
    pub fn new(ctx: &GpuContext, len: usize) -> Result<Self, GpuError> {
        let len_u32 =
            u32::try_from(len)
                .ok()
                .filter(|&v| v > 0)
                .ok_or_else(|| GpuError::Invalid {
                    what: "image error",
                    reason: format!("{len} values (1 to {} supported)", u32::MAX),
                })?;
        let n_partials = len_u32.div_ceil(WORKGROUP);
        Ok(Self {
            len: len_u32,
            n_partials,
            partial_sums: storage_output::<f32>(ctx, "image error sums", n_partials as usize)?,
            result: storage_output::<f32>(ctx, "image error result", IMAGE_ERROR_RESULT_LEN)?,
        })
    }

    /// Number of image values compared.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// Always false: [`Self::new`] refuses empty images.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Records the sum over the first [`Self::len`] values of `(render - gt)^2` into
    /// [`Self::result`]. Both buffers may be longer: the RGB plane at the start of
    /// [`crate::composite::GpuImages::pixels`] (`3 * width * height` values, HWC) is passed as
    /// is, as [`crate::losses::GpuRgbLoss`] takes it, with the ground truth of
    /// [`crate::GpuImage::buffer`].
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        render: &wgpu::Buffer,
        gt: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        check_len("image error render", render, self.len())?;
        check_len("image error gt", gt, self.len())?;
        let params = ImageErrorParams {
            len: self.len,
            n_partials: self.n_partials,
        };
        let kernel = ctx.kernel(&IMAGE_ERROR)?;
        let uniform = uniform_from(ctx, "image error params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[&uniform, render, gt, &self.partial_sums, &self.result],
        )?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("image error"),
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
        render: &wgpu::Buffer,
        gt: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_image_error", len = self.len).entered();
        let mut encoder = ctx.encoder("image error");
        self.encode(ctx, &mut encoder, render, gt)?;
        ctx.submit_and_wait("image error", encoder)
    }

    /// Reads the sum of squared errors of the last run back.
    pub fn read(&self, ctx: &GpuContext) -> Result<f32, GpuError> {
        let r: Vec<f32> = read_back(ctx, "image error result", &self.result, 1)?;
        Ok(r[0])
    }

    /// Reads the last run back as a PSNR in dB ([`psnr_of`]).
    pub fn read_psnr(&self, ctx: &GpuContext) -> Result<f64, GpuError> {
        Ok(psnr_of(self.read(ctx)?, self.len()))
    }
}

/// The PSNR (dB, peak 1) of a sum of squared errors over `len` values, with the formula of
/// `train::losses::psnr`: `-10 log10(sum / len)` in f64; `+inf` for identical images, NaN for
/// `len == 0` (the CPU's value for empty images).
pub fn psnr_of(sum: f32, len: usize) -> f64 {
    if len == 0 {
        return f64::NAN;
    }
    let mse = f64::from(sum) / len as f64;
    -10.0 * mse.log10()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::storage_zeroed;
    use crate::testing::test_context;
    use scene::rng::SplitMix64;

    #[test]
    fn density_stats_round_trip_and_check_lengths() {
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(5);
        let n = 300;
        let host = DensityStatsHost {
            grad_accum: (0..n).map(|_| rng.range_f32(0.0, 1.0)).collect(),
            abs_grad_accum: (0..n).map(|_| rng.range_f32(0.0, 1.0)).collect(),
            denom: (0..n).map(|_| rng.next_u32()).collect(),
            max_radii: (0..n).map(|_| rng.range_f32(0.0, 100.0)).collect(),
        };
        let stats = GpuDensityStats::upload(&ctx, &host).expect("upload");
        assert_eq!(stats.count, n);
        assert_eq!(stats.download(&ctx).expect("download"), host);
        // Empty stats round-trip too (zero-sized buffers are padded, the count is 0).
        let empty = GpuDensityStats::upload(&ctx, &DensityStatsHost::default()).expect("upload");
        assert_eq!(
            empty.download(&ctx).expect("download"),
            DensityStatsHost::default()
        );
        for bad in [
            DensityStatsHost {
                denom: vec![0; n - 1],
                ..host.clone()
            },
            DensityStatsHost {
                max_radii: vec![0.0; n + 1],
                ..host.clone()
            },
            DensityStatsHost {
                abs_grad_accum: Vec::new(),
                ..host.clone()
            },
        ] {
            assert!(matches!(
                GpuDensityStats::upload(&ctx, &bad),
                Err(GpuError::LengthMismatch { .. })
            ));
        }
        // Short radii or gradients are refused before anything is recorded.
        let radii = storage_zeroed::<u32>(&ctx, "radii", n).expect("alloc");
        let short_radii = storage_zeroed::<u32>(&ctx, "radii", n - 1).expect("alloc");
        let grads = storage_zeroed::<f32>(&ctx, "grads", GRAD_STRIDE * n).expect("alloc");
        let short_grads = storage_zeroed::<f32>(&ctx, "grads", GRAD_STRIDE * n - 1).expect("alloc");
        let length = |r: Result<(), GpuError>| matches!(r, Err(GpuError::LengthMismatch { .. }));
        assert!(length(stats.accumulate(&ctx, &short_radii, &grads)));
        assert!(length(stats.accumulate(&ctx, &radii, &short_grads)));
        // All radii zero: nothing changes.
        stats.accumulate(&ctx, &radii, &grads).expect("accumulate");
        assert_eq!(stats.download(&ctx).expect("download"), host);
    }
}
