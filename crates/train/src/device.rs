//! The seam between the warm-up [`crate::Trainer`] and a device backend (the `gpu` crate's
//! wgpu trainer): the device keeps the model resident and runs one iteration's numerics (render,
//! image losses, scale loss, backward, Adam, density accumulators) per [`DeviceBackend::step`];
//! the trainer keeps everything else on the host (view order, schedules, SH degree, density
//! control, checkpoints) and moves the model across only when the host needs it: around
//! densification, opacity resets and trimming, checkpoints and the end of the stage.

use crate::error::TrainError;
use crate::model::Model;
use crate::rng::Rng;
use crate::stage2::mesh_loss::MeshLossValues;
use crate::stage2::MeshDepthLoss;
use crate::step::{LearningRates, LossValues};
use mesh::points::{SampleMode, UnitCube};
use splat::RenderSettings;

/// Stage 2's proxy chain for the device (`train::stage2::proxy::ProxyChain::new`'s arguments).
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

/// Stage 2's per-iteration terms for the device (`CoEvolution`'s hook).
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
pub struct MultiViewJob<'a> {
    /// Training view index of the neighbour (the device may cache its grey image under it).
    pub view: usize,
    pub camera: &'a scene::Camera,
    pub image: &'a [f32],
    pub geo_weight: f32,
    pub ncc_weight: f32,
    pub max_error: f32,
    pub max_samples: usize,
    pub ncc_scale: f64,
}

/// One iteration for the device: the view, its image and every weight and rate of the step.
#[derive(Clone, Copy, Debug)]
pub struct DeviceJob<'a> {
    /// 1-based iteration.
    pub iteration: usize,
    /// Training view index: the device may cache the image (and its edge weight) under it.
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
    pub rates: LearningRates,
    /// Add this view's mean2D / AbsGS gradients and radii into the density accumulators.
    pub accumulate_density: bool,
    /// Stage 2's terms (`None` in the warm-up); needs [`DeviceBackend::start_mesh_loop`].
    pub mesh: Option<MeshTerms>,
    /// The multi-view losses with the neighbour drawn for this step (`None`: off).
    pub multi_view: Option<MultiViewJob<'a>>,
}

/// What the device measured in one step (the same quantities as the CPU step).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DeviceOutcome {
    /// `total` includes the weighted single-view and scale terms, as on the CPU.
    pub losses: LossValues,
    /// PSNR of the render (without exposure compensation) against the view's image.
    pub psnr: f64,
    /// `dL/d[a, b]` of the view's exposure (zero without `exposure`).
    pub d_exposure: [f32; 2],
    /// The mesh losses of a stage-2 step (zero count when inactive or without a proxy).
    pub mesh: MeshLossValues,
}

/// A device that runs the warm-up's iterations with the model resident on it.
pub trait DeviceBackend {
    /// The backend and its adapter, for logs and `metrics.json`.
    fn describe(&self) -> String;

    /// Makes `model` (parameters, Adam moments and step, density accumulators) the device's
    /// state.
    fn upload(&mut self, model: &Model) -> Result<(), TrainError>;

    /// Writes the device's state into `model` (the SH degree stays the host's).
    fn download(&mut self, model: &mut Model) -> Result<(), TrainError>;

    /// Runs one iteration on the device's model; `rng` is the trainer's generator (the NCC
    /// samples are drawn from it, as on the CPU).
    fn step(&mut self, job: &DeviceJob<'_>, rng: &mut Rng) -> Result<DeviceOutcome, TrainError>;

    /// Per surfel of the device's model, how many pixels of the view `camera` it is the
    /// largest contributor of (`RenderOutput::observe`), for trimming.
    fn observe(
        &mut self,
        camera: &scene::Camera,
        settings: &RenderSettings,
    ) -> Result<Vec<u32>, TrainError>;

    /// Sets up stage 2's proxy chain on the device.
    fn start_mesh_loop(&mut self, setup: &MeshLoopSetup<'_>) -> Result<(), TrainError>;

    /// Makes the normal signs and view accumulators (one per surfel of the device's model) the
    /// device's orientation state.
    fn upload_orientation(
        &mut self,
        signs: &[f32],
        view_acc: &[[f32; 3]],
    ) -> Result<(), TrainError>;

    /// The device's view accumulators (`Orientation::view_acc`).
    fn download_view_acc(&mut self) -> Result<Vec<[f32; 3]>, TrainError>;

    /// The proxy mesh of the device's current surfels (world space; `None` when empty).
    fn proxy_mesh(&mut self) -> Result<Option<mesh::Mesh>, TrainError>;
}

/// Makes a device backend (a plain function, so that run options stay `Copy`).
pub type DeviceFactory = fn() -> Result<Box<dyn DeviceBackend>, TrainError>;
