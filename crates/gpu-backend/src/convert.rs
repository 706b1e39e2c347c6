//! The glue between the trainer's types and the kernels' plain ones: the kernels in `gpu` know
//! only `splat`/`mesh`/`scene` types, flat buffers and their own small settings structs, and
//! these functions fill those from a `train::Model`, a `StepPlan`'s rates and settings, or the
//! mesh loop's terms (and back, for what the executor reports to the trainer). Field for field,
//! no arithmetic: the numbers the kernels see are the trainer's.

use gpu::mesh_loss::{GpuMeshLossValues, MeshDepthForm};
use gpu::model::{GroupMoments, ModelMoments};
use gpu::multiview::MultiViewLossSettings;
use gpu::surfel_terms::DensityStatsHost;
use gpu::GroupRates;
use train::adam::Moments;
use train::backend::MultiViewSettings;
use train::stage2::mesh_loss::MeshLossValues;
use train::stage2::MeshDepthLoss;
use train::step::LearningRates;
use train::Model;

/// The step's learning rate of each parameter group (the exposure rate stays on the host).
pub fn group_rates(lr: &LearningRates) -> GroupRates {
    GroupRates {
        position: lr.position,
        sh_dc: lr.sh_dc,
        sh_rest: lr.sh_rest,
        opacity: lr.opacity,
        scaling: lr.scaling,
        rotation: lr.rotation,
    }
}

/// The trainer's Adam hyper-parameters (the device optimiser steps with the same ones as
/// `train::step::optimiser_step`).
pub fn adam_settings(s: &train::adam::AdamSettings) -> gpu::adam::AdamSettings {
    gpu::adam::AdamSettings {
        beta1: s.beta1,
        beta2: s.beta2,
        eps: s.eps,
    }
}

/// The multi-view terms' settings of a plan.
pub fn multi_view_settings(s: &MultiViewSettings) -> MultiViewLossSettings {
    MultiViewLossSettings {
        geo_weight: s.geo_weight,
        ncc_weight: s.ncc_weight,
        max_error: s.max_error,
        max_samples: s.max_samples,
        ncc_scale: s.ncc_scale,
    }
}

/// The kernel's form of the mesh depth loss.
pub fn mesh_depth_form(form: MeshDepthLoss) -> MeshDepthForm {
    match form {
        MeshDepthLoss::Code => MeshDepthForm::Code,
        MeshDepthLoss::Paper => MeshDepthForm::Paper,
    }
}

/// The mesh-loss values read back from the device, as the trainer reports them.
pub fn mesh_loss_values(v: &GpuMeshLossValues) -> MeshLossValues {
    MeshLossValues {
        depth: f64::from(v.depth),
        normal: f64::from(v.normal),
        count: v.count,
    }
}

fn group_moments(m: &Moments) -> GroupMoments {
    GroupMoments {
        m: m.m.clone(),
        v: m.v.clone(),
    }
}

fn host_moments(m: GroupMoments) -> Moments {
    Moments { m: m.m, v: m.v }
}

/// The Adam moments of every group of `model`, for `gpu::GpuModel::upload`.
pub fn model_moments(model: &Model) -> ModelMoments {
    ModelMoments {
        means: group_moments(&model.means_moments),
        rotations: group_moments(&model.rotations_moments),
        log_scales: group_moments(&model.log_scales_moments),
        opacity: group_moments(&model.opacity_moments),
        sh: group_moments(&model.sh_moments),
    }
}

/// Writes moments read back from the device into `model`.
pub fn set_model_moments(model: &mut Model, m: ModelMoments) {
    model.means_moments = host_moments(m.means);
    model.rotations_moments = host_moments(m.rotations);
    model.log_scales_moments = host_moments(m.log_scales);
    model.opacity_moments = host_moments(m.opacity);
    model.sh_moments = host_moments(m.sh);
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
