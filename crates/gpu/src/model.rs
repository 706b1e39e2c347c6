//! The trainable model on the device: surfel parameters ([`GpuSurfels`], what the renderer
//! reads) and the Adam moments of each parameter group, uploaded once and updated in place by
//! the device step ([`crate::step::encode_adam_groups`]), with the shared Adam step counter of
//! `train::Model::step`. [`GpuModel::download`] and [`GpuModel::read_moments`] bring the state
//! back.
//!
//! The host side is `splat::Surfels` plus [`ModelMoments`], the five `splat::adam::Moments` of
//! `train::Model` (same flat layouts: means 3, rotations 4, log-scales 3, opacity 1 and SH 48
//! values per surfel), so the kernels' tests need no trainer; `gpu_backend::convert` copies a
//! `train::Model`'s into them and back.

use crate::buffers::{read_back, storage_from, storage_zeroed};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::project::GpuSurfels;
use splat::adam::Moments;
use splat::{Surfels, SH_COEFFS};

/// Values per surfel of each group, in [`GROUPS`] order.
pub(crate) const WIDTHS: [usize; 5] = [3, 4, 3, 1, 3 * SH_COEFFS];

/// The parameter groups, in the order of [`ModelMoments`] and `train::step::optimiser_step`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Group {
    Means,
    Rotations,
    LogScales,
    Opacity,
    Sh,
}

/// Every group, in order.
pub const GROUPS: [Group; 5] = [
    Group::Means,
    Group::Rotations,
    Group::LogScales,
    Group::Opacity,
    Group::Sh,
];

/// The Adam moments of every group (the `*_moments` fields of `train::Model`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ModelMoments {
    pub means: Moments,
    pub rotations: Moments,
    pub log_scales: Moments,
    pub opacity: Moments,
    pub sh: Moments,
}

impl ModelMoments {
    /// Zero moments for `count` surfels.
    pub fn zeros(count: usize) -> Self {
        let [a, b, c, d, e] = WIDTHS.map(|w| Moments::zeros(w * count));
        Self {
            means: a,
            rotations: b,
            log_scales: c,
            opacity: d,
            sh: e,
        }
    }

    fn groups(&self) -> [&Moments; 5] {
        [
            &self.means,
            &self.rotations,
            &self.log_scales,
            &self.opacity,
            &self.sh,
        ]
    }
}

/// Device moments of one group.
#[derive(Debug)]
pub(crate) struct DeviceMoments {
    pub m: wgpu::Buffer,
    pub v: wgpu::Buffer,
}

/// Surfel parameters and their Adam state on the device.
#[derive(Debug)]
pub struct GpuModel {
    /// The parameters, as the renderer reads them.
    pub surfels: GpuSurfels,
    /// Adam steps taken so far (`train::Model::step`): the next step is `step + 1`.
    pub step: u64,
    /// Moments per group, in [`GROUPS`] order.
    pub(crate) moments: [DeviceMoments; 5],
}

impl GpuModel {
    /// Uploads `surfels` after `step` Adam steps with `moments` (zeros when `None`, as
    /// `train::Model::new`).
    pub fn upload(
        ctx: &GpuContext,
        surfels: &Surfels,
        step: u64,
        moments: Option<&ModelMoments>,
    ) -> Result<Self, GpuError> {
        let count = surfels.count();
        let gpu_surfels = GpuSurfels::upload(ctx, &surfels.params())?;
        let zeros = ModelMoments::default();
        let host = moments.unwrap_or(&zeros).groups();
        let mut made = Vec::with_capacity(GROUPS.len());
        for (g, (width, h)) in WIDTHS.iter().zip(host).enumerate() {
            let len = width * count;
            let buffers = if moments.is_none() {
                DeviceMoments {
                    m: storage_zeroed::<f32>(ctx, "adam m", len)?,
                    v: storage_zeroed::<f32>(ctx, "adam v", len)?,
                }
            } else {
                for got in [h.m.len(), h.v.len()] {
                    if got != len {
                        return Err(GpuError::LengthMismatch {
                            what: MOMENT_NAMES[g],
                            expected: len,
                            got,
                        });
                    }
                }
                DeviceMoments {
                    m: storage_from(ctx, "adam m", &h.m)?,
                    v: storage_from(ctx, "adam v", &h.v)?,
                }
            };
            made.push(buffers);
        }
        let moments: [DeviceMoments; 5] = made.try_into().map_err(|_| GpuError::Invalid {
            what: "gpu model",
            reason: "moment groups".into(),
        })?;
        Ok(Self {
            surfels: gpu_surfels,
            step,
            moments,
        })
    }

    /// Number of surfels.
    pub fn count(&self) -> usize {
        self.surfels.count
    }

    /// The parameter buffer of `group`.
    pub fn params(&self, group: Group) -> &wgpu::Buffer {
        let s = &self.surfels;
        match group {
            Group::Means => &s.means,
            Group::Rotations => &s.rotations,
            Group::LogScales => &s.log_scales,
            Group::Opacity => &s.opacity_logits,
            Group::Sh => &s.sh,
        }
    }

    /// Reads the parameters back.
    pub fn download(&self, ctx: &GpuContext) -> Result<Surfels, GpuError> {
        let n = self.count();
        let s = &self.surfels;
        Ok(Surfels {
            means: read_back(ctx, "surfel means", &s.means, n)?,
            rotations: read_back(ctx, "surfel rotations", &s.rotations, n)?,
            log_scales: read_back(ctx, "surfel log-scales", &s.log_scales, n)?,
            opacity_logits: read_back(ctx, "surfel opacity logits", &s.opacity_logits, n)?,
            sh: read_back(ctx, "surfel sh", &s.sh, SH_COEFFS * n)?,
        })
    }

    /// Reads the Adam moments back.
    pub fn read_moments(&self, ctx: &GpuContext) -> Result<ModelMoments, GpuError> {
        let n = self.count();
        let mut out = Vec::with_capacity(GROUPS.len());
        for (width, d) in WIDTHS.iter().zip(&self.moments) {
            out.push(Moments {
                m: read_back(ctx, "adam m", &d.m, width * n)?,
                v: read_back(ctx, "adam v", &d.v, width * n)?,
            });
        }
        let mut it = out.into_iter();
        let mut next = || it.next().unwrap_or_default();
        Ok(ModelMoments {
            means: next(),
            rotations: next(),
            log_scales: next(),
            opacity: next(),
            sh: next(),
        })
    }
}

/// Moment buffer names per group, for length errors.
const MOMENT_NAMES: [&str; 5] = [
    "means moments",
    "rotations moments",
    "log-scales moments",
    "opacity moments",
    "sh moments",
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_scenes::random_surfels;
    use crate::testing::test_context;
    use scene::rng::SplitMix64;

    #[test]
    fn model_upload_and_download_round_trip() {
        let Some(ctx) = test_context() else { return };
        let surfels = random_surfels(3, 257);
        let mut moments = ModelMoments::zeros(257);
        let mut rng = SplitMix64::new(4);
        for g in [
            &mut moments.means,
            &mut moments.rotations,
            &mut moments.log_scales,
            &mut moments.opacity,
            &mut moments.sh,
        ] {
            g.m.iter_mut()
                .chain(g.v.iter_mut())
                .for_each(|x| *x = rng.range_f32(0.0, 1.0));
        }
        let model = GpuModel::upload(&ctx, &surfels, 7, Some(&moments)).expect("upload");
        assert_eq!((model.count(), model.step), (257, 7));
        assert_eq!(model.download(&ctx).expect("download"), surfels);
        assert_eq!(model.read_moments(&ctx).expect("moments"), moments);
        let fresh = GpuModel::upload(&ctx, &surfels, 0, None).expect("upload");
        assert_eq!(
            fresh.read_moments(&ctx).expect("moments"),
            ModelMoments::zeros(257)
        );
        let mut short = moments.clone();
        short.sh.v.pop();
        assert!(GpuModel::upload(&ctx, &surfels, 0, Some(&short)).is_err());
    }
}
