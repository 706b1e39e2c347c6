//! The pieces of a device training step that sit around the kernels: the ground truth on the
//! device ([`GpuImage`], uploaded once per view) and one Adam step of every parameter group at
//! the step's learning rates ([`encode_adam_groups`], reading each group's gradient straight
//! from the backward's packed per-surfel records, [`GradLayout::packed`]). The step itself is
//! composed by the executor, `gpu_backend::WgpuBackend`, which passes the trainer's
//! `splat::adam::GroupRates`.

use crate::adam::{encode_adam_step, AdamGroup, AdamLr, GradLayout};
use crate::backward::{GRAD_OFFSETS, GRAD_STRIDE};
use crate::buffers::storage_from;
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::model::{GpuModel, GROUPS, WIDTHS};
use splat::adam::{AdamSettings, GroupRates};
use splat::SH_COEFFS;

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

/// The rates of each group in [`GROUPS`] order, SH split into DC (the first 3 of each surfel's
/// 48 values) and rest, as `train::step::optimiser_step`.
fn per_group(rates: &GroupRates) -> [AdamLr; 5] {
    [
        AdamLr::uniform(rates.position),
        AdamLr::uniform(rates.rotation),
        AdamLr::uniform(rates.scaling),
        AdamLr::uniform(rates.opacity),
        AdamLr {
            head: rates.sh_dc,
            tail: rates.sh_rest,
            period: (3 * SH_COEFFS) as u32,
            head_len: 3,
        },
    ]
}

/// Records one Adam step of every group of `model` at `rates` with the hyper-parameters `adam`
/// from the backward's packed per-surfel records `grads`, at the model's step counter
/// (incremented by the caller first).
pub fn encode_adam_groups(
    ctx: &GpuContext,
    encoder: &mut wgpu::CommandEncoder,
    model: &GpuModel,
    grads: &wgpu::Buffer,
    rates: &GroupRates,
    adam: &AdamSettings,
) -> Result<(), GpuError> {
    let n = model.count();
    for (g, lr) in per_group(rates).into_iter().enumerate() {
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
        encode_adam_step(ctx, encoder, &group, model.step, adam, lr)?;
    }
    Ok(())
}
