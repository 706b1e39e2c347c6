//! `Trainer`: the warm-up's state machine behind a narrow interface (`new`, `step`, `model`,
//! checkpoint state), so a GPU backend or the stage-2 co-evolution can drive the same loop.
//! One `step` = pick the next view (shuffled, without replacement), render, losses, backward,
//! Adam, then the density control that is due at this iteration. With the multi-view losses on,
//! a neighbour view (drawn with the trainer's generator from PGSR's neighbour list) is rendered
//! too, and its backward adds into the surfel gradients. With `--exposure` the view's learnt
//! exposure (see [`crate::exposure`]) enters the L1 term and is stepped by its own Adam group.

use crate::config::TrainConfig;
use crate::density::{densify_and_prune, reset_opacity, trim_by_views, DensifyStats};
use crate::device::{DeviceBackend, DeviceJob, MeshTerms, MultiViewJob};
use crate::error::TrainError;
use crate::exposure::Exposure;
use crate::init;
use crate::losses::multiview::{grey_image, grey_size};
use crate::losses::{edge_weight, psnr};
use crate::model::Model;
use crate::rng::Rng;
use crate::step::{
    accumulate_density_stats, add_parameter_grads, add_scale_loss, image_losses, multi_view_losses,
    optimiser_step, LearningRates, LossValues, MultiViewGrads, MultiViewInputs, OutputGrads,
};
use scene::Scene;
use splat::{CameraF, RenderGrads, RenderSettings, RenderState, SurfelGrads};
use std::time::Instant;

/// Extra terms a later stage adds to the warm-up's step (stage 2's mesh losses): called once the
/// image (and multi-view) losses of the view are known, and once the render's backward is done.
pub trait StepHook {
    /// Adds loss values and upstream gradients of the render outputs (`grads`, resized by the
    /// hook where empty) for the view `camera` rendered as `out` at 1-based `iteration`.
    fn after_losses(
        &mut self,
        iteration: usize,
        camera: &scene::Camera,
        out: &splat::RenderOutput,
        model: &Model,
        grads: &mut OutputGrads,
        losses: &mut LossValues,
    ) -> Result<(), TrainError>;

    /// Adds parameter gradients (or masks them) before the optimiser step.
    fn add_surfel_grads(
        &mut self,
        iteration: usize,
        model: &Model,
        grads: &mut splat::SurfelGrads,
    ) -> Result<(), TrainError>;
}

/// Seconds spent in each phase of one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PhaseTimes {
    pub render: f64,
    pub losses: f64,
    pub backward: f64,
    pub optimiser: f64,
    pub density: f64,
}

/// What one step did.
#[derive(Clone, Debug, PartialEq)]
pub struct StepReport {
    /// 1-based iteration just completed.
    pub iteration: usize,
    pub view: usize,
    pub losses: LossValues,
    /// PSNR of this view's render (without exposure compensation) against its image.
    pub psnr: f64,
    pub surfels: usize,
    pub densify: Option<DensifyStats>,
    pub trimmed: usize,
    pub times: PhaseTimes,
    /// Stage 2's mesh losses when a device ran them (the CPU's are in its hook).
    pub mesh: crate::stage2::mesh_loss::MeshLossValues,
}

/// The resumable part of a trainer (everything but the scene and buffers).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainerState {
    pub model: Model,
    pub rng: Rng,
    /// Iterations completed.
    pub iteration: usize,
    /// Views still to visit in the current pass, visited from the back.
    pub order: Vec<usize>,
    /// Per training view exposure `[a, b]` with its Adam state (empty with `--exposure` off).
    /// Per image, not per surfel: a later stage carries it over.
    pub exposure: Exposure,
}

/// The warm-up trainer over a loaded scene.
pub struct Trainer<'a> {
    scene: &'a Scene,
    config: TrainConfig,
    pub state: TrainerState,
    render_state: RenderState,
    grads: OutputGrads,
    /// Per training view, the single-view edge weight (computed on first use).
    weights: Vec<Option<Vec<f32>>>,
    /// Per training view, its PGSR neighbour views (indices into `scene.train`).
    neighbours: Vec<Vec<usize>>,
    /// Per training view, the NCC grey image at `ncc_scale` (computed on first use).
    greys: Vec<Option<Vec<f32>>>,
    neighbour_state: RenderState,
    /// The parameter gradients of the step and of the neighbour's depth (reused every step).
    surfel_grads: SurfelGrads,
    neighbour_grads: SurfelGrads,
    multi_view: MultiViewGrads,
    /// The device running the iterations (`None`: this host, [`Self::step_with`]'s CPU path).
    device: Option<Box<dyn DeviceBackend>>,
    /// Whether the device's model has moved on since `state.model` was last downloaded.
    host_stale: bool,
    /// On a device, the means before the last step's density control changed the surfels (for
    /// stage 2's orientation remap).
    pre_density_means: Option<Vec<[f32; 3]>>,
}

/// Makes sure `greys[i]` holds view `i`'s grey image at `ncc_scale`.
fn ensure_grey(
    greys: &mut [Option<Vec<f32>>],
    view: &scene::View,
    i: usize,
    ncc_scale: f64,
) -> Result<(), TrainError> {
    if greys[i].is_some() {
        return Ok(());
    }
    let (w, h) = (view.image.width as usize, view.image.height as usize);
    let (gw, gh) = grey_size(w, h, ncc_scale);
    let mut grey = Vec::new();
    grey_image(&view.image.data, w, h, gw, gh, &mut grey)
        .map_err(|e| TrainError::Scene(format!("view '{}': {e}", view.camera.name)))?;
    greys[i] = Some(grey);
    Ok(())
}

/// The density-control operations due after an iteration.
struct DensityDue {
    densify: bool,
    reset: bool,
    trim: bool,
}

impl DensityDue {
    fn at(c: &TrainConfig, iteration: usize) -> Self {
        let every = |interval: usize| interval > 0 && iteration.is_multiple_of(interval);
        let densifying = iteration < c.densify_until;
        Self {
            densify: densifying && iteration > c.densify_from && every(c.densify_interval),
            reset: densifying && every(c.opacity_reset_interval),
            trim: iteration < c.trim_until && every(c.trim_interval),
        }
    }
}

fn render_settings_of(config: &TrainConfig, sh_degree: usize) -> RenderSettings {
    RenderSettings {
        background: if config.white_background {
            [1.0; 3]
        } else {
            [0.0; 3]
        },
        sh_degree,
        dilation: config.screen_dilation,
        opacity_compensation: config.opacity_compensation,
        ..RenderSettings::default()
    }
}

fn non_finite(iteration: usize, tensor: &str, value: f64, view: &str) -> TrainError {
    TrainError::NonFinite {
        iteration,
        tensor: tensor.to_string(),
        value,
        view: format!(", view '{view}'"),
    }
}

impl<'a> Trainer<'a> {
    /// A trainer with surfels initialised from the scene's points (or randomly without any).
    pub fn new(scene: &'a Scene, config: TrainConfig) -> Result<Self, TrainError> {
        config.validate()?;
        if scene.train.is_empty() {
            return Err(TrainError::Scene("no training views".into()));
        }
        let mut rng = Rng::new(config.seed);
        let points = if scene.points.positions.is_empty() {
            let cams: Vec<&scene::Camera> = scene.train.iter().map(|v| &v.camera).collect();
            init::random_points(&cams, config.random_init_count, &mut rng)
        } else {
            scene.points.clone()
        };
        let surfels = init::from_points(&points, config.init_opacity as f32);
        if surfels.count() == 0 {
            return Err(TrainError::Scene(
                "no initial surfels: the scene has no points and no region seen by the cameras"
                    .into(),
            ));
        }
        let state = TrainerState {
            model: Model::new(surfels),
            rng,
            iteration: 0,
            order: Vec::new(),
            exposure: Exposure::default(),
        };
        Ok(Self::from_state(scene, config, state))
    }

    /// A trainer continuing from a saved state. With `--exposure` on and no exposure in `state`
    /// (a new run, or a checkpoint written without it) every image starts at `a = b = 0`.
    pub fn from_state(scene: &'a Scene, config: TrainConfig, mut state: TrainerState) -> Self {
        if config.exposure && state.exposure.is_empty() {
            state.exposure = Exposure::zeros(scene.train.len());
        }
        let cameras = scene.train.iter().map(|v| &v.camera);
        Self {
            neighbours: scene::neighbours(cameras, &config.neighbour_params()),
            greys: vec![None; scene.train.len()],
            neighbour_state: RenderState::default(),
            surfel_grads: SurfelGrads::default(),
            neighbour_grads: SurfelGrads::default(),
            multi_view: MultiViewGrads::default(),
            weights: vec![None; scene.train.len()],
            scene,
            config,
            state,
            render_state: RenderState::default(),
            grads: OutputGrads::default(),
            device: None,
            host_stale: false,
            pre_density_means: None,
        }
    }

    /// Runs the iterations on `device` from now on (the model is uploaded to it).
    pub fn with_device(mut self, mut device: Box<dyn DeviceBackend>) -> Result<Self, TrainError> {
        self.sync()?;
        device.upload(&self.state.model)?;
        self.device = Some(device);
        Ok(self)
    }

    /// The backend running the iterations, for logs.
    pub fn backend(&self) -> String {
        match &self.device {
            Some(d) => d.describe(),
            None => "cpu".into(),
        }
    }

    /// Brings `state` up to date with the device's model (nothing to do on the CPU). Call before
    /// reading [`Self::model`] or `state` after device steps.
    pub fn sync(&mut self) -> Result<(), TrainError> {
        if let (Some(device), true) = (self.device.as_mut(), self.host_stale) {
            device.download(&mut self.state.model)?;
            self.host_stale = false;
            self.state.model.check_finite(self.state.iteration)?;
        }
        Ok(())
    }

    /// The device running the iterations, if any.
    pub fn device_mut(&mut self) -> Option<&mut (dyn DeviceBackend + 'static)> {
        self.device.as_deref_mut()
    }

    /// Uploads `state.model` to the device after the host changed it (nothing on the CPU).
    pub fn upload_model(&mut self) -> Result<(), TrainError> {
        if let Some(d) = self.device.as_mut() {
            d.upload(&self.state.model)?;
            self.host_stale = false;
        }
        Ok(())
    }

    /// The means before the density control of the last device step that changed the surfels.
    pub fn take_pre_density_means(&mut self) -> Option<Vec<[f32; 3]>> {
        self.pre_density_means.take()
    }

    /// One stage-2 iteration on the device with the mesh `terms` (the device twin of
    /// [`Self::step_with`] and the `CoEvolution` hook).
    pub fn step_mesh(&mut self, terms: MeshTerms) -> Result<StepReport, TrainError> {
        if self.device.is_none() {
            return Err(TrainError::Config(
                "step_mesh needs a device backend (the CPU runs the CoEvolution hook)".into(),
            ));
        }
        let iteration = self.state.iteration + 1;
        self.advance_sh_degree(iteration);
        self.device_step(iteration, Some(terms))
    }

    fn advance_sh_degree(&mut self, iteration: usize) {
        let c = &self.config;
        if c.sh_degree_interval > 0
            && iteration.is_multiple_of(c.sh_degree_interval)
            && self.state.model.sh_degree < c.sh_degree
        {
            self.state.model.sh_degree += 1;
        }
    }

    /// Moves the device off this trainer (its final state synced to the host first), so that a
    /// later stage can run with it.
    pub fn take_device(&mut self) -> Result<Option<Box<dyn DeviceBackend>>, TrainError> {
        self.sync()?;
        Ok(self.device.take())
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The current model (on a device backend: as of the last [`Self::sync`]).
    pub fn model(&self) -> &Model {
        &self.state.model
    }

    /// Iterations completed.
    pub fn iteration(&self) -> usize {
        self.state.iteration
    }

    /// Whether every configured iteration has run.
    pub fn finished(&self) -> bool {
        self.state.iteration >= self.config.iterations
    }

    /// Render settings of the current state (background, active SH degree).
    pub fn render_settings(&self) -> RenderSettings {
        render_settings_of(&self.config, self.state.model.sh_degree)
    }

    fn next_view(&mut self) -> usize {
        if self.state.order.is_empty() {
            self.state.order = (0..self.scene.train.len()).collect();
            self.state.rng.shuffle(&mut self.state.order);
        }
        self.state.order.pop().unwrap_or(0)
    }

    /// Runs one iteration.
    pub fn step(&mut self) -> Result<StepReport, TrainError> {
        self.step_with(None)
    }

    /// Runs one iteration with `hook`'s extra loss terms (stage 2's mesh losses).
    pub fn step_with(
        &mut self,
        mut hook: Option<&mut dyn StepHook>,
    ) -> Result<StepReport, TrainError> {
        let iteration = self.state.iteration + 1;
        let extent = self.scene.extent;
        let _span = tracing::trace_span!("train_step", iteration).entered();
        self.advance_sh_degree(iteration);
        if self.device.is_some() {
            if hook.is_some() {
                return Err(TrainError::Config(
                    "a step hook runs on the CPU: on a device, stage 2 calls step_mesh".into(),
                ));
            }
            return self.device_step(iteration, None);
        }
        let v = self.next_view();
        let view = &self.scene.train[v];
        let camera = &view.camera;
        let settings = render_settings_of(&self.config, self.state.model.sh_degree);
        let mut times = PhaseTimes::default();

        let t = Instant::now();
        let out = splat::render(
            &self.state.model.surfels,
            camera,
            &settings,
            &mut self.render_state,
        )?;
        times.render = t.elapsed().as_secs_f64();

        let t = Instant::now();
        let (w, h) = (out.width, out.height);
        let single_view = iteration >= self.config.single_view_from;
        if single_view && self.weights[v].is_none() {
            let mut wt = vec![0.0; w * h];
            edge_weight(&view.image.data, w, h, 3, &mut wt);
            self.weights[v] = Some(wt);
        }
        let weight = self.weights[v].as_deref().unwrap_or(&[]);
        let camf = CameraF::new(camera);
        let exposure = if self.config.exposure {
            let e = &self.state.exposure;
            if e.len() != self.scene.train.len() || !e.is_consistent() {
                return Err(TrainError::Scene(format!(
                    "the exposure state has {} images, the scene {} training views",
                    e.len(),
                    self.scene.train.len()
                )));
            }
            Some(e.get(v))
        } else {
            None
        };
        let mut losses = image_losses(
            &out,
            &view.image.data,
            &camf,
            weight,
            &self.config,
            single_view,
            exposure,
            &mut self.grads,
        )?;
        let psnr = psnr(&out.rgb, &view.image.data);
        times.losses = t.elapsed().as_secs_f64();

        let c = &self.config;
        let multi_view = iteration >= c.multi_view_from
            && (c.multi_view_geo_weight > 0.0 || c.multi_view_ncc_weight > 0.0)
            && !self.neighbours[v].is_empty();
        let neighbour = if multi_view {
            let list = &self.neighbours[v];
            Some(list[self.state.rng.below(list.len())])
        } else {
            None
        };
        if let Some(j) = neighbour {
            let nview = &self.scene.train[j];
            let t = Instant::now();
            let nout = splat::render(
                &self.state.model.surfels,
                &nview.camera,
                &settings,
                &mut self.neighbour_state,
            )?;
            times.render += t.elapsed().as_secs_f64();
            let t = Instant::now();
            ensure_grey(&mut self.greys, view, v, c.ncc_scale)?;
            ensure_grey(&mut self.greys, nview, j, c.ncc_scale)?;
            let inputs = MultiViewInputs {
                reference: camera,
                neighbour: &nview.camera,
                neighbour_out: &nout,
                reference_grey: self.greys[v].as_deref().unwrap_or(&[]),
                neighbour_grey: self.greys[j].as_deref().unwrap_or(&[]),
            };
            multi_view_losses(
                &out,
                &inputs,
                c,
                &mut self.state.rng,
                &mut self.grads,
                &mut self.multi_view,
                &mut losses,
            )
            .map_err(|e| TrainError::Scene(format!("view '{}': {e}", camera.name)))?;
            times.losses += t.elapsed().as_secs_f64();
        }

        if let Some(h) = hook.as_deref_mut() {
            let t = Instant::now();
            h.after_losses(
                iteration,
                camera,
                &out,
                &self.state.model,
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
            ..RenderGrads::default()
        };
        let grads = &mut self.surfel_grads;
        splat::render_backward_into(
            &self.state.model.surfels,
            camera,
            &settings,
            &mut self.render_state,
            &grads_in,
            grads,
        )?;
        if let Some(j) = neighbour.filter(|_| self.config.multi_view_geo_weight > 0.0) {
            splat::render_backward_into(
                &self.state.model.surfels,
                &self.scene.train[j].camera,
                &settings,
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
        losses.scale = add_scale_loss(
            &self.state.model,
            &visible,
            self.config.scale_loss_weight,
            grads,
        );
        losses.total += self.config.scale_loss_weight * losses.scale;
        if let Some(h) = hook {
            h.add_surfel_grads(iteration, &self.state.model, grads)?;
        }
        times.backward = t.elapsed().as_secs_f64();
        if !losses.total.is_finite() {
            return Err(non_finite(iteration, "loss", losses.total, &camera.name));
        }
        for (name, values) in [
            ("gradient of means", grads.means.as_flattened()),
            ("gradient of rotations", grads.rotations.as_flattened()),
            ("gradient of log_scales", grads.log_scales.as_flattened()),
            ("gradient of opacity_logits", &grads.opacity_logits[..]),
            ("gradient of sh", grads.sh.as_flattened()),
        ] {
            if let Some(x) = values.iter().find(|x| !x.is_finite()) {
                return Err(non_finite(iteration, name, f64::from(*x), &camera.name));
            }
        }
        if let Some(x) = self.grads.d_exposure.iter().find(|x| !x.is_finite()) {
            let name = "gradient of exposure";
            return Err(non_finite(iteration, name, f64::from(*x), &camera.name));
        }

        let t = Instant::now();
        let lr = LearningRates::at(&self.config, iteration, extent);
        optimiser_step(&mut self.state.model, grads, &lr);
        if exposure.is_some() {
            let e = &mut self.state.exposure;
            e.optimiser_step(v, self.grads.d_exposure, lr.exposure);
            if let Some((i, x)) = e.first_non_finite() {
                let name = &self.scene.train[i].camera.name;
                return Err(non_finite(iteration, "exposure", f64::from(x), name));
            }
        }
        times.optimiser = t.elapsed().as_secs_f64();

        let t = Instant::now();
        let c = &self.config;
        let model = &mut self.state.model;
        let mut densify = None;
        let mut trimmed = 0;
        let due = DensityDue::at(c, iteration);
        if iteration < c.densify_until {
            accumulate_density_stats(model, &out, grads);
        }
        if due.densify {
            densify = Some(densify_and_prune(model, c, extent, &mut self.state.rng));
        }
        if due.reset {
            reset_opacity(model);
        }
        if due.trim {
            let trim_settings = render_settings_of(c, model.sh_degree);
            let mut observe = Vec::with_capacity(self.scene.train.len());
            for view in &self.scene.train {
                let o = splat::render(
                    &model.surfels,
                    &view.camera,
                    &trim_settings,
                    &mut self.render_state,
                )?;
                observe.push(o.observe);
            }
            trimmed = trim_by_views(model, &observe, c.trim_min_views);
        }
        times.density = t.elapsed().as_secs_f64();
        model.check_finite(iteration)?;
        self.state.iteration = iteration;
        Ok(StepReport {
            iteration,
            view: v,
            losses,
            psnr,
            surfels: model.count(),
            densify,
            trimmed,
            times,
            mesh: Default::default(),
        })
    }

    /// [`Self::step_with`] on the device: the numerics of the iteration in one
    /// [`DeviceBackend::step`], density control on the host around a download and an upload.
    /// Non-finite gradients are not scanned on the device: they surface as a non-finite loss
    /// (checked every step) or parameter (checked at every sync).
    fn device_step(
        &mut self,
        iteration: usize,
        mesh: Option<MeshTerms>,
    ) -> Result<StepReport, TrainError> {
        let v = self.next_view();
        let c = &self.config;
        let extent = self.scene.extent;
        let view = &self.scene.train[v];
        let single_view = iteration >= c.single_view_from && c.single_view_weight > 0.0;
        let exposure = if c.exposure {
            let e = &self.state.exposure;
            if e.len() != self.scene.train.len() || !e.is_consistent() {
                return Err(TrainError::Scene(format!(
                    "the exposure state has {} images, the scene {} training views",
                    e.len(),
                    self.scene.train.len()
                )));
            }
            Some(e.get(v))
        } else {
            None
        };
        let rates = LearningRates::at(c, iteration, extent);
        // The neighbour is drawn where the CPU draws it: after the view, before the NCC samples.
        let multi_view_on = iteration >= c.multi_view_from
            && (c.multi_view_geo_weight > 0.0 || c.multi_view_ncc_weight > 0.0)
            && !self.neighbours[v].is_empty();
        let multi_view = if multi_view_on {
            let list = &self.neighbours[v];
            let j = list[self.state.rng.below(list.len())];
            let nview = &self.scene.train[j];
            Some(MultiViewJob {
                view: j,
                camera: &nview.camera,
                image: &nview.image.data,
                geo_weight: c.multi_view_geo_weight as f32,
                ncc_weight: c.multi_view_ncc_weight as f32,
                max_error: c.multi_view_max_error as f32,
                max_samples: c.multi_view_samples,
                ncc_scale: c.ncc_scale,
            })
        } else {
            None
        };
        let job = DeviceJob {
            iteration,
            view: v,
            camera: &view.camera,
            image: &view.image.data,
            settings: render_settings_of(c, self.state.model.sh_degree),
            lambda_dssim: c.lambda_dssim as f32,
            exposure,
            single_view_weight: if single_view {
                c.single_view_weight as f32
            } else {
                0.0
            },
            scale_loss_weight: c.scale_loss_weight as f32,
            rates,
            accumulate_density: iteration < c.densify_until,
            mesh,
            multi_view,
        };
        let device = self
            .device
            .as_mut()
            .ok_or_else(|| TrainError::Config("no device".into()))?;
        let mut times = PhaseTimes::default();
        let t = Instant::now();
        let outcome = device.step(&job, &mut self.state.rng)?;
        // The device does not split its phases: the whole step is counted as the render.
        times.render = t.elapsed().as_secs_f64();
        self.host_stale = true;
        let name = &view.camera.name;
        if !outcome.losses.total.is_finite() {
            let m = outcome.mesh;
            let tensor = if !m.depth.is_finite() {
                "mesh depth loss"
            } else if !m.normal.is_finite() {
                "mesh normal loss"
            } else {
                "loss"
            };
            return Err(non_finite(iteration, tensor, outcome.losses.total, name));
        }
        if exposure.is_some() {
            if let Some(x) = outcome.d_exposure.iter().find(|x| !x.is_finite()) {
                return Err(non_finite(
                    iteration,
                    "gradient of exposure",
                    f64::from(*x),
                    name,
                ));
            }
            let e = &mut self.state.exposure;
            e.optimiser_step(v, outcome.d_exposure, rates.exposure);
            if let Some((i, x)) = e.first_non_finite() {
                let name = &self.scene.train[i].camera.name;
                return Err(non_finite(iteration, "exposure", f64::from(x), name));
            }
        }

        let t = Instant::now();
        let mut densify = None;
        let mut trimmed = 0;
        let DensityDue {
            densify: densify_due,
            reset: reset_due,
            trim: trim_due,
        } = DensityDue::at(c, iteration);
        if densify_due || reset_due || trim_due {
            device.download(&mut self.state.model)?;
            self.host_stale = false;
            self.state.model.check_finite(iteration)?;
        }
        // The CPU's order: densify, reset, then trim by renders of the densified model.
        if densify_due || trim_due {
            self.pre_density_means = Some(self.state.model.surfels.means.clone());
        }
        let model = &mut self.state.model;
        if densify_due || reset_due {
            if densify_due {
                densify = Some(densify_and_prune(model, c, extent, &mut self.state.rng));
            }
            if reset_due {
                reset_opacity(model);
            }
            device.upload(model)?;
        }
        if trim_due {
            let settings = render_settings_of(c, model.sh_degree);
            let mut observe = Vec::with_capacity(self.scene.train.len());
            for view in &self.scene.train {
                observe.push(device.observe(&view.camera, &settings)?);
            }
            trimmed = trim_by_views(model, &observe, c.trim_min_views);
            device.upload(model)?;
        }
        times.density = t.elapsed().as_secs_f64();
        self.state.iteration = iteration;
        Ok(StepReport {
            iteration,
            view: v,
            losses: outcome.losses,
            psnr: outcome.psnr,
            surfels: self.state.model.count(),
            densify,
            trimmed,
            times,
            mesh: outcome.mesh,
        })
    }
}
