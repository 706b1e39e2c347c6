//! The differentiable surfel renderer of toposurfel (PGSR's planar-Gaussian rasteriser with 3DGS
//! EWA splatting): surfel parameters, spherical harmonics, projection, 16x16 tile binning and depth
//! sort, compositing of colour, alpha, normal, plane distance and unbiased plane depth, with an
//! explicit forward and backward over structure-of-arrays buffers.
//!
//! Entry points: [`render`] / [`render_backward`] (f32, on [`Surfels`]) and their generic twins
//! [`render_params`] / [`render_backward_params`] (any [`Real`], on [`SurfelParams`]), plus
//! [`depth_normal`] / [`depth_normal_backward`].
//!
//! Also here, below both the trainer and the wgpu kernels so that each is defined once: the
//! optimiser's settings, rates and moments with its CPU step ([`adam`]), the mask loss on the
//! render's alpha ([`mask_loss`]), the two-view geometry, pixel sampling, grey images and
//! settings of the multi-view losses ([`multiview`]), the SSIM window ([`ssim_window`]) and the
//! plane depth's gradient gate ([`plane_depth::DEPTH_GRADIENT_MIN_ALPHA`]).

pub mod adam;
pub mod camera_f;
mod composite;
pub mod depth_normal;
pub mod mask_loss;
pub mod multiview;
pub mod params;
pub mod plane_depth;
pub mod ply;
pub mod project;
pub mod render;
pub mod sh;
pub mod ssim_window;
pub use scene::simd;
pub mod surfels;
pub mod tiles;

pub use camera_f::CameraF;
pub use composite::{ALPHA_MAX, ALPHA_MIN, T_MIN};
pub use depth_normal::{
    depth_normal, depth_normal_backward, depth_normal_backward_into, depth_normal_into,
    DifferenceGrads,
};
pub use params::{SurfelBuffers, SurfelParams};
pub use render::{
    render, render_backward, render_backward_into, render_backward_params,
    render_backward_params_into, render_params, RenderError, RenderGrads, RenderOutput,
    RenderSettings, RenderState, SurfelGrads, DILATION_3DGS, TILE,
};
pub use surfels::{Surfels, SH_COEFFS};

/// The float types the kernels run in: f32 for speed, f64 for finite-difference tests.
pub trait Real:
    num_traits::Float + Default + Send + Sync + std::fmt::Debug + 'static + composite::TileKernels
{
    /// `e^self` as the compositor evaluates it: exact `exp` unless a type overrides it. f32 uses
    /// a branch-free, inlined polynomial (relative error < 2.5e-7, about 2 ulp) instead of a libm
    /// call; f64 stays exact so the finite-difference tests keep their precision.
    #[inline(always)]
    fn fast_exp(self) -> Self {
        self.exp()
    }
}
impl Real for f32 {
    #[inline(always)]
    fn fast_exp(self) -> Self {
        exp_f32(self)
    }
}
impl Real for f64 {}

/// `e^x` for f32 without branches or table lookups (Cephes `expf`): `x = n ln 2 + r` with
/// `|r| <= ln 2 / 2` (Cody-Waite split of ln 2), `e^r` by a degree-7 polynomial (Estrin), `2^n` added to
/// the exponent bits. Relative error below 2.5e-7 for `x` in [-87, 88]; inputs outside are clamped
/// there (so it never returns 0 or infinity); NaN stays NaN.
#[inline(always)]
fn exp_f32(x: f32) -> f32 {
    // Adding 1.5 * 2^23 rounds to an integer held in the low mantissa bits.
    const SHIFT: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let k = x * std::f32::consts::LOG2_E + SHIFT;
    let n = k - SHIFT;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    // Estrin's scheme (three independent pairs, then r^2 and r^4): half the dependent steps of
    // Horner's, which bound the compositor's inner loop.
    let r2 = r * r;
    let q0 = 0.166_666_66 * r + 0.5;
    let q1 = 8.333_452e-3 * r + 4.166_579_6e-2;
    let q2 = 1.987_569_1e-4 * r + 1.398_199_9e-3;
    let p = (q0 + q1 * r2) + q2 * (r2 * r2);
    let y = p * r2 + r + 1.0;
    let n_bits = (k.to_bits() as i32).wrapping_sub(SHIFT.to_bits() as i32);
    f32::from_bits((y.to_bits() as i32).wrapping_add(n_bits << 23) as u32)
}

#[cfg(test)]
mod tests {
    #[test]
    fn exp_f32_is_within_a_few_ulp_of_exp() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x <= 88.0 {
            let exact = f64::from(x).exp();
            let rel = ((f64::from(super::exp_f32(x)) - exact) / exact).abs();
            worst = worst.max(rel);
            x += 1.37e-3;
        }
        assert!(worst < 2.5e-7, "worst relative error {worst:e}");
        assert_eq!(super::exp_f32(0.0), 1.0);
        assert!(super::exp_f32(-1000.0) > 0.0 && super::exp_f32(1000.0).is_finite());
        assert!(super::exp_f32(f32::NAN).is_nan());
    }
}
