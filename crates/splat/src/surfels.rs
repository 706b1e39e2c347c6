//! Surfel parameters in structure-of-arrays layout, stored pre-activation as optimised.
//!
//! Activations (ALGORITHM.md section 1): scale = exp(log_scale), opacity = sigmoid(logit),
//! rotation = normalise(quaternion w, x, y, z). Colour is spherical harmonics up to degree 3 with
//! 16 coefficients per channel: `sh[i * 16 + k]` is the RGB of coefficient k of surfel i
//! (k = 0 is the DC term; k = 1..4 degree 1, 4..9 degree 2, 9..16 degree 3).

/// Number of SH coefficients per channel stored for every surfel (degree 3).
pub const SH_COEFFS: usize = 16;

/// Gaussian surfels, pre-activation parameters.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Surfels {
    pub means: Vec<[f32; 3]>,
    /// Quaternions (w, x, y, z), not necessarily normalised.
    pub rotations: Vec<[f32; 4]>,
    pub log_scales: Vec<[f32; 3]>,
    pub opacity_logits: Vec<f32>,
    /// `len() == 16 * count()`; see the module docs for the layout.
    pub sh: Vec<[f32; 3]>,
}

impl Surfels {
    /// Number of surfels.
    pub fn count(&self) -> usize {
        self.means.len()
    }

    /// Whether all buffers agree on the count.
    pub fn is_consistent(&self) -> bool {
        self.params().is_consistent()
    }

    /// Appends one surfel.
    pub fn push(
        &mut self,
        mean: [f32; 3],
        rotation: [f32; 4],
        log_scale: [f32; 3],
        opacity_logit: f32,
        sh: &[[f32; 3]; SH_COEFFS],
    ) {
        self.means.push(mean);
        self.rotations.push(rotation);
        self.log_scales.push(log_scale);
        self.opacity_logits.push(opacity_logit);
        self.sh.extend_from_slice(sh);
    }
}

/// `sigmoid(x)`.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// `logit(p) = ln(p / (1 - p))`, the inverse of `sigmoid`.
pub fn inverse_sigmoid(p: f32) -> f32 {
    (p / (1.0 - p)).ln()
}

/// The SH degree-0 basis constant: colour = C0 * dc + 0.5.
pub const SH_C0: f32 = 0.282_094_8;
