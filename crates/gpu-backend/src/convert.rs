//! The glue between `train::Model` and the device state: the model keeps its Adam moments and
//! density accumulators as separate fields, the kernels take them grouped ([`ModelMoments`],
//! [`DensityStatsHost`]). Everything else the executor hands the kernels (rates, Adam and
//! multi-view settings, the mesh depth form, the mesh-loss values) is one type, defined below
//! both crates in `splat` and `mesh`, so it passes through unconverted.

use gpu::model::ModelMoments;
use gpu::surfel_terms::DensityStatsHost;
use train::Model;

/// The Adam moments of every group of `model`, for `gpu::GpuModel::upload`.
pub fn model_moments(model: &Model) -> ModelMoments {
    ModelMoments {
        means: model.means_moments.clone(),
        rotations: model.rotations_moments.clone(),
        log_scales: model.log_scales_moments.clone(),
        opacity: model.opacity_moments.clone(),
        sh: model.sh_moments.clone(),
    }
}

/// Writes moments read back from the device into `model`.
pub fn set_model_moments(model: &mut Model, m: ModelMoments) {
    model.means_moments = m.means;
    model.rotations_moments = m.rotations;
    model.log_scales_moments = m.log_scales;
    model.opacity_moments = m.opacity;
    model.sh_moments = m.sh;
}

/// The density accumulators of `model`, for `gpu::surfel_terms::GpuDensityStats::upload`.
pub fn density_stats(model: &Model) -> DensityStatsHost {
    DensityStatsHost {
        grad_accum: model.grad_accum.clone(),
        abs_grad_accum: model.abs_grad_accum.clone(),
        denom: model.denom.clone(),
        max_radii: model.max_radii.clone(),
    }
}

/// Writes density accumulators read back from the device into `model`.
pub fn set_density_stats(model: &mut Model, stats: DensityStatsHost) {
    model.grad_accum = stats.grad_accum;
    model.abs_grad_accum = stats.abs_grad_accum;
    model.denom = stats.denom;
    model.max_radii = stats.max_radii;
}
