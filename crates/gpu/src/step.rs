//! One device-resident photometric training step, the GPU twin of the CPU trainer's iteration
//! without the geometric losses: `splat::render` -> `train::step::image_losses` (L1 + SSIM only,
//! no exposure) -> `splat::render_backward` -> `train::step::optimiser_step`.
//!
//! Everything stays on the device: the render ([`crate::render()`]), the loss and its gradient
//! ([`GpuRgbLoss`], copied into the rgb plane of the backward's upstream buffer by the device),
//! the parameter gradients ([`render_backward_device`]) and the Adam update of each group,
//! which reads its gradient straight from the backward's packed per-surfel records
//! ([`GradLayout::packed`]). The ground-truth images are uploaded once ([`GpuImage`]). The loss
//! scalars are copied into a device log and read back in batches ([`GpuModel::take_losses`]);
//! the only per-step read-back is the intersection count the tile binning needs to size its
//! buffers.

use crate::adam::{encode_adam_step, AdamGroup, AdamLr, AdamSettings, GradLayout};
use crate::backward::{render_backward_device, upstream_len, GRAD_OFFSETS, GRAD_STRIDE};
use crate::buffers::{read_back, storage_from, storage_zeroed};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::losses::{GpuRgbLoss, RgbLossValue, RESULT_LEN};
use crate::model::{GpuModel, GROUPS, WIDTHS};
use crate::render::render;
use splat::{CameraF, RenderSettings, SH_COEFFS};

/// Loss records the device log holds before [`photometric_step`] reads them back.
const LOG_CAPACITY: usize = 256;

/// A ground-truth image on the device: HWC RGB f32, uploaded once per view.
#[derive(Debug)]
pub struct GpuImage {
    pub buffer: wgpu::Buffer,
    pub width: usize,
    pub height: usize,
}

impl GpuImage {
    /// Uploads `data` (`3 * width * height` values, row-major HWC as `scene::ImageRgb`).
    pub fn upload(
        ctx: &GpuContext,
        data: &[f32],
        width: usize,
        height: usize,
    ) -> Result<Self, GpuError> {
        let expected = 3 * width * height;
        if data.len() != expected {
            return Err(GpuError::LengthMismatch {
                what: "gpu image",
                expected,
                got: data.len(),
            });
        }
        Ok(Self {
            buffer: storage_from(ctx, "ground truth image", data)?,
            width,
            height,
        })
    }
}

/// The learning rate of each parameter group for one step (`train::step::LearningRates`
/// without the exposure rate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupRates {
    pub position: f32,
    pub sh_dc: f32,
    pub sh_rest: f32,
    pub opacity: f32,
    pub scaling: f32,
    pub rotation: f32,
}

impl GroupRates {
    /// The rates of each group in [`GROUPS`] order, SH split into DC (the first 3 of each
    /// surfel's 48 values) and rest, as `train::step::optimiser_step`.
    fn per_group(&self) -> [AdamLr; 5] {
        [
            AdamLr::uniform(self.position),
            AdamLr::uniform(self.rotation),
            AdamLr::uniform(self.scaling),
            AdamLr::uniform(self.opacity),
            AdamLr {
                head: self.sh_dc,
                tail: self.sh_rest,
                period: (3 * SH_COEFFS) as u32,
                head_len: 3,
            },
        ]
    }
}

impl From<&train::step::LearningRates> for GroupRates {
    fn from(lr: &train::step::LearningRates) -> Self {
        Self {
            position: lr.position,
            sh_dc: lr.sh_dc,
            sh_rest: lr.sh_rest,
            opacity: lr.opacity,
            scaling: lr.scaling,
            rotation: lr.rotation,
        }
    }
}

/// Records one Adam step of every group of `model` at `rates` from the backward's packed
/// per-surfel records `grads`, at the model's step counter (incremented by the caller first).
pub(crate) fn encode_adam_groups(
    ctx: &GpuContext,
    encoder: &mut wgpu::CommandEncoder,
    model: &GpuModel,
    grads: &wgpu::Buffer,
    rates: &GroupRates,
) -> Result<(), GpuError> {
    let n = model.count();
    let adam = AdamSettings::default();
    for (g, lr) in rates.per_group().into_iter().enumerate() {
        let group = AdamGroup {
            params: model.params(GROUPS[g]),
            grads,
            layout: GradLayout::packed(
                WIDTHS[g] as u32,
                GRAD_STRIDE as u32,
                GRAD_OFFSETS[g] as u32,
            ),
            m: &model.moments[g].m,
            v: &model.moments[g].v,
            len: WIDTHS[g] * n,
        };
        encode_adam_step(ctx, encoder, &group, model.step, &adam, lr)?;
    }
    Ok(())
}

/// What one step reports without reading anything back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StepStats {
    /// The Adam step just taken (1-based, `GpuModel::step` after the step).
    pub step: u64,
    /// Tile intersections of the view's render.
    pub intersections: u32,
}

/// Buffers sized for one image size.
#[derive(Debug)]
struct Sized {
    width: usize,
    height: usize,
    loss: GpuRgbLoss,
    /// The backward's upstream planes: the rgb plane is the loss gradient, the rest stay zero.
    upstream: wgpu::Buffer,
}

/// Scratch of [`photometric_step`] kept in the model between steps, and the loss log.
#[derive(Debug)]
pub(crate) struct StepScratch {
    sized: Option<Sized>,
    /// [`LOG_CAPACITY`] records of [`RESULT_LEN`] f32.
    log: wgpu::Buffer,
    logged: usize,
    pending: Vec<RgbLossValue>,
}

impl StepScratch {
    fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        Ok(Self {
            sized: None,
            log: storage_zeroed::<f32>(ctx, "loss log", LOG_CAPACITY * RESULT_LEN)?,
            logged: 0,
            pending: Vec::new(),
        })
    }

    /// Moves the device log into `pending`.
    fn flush(&mut self, ctx: &GpuContext) -> Result<(), GpuError> {
        if self.logged == 0 {
            return Ok(());
        }
        let raw: Vec<f32> = read_back(ctx, "loss log", &self.log, self.logged * RESULT_LEN)?;
        self.pending
            .extend(raw.chunks_exact(RESULT_LEN).map(|r| RgbLossValue {
                total: r[0],
                l1: r[1],
                ssim: r[2],
                d_exposure: [r[3], r[4]],
            }));
        self.logged = 0;
        Ok(())
    }

    /// Makes [`Self::sized`] fit `width x height`, reallocating when the size changes.
    fn ensure_sized(
        &mut self,
        ctx: &GpuContext,
        width: usize,
        height: usize,
    ) -> Result<(), GpuError> {
        let fits = self
            .sized
            .as_ref()
            .is_some_and(|s| (s.width, s.height) == (width, height));
        if !fits {
            // Free the old buffers before allocating the new ones.
            self.sized = None;
            self.sized = Some(Sized {
                width,
                height,
                loss: GpuRgbLoss::new(ctx, width, height, 3)?,
                upstream: storage_zeroed::<f32>(
                    ctx,
                    "upstream grads",
                    upstream_len(width * height),
                )?,
            });
        }
        Ok(())
    }
}

impl GpuModel {
    /// The loss of every [`photometric_step`] since the last call, in step order (one read-back
    /// of the device log).
    pub fn take_losses(&mut self, ctx: &GpuContext) -> Result<Vec<RgbLossValue>, GpuError> {
        match self.scratch.as_mut() {
            None => Ok(Vec::new()),
            Some(s) => {
                s.flush(ctx)?;
                Ok(std::mem::take(&mut s.pending))
            }
        }
    }
}

/// One photometric training step of `model` on the view `camera` with ground truth `gt`:
/// render with `settings`, `L = (1 - lambda) L1 + lambda (1 - SSIM)` and its gradient, the
/// backward, and one Adam step of every group at `rates` (bias correction at the model's shared
/// step counter, incremented first, as `train::step::optimiser_step`). The loss goes to the
/// model's device log ([`GpuModel::take_losses`]).
pub fn photometric_step(
    ctx: &GpuContext,
    model: &mut GpuModel,
    gt: &GpuImage,
    camera: &CameraF<f32>,
    settings: &RenderSettings,
    lambda_dssim: f32,
    rates: &GroupRates,
) -> Result<StepStats, GpuError> {
    let _span = tracing::trace_span!("gpu_photometric_step", step = model.step + 1).entered();
    if (gt.width, gt.height) != (camera.width, camera.height) {
        return Err(GpuError::Invalid {
            what: "photometric step",
            reason: format!(
                "ground truth of {} x {} for a camera of {} x {}",
                gt.width, gt.height, camera.width, camera.height
            ),
        });
    }
    if model.scratch.is_none() {
        model.scratch = Some(StepScratch::new(ctx)?);
    }
    let frame = render(ctx, &model.surfels, camera, settings)?;
    let scratch = model.scratch.as_mut().ok_or_else(|| GpuError::Invalid {
        what: "photometric step",
        reason: "scratch missing".into(),
    })?;
    if scratch.logged == LOG_CAPACITY {
        scratch.flush(ctx)?;
    }
    scratch.ensure_sized(ctx, camera.width, camera.height)?;
    let sized = scratch.sized.as_ref().ok_or_else(|| GpuError::Invalid {
        what: "photometric step",
        reason: "scratch missing".into(),
    })?;

    // Loss and gradient, the gradient into the upstream rgb plane, the scalars into the log.
    let mut encoder = ctx.encoder("photometric loss");
    sized.loss.encode(
        ctx,
        &mut encoder,
        &frame.images.pixels,
        &gt.buffer,
        lambda_dssim,
        [0.0, 0.0],
    )?;
    let rgb_bytes = (sized.loss.len() * 4) as u64;
    encoder.copy_buffer_to_buffer(&sized.loss.grad, 0, &sized.upstream, 0, rgb_bytes);
    let record = (RESULT_LEN * 4) as u64;
    let at = scratch.logged as u64 * record;
    encoder.copy_buffer_to_buffer(&sized.loss.result, 0, &scratch.log, at, record);
    ctx.submit_and_wait("photometric loss", encoder)?;
    let upstream = sized.upstream.clone();
    scratch.logged += 1;

    let grads = render_backward_device(ctx, &model.surfels, &frame, &upstream, false)?;

    model.step += 1;
    let mut encoder = ctx.encoder("optimiser step");
    encode_adam_groups(ctx, &mut encoder, model, &grads.grads, rates)?;
    ctx.submit_and_wait("optimiser step", encoder)?;
    Ok(StepStats {
        step: model.step,
        intersections: frame.bins.total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::test_context;
    use splat::{RenderGrads, RenderState, Surfels};
    use train::step::{image_losses, optimiser_step, LearningRates, OutputGrads};
    use train::TrainConfig;

    /// Steps of the comparison: four passes over the eight views.
    const K: usize = 32;

    fn config() -> TrainConfig {
        TrainConfig {
            white_background: true,
            sh_degree: 0,
            single_view_weight: 0.0,
            multi_view_geo_weight: 0.0,
            multi_view_ncc_weight: 0.0,
            scale_loss_weight: 0.0,
            densify_from: 100_000,
            ..TrainConfig::default()
        }
    }

    fn rates(lr: &LearningRates) -> GroupRates {
        GroupRates::from(lr)
    }

    /// `max |a - b|`.
    fn worst(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
    }

    /// The values of `x` at the indices `keep` accepts.
    fn pick(x: &[f32], keep: impl Fn(usize) -> bool) -> Vec<f32> {
        x.iter()
            .enumerate()
            .filter(|(i, _)| keep(*i))
            .map(|(_, v)| *v)
            .collect()
    }

    /// Final parameter differences of one group in units of `K lr`.
    #[derive(Debug)]
    #[allow(dead_code)] // read through Debug
    struct GroupDiff {
        name: &'static str,
        /// Over every value.
        all: f32,
        /// Over the values whose CPU gradient stayed >= 1e-3 of the group's largest (or 0).
        conditioned: f32,
        /// How many values that is.
        conditioned_count: usize,
        count: usize,
    }

    fn compare(name: &'static str, g: &[f32], c: &[f32], floor: &[f32], unit: f32) -> GroupDiff {
        assert_eq!((g.len(), c.len()), (floor.len(), floor.len()));
        assert!(g.iter().all(|x| x.is_finite()), "non-finite GPU {name}");
        let (mut all, mut conditioned, mut conditioned_count) = (0.0f32, 0.0f32, 0);
        for ((a, b), f) in g.iter().zip(c).zip(floor) {
            let d = (a - b).abs() / unit;
            all = all.max(d);
            if *f >= 1e-3 {
                conditioned = conditioned.max(d);
                conditioned_count += 1;
            }
        }
        GroupDiff {
            name,
            all,
            conditioned,
            conditioned_count,
            count: g.len(),
        }
    }

    #[test]
    fn photometric_steps_match_the_cpu_trainer() {
        let Some(ctx) = test_context() else { return };
        let (scene, _) = train::synthetic::sphere_scene(8, 48, 2000, 1);
        let config = config();
        let views = scene.train.len();
        assert_eq!(views, 8);
        let initial = train::init::from_points(&scene.points, config.init_opacity as f32);
        let n = initial.count();
        let settings = RenderSettings {
            background: [1.0; 3],
            sh_degree: 0,
            ..RenderSettings::default()
        };
        let lambda = config.lambda_dssim as f32;

        // The CPU trainer's iteration, photometric terms only, views in order 0, 1, 2, ...
        let mut cpu = train::Model::new(initial.clone());
        let mut state = RenderState::default();
        let mut out_grads = OutputGrads::default();
        let mut cpu_losses = Vec::with_capacity(K);
        // Per value, the smallest |gradient| / the group's largest over the steps where it is
        // not zero: how close to rounding level the value's Adam steps get.
        let mut floor = crate::model::WIDTHS.map(|w| vec![1.0f32; w * n]);
        for k in 1..=K {
            let view = &scene.train[(k - 1) % views];
            let out = splat::render(&cpu.surfels, &view.camera, &settings, &mut state)
                .expect("cpu render");
            let camf = CameraF::new(&view.camera);
            let values = image_losses(
                &out,
                &view.image.data,
                &camf,
                &[],
                &config,
                false,
                None,
                &mut out_grads,
            )
            .expect("cpu losses");
            cpu_losses.push(values.total);
            let grads_in = RenderGrads {
                d_rgb: &out_grads.d_rgb,
                ..RenderGrads::default()
            };
            let grads =
                splat::render_backward(&cpu.surfels, &view.camera, &settings, &state, &grads_in)
                    .expect("cpu backward");
            let flat = [
                grads.means.as_flattened(),
                grads.rotations.as_flattened(),
                grads.log_scales.as_flattened(),
                &grads.opacity_logits[..],
                grads.sh.as_flattened(),
            ];
            for (f, gr) in floor.iter_mut().zip(flat) {
                let top = gr.iter().fold(0.0f32, |m, x| m.max(x.abs()));
                for (f, x) in f.iter_mut().zip(gr) {
                    if *x != 0.0 {
                        *f = f.min(x.abs() / top);
                    }
                }
            }
            optimiser_step(
                &mut cpu,
                &grads,
                &LearningRates::at(&config, k, scene.extent),
            );
        }

        // The same on the device, every image uploaded once.
        let images: Vec<GpuImage> = scene
            .train
            .iter()
            .map(|v| {
                let (w, h) = (v.image.width as usize, v.image.height as usize);
                GpuImage::upload(&ctx, &v.image.data, w, h).expect("upload image")
            })
            .collect();
        let cameras: Vec<CameraF<f32>> = scene
            .train
            .iter()
            .map(|v| CameraF::new(&v.camera))
            .collect();
        let mut gpu = GpuModel::upload(&ctx, &initial, 0, None).expect("upload model");
        let t = std::time::Instant::now();
        for k in 1..=K {
            let v = (k - 1) % views;
            let lr = rates(&LearningRates::at(&config, k, scene.extent));
            let stats = photometric_step(
                &ctx,
                &mut gpu,
                &images[v],
                &cameras[v],
                &settings,
                lambda,
                &lr,
            )
            .expect("gpu step");
            assert_eq!(stats.step, k as u64);
        }
        let gpu_time = t.elapsed();
        let gpu_losses = gpu.take_losses(&ctx).expect("losses");
        assert_eq!(gpu_losses.len(), K);
        assert!(gpu.take_losses(&ctx).expect("losses").is_empty());

        // Loss curves.
        let rel: Vec<f64> = gpu_losses
            .iter()
            .zip(&cpu_losses)
            .map(|(g, c)| (f64::from(g.total) - c).abs() / c.abs())
            .collect();
        let worst_rel = rel.iter().copied().fold(0.0, f64::max);
        let first_pass: f64 = gpu_losses[..views].iter().map(|l| f64::from(l.total)).sum();
        let last_pass: f64 = gpu_losses[K - views..]
            .iter()
            .map(|l| f64::from(l.total))
            .sum();
        let decrease = first_pass / last_pass;
        eprintln!(
            "{n} surfels, {views} views of 48 px, {K} steps ({gpu_time:?} on the device): loss \
             step 1 gpu {} cpu {}, step {K} gpu {} cpu {}; relative difference step 1 {:.2e}, \
             final {:.2e}, worst {worst_rel:.2e}; first pass / last pass (gpu) {decrease:.3}",
            gpu_losses[0].total,
            cpu_losses[0],
            gpu_losses[K - 1].total,
            cpu_losses[K - 1],
            rel[0],
            rel[K - 1],
        );

        // Parameters, relative to K * lr of each group (Adam moves a value by at most about lr
        // per step, so this is the largest displacement K steps can make), over all values and
        // over the values whose CPU gradient never fell below 1e-3 of the group's largest (the
        // backward's differences are up to 5e-5 of the largest for rotations): where a gradient
        // is at rounding level (the rotation of an identity quaternion about the normal of an
        // isotropic surfel, its w component) Adam turns float noise into full-size steps, of
        // either sign, on both sides.
        let lr1 = LearningRates::at(&config, 1, scene.extent);
        let k = K as f32;
        let g: Surfels = gpu.download(&ctx).expect("download");
        let c = &cpu.surfels;
        let row = 3 * SH_COEFFS;
        let dc = |x: &[f32]| -> Vec<f32> { pick(x, |i| i % row < 3) };
        let rest = |x: &[f32]| -> Vec<f32> { pick(x, |i| i % row >= 3) };
        let (gsh, csh, fsh) = (g.sh.as_flattened(), c.sh.as_flattened(), &floor[4][..]);
        let groups = [
            compare(
                "means",
                g.means.as_flattened(),
                c.means.as_flattened(),
                &floor[0],
                k * lr1.position,
            ),
            compare(
                "rotations",
                g.rotations.as_flattened(),
                c.rotations.as_flattened(),
                &floor[1],
                k * lr1.rotation,
            ),
            compare(
                "log_scales",
                g.log_scales.as_flattened(),
                c.log_scales.as_flattened(),
                &floor[2],
                k * lr1.scaling,
            ),
            compare(
                "opacity",
                &g.opacity_logits,
                &c.opacity_logits,
                &floor[3],
                k * lr1.opacity,
            ),
            compare("sh_dc", &dc(gsh), &dc(csh), &dc(fsh), k * lr1.sh_dc),
            compare(
                "sh_rest",
                &rest(gsh),
                &rest(csh),
                &rest(fsh),
                k * lr1.sh_rest,
            ),
        ];
        // How far the CPU moved the groups, in the same unit: the comparison is not trivial.
        let moved = [
            worst(c.means.as_flattened(), initial.means.as_flattened()) / (k * lr1.position),
            worst(&c.opacity_logits, &initial.opacity_logits) / (k * lr1.opacity),
            worst(&dc(csh), &dc(initial.sh.as_flattened())) / (k * lr1.sh_dc),
        ];
        for d in &groups {
            eprintln!("{d:?}");
        }
        eprintln!("cpu max displacement / (K lr): means, opacity, sh_dc {moved:?}");

        assert!(rel[0] < 1e-5, "step 1 loss differs by {:.2e}", rel[0]);
        assert!(worst_rel < 1e-3, "{rel:?}");
        assert!(decrease > 1.1, "loss decreased by only {decrease}");
        assert!(moved.iter().all(|&m| m > 0.5), "{moved:?}");
        // Measured on lavapipe: all values 0.013 (means), 0.038 (log-scales), 0.0094 (opacity),
        // 0.0066 (SH DC), 0.53 (rotations); well-conditioned values <= 0.063 (rotations).
        for d in &groups {
            assert!(d.conditioned < 0.1, "{d:?}");
            let bound = if d.name == "rotations" { 1.0 } else { 0.1 };
            assert!(d.all < bound, "{d:?}");
        }
        // Degree 0: neither side touches the higher SH.
        assert_eq!(groups[5].all, 0.0);
    }

    #[test]
    fn bad_step_arguments_are_errors() {
        let Some(ctx) = test_context() else { return };
        let surfels = crate::test_scenes::random_surfels(1, 10);
        let mut model = GpuModel::upload(&ctx, &surfels, 0, None).expect("upload");
        assert!(GpuImage::upload(&ctx, &[0.0; 10], 2, 2).is_err());
        let gt = GpuImage::upload(&ctx, &[0.5; 3 * 16 * 16], 16, 16).expect("upload");
        let cam = CameraF::<f32>::new(&crate::test_scenes::camera(32, 32));
        let lr = GroupRates {
            position: 1e-3,
            sh_dc: 1e-3,
            sh_rest: 1e-3,
            opacity: 1e-3,
            scaling: 1e-3,
            rotation: 1e-3,
        };
        let settings = RenderSettings::default();
        assert!(photometric_step(&ctx, &mut model, &gt, &cam, &settings, 0.2, &lr).is_err());
        assert_eq!(model.step, 0);
        assert!(model.take_losses(&ctx).expect("losses").is_empty());
    }
}
