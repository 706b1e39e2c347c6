//! The seam between the warm-up [`crate::Trainer`] and a device backend (the `gpu` crate's
//! wgpu trainer): the device keeps the model resident and runs one iteration's numerics (render,
//! image losses, scale loss, backward, Adam, density accumulators) per [`DeviceBackend::step`];
//! the trainer keeps everything else on the host (view order, schedules, SH degree, density
//! control, checkpoints) and moves the model across only when the host needs it: around
//! densification, opacity resets and trimming, checkpoints and the end of the stage.
//!
//! What a device does not run is refused up front by [`unsupported`], by flag name, rather than
//! computed differently.

use crate::config::TrainConfig;
use crate::error::TrainError;
use crate::model::Model;
use crate::step::{LearningRates, LossValues};
use splat::RenderSettings;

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

    /// Runs one iteration on the device's model.
    fn step(&mut self, job: &DeviceJob<'_>) -> Result<DeviceOutcome, TrainError>;

    /// Per surfel of the device's model, how many pixels of the view `camera` it is the
    /// largest contributor of (`RenderOutput::observe`), for trimming.
    fn observe(
        &mut self,
        camera: &scene::Camera,
        settings: &RenderSettings,
    ) -> Result<Vec<u32>, TrainError>;
}

/// Makes a device backend (a plain function, so that run options stay `Copy`).
pub type DeviceFactory = fn() -> Result<Box<dyn DeviceBackend>, TrainError>;

/// The first setting of `config` the device trainer does not run, as a message naming the flag
/// and what to pass instead; `multi_view_active` says whether the multi-view losses would
/// really run on this scene (some view has a neighbour).
pub fn unsupported(config: &TrainConfig, multi_view_active: bool) -> Option<String> {
    let multi_view_weights =
        config.multi_view_geo_weight > 0.0 || config.multi_view_ncc_weight > 0.0;
    if multi_view_weights && multi_view_active && config.multi_view_from < config.iterations {
        return Some(format!(
            "the multi-view losses (--multi-view-geo-weight {}, --multi-view-ncc-weight {}, on \
             from iteration {}) are not implemented on the wgpu backend yet; pass \
             --multi-view-geo-weight 0 --multi-view-ncc-weight 0, or use --backend cpu",
            config.multi_view_geo_weight, config.multi_view_ncc_weight, config.multi_view_from
        ));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsupported_settings_are_named() {
        let c = TrainConfig {
            multi_view_geo_weight: 0.0,
            multi_view_ncc_weight: 0.0,
            ..TrainConfig::default()
        };
        assert_eq!(unsupported(&c, true), None);
        let mv = TrainConfig {
            multi_view_geo_weight: 0.2,
            ..c.clone()
        };
        assert!(unsupported(&mv, true).is_some_and(|m| m.contains("--multi-view-geo-weight 0")));
        // Without a neighbour anywhere the losses never run, so nothing is refused.
        assert_eq!(unsupported(&mv, false), None);
        let late = TrainConfig {
            multi_view_from: mv.iterations,
            ..mv
        };
        assert_eq!(unsupported(&late, true), None);
    }
}
