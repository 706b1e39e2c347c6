//! Unbiased plane depth per pixel (PGSR): `depth = D / -(N . r + 1e-8)`, with `N` the blended
//! camera-space normal (facing the camera, so `N . r < 0` on a surface), `D` the blended plane
//! distance and `r = (rx, ry, 1)` the pixel's z = 1 ray. For a single plane `n . x = -D` this is
//! exactly the z where the ray meets it.

use crate::camera_f::cast;
use num_traits::Float;

/// Added to `N . r` so a pixel without coverage (N = 0) divides by -1e-8, not 0.
pub const EPS: f64 = 1e-8;

/// Pixels with less accumulated opacity than this get no plane-depth gradient: the plane depth
/// `D / -(N . r)` has a near-singular derivative where `N` is almost zero. Every depth loss of
/// the trainer gates its gradient with it, on the CPU and in the wgpu kernels.
pub const DEPTH_GRADIENT_MIN_ALPHA: f32 = 0.1;

/// Plane depth from distance `d`, normal `n` and ray `(r[0], r[1], 1)`.
pub fn depth<F: Float>(d: F, n: [F; 3], r: [F; 2]) -> F {
    let den = -(n[0] * r[0] + n[1] * r[1] + n[2] + cast(EPS));
    d / den
}

/// Backward of [`depth`]: returns `(dL/dD, dL/dN)` for upstream gradient `g`.
pub fn depth_backward<F: Float>(d: F, n: [F; 3], r: [F; 2], g: F) -> (F, [F; 3]) {
    let den = -(n[0] * r[0] + n[1] * r[1] + n[2] + cast(EPS));
    let inv = F::one() / den;
    // d(D/den)/dN_k = D r_k / den^2 (den = -(N . r + eps)).
    let s = g * d * inv * inv;
    (g * inv, [s * r[0], s * r[1], s])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plane_gives_the_ray_intersection_depth_and_gradients_match_differences() {
        // Plane n . x = -D with n facing the camera (n . x < 0 in front of it).
        let n = [0.2f64, -0.1, -0.9747];
        let dist = 2.5;
        let r = [0.13, -0.07];
        let z = depth(dist, n, r);
        let x = [r[0] * z, r[1] * z, z];
        assert!((n[0] * x[0] + n[1] * x[1] + n[2] * x[2] + dist).abs() < 1e-7);
        let (gd, gn) = depth_backward(dist, n, r, 1.0);
        let h = 1e-6;
        let fd_d = (depth(dist + h, n, r) - depth(dist - h, n, r)) / (2.0 * h);
        assert!((fd_d - gd).abs() < 1e-6);
        for k in 0..3 {
            let (mut a, mut b) = (n, n);
            a[k] += h;
            b[k] -= h;
            let fd = (depth(dist, a, r) - depth(dist, b, r)) / (2.0 * h);
            assert!(
                (fd - gn[k]).abs() < 1e-5 * fd.abs().max(1.0),
                "{k}: {fd} {}",
                gn[k]
            );
        }
    }
}
