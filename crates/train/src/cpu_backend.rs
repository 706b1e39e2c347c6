//! [`CpuBackend`]: the [`Backend`] that executes a [`StepPlan`] on this host, over the host's
//! `Model` itself: render (and the neighbour's for the multi-view losses), image losses,
//! multi-view losses, stage 2's mesh terms ([`CoEvolution`]), the render backward(s), the scale
//! loss, Adam, the density accumulators. Per-view inputs (the single-view edge weight, the NCC
//! grey image) are made on first use and kept by view index.

use crate::backend::{Backend, MeshLoopSetup, StepOutcome, StepPlan};
use crate::error::TrainError;
use crate::losses::{edge_weight, psnr};
use crate::model::Model;
use crate::stage2::coevolution::CoEvolution;
use crate::stage2::orientation::Orientation;
use crate::stage2::proxy::ProxyChain;
use crate::step::{
    accumulate_density_stats, add_mask_loss, add_parameter_grads, add_scale_loss, image_losses,
    multi_view_losses, optimiser_step, MultiViewGrads, MultiViewInputs, OutputGrads,
};
use scene::rng::Xoshiro256PlusPlus;
use splat::multiview::{grey_image, grey_size};
use splat::{CameraF, RenderGrads, RenderSettings, RenderState, SurfelGrads};
use std::time::Instant;

/// The host executor: render states and gradient buffers reused between steps.
#[derive(Default)]
pub struct CpuBackend {
    render_state: RenderState,
    neighbour_state: RenderState,
    grads: OutputGrads,
    surfel_grads: SurfelGrads,
    neighbour_grads: SurfelGrads,
    multi_view: MultiViewGrads,
    /// Per training view, the single-view edge weight (made on first use).
    weights: Vec<Option<Vec<f32>>>,
    /// Per training view, the NCC grey image and the scale it was made at.
    greys: Vec<Option<(f64, Vec<f32>)>>,
    /// Stage 2's terms after [`Backend::start_mesh_loop`].
    co: Option<CoEvolution>,
    /// The last step's iteration (for the proxy's error messages).
    iteration: usize,
}

/// `slot` (grown to `i + 1` entries) made by `make` on first use.
fn cached<T>(slots: &mut Vec<Option<T>>, i: usize, make: impl FnOnce() -> T) -> &mut T {
    if slots.len() <= i {
        slots.resize_with(i + 1, || None);
    }
    slots[i].get_or_insert_with(make)
}

/// Makes sure `greys[i]` holds the grey image of `image` (`camera`'s size) at `scale`.
fn ensure_grey(
    greys: &mut Vec<Option<(f64, Vec<f32>)>>,
    i: usize,
    camera: &scene::Camera,
    image: &[f32],
    scale: f64,
) -> Result<(), TrainError> {
    if greys
        .get(i)
        .and_then(|g| g.as_ref())
        .is_some_and(|(s, _)| *s == scale)
    {
        return Ok(());
    }
    let (w, h) = (camera.width as usize, camera.height as usize);
    let (gw, gh) = grey_size(w, h, scale);
    let mut grey = Vec::new();
    grey_image(image, w, h, gw, gh, &mut grey)
        .map_err(|e| TrainError::Scene(format!("view '{}': {e}", camera.name)))?;
    *cached(greys, i, Default::default) = (scale, grey);
    Ok(())
}

impl CpuBackend {
    /// A backend with empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    fn co(&mut self) -> Result<&mut CoEvolution, TrainError> {
        self.co
            .as_mut()
            .ok_or_else(|| TrainError::Config("stage 2's terms before start_mesh_loop".into()))
    }
}

impl Backend for CpuBackend {
    fn describe(&self) -> String {
        "cpu".into()
    }

    fn upload(&mut self, _model: &Model) -> Result<(), TrainError> {
        Ok(())
    }

    fn download(&mut self, _model: &mut Model) -> Result<(), TrainError> {
        Ok(())
    }

    fn step(
        &mut self,
        plan: &StepPlan<'_>,
        model: &mut Model,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<StepOutcome, TrainError> {
        let iteration = plan.iteration;
        self.iteration = iteration;
        let camera = plan.camera;
        let settings = &plan.settings;
        let mut outcome = StepOutcome::default();
        let times = &mut outcome.times;

        let t = Instant::now();
        let out = splat::render(&model.surfels, camera, settings, &mut self.render_state)?;
        times.render = t.elapsed().as_secs_f64();

        let t = Instant::now();
        let (w, h) = (out.width, out.height);
        let weight: &[f32] = if plan.single_view_weight > 0.0 {
            cached(&mut self.weights, plan.view, || {
                let mut wt = vec![0.0; w * h];
                edge_weight(plan.image, w, h, 3, &mut wt);
                wt
            })
        } else {
            &[]
        };
        let camf = CameraF::new(camera);
        let mut losses = image_losses(
            &out,
            plan.image,
            &camf,
            weight,
            plan.lambda_dssim,
            plan.single_view_weight,
            plan.exposure,
            &mut self.grads,
        )?;
        add_mask_loss(
            &out,
            plan.mask.as_ref(),
            &camera.name,
            &mut self.grads,
            &mut losses,
        )?;
        outcome.psnr = psnr(&out.rgb, plan.image);
        times.losses = t.elapsed().as_secs_f64();

        if let Some(mv) = &plan.multi_view {
            let t = Instant::now();
            let nout = splat::render(
                &model.surfels,
                mv.camera,
                settings,
                &mut self.neighbour_state,
            )?;
            times.render += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let scale = mv.settings.ncc_scale;
            ensure_grey(&mut self.greys, plan.view, camera, plan.image, scale)?;
            ensure_grey(&mut self.greys, mv.view, mv.camera, mv.image, scale)?;
            let grey = |i: usize| self.greys[i].as_ref().map_or(&[][..], |(_, g)| &g[..]);
            let inputs = MultiViewInputs {
                reference: camera,
                neighbour: mv.camera,
                neighbour_out: &nout,
                reference_grey: grey(plan.view),
                neighbour_grey: grey(mv.view),
            };
            multi_view_losses(
                &out,
                &inputs,
                &mv.settings,
                rng,
                &mut self.grads,
                &mut self.multi_view,
                &mut losses,
            )
            .map_err(|e| TrainError::Scene(format!("view '{}': {e}", camera.name)))?;
            times.losses += t.elapsed().as_secs_f64();
        }

        if let Some(terms) = &plan.mesh {
            let t = Instant::now();
            let co = self.co.as_mut().ok_or_else(|| {
                TrainError::Config("stage 2's terms before start_mesh_loop".into())
            })?;
            co.after_losses(
                iteration,
                terms,
                camera,
                &out,
                model,
                &mut self.grads,
                &mut losses,
            )?;
            times.losses += t.elapsed().as_secs_f64();
        }

        let t = Instant::now();
        let grads_in = RenderGrads {
            d_rgb: &self.grads.d_rgb,
            d_normal: &self.grads.d_normal,
            d_depth: &self.grads.d_depth,
            d_distance: &self.grads.d_distance,
            d_alpha: &self.grads.d_alpha,
        };
        let grads = &mut self.surfel_grads;
        splat::render_backward_into(
            &model.surfels,
            camera,
            settings,
            &mut self.render_state,
            &grads_in,
            grads,
        )?;
        if let Some(mv) = plan.multi_view.filter(|m| m.settings.geo_weight > 0.0) {
            splat::render_backward_into(
                &model.surfels,
                mv.camera,
                settings,
                &mut self.neighbour_state,
                &RenderGrads {
                    d_depth: &self.multi_view.d_depth,
                    ..RenderGrads::default()
                },
                &mut self.neighbour_grads,
            )?;
            add_parameter_grads(grads, &self.neighbour_grads);
        }
        let visible = out.visibility();
        let scale_weight = f64::from(plan.scale_loss_weight);
        losses.scale = add_scale_loss(model, &visible, scale_weight, grads);
        losses.total += scale_weight * losses.scale;
        if let (Some(terms), Some(co)) = (&plan.mesh, self.co.as_mut()) {
            co.add_surfel_grads(terms, grads);
            outcome.mesh = co.values;
            outcome.mesh_times = co.times;
            outcome.proxy_faces = co.built_faces;
        }
        times.backward = t.elapsed().as_secs_f64();
        if !losses.total.is_finite() {
            return Err(TrainError::non_finite(
                iteration,
                "loss",
                losses.total,
                &camera.name,
            ));
        }
        for (name, values) in [
            ("gradient of means", grads.means.as_flattened()),
            ("gradient of rotations", grads.rotations.as_flattened()),
            ("gradient of log_scales", grads.log_scales.as_flattened()),
            ("gradient of opacity_logits", &grads.opacity_logits[..]),
            ("gradient of sh", grads.sh.as_flattened()),
        ] {
            if let Some(x) = values.iter().find(|x| !x.is_finite()) {
                return Err(TrainError::non_finite(
                    iteration,
                    name,
                    f64::from(*x),
                    &camera.name,
                ));
            }
        }

        let t = Instant::now();
        optimiser_step(model, grads, &plan.rates.groups);
        times.optimiser = t.elapsed().as_secs_f64();
        if plan.accumulate_density {
            accumulate_density_stats(model, &out, grads);
        }
        model.check_finite(iteration)?;
        outcome.losses = losses;
        outcome.d_exposure = self.grads.d_exposure;
        Ok(outcome)
    }

    fn observe(
        &mut self,
        model: &Model,
        camera: &scene::Camera,
        settings: &RenderSettings,
    ) -> Result<Vec<u32>, TrainError> {
        let o = splat::render(&model.surfels, camera, settings, &mut self.render_state)?;
        Ok(o.observe)
    }

    fn start_mesh_loop(&mut self, setup: &MeshLoopSetup<'_>) -> Result<(), TrainError> {
        let chain = ProxyChain::<f32>::from_setup(setup)
            .map_err(|e| TrainError::Mesh(format!("proxy mesh at R = {}: {e}", setup.res)))?;
        self.co = Some(CoEvolution::new(chain, Orientation::new(0)));
        Ok(())
    }

    fn upload_orientation(
        &mut self,
        signs: &[f32],
        view_acc: &[[f32; 3]],
    ) -> Result<(), TrainError> {
        let o = &mut self.co()?.orientation;
        o.signs.clear();
        o.signs.extend_from_slice(signs);
        o.view_acc.clear();
        o.view_acc.extend_from_slice(view_acc);
        Ok(())
    }

    fn download_view_acc(&mut self) -> Result<Vec<[f32; 3]>, TrainError> {
        Ok(self.co()?.orientation.view_acc.clone())
    }

    fn proxy_mesh(&mut self, model: &Model) -> Result<Option<mesh::Mesh>, TrainError> {
        let iteration = self.iteration;
        let co = self.co()?;
        if !co.build(iteration, model)? {
            return Ok(None);
        }
        Ok(Some(co.chain.mesh()))
    }
}
