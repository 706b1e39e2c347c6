//! `Trainer`: the training loop's state machine behind a narrow interface (`new`, `step`,
//! `model`, checkpoint state), for both stages and any [`Backend`]. One step = pick the next view
//! (shuffled, without replacement), draw the multi-view neighbour (with the trainer's generator,
//! from PGSR's neighbour list), decide the step's losses, weights and rates as a
//! [`StepPlan`], let the backend execute it, then step the view's learnt exposure (see
//! [`crate::exposure`]) and run the density control that is due, on the host.

use crate::backend::{Backend, MaskTerm, MeshLoopSetup, MeshTerms, MultiViewPlan, StepPlan};
use crate::config::TrainConfig;
use crate::cpu_backend::CpuBackend;
use crate::density::{densify_and_prune, reset_opacity, trim_by_views, DensifyStats};
use crate::error::TrainError;
use crate::exposure::Exposure;
use crate::init;
use crate::model::Model;
use crate::stage2::coevolution::CoTimes;
use crate::step::{LearningRates, LossValues};
use scene::rng::Xoshiro256PlusPlus;
use scene::Scene;
use splat::RenderSettings;
use std::time::Instant;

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
    /// Stage 2's mesh losses (zero count when inactive or without a proxy).
    pub mesh: mesh::supervision::MeshLossValues,
    /// Seconds per part of stage 2's mesh terms (zero where the backend does not measure them).
    pub mesh_times: CoTimes,
    /// Faces of the proxy built in this step (0: none built).
    pub proxy_faces: usize,
    /// The means just before this step's density control changed the surfels (`None`: it did
    /// not): the rows of per-surfel state kept beside the model (stage 2's orientation) are
    /// remapped from these.
    pub pre_density_means: Option<Vec<[f32; 3]>>,
}

/// The resumable part of a trainer (everything but the scene and buffers).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainerState {
    pub model: Model,
    pub rng: Xoshiro256PlusPlus,
    /// Iterations completed.
    pub iteration: usize,
    /// Views still to visit in the current pass, visited from the back.
    pub order: Vec<usize>,
    /// Per training view exposure `[a, b]` with its Adam state (empty with `--exposure` off).
    /// Per image, not per surfel: a later stage carries it over.
    pub exposure: Exposure,
}

/// The trainer over a loaded scene.
pub struct Trainer<'a> {
    scene: &'a Scene,
    config: TrainConfig,
    pub state: TrainerState,
    /// Per training view, its PGSR neighbour views (indices into `scene.train`).
    neighbours: Vec<Vec<usize>>,
    /// The executor of the steps ([`CpuBackend`] unless [`Self::with_backend`]).
    backend: Box<dyn Backend>,
    /// Whether the backend's model has moved on since `state.model` was last downloaded.
    host_stale: bool,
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

impl<'a> Trainer<'a> {
    /// A trainer with surfels initialised from the scene's points (or randomly without any).
    pub fn new(scene: &'a Scene, config: TrainConfig) -> Result<Self, TrainError> {
        config.validate()?;
        if scene.train.is_empty() {
            return Err(TrainError::Scene("no training views".into()));
        }
        if config.mask_loss_weight > 0.0 {
            let unmasked = scene.train.iter().filter(|v| v.mask.is_none()).count();
            if let Some(v) = scene.train.iter().find(|v| v.mask.is_none()) {
                return Err(TrainError::Scene(format!(
                    "--mask-loss-weight {} needs a mask for every training view; {unmasked} of {} \
                     have none (the first: '{}')",
                    config.mask_loss_weight,
                    scene.train.len(),
                    v.camera.name
                )));
            }
        }
        let mut rng = Xoshiro256PlusPlus::new(config.seed);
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
            scene,
            config,
            state,
            backend: Box::new(CpuBackend::new()),
            host_stale: false,
        }
    }

    /// Runs the iterations on `backend` from now on (the model is uploaded to it).
    pub fn with_backend(mut self, mut backend: Box<dyn Backend>) -> Result<Self, TrainError> {
        self.sync()?;
        backend.upload(&self.state.model)?;
        self.backend = backend;
        Ok(self)
    }

    /// The backend running the iterations, for logs.
    pub fn backend(&self) -> String {
        self.backend.describe()
    }

    /// Brings `state` up to date with the backend's model. Call before reading
    /// [`Self::model`] or `state` after steps on a resident backend.
    pub fn sync(&mut self) -> Result<(), TrainError> {
        if self.host_stale {
            self.backend.download(&mut self.state.model)?;
            self.host_stale = false;
            self.state.model.check_finite(self.state.iteration)?;
        }
        Ok(())
    }

    /// Uploads `state.model` to the backend after the host changed it.
    pub fn upload_model(&mut self) -> Result<(), TrainError> {
        self.backend.upload(&self.state.model)?;
        self.host_stale = false;
        Ok(())
    }

    /// Moves the backend off this trainer (its final state synced to the host first), so that
    /// a later stage can run with it; this trainer goes on with a fresh [`CpuBackend`].
    pub fn take_backend(&mut self) -> Result<Box<dyn Backend>, TrainError> {
        self.sync()?;
        Ok(std::mem::replace(
            &mut self.backend,
            Box::new(CpuBackend::new()),
        ))
    }

    /// Sets up stage 2's proxy chain on the backend with the orientation rows `signs` and
    /// `view_acc` (one per surfel).
    pub fn start_mesh_loop(
        &mut self,
        setup: &MeshLoopSetup<'_>,
        signs: &[f32],
        view_acc: &[[f32; 3]],
    ) -> Result<(), TrainError> {
        self.backend.start_mesh_loop(setup)?;
        self.backend.upload_orientation(signs, view_acc)
    }

    /// Makes `signs` and `view_acc` the backend's orientation state.
    pub fn upload_orientation(
        &mut self,
        signs: &[f32],
        view_acc: &[[f32; 3]],
    ) -> Result<(), TrainError> {
        self.backend.upload_orientation(signs, view_acc)
    }

    /// The backend's orientation view accumulators.
    pub fn download_view_acc(&mut self) -> Result<Vec<[f32; 3]>, TrainError> {
        self.backend.download_view_acc()
    }

    /// The proxy mesh of the current surfels (`None` when empty); needs
    /// [`Self::start_mesh_loop`].
    pub fn proxy_mesh(&mut self) -> Result<Option<mesh::Mesh>, TrainError> {
        self.backend.proxy_mesh(&self.state.model)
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

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The current model (on a resident backend: as of the last [`Self::sync`]).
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
        self.step_mesh(None)
    }

    /// Runs one iteration with stage 2's `mesh` terms (`None`: the warm-up's step).
    pub fn step_mesh(&mut self, mesh: Option<MeshTerms>) -> Result<StepReport, TrainError> {
        let iteration = self.state.iteration + 1;
        let _span = tracing::trace_span!("train_step", iteration).entered();
        self.advance_sh_degree(iteration);
        let v = self.next_view();
        let c = &self.config;
        let extent = self.scene.extent;
        let view = &self.scene.train[v];
        let single_view = iteration >= c.single_view_from;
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
        let mask = if c.mask_loss_weight > 0.0 {
            let m = view.mask.as_ref().ok_or_else(|| {
                TrainError::Scene(format!(
                    "view '{}' has no mask for --mask-loss-weight",
                    view.camera.name
                ))
            })?;
            Some(MaskTerm {
                mask: &m.data,
                weight: c.mask_loss_weight as f32,
            })
        } else {
            None
        };
        // The neighbour is drawn after the view, before the backend draws the NCC samples.
        let multi_view_on = iteration >= c.multi_view_from
            && (c.multi_view_geo_weight > 0.0 || c.multi_view_ncc_weight > 0.0)
            && !self.neighbours[v].is_empty();
        let multi_view = if multi_view_on {
            let list = &self.neighbours[v];
            let j = list[self.state.rng.below(list.len())];
            let nview = &self.scene.train[j];
            Some(MultiViewPlan {
                view: j,
                camera: &nview.camera,
                image: &nview.image.data,
                settings: c.multi_view_settings(),
            })
        } else {
            None
        };
        let plan = StepPlan {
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
            mask,
            rates,
            accumulate_density: iteration < c.densify_until,
            mesh,
            multi_view,
        };
        let outcome = self
            .backend
            .step(&plan, &mut self.state.model, &mut self.state.rng)?;
        self.host_stale = true;
        let mut times = outcome.times;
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
            return Err(TrainError::non_finite(
                iteration,
                tensor,
                outcome.losses.total,
                name,
            ));
        }
        if exposure.is_some() {
            let t = Instant::now();
            if let Some(x) = outcome.d_exposure.iter().find(|x| !x.is_finite()) {
                let value = f64::from(*x);
                return Err(TrainError::non_finite(
                    iteration,
                    "gradient of exposure",
                    value,
                    name,
                ));
            }
            let e = &mut self.state.exposure;
            e.optimiser_step(v, outcome.d_exposure, rates.exposure);
            if let Some((i, x)) = e.first_non_finite() {
                let name = &self.scene.train[i].camera.name;
                return Err(TrainError::non_finite(
                    iteration,
                    "exposure",
                    f64::from(x),
                    name,
                ));
            }
            times.optimiser += t.elapsed().as_secs_f64();
        }

        let t = Instant::now();
        let (densify, trimmed, pre_density_means) = self.density_control(iteration)?;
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
            mesh_times: outcome.mesh_times,
            proxy_faces: outcome.proxy_faces,
            pre_density_means,
        })
    }

    /// The density control due after `iteration`, on the host's model (downloaded from the
    /// backend first and uploaded after): densify, reset, then trim by the backend's renders of
    /// the densified model. Returns what it did and the means before it changed the surfels.
    #[allow(clippy::type_complexity)]
    fn density_control(
        &mut self,
        iteration: usize,
    ) -> Result<(Option<DensifyStats>, usize, Option<Vec<[f32; 3]>>), TrainError> {
        let c = &self.config;
        let due = DensityDue::at(c, iteration);
        if !(due.densify || due.reset || due.trim) {
            return Ok((None, 0, None));
        }
        self.backend.download(&mut self.state.model)?;
        self.host_stale = false;
        self.state.model.check_finite(iteration)?;
        let pre = (due.densify || due.trim).then(|| self.state.model.surfels.means.clone());
        let extent = self.scene.extent;
        let model = &mut self.state.model;
        let mut densify = None;
        if due.densify {
            densify = Some(densify_and_prune(model, c, extent, &mut self.state.rng));
        }
        if due.reset {
            reset_opacity(model);
        }
        let mut trimmed = 0;
        if due.trim {
            if due.densify || due.reset {
                self.backend.upload(model)?;
            }
            let settings = render_settings_of(c, model.sh_degree);
            let mut observe = Vec::with_capacity(self.scene.train.len());
            for view in &self.scene.train {
                observe.push(self.backend.observe(model, &view.camera, &settings)?);
            }
            trimmed = trim_by_views(model, &observe, c.trim_min_views);
        }
        self.backend.upload(model)?;
        model.check_finite(iteration)?;
        Ok((densify, trimmed, pre))
    }
}
