//! The trained state: surfel parameters, their Adam moments, the active SH degree and the
//! densification accumulators. Rows are added and removed in every buffer at once, so the
//! parameters, the moments and the accumulators can never disagree on the surfel count.

use crate::error::TrainError;
use splat::adam::{retain_rows, Moments};
use splat::{Surfels, SH_COEFFS};

/// Surfels plus everything the optimiser and the density control keep per surfel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Model {
    pub surfels: Surfels,
    pub means_moments: Moments,
    pub rotations_moments: Moments,
    pub log_scales_moments: Moments,
    pub opacity_moments: Moments,
    pub sh_moments: Moments,
    /// Adam step counter shared by every group (all groups step every iteration).
    pub step: u64,
    /// Active SH degree.
    pub sh_degree: usize,
    /// Per surfel: sum over views of `|dL/d mean2D|` (3DGS `xyz_gradient_accum`).
    pub grad_accum: Vec<f32>,
    /// Per surfel: sum over views of the AbsGS absolute gradient norm.
    pub abs_grad_accum: Vec<f32>,
    /// Per surfel: views in which it was visible since the last densification.
    pub denom: Vec<u32>,
    /// Per surfel: largest screen radius since the last densification.
    pub max_radii: Vec<f32>,
}

impl Model {
    /// A model around `surfels` with zero moments and accumulators.
    pub fn new(surfels: Surfels) -> Self {
        let n = surfels.count();
        Self {
            means_moments: Moments::zeros(3 * n),
            rotations_moments: Moments::zeros(4 * n),
            log_scales_moments: Moments::zeros(3 * n),
            opacity_moments: Moments::zeros(n),
            sh_moments: Moments::zeros(3 * SH_COEFFS * n),
            step: 0,
            sh_degree: 0,
            grad_accum: vec![0.0; n],
            abs_grad_accum: vec![0.0; n],
            denom: vec![0; n],
            max_radii: vec![0.0; n],
            surfels,
        }
    }

    /// Number of surfels.
    pub fn count(&self) -> usize {
        self.surfels.count()
    }

    /// Whether every buffer agrees on the count.
    pub fn is_consistent(&self) -> bool {
        let n = self.count();
        self.surfels.is_consistent()
            && self.means_moments.len() == 3 * n
            && self.rotations_moments.len() == 4 * n
            && self.log_scales_moments.len() == 3 * n
            && self.opacity_moments.len() == n
            && self.sh_moments.len() == 3 * SH_COEFFS * n
            && self.grad_accum.len() == n
            && self.abs_grad_accum.len() == n
            && self.denom.len() == n
            && self.max_radii.len() == n
    }

    /// Keeps the surfels with `keep[i]`, in every buffer.
    pub fn retain(&mut self, keep: &[bool]) {
        let s = &mut self.surfels;
        retain_rows(&mut s.means, 1, keep);
        retain_rows(&mut s.rotations, 1, keep);
        retain_rows(&mut s.log_scales, 1, keep);
        retain_rows(&mut s.opacity_logits, 1, keep);
        retain_rows(&mut s.sh, SH_COEFFS, keep);
        self.means_moments.retain_rows(3, keep);
        self.rotations_moments.retain_rows(4, keep);
        self.log_scales_moments.retain_rows(3, keep);
        self.opacity_moments.retain_rows(1, keep);
        self.sh_moments.retain_rows(3 * SH_COEFFS, keep);
        retain_rows(&mut self.grad_accum, 1, keep);
        retain_rows(&mut self.abs_grad_accum, 1, keep);
        retain_rows(&mut self.denom, 1, keep);
        retain_rows(&mut self.max_radii, 1, keep);
    }

    /// Appends surfels with zero moments and accumulators.
    pub fn append(&mut self, new: &Surfels) {
        let k = new.count();
        let s = &mut self.surfels;
        s.means.extend_from_slice(&new.means);
        s.rotations.extend_from_slice(&new.rotations);
        s.log_scales.extend_from_slice(&new.log_scales);
        s.opacity_logits.extend_from_slice(&new.opacity_logits);
        s.sh.extend_from_slice(&new.sh);
        self.means_moments.extend_zero(3, k);
        self.rotations_moments.extend_zero(4, k);
        self.log_scales_moments.extend_zero(3, k);
        self.opacity_moments.extend_zero(1, k);
        self.sh_moments.extend_zero(3 * SH_COEFFS, k);
        let n = self.count();
        self.grad_accum.resize(n, 0.0);
        self.abs_grad_accum.resize(n, 0.0);
        self.denom.resize(n, 0);
        self.max_radii.resize(n, 0.0);
    }

    /// Zeroes the densification accumulators.
    pub fn reset_accumulators(&mut self) {
        self.grad_accum.fill(0.0);
        self.abs_grad_accum.fill(0.0);
        self.denom.fill(0);
        self.max_radii.fill(0.0);
    }

    /// The first non-finite parameter, as an error naming the tensor, the surfel and the value.
    pub fn check_finite(&self, iteration: usize) -> Result<(), TrainError> {
        let s = &self.surfels;
        let groups: [(&str, &[f32], usize); 5] = [
            ("means", s.means.as_flattened(), 3),
            ("rotations", s.rotations.as_flattened(), 4),
            ("log_scales", s.log_scales.as_flattened(), 3),
            ("opacity_logits", &s.opacity_logits, 1),
            ("sh", s.sh.as_flattened(), 3 * SH_COEFFS),
        ];
        for (name, values, row) in groups {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(TrainError::NonFinite {
                    iteration,
                    tensor: format!("parameter '{name}' of surfel {}", i / row),
                    value: f64::from(values[i]),
                    view: String::new(),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn surfels(n: usize) -> Surfels {
        let mut s = Surfels::default();
        for i in 0..n {
            let v = i as f32;
            s.push(
                [v; 3],
                [1.0, 0.0, 0.0, 0.0],
                [v; 3],
                v,
                &[[v; 3]; SH_COEFFS],
            );
        }
        s
    }

    #[test]
    fn retain_and_append_keep_buffers_aligned() {
        let mut m = Model::new(surfels(4));
        m.means_moments.m[3] = 7.0; // surfel 1, x
        m.grad_accum[1] = 5.0;
        m.retain(&[false, true, false, true]);
        assert!(m.is_consistent());
        assert_eq!(m.count(), 2);
        assert_eq!(m.surfels.means[0], [1.0; 3]);
        assert_eq!(m.surfels.sh[SH_COEFFS], [3.0; 3]);
        assert_eq!(m.means_moments.m[0], 7.0);
        assert_eq!(m.grad_accum, vec![5.0, 0.0]);
        m.append(&surfels(3));
        assert!(m.is_consistent());
        assert_eq!(m.count(), 5);
        assert_eq!(m.surfels.means[4], [2.0; 3]);
        assert_eq!(m.means_moments.m[3 * 4], 0.0);
    }

    #[test]
    fn non_finite_parameters_are_named() {
        let mut m = Model::new(surfels(3));
        assert!(m.check_finite(1).is_ok());
        m.surfels.log_scales[2][1] = f32::NAN;
        let e = m.check_finite(42).expect_err("nan").to_string();
        assert!(
            e.contains("iteration 42") && e.contains("log_scales") && e.contains("surfel 2"),
            "{e}"
        );
    }
}
