//! One training step, two executors. The [`crate::Trainer`] decides everything about an
//! iteration once, for any backend, as a [`StepPlan`]: the view, the neighbour drawn for the
//! multi-view losses, which losses are on with their weights, the learning rates, stage 2's mesh
//! terms, whether the density accumulators run. A [`Backend`] executes the plan's numerics
//! (render, losses, backward, Adam, density accumulators) and reports a [`StepOutcome`]; the
//! trainer then runs the density control that is due on the host.
//!
//! Two backends implement it: [`crate::cpu_backend::CpuBackend`] (this crate, the model is the
//! host's `Model` itself) and `gpu_backend::WgpuBackend`, the wgpu executor over the `gpu`
//! kernels (the model resident on the device, moved across by [`Backend::upload`] /
//! [`Backend::download`] only when the host needs it: density control, checkpoints, the end of
//! a stage). A new loss term is one field of the plan and one kernel per backend.

use crate::error::TrainError;
use crate::model::Model;
use crate::stage2::coevolution::CoTimes;
use crate::step::{LearningRates, LossValues};
use crate::trainer::PhaseTimes;
use mesh::points::{SampleMode, UnitCube};
use mesh::supervision::MeshDepthLoss;
use mesh::supervision::MeshLossValues;
use scene::rng::Xoshiro256PlusPlus;
use splat::multiview::MultiViewSettings;
use splat::RenderSettings;

/// Stage 2's proxy chain (`train::stage2::proxy::ProxyChain::new`'s arguments).
#[derive(Clone, Copy, Debug)]
pub struct MeshLoopSetup<'a> {
    pub res: usize,
    pub sigma: f64,
    pub cube: UnitCube,
    pub mode: SampleMode,
    pub min_opacity: f64,
    /// World vertices of the initial mesh for the surface prior (`None`: no prior).
    pub prior: Option<&'a [[f32; 3]]>,
}

/// Stage 2's terms of one iteration. With a plan's `mesh` set, the backend accumulates the
/// orientation's view statistics every step; the rest as the fields say.
#[derive(Clone, Copy, Debug)]
pub struct MeshTerms {
    /// Build the proxy and add the mesh losses at this iteration.
    pub active: bool,
    pub depth_weight: f32,
    pub normal_weight: f32,
    pub form: MeshDepthLoss,
    /// The mesh losses' gradient reaches the mesh side only.
    pub detach_surfel_side: bool,
    /// Scene extent `E` (the depth loss is relative to it).
    pub extent: f32,
    /// Zero the rotation gradients (the freeze of the stage's first iterations).
    pub freeze_rotation: bool,
}

/// The multi-view losses of one step: the neighbour view and the losses' settings.
#[derive(Clone, Copy, Debug)]
pub struct MultiViewPlan<'a> {
    /// Training view index of the neighbour (a backend may cache its grey image under it).
    pub view: usize,
    pub camera: &'a scene::Camera,
    pub image: &'a [f32],
    pub settings: MultiViewSettings,
}

/// The mask loss of one step (`losses::mask`): the view's mask, one value in [0, 1] per pixel,
/// and the term's weight.
#[derive(Clone, Copy, Debug)]
pub struct MaskTerm<'a> {
    pub mask: &'a [f32],
    pub weight: f32,
}

/// One iteration, decided by the trainer for any backend.
#[derive(Clone, Copy, Debug)]
pub struct StepPlan<'a> {
    /// 1-based iteration.
    pub iteration: usize,
    /// Training view index: a backend may cache the image (and its edge weight) under it.
    pub view: usize,
    pub camera: &'a scene::Camera,
    /// The view's ground truth, HWC RGB.
    pub image: &'a [f32],
    pub settings: RenderSettings,
    pub lambda_dssim: f32,
    /// The view's exposure `[a, b]` (`--exposure`): the L1 term compares `exp(a) render + b`.
    pub exposure: Option<[f32; 2]>,
    /// Weight of PGSR's single-view term, 0 when it is off at this iteration.
    pub single_view_weight: f32,
    pub scale_loss_weight: f32,
    /// The mask loss against the view's object mask (`None`: off).
    pub mask: Option<MaskTerm<'a>>,
    pub rates: LearningRates,
    /// Add this view's mean2D / AbsGS gradients and radii into the density accumulators.
    pub accumulate_density: bool,
    /// Stage 2's terms (`None` in the warm-up); needs [`Backend::start_mesh_loop`].
    pub mesh: Option<MeshTerms>,
    /// The multi-view losses with the neighbour drawn for this step (`None`: off).
    pub multi_view: Option<MultiViewPlan<'a>>,
}

/// What a backend measured in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepOutcome {
    /// `total` includes every weighted term of the step.
    pub losses: LossValues,
    /// PSNR of the render (without exposure compensation) against the view's image.
    pub psnr: f64,
    /// `dL/d[a, b]` of the view's exposure (zero without `exposure`).
    pub d_exposure: [f32; 2],
    /// The mesh losses of a stage-2 step (zero count when inactive or without a proxy).
    pub mesh: MeshLossValues,
    /// Faces of the proxy built in this step (0: none built).
    pub proxy_faces: usize,
    /// Seconds per phase (a backend that cannot split its phases counts all as the render).
    pub times: PhaseTimes,
    /// Seconds per part of the mesh terms (zero where not measured).
    pub mesh_times: CoTimes,
}

/// An executor of [`StepPlan`]s. `model` is always the host's copy: a host backend reads and
/// steps it; a resident one keeps its own and touches the host's only in `upload`/`download`.
pub trait Backend {
    /// The backend and its adapter, for logs and `metrics.json`.
    fn describe(&self) -> String;

    /// Makes `model` (parameters, Adam moments and step, density accumulators) the backend's
    /// state (nothing to do for a host backend).
    fn upload(&mut self, model: &Model) -> Result<(), TrainError>;

    /// Writes the backend's state into `model`; the SH degree stays the host's (nothing to do
    /// for a host backend).
    fn download(&mut self, model: &mut Model) -> Result<(), TrainError>;

    /// Runs the plan's numerics: render, losses, backward, Adam, density accumulators. `rng` is
    /// the trainer's generator (the NCC samples are drawn from it).
    fn step(
        &mut self,
        plan: &StepPlan<'_>,
        model: &mut Model,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<StepOutcome, TrainError>;

    /// Per surfel, how many pixels of the view `camera` it is the largest contributor of
    /// (`RenderOutput::observe`), for trimming.
    fn observe(
        &mut self,
        model: &Model,
        camera: &scene::Camera,
        settings: &RenderSettings,
    ) -> Result<Vec<u32>, TrainError>;

    /// Sets up stage 2's proxy chain.
    fn start_mesh_loop(&mut self, setup: &MeshLoopSetup<'_>) -> Result<(), TrainError>;

    /// Makes the normal signs and view accumulators (one per surfel) the backend's orientation
    /// state.
    fn upload_orientation(
        &mut self,
        signs: &[f32],
        view_acc: &[[f32; 3]],
    ) -> Result<(), TrainError>;

    /// The backend's view accumulators (`Orientation::view_acc`).
    fn download_view_acc(&mut self) -> Result<Vec<[f32; 3]>, TrainError>;

    /// The proxy mesh of the current surfels (world space; `None` when empty).
    fn proxy_mesh(&mut self, model: &Model) -> Result<Option<mesh::Mesh>, TrainError>;
}

/// Makes a backend (a plain function, so that run options stay `Copy`).
pub type BackendFactory = fn() -> Result<Box<dyn Backend>, TrainError>;
