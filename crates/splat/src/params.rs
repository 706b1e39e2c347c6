//! `SurfelParams`: borrowed, precision-generic views of surfel parameters, so the same kernels run
//! on the f32 model (`Surfels::params`) and on f64 copies in finite-difference tests.

use crate::surfels::{Surfels, SH_COEFFS};

/// Pre-activation surfel parameters (see `surfels` for the activations and SH layout).
#[derive(Clone, Copy, Debug)]
pub struct SurfelParams<'a, F> {
    pub means: &'a [[F; 3]],
    /// Quaternions (w, x, y, z), normalised on use.
    pub rotations: &'a [[F; 4]],
    pub log_scales: &'a [[F; 3]],
    pub opacity_logits: &'a [F],
    /// `SH_COEFFS` RGB coefficients per surfel.
    pub sh: &'a [[F; 3]],
}

impl<F> SurfelParams<'_, F> {
    /// Number of surfels.
    pub fn count(&self) -> usize {
        self.means.len()
    }

    /// Whether all buffers agree on the count.
    pub fn is_consistent(&self) -> bool {
        let n = self.means.len();
        self.rotations.len() == n
            && self.log_scales.len() == n
            && self.opacity_logits.len() == n
            && self.sh.len() == n * SH_COEFFS
    }
}

/// Owned parameters in any precision (f64 copies for tests, gradient-shaped buffers).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SurfelBuffers<F> {
    pub means: Vec<[F; 3]>,
    pub rotations: Vec<[F; 4]>,
    pub log_scales: Vec<[F; 3]>,
    pub opacity_logits: Vec<F>,
    pub sh: Vec<[F; 3]>,
}

impl<F: Copy> SurfelBuffers<F> {
    /// Borrowed view.
    pub fn params(&self) -> SurfelParams<'_, F> {
        SurfelParams {
            means: &self.means,
            rotations: &self.rotations,
            log_scales: &self.log_scales,
            opacity_logits: &self.opacity_logits,
            sh: &self.sh,
        }
    }
}

impl SurfelBuffers<f64> {
    /// An f64 copy of an f32 model.
    pub fn from_surfels(s: &Surfels) -> Self {
        let c3 = |v: &[f32; 3]| v.map(f64::from);
        Self {
            means: s.means.iter().map(c3).collect(),
            rotations: s.rotations.iter().map(|q| q.map(f64::from)).collect(),
            log_scales: s.log_scales.iter().map(c3).collect(),
            opacity_logits: s.opacity_logits.iter().map(|&o| f64::from(o)).collect(),
            sh: s.sh.iter().map(c3).collect(),
        }
    }
}

impl Surfels {
    /// Borrowed f32 view for the renderer.
    pub fn params(&self) -> SurfelParams<'_, f32> {
        SurfelParams {
            means: &self.means,
            rotations: &self.rotations,
            log_scales: &self.log_scales,
            opacity_logits: &self.opacity_logits,
            sh: &self.sh,
        }
    }
}
