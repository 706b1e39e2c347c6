//! The warm-up trainer's device backend, [`GpuWarmup`]: `train::DeviceBackend` over this
//! crate's kernels, so `train --backend wgpu` runs each iteration on the GPU with the model,
//! its Adam moments and the density accumulators resident there. One step is the CPU step's
//! numerics in the same order: render, L1 (with the view's exposure) + SSIM (+ PGSR's
//! single-view term), the render
//! backward, the scale loss, the density accumulators, Adam per group; one small read-back of
//! the loss values and PSNR per step. Ground truth and its edge weight are uploaded once per
//! view. Density control stays on the host (`train::Trainer` downloads and re-uploads around it).

use crate::backward::render_backward_device;
use crate::buffers::{read_back, storage_zeroed};
use crate::context::GpuContext;
use crate::depth_normal::{GpuEdgeWeight, GpuImageLosses};
use crate::error::GpuError;
use crate::losses::RESULT_LEN;
use crate::model::{GpuModel, GroupMoments, ModelMoments};
use crate::render::render;
use crate::step::{encode_adam_groups, GpuImage, GroupRates};
use crate::surfel_terms::{
    psnr_of, DensityStatsHost, GpuDensityStats, GpuImageError, GpuScaleLoss,
};
use splat::{CameraF, RenderSettings};
use train::adam::Moments;
use train::step::LossValues;
use train::{DeviceBackend, DeviceJob, DeviceOutcome, Model, TrainError};

/// Offsets in the per-step report buffer: the RGB loss record, then the single-view loss, the
/// scale loss and the image's summed squared error.
const REPORT_SV: usize = RESULT_LEN;
const REPORT_SCALE: usize = RESULT_LEN + 1;
const REPORT_ERROR: usize = RESULT_LEN + 2;
const REPORT_LEN: usize = RESULT_LEN + 4;

fn device_error(e: GpuError) -> TrainError {
    TrainError::Device(e.to_string())
}

/// A training view on the device.
struct DeviceView {
    image: GpuImage,
    weight: GpuEdgeWeight,
}

/// Scratch for one image size.
struct Sized {
    width: usize,
    height: usize,
    losses: GpuImageLosses,
    error: GpuImageError,
}

/// The model on the device with what its steps need.
struct Resident {
    model: GpuModel,
    stats: GpuDensityStats,
    scale: GpuScaleLoss,
}

/// The wgpu backend of the warm-up trainer.
pub struct GpuWarmup {
    ctx: GpuContext,
    resident: Option<Resident>,
    views: Vec<Option<DeviceView>>,
    sized: Option<Sized>,
    report: wgpu::Buffer,
}

impl GpuWarmup {
    /// A backend on `ctx`'s adapter (no model until the trainer uploads one).
    pub fn new(ctx: GpuContext) -> Result<Self, GpuError> {
        let report = storage_zeroed::<f32>(&ctx, "step report", REPORT_LEN)?;
        Ok(Self {
            ctx,
            resident: None,
            views: Vec::new(),
            sized: None,
            report,
        })
    }

    /// A backend on the default adapter, boxed for `train::RunOptions::device`.
    pub fn open() -> Result<Box<dyn DeviceBackend>, TrainError> {
        let ctx = GpuContext::new().map_err(device_error)?;
        Ok(Box::new(Self::new(ctx).map_err(device_error)?))
    }

    fn resident(&mut self) -> Result<&mut Resident, TrainError> {
        self.resident
            .as_mut()
            .ok_or_else(|| TrainError::Device("no model on the device (upload first)".into()))
    }

    /// Uploads view `v`'s image and edge weight on its first use.
    fn ensure_view(&mut self, v: usize, image: &[f32], w: usize, h: usize) -> Result<(), GpuError> {
        if self.views.len() <= v {
            self.views.resize_with(v + 1, || None);
        }
        let fits = self.views[v]
            .as_ref()
            .is_some_and(|d| (d.image.width, d.image.height) == (w, h));
        if !fits {
            let image = GpuImage::upload(&self.ctx, image, w, h)?;
            let weight = GpuEdgeWeight::new(&self.ctx, &image)?;
            self.views[v] = Some(DeviceView { image, weight });
        }
        Ok(())
    }

    fn ensure_sized(&mut self, w: usize, h: usize) -> Result<(), GpuError> {
        let fits = self
            .sized
            .as_ref()
            .is_some_and(|s| (s.width, s.height) == (w, h));
        if !fits {
            self.sized = None;
            self.sized = Some(Sized {
                width: w,
                height: h,
                losses: GpuImageLosses::new(&self.ctx, w, h)?,
                error: GpuImageError::new(&self.ctx, 3 * w * h)?,
            });
        }
        Ok(())
    }

    fn step_on_device(&mut self, job: &DeviceJob<'_>) -> Result<DeviceOutcome, GpuError> {
        let camera = CameraF::<f32>::new(job.camera);
        let (w, h) = (camera.width, camera.height);
        self.ensure_view(job.view, job.image, w, h)?;
        self.ensure_sized(w, h)?;
        let missing = |what: &str| GpuError::Invalid {
            what: "gpu warm-up step",
            reason: format!("{what} missing"),
        };
        let ctx = &self.ctx;
        let res = self.resident.as_mut().ok_or_else(|| missing("model"))?;
        let view = self.views[job.view]
            .as_ref()
            .ok_or_else(|| missing("view"))?;
        let sized = self.sized.as_ref().ok_or_else(|| missing("scratch"))?;

        let frame = render(ctx, &res.model.surfels, &camera, &job.settings)?;
        let mut encoder = ctx.encoder("warm-up losses");
        let has_depth = sized.losses.encode(
            ctx,
            &mut encoder,
            &frame,
            &view.image,
            &view.weight,
            job.lambda_dssim,
            job.exposure.unwrap_or([0.0; 2]),
            job.single_view_weight,
        )?;
        sized
            .error
            .encode(ctx, &mut encoder, &frame.images.pixels, &view.image.buffer)?;
        ctx.submit_and_wait("warm-up losses", encoder)?;

        let grads = render_backward_device(
            ctx,
            &res.model.surfels,
            &frame,
            &sized.losses.upstream,
            has_depth,
        )?;
        let radii = &frame.splats.radii;
        let mut encoder = ctx.encoder("warm-up update");
        if job.scale_loss_weight > 0.0 {
            res.scale.encode(
                ctx,
                &mut encoder,
                &res.model.surfels.log_scales,
                radii,
                &grads.grads,
                job.scale_loss_weight,
            )?;
        }
        if job.accumulate_density {
            res.stats
                .encode_accumulate(ctx, &mut encoder, radii, &grads.grads)?;
        }
        res.model.step += 1;
        encode_adam_groups(
            ctx,
            &mut encoder,
            &res.model,
            &grads.grads,
            &GroupRates::from(&job.rates),
        )?;
        let f = 4u64;
        let report = &self.report;
        encoder.clear_buffer(report, 0, None);
        let rgb = (RESULT_LEN * 4) as u64;
        encoder.copy_buffer_to_buffer(&sized.losses.rgb.result, 0, report, 0, rgb);
        if has_depth {
            let sv = &sized.losses.single_view.result;
            encoder.copy_buffer_to_buffer(sv, 0, report, REPORT_SV as u64 * f, f);
        }
        if job.scale_loss_weight > 0.0 {
            let at = REPORT_SCALE as u64 * f;
            encoder.copy_buffer_to_buffer(&res.scale.result, 0, report, at, f);
        }
        let at = REPORT_ERROR as u64 * f;
        encoder.copy_buffer_to_buffer(&sized.error.result, 0, report, at, f);
        ctx.submit_and_wait("warm-up update", encoder)?;

        let r: Vec<f32> = read_back(ctx, "step report", report, REPORT_LEN)?;
        let (sv, scale) = (f64::from(r[REPORT_SV]), f64::from(r[REPORT_SCALE]));
        let total = f64::from(r[0])
            + f64::from(job.single_view_weight * r[REPORT_SV])
            + f64::from(job.scale_loss_weight) * scale;
        Ok(DeviceOutcome {
            losses: LossValues {
                total,
                l1: f64::from(r[1]),
                ssim: f64::from(r[2]),
                scale,
                single_view: sv,
                ..LossValues::default()
            },
            psnr: psnr_of(r[REPORT_ERROR], 3 * w * h),
            d_exposure: if job.exposure.is_some() {
                [r[3], r[4]]
            } else {
                [0.0; 2]
            },
        })
    }
}

fn to_gpu_moments(m: &Moments) -> GroupMoments {
    GroupMoments {
        m: m.m.clone(),
        v: m.v.clone(),
    }
}

fn to_host_moments(m: GroupMoments) -> Moments {
    Moments { m: m.m, v: m.v }
}

impl DeviceBackend for GpuWarmup {
    fn describe(&self) -> String {
        format!("wgpu on {}", self.ctx.describe())
    }

    fn upload(&mut self, model: &Model) -> Result<(), TrainError> {
        if !model.is_consistent() {
            return Err(TrainError::Device(
                "the model's buffers disagree on the surfel count".into(),
            ));
        }
        let moments = ModelMoments {
            means: to_gpu_moments(&model.means_moments),
            rotations: to_gpu_moments(&model.rotations_moments),
            log_scales: to_gpu_moments(&model.log_scales_moments),
            opacity: to_gpu_moments(&model.opacity_moments),
            sh: to_gpu_moments(&model.sh_moments),
        };
        let stats = DensityStatsHost {
            grad_accum: model.grad_accum.clone(),
            abs_grad_accum: model.abs_grad_accum.clone(),
            denom: model.denom.clone(),
            max_radii: model.max_radii.clone(),
        };
        // Free the old model before allocating the new one.
        self.resident = None;
        let ctx = &self.ctx;
        let made = (|| {
            Ok::<_, GpuError>(Resident {
                model: GpuModel::upload(ctx, &model.surfels, model.step, Some(&moments))?,
                stats: GpuDensityStats::upload(ctx, &stats)?,
                scale: GpuScaleLoss::new(ctx, model.count())?,
            })
        })()
        .map_err(device_error)?;
        self.resident = Some(made);
        Ok(())
    }

    fn download(&mut self, model: &mut Model) -> Result<(), TrainError> {
        let ctx = &self.ctx;
        let res = self
            .resident
            .as_ref()
            .ok_or_else(|| TrainError::Device("no model on the device".into()))?;
        let surfels = res.model.download(ctx).map_err(device_error)?;
        let m = res.model.read_moments(ctx).map_err(device_error)?;
        let stats = res.stats.download(ctx).map_err(device_error)?;
        model.surfels = surfels;
        model.means_moments = to_host_moments(m.means);
        model.rotations_moments = to_host_moments(m.rotations);
        model.log_scales_moments = to_host_moments(m.log_scales);
        model.opacity_moments = to_host_moments(m.opacity);
        model.sh_moments = to_host_moments(m.sh);
        model.step = res.model.step;
        model.grad_accum = stats.grad_accum;
        model.abs_grad_accum = stats.abs_grad_accum;
        model.denom = stats.denom;
        model.max_radii = stats.max_radii;
        Ok(())
    }

    fn step(&mut self, job: &DeviceJob<'_>) -> Result<DeviceOutcome, TrainError> {
        self.resident()?;
        let _span = tracing::trace_span!("gpu_warmup_step", iteration = job.iteration).entered();
        self.step_on_device(job).map_err(|e| {
            TrainError::Device(format!(
                "iteration {}, view '{}': {e}",
                job.iteration, job.camera.name
            ))
        })
    }

    fn observe(
        &mut self,
        camera: &scene::Camera,
        settings: &RenderSettings,
    ) -> Result<Vec<u32>, TrainError> {
        let res = self
            .resident
            .as_ref()
            .ok_or_else(|| TrainError::Device("no model on the device".into()))?;
        let ctx = &self.ctx;
        let cam = CameraF::<f32>::new(camera);
        let frame = render(ctx, &res.model.surfels, &cam, settings).map_err(device_error)?;
        let n = frame.images.count;
        read_back(ctx, "observe", &frame.images.observe, n).map_err(device_error)
    }
}
