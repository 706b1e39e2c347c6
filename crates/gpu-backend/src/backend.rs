//! The trainer's wgpu executor, [`WgpuBackend`]: `train::Backend` over the `gpu` kernels, so
//! `train --backend wgpu` runs every iteration of both stages on the GPU with the model, its
//! Adam moments and the density accumulators resident there. It executes the trainer's
//! `StepPlan` as `train::CpuBackend` does, in the same order: render; L1 (with the view's
//! exposure) + SSIM, PGSR's single-view term, the mask loss; the multi-view losses against a
//! neighbour render; stage 2's co-evolution terms ([`crate::coevolution`]); the render
//! backward(s), the mesh-side chain, the scale loss, the density accumulators, Adam per group.
//! Per step one small read-back of the loss values and PSNR (plus the multi-view mask and the
//! mesh-loss values when those run). Ground truth, its edge weight, its grey image and its
//! object mask are uploaded once per view. Density control, the orientation refresh and the
//! mesh-guided density stay on the host (`train` downloads and re-uploads around them).

use crate::coevolution::GpuCoEvolution;
use crate::convert::{density_stats, model_moments, set_density_stats, set_model_moments};
use gpu::backward::render_backward_device;
use gpu::buffers::{read_back, storage_from, storage_zeroed};
use gpu::context::GpuContext;
use gpu::depth_normal::{GpuEdgeWeight, GpuImageLosses};
use gpu::error::GpuError;
use gpu::losses::RESULT_LEN;
use gpu::mask_loss::GpuMaskLoss;
use gpu::model::GpuModel;
use gpu::multiview::{add_parameter_grads, GpuGreyImage, GpuMultiViewLoss, MultiViewFrames};
use gpu::render::render;
use gpu::step::{encode_adam_groups, GpuImage};
use gpu::surfel_terms::{psnr_of, GpuDensityStats, GpuImageError, GpuScaleLoss};
use mesh::supervision::MeshLossValues;
use scene::rng::Xoshiro256PlusPlus;
use splat::{CameraF, RenderSettings};
use std::time::Instant;
use train::backend::MeshLoopSetup;
use train::step::LossValues;
use train::{Backend, Model, StepOutcome, StepPlan, TrainError};

/// Offsets in the per-step report buffer: the RGB loss record, then the single-view loss, the
/// scale loss, the image's summed squared error and the mask loss.
const REPORT_SV: usize = RESULT_LEN;
const REPORT_SCALE: usize = RESULT_LEN + 1;
const REPORT_ERROR: usize = RESULT_LEN + 2;
const REPORT_MASK: usize = RESULT_LEN + 3;
const REPORT_LEN: usize = RESULT_LEN + 4;

fn device_error(e: GpuError) -> TrainError {
    TrainError::Device(e.to_string())
}

/// A training view on the device.
struct DeviceView {
    image: GpuImage,
    weight: GpuEdgeWeight,
    /// Its grey image for the NCC term, at `grey_scale` (made on first use).
    grey: Option<GpuGreyImage>,
    grey_scale: f64,
    /// Its object mask for the mask loss (uploaded on first use).
    mask: Option<wgpu::Buffer>,
}

/// Scratch for one image size.
struct Sized {
    width: usize,
    height: usize,
    losses: GpuImageLosses,
    error: GpuImageError,
    mask: GpuMaskLoss,
}

/// The model on the device with what its steps need.
struct Resident {
    model: GpuModel,
    stats: GpuDensityStats,
    scale: GpuScaleLoss,
}

/// The wgpu backend of the warm-up trainer.
pub struct WgpuBackend {
    ctx: GpuContext,
    resident: Option<Resident>,
    views: Vec<Option<DeviceView>>,
    sized: Option<Sized>,
    report: wgpu::Buffer,
    multi_view: Option<GpuMultiViewLoss>,
    coevolution: Option<GpuCoEvolution>,
}

impl WgpuBackend {
    /// A backend on `ctx`'s adapter (no model until the trainer uploads one).
    pub fn new(ctx: GpuContext) -> Result<Self, GpuError> {
        let report = storage_zeroed::<f32>(&ctx, "step report", REPORT_LEN)?;
        Ok(Self {
            ctx,
            resident: None,
            views: Vec::new(),
            sized: None,
            report,
            multi_view: None,
            coevolution: None,
        })
    }

    /// A backend on the default adapter, boxed for `train::RunOptions::device`.
    pub fn open() -> Result<Box<dyn Backend>, TrainError> {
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
            self.views[v] = Some(DeviceView {
                image,
                weight,
                grey: None,
                grey_scale: 0.0,
                mask: None,
            });
        }
        Ok(())
    }

    /// Makes view `v`'s grey image at `scale` (its RGB image uploaded by [`Self::ensure_view`]).
    fn ensure_grey(
        &mut self,
        v: usize,
        image: &[f32],
        w: usize,
        h: usize,
        scale: f64,
    ) -> Result<(), GpuError> {
        self.ensure_view(v, image, w, h)?;
        if let Some(d) = self.views[v].as_mut() {
            if d.grey.is_none() || d.grey_scale != scale {
                d.grey = Some(GpuGreyImage::from_rgb(&self.ctx, image, w, h, scale)?);
                d.grey_scale = scale;
            }
        }
        Ok(())
    }

    /// Uploads view `v`'s mask on its first use (its image uploaded by [`Self::ensure_view`]).
    fn ensure_mask(&mut self, v: usize, mask: &[f32]) -> Result<(), GpuError> {
        if let Some(d) = self.views.get_mut(v).and_then(|d| d.as_mut()) {
            if d.mask.is_none() {
                d.mask = Some(storage_from(&self.ctx, "view mask", mask)?);
            }
        }
        Ok(())
    }

    fn ensure_multi_view(
        &mut self,
        reference: (usize, usize),
        neighbour: (usize, usize),
    ) -> Result<(), GpuError> {
        let fits = self
            .multi_view
            .as_ref()
            .is_some_and(|m| m.reference_size == reference && m.neighbour_size == neighbour);
        if !fits {
            self.multi_view = None;
            self.multi_view = Some(GpuMultiViewLoss::new(&self.ctx, reference, neighbour)?);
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
                mask: GpuMaskLoss::new(&self.ctx, w * h)?,
            });
        }
        Ok(())
    }

    fn step_on_device(
        &mut self,
        job: &StepPlan<'_>,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<StepOutcome, GpuError> {
        let camera = CameraF::<f32>::new(job.camera);
        let (w, h) = (camera.width, camera.height);
        self.ensure_view(job.view, job.image, w, h)?;
        if let Some(m) = &job.mask {
            self.ensure_mask(job.view, m.mask)?;
        }
        self.ensure_sized(w, h)?;
        let neighbour_camera = job.multi_view.map(|mv| CameraF::<f32>::new(mv.camera));
        if let (Some(mv), Some(nc)) = (&job.multi_view, &neighbour_camera) {
            let (nw, nh) = (nc.width, nc.height);
            self.ensure_grey(job.view, job.image, w, h, mv.settings.ncc_scale)?;
            self.ensure_grey(mv.view, mv.image, nw, nh, mv.settings.ncc_scale)?;
            self.ensure_multi_view((w, h), (nw, nh))?;
        }
        let missing = |what: &str| GpuError::Invalid {
            what: "gpu training step",
            reason: format!("{what} missing"),
        };
        let ctx = &self.ctx;
        let res = self.resident.as_mut().ok_or_else(|| missing("model"))?;
        let view = self.views[job.view]
            .as_ref()
            .ok_or_else(|| missing("view"))?;
        let sized = self.sized.as_ref().ok_or_else(|| missing("scratch"))?;
        let upstream = &sized.losses.upstream;

        let frame = render(ctx, &res.model.surfels, &camera, &job.settings)?;
        let mut encoder = ctx.encoder("image losses");
        let mut has_depth = sized.losses.encode(
            ctx,
            &mut encoder,
            &frame,
            &view.image,
            &view.weight,
            job.lambda_dssim,
            job.exposure.unwrap_or([0.0; 2]),
            job.single_view_weight,
        )?;
        if let Some(m) = &job.mask {
            let mask = view.mask.as_ref().ok_or_else(|| missing("view mask"))?;
            let planes = &frame.images.pixels;
            sized
                .mask
                .encode(ctx, &mut encoder, planes, mask, m.weight, upstream)?;
        }
        sized
            .error
            .encode(ctx, &mut encoder, &frame.images.pixels, &view.image.buffer)?;
        ctx.submit_and_wait("image losses", encoder)?;

        // The multi-view losses against the neighbour's render (added into the upstream).
        let mut neighbour = None;
        let (mut geometric, mut ncc) = (0.0, 0.0);
        if let (Some(mv), Some(nc)) = (&job.multi_view, &neighbour_camera) {
            let loss = self
                .multi_view
                .as_mut()
                .ok_or_else(|| missing("multi-view"))?;
            let grey = |v: usize| {
                self.views
                    .get(v)
                    .and_then(|d| d.as_ref())
                    .and_then(|d| d.grey.as_ref())
                    .ok_or_else(|| missing("grey image"))
            };
            let nframe = render(ctx, &res.model.surfels, nc, &job.settings)?;
            let frames = MultiViewFrames {
                reference: &frame,
                neighbour: &nframe,
                reference_camera: job.camera,
                neighbour_camera: mv.camera,
                reference_grey: grey(job.view)?,
                neighbour_grey: grey(mv.view)?,
            };
            let settings = mv.settings;
            let v = loss.run(ctx, &frames, &settings, rng, upstream)?;
            (geometric, ncc) = (v.geometric, v.ncc);
            has_depth = true;
            neighbour = Some(nframe);
        }

        // Stage 2's terms after the image losses, as the CPU's hook.
        let mut mesh = MeshLossValues::default();
        let mut proxy_faces = 0;
        if let Some(terms) = &job.mesh {
            let co = self
                .coevolution
                .as_mut()
                .ok_or_else(|| missing("mesh loop"))?;
            mesh = co.forward(ctx, &frame, job.camera, &res.model.surfels, terms, upstream)?;
            has_depth |= mesh.count > 0 && !terms.detach_surfel_side;
            if terms.active {
                proxy_faces = co.face_count();
            }
        }

        let grads = render_backward_device(ctx, &res.model.surfels, &frame, upstream, has_depth)?;
        if let (Some(mv), Some(nframe)) = (&job.multi_view, &neighbour) {
            if mv.settings.geo_weight > 0.0 {
                let loss = self
                    .multi_view
                    .as_ref()
                    .ok_or_else(|| missing("multi-view"))?;
                let ng = render_backward_device(
                    ctx,
                    &res.model.surfels,
                    nframe,
                    &loss.neighbour_upstream,
                    true,
                )?;
                add_parameter_grads(ctx, &grads, &ng)?;
            }
        }
        if let Some(terms) = &job.mesh {
            let co = self
                .coevolution
                .as_mut()
                .ok_or_else(|| missing("mesh loop"))?;
            co.backward(ctx, terms, &grads)?;
        }
        let radii = &frame.splats.radii;
        let mut encoder = ctx.encoder("optimiser step");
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
            &job.rates.groups,
            &splat::adam::AdamSettings::default(),
        )?;
        let f = 4u64;
        let report = &self.report;
        encoder.clear_buffer(report, 0, None);
        let rgb = (RESULT_LEN * 4) as u64;
        encoder.copy_buffer_to_buffer(&sized.losses.rgb.result, 0, report, 0, rgb);
        if job.single_view_weight > 0.0 {
            let sv = &sized.losses.single_view.result;
            encoder.copy_buffer_to_buffer(sv, 0, report, REPORT_SV as u64 * f, f);
        }
        if job.scale_loss_weight > 0.0 {
            let at = REPORT_SCALE as u64 * f;
            encoder.copy_buffer_to_buffer(&res.scale.result, 0, report, at, f);
        }
        let at = REPORT_ERROR as u64 * f;
        encoder.copy_buffer_to_buffer(&sized.error.result, 0, report, at, f);
        if job.mask.is_some() {
            let at = REPORT_MASK as u64 * f;
            encoder.copy_buffer_to_buffer(&sized.mask.result, 0, report, at, f);
        }
        ctx.submit_and_wait("optimiser step", encoder)?;

        let r: Vec<f32> = read_back(ctx, "step report", report, REPORT_LEN)?;
        let (sv, scale) = (f64::from(r[REPORT_SV]), f64::from(r[REPORT_SCALE]));
        let mask = f64::from(r[REPORT_MASK]);
        let mut total = f64::from(r[0])
            + f64::from(job.single_view_weight * r[REPORT_SV])
            + f64::from(job.scale_loss_weight) * scale
            + job.mask.map_or(0.0, |m| f64::from(m.weight) * mask);
        if let Some(mv) = &job.multi_view {
            total += f64::from(mv.settings.geo_weight) * geometric
                + f64::from(mv.settings.ncc_weight) * ncc;
        }
        if let Some(t) = &job.mesh {
            total +=
                f64::from(t.depth_weight) * mesh.depth + f64::from(t.normal_weight) * mesh.normal;
        }
        Ok(StepOutcome {
            losses: LossValues {
                total,
                l1: f64::from(r[1]),
                ssim: f64::from(r[2]),
                scale,
                single_view: sv,
                geometric,
                ncc,
                mask,
            },
            psnr: psnr_of(r[REPORT_ERROR], 3 * w * h),
            d_exposure: if job.exposure.is_some() {
                [r[3], r[4]]
            } else {
                [0.0; 2]
            },
            mesh,
            proxy_faces,
            ..StepOutcome::default()
        })
    }
}

impl Backend for WgpuBackend {
    fn describe(&self) -> String {
        format!("wgpu on {}", self.ctx.describe())
    }

    fn upload(&mut self, model: &Model) -> Result<(), TrainError> {
        if !model.is_consistent() {
            return Err(TrainError::Device(
                "the model's buffers disagree on the surfel count".into(),
            ));
        }
        let moments = model_moments(model);
        let stats = density_stats(model);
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
        set_model_moments(model, m);
        model.step = res.model.step;
        set_density_stats(model, stats);
        Ok(())
    }

    fn step(
        &mut self,
        plan: &StepPlan<'_>,
        _model: &mut Model,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<StepOutcome, TrainError> {
        self.resident()?;
        let _span = tracing::trace_span!("gpu_warmup_step", iteration = plan.iteration).entered();
        let t = Instant::now();
        let mut outcome = self.step_on_device(plan, rng).map_err(|e| {
            TrainError::Device(format!(
                "iteration {}, view '{}': {e}",
                plan.iteration, plan.camera.name
            ))
        })?;
        // The device does not split its phases: the whole step is counted as the render.
        outcome.times.render = t.elapsed().as_secs_f64();
        Ok(outcome)
    }

    fn observe(
        &mut self,
        _model: &Model,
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

    fn start_mesh_loop(&mut self, setup: &MeshLoopSetup<'_>) -> Result<(), TrainError> {
        self.coevolution = None;
        self.coevolution = Some(GpuCoEvolution::new(&self.ctx, setup).map_err(device_error)?);
        Ok(())
    }

    fn upload_orientation(
        &mut self,
        signs: &[f32],
        view_acc: &[[f32; 3]],
    ) -> Result<(), TrainError> {
        let co = self
            .coevolution
            .as_mut()
            .ok_or_else(|| TrainError::Device("no mesh loop on the device".into()))?;
        co.set_orientation(&self.ctx, signs, view_acc)
            .map_err(device_error)
    }

    fn download_view_acc(&mut self) -> Result<Vec<[f32; 3]>, TrainError> {
        let co = self
            .coevolution
            .as_ref()
            .ok_or_else(|| TrainError::Device("no mesh loop on the device".into()))?;
        co.view_acc(&self.ctx).map_err(device_error)
    }

    fn proxy_mesh(&mut self, _model: &Model) -> Result<Option<mesh::Mesh>, TrainError> {
        let res = self
            .resident
            .as_ref()
            .ok_or_else(|| TrainError::Device("no model on the device".into()))?;
        let co = self
            .coevolution
            .as_mut()
            .ok_or_else(|| TrainError::Device("no mesh loop on the device".into()))?;
        co.proxy_mesh(&self.ctx, &res.model.surfels)
            .map_err(device_error)
    }
}
