//! The window and constants of SSIM as 3DGS computes it (`utils/loss_utils.ssim`): an 11x11
//! Gaussian window (sigma 1.5), separable, applied per channel as a "same" convolution with zero
//! padding, and the stabilising constants of the SSIM fraction. The photometric loss of `train`
//! and its WGSL twin in `gpu` both filter with these, so they are defined once here, below both.

use num_traits::Float;

/// Window radius: the window is `2 * RADIUS + 1 = 11` taps wide.
pub const RADIUS: usize = 5;
/// The window's standard deviation in pixels.
pub const SIGMA: f64 = 1.5;
/// The stabilising constants of the SSIM fraction, `(0.01 L)^2` and `(0.03 L)^2` for `L = 1`.
pub const C1: f64 = 0.01 * 0.01;
pub const C2: f64 = 0.03 * 0.03;

/// The normalised 1-D Gaussian taps, computed in f64 and rounded to `T`.
pub fn taps<T: Float>() -> [T; 2 * RADIUS + 1] {
    let mut w = [0.0f64; 2 * RADIUS + 1];
    for (i, wi) in w.iter_mut().enumerate() {
        let x = i as f64 - RADIUS as f64;
        *wi = (-x * x / (2.0 * SIGMA * SIGMA)).exp();
    }
    let sum: f64 = w.iter().sum();
    w.map(|v| T::from(v / sum).unwrap_or_else(T::zero))
}
