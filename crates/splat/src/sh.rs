//! Real spherical harmonics up to degree 3 in the 3DGS convention (constants, signs and basis
//! order of the reference rasteriser), with the gradient of every basis function so the colour
//! backward reaches both the coefficients and the view direction (hence the surfel centre).

use crate::camera_f::cast;
use num_traits::Float;

/// Highest supported SH degree.
pub const MAX_SH_DEGREE: usize = 3;

/// Basis constants of degrees 0 to 3 (3DGS's values), also the GPU's (`gpu::shader_constants`).
pub const C0: f64 = 0.282_094_791_773_878_14;
pub const C1: f64 = 0.488_602_511_902_919_9;
pub const C2: [f64; 5] = [
    1.092_548_430_592_079_2,
    -1.092_548_430_592_079_2,
    0.315_391_565_252_520_05,
    -1.092_548_430_592_079_2,
    0.546_274_215_296_039_6,
];
pub const C3: [f64; 7] = [
    -0.590_043_589_926_643_5,
    2.890_611_442_640_554,
    -0.457_045_799_464_465_8,
    0.373_176_332_590_115_4,
    -0.457_045_799_464_465_8,
    1.445_305_721_320_277,
    -0.590_043_589_926_643_5,
];

/// Number of coefficients used at `degree` (`(degree + 1)^2`).
pub fn coeffs_for_degree(degree: usize) -> usize {
    (degree.min(MAX_SH_DEGREE) + 1).pow(2)
}

/// Basis values `b[k]` at the unit direction `d`, for the first `coeffs_for_degree(degree)`
/// entries (the rest are zero), and their gradients with respect to `d` when `grad` is given.
pub fn basis<F: Float>(degree: usize, d: [F; 3], mut grad: Option<&mut [[F; 3]; 16]>) -> [F; 16] {
    let z0 = F::zero();
    let mut b = [z0; 16];
    b[0] = cast(C0);
    if let Some(g) = grad.as_deref_mut() {
        *g = [[z0; 3]; 16];
    }
    if degree == 0 {
        return b;
    }
    let [x, y, z] = d;
    let c1: F = cast(C1);
    b[1] = -c1 * y;
    b[2] = c1 * z;
    b[3] = -c1 * x;
    if let Some(g) = grad.as_deref_mut() {
        g[1] = [z0, -c1, z0];
        g[2] = [z0, z0, c1];
        g[3] = [-c1, z0, z0];
    }
    if degree == 1 {
        return b;
    }
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, yz, xz) = (x * y, y * z, x * z);
    let c2 = C2.map(cast::<F>);
    let two: F = cast(2.0);
    let three: F = cast(3.0);
    let four: F = cast(4.0);
    b[4] = c2[0] * xy;
    b[5] = c2[1] * yz;
    b[6] = c2[2] * (two * zz - xx - yy);
    b[7] = c2[3] * xz;
    b[8] = c2[4] * (xx - yy);
    if let Some(g) = grad.as_deref_mut() {
        g[4] = [c2[0] * y, c2[0] * x, z0];
        g[5] = [z0, c2[1] * z, c2[1] * y];
        g[6] = [-two * c2[2] * x, -two * c2[2] * y, four * c2[2] * z];
        g[7] = [c2[3] * z, z0, c2[3] * x];
        g[8] = [two * c2[4] * x, -two * c2[4] * y, z0];
    }
    if degree == 2 {
        return b;
    }
    let c3 = C3.map(cast::<F>);
    let six: F = cast(6.0);
    let eight: F = cast(8.0);
    b[9] = c3[0] * y * (three * xx - yy);
    b[10] = c3[1] * xy * z;
    b[11] = c3[2] * y * (four * zz - xx - yy);
    b[12] = c3[3] * z * (two * zz - three * xx - three * yy);
    b[13] = c3[4] * x * (four * zz - xx - yy);
    b[14] = c3[5] * z * (xx - yy);
    b[15] = c3[6] * x * (xx - three * yy);
    if let Some(g) = grad {
        g[9] = [six * c3[0] * xy, c3[0] * (three * xx - three * yy), z0];
        g[10] = [c3[1] * yz, c3[1] * xz, c3[1] * xy];
        g[11] = [
            -two * c3[2] * xy,
            c3[2] * (four * zz - xx - three * yy),
            eight * c3[2] * yz,
        ];
        g[12] = [
            -six * c3[3] * xz,
            -six * c3[3] * yz,
            c3[3] * (six * zz - three * xx - three * yy),
        ];
        g[13] = [
            c3[4] * (four * zz - three * xx - yy),
            -two * c3[4] * xy,
            eight * c3[4] * xz,
        ];
        g[14] = [two * c3[5] * xz, -two * c3[5] * yz, c3[5] * (xx - yy)];
        g[15] = [c3[6] * (three * xx - three * yy), -six * c3[6] * xy, z0];
    }
    b
}

/// `sum_k b[k] coeffs[k]` per channel (before the +0.5 offset and the clamp).
pub fn eval<F: Float>(degree: usize, d: [F; 3], coeffs: &[[F; 3]]) -> [F; 3] {
    let b = basis(degree, d, None);
    let mut c = [F::zero(); 3];
    for (bk, ck) in b.iter().zip(coeffs).take(coeffs_for_degree(degree)) {
        for ch in 0..3 {
            c[ch] = c[ch] + *bk * ck[ch];
        }
    }
    c
}

/// Backward of [`eval`]: adds `b[k] d_color` to `d_coeffs[k]` and returns `dL/dd` (the gradient
/// with respect to the unit direction).
pub fn backward<F: Float>(
    degree: usize,
    d: [F; 3],
    coeffs: &[[F; 3]],
    d_color: [F; 3],
    d_coeffs: &mut [[F; 3]],
) -> [F; 3] {
    let mut g = [[F::zero(); 3]; 16];
    let b = basis(degree, d, Some(&mut g));
    let mut d_dir = [F::zero(); 3];
    let n = coeffs_for_degree(degree);
    for k in 0..n {
        let mut dot = F::zero();
        for ch in 0..3 {
            d_coeffs[k][ch] = d_coeffs[k][ch] + b[k] * d_color[ch];
            dot = dot + coeffs[k][ch] * d_color[ch];
        }
        for a in 0..3 {
            d_dir[a] = d_dir[a] + dot * g[k][a];
        }
    }
    d_dir
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_gradients_match_finite_differences() {
        let d = [0.3f64, -0.5, 0.7];
        let mut g = [[0.0; 3]; 16];
        let _ = basis(3, d, Some(&mut g));
        let h = 1e-6;
        for a in 0..3 {
            let mut p = d;
            let mut m = d;
            p[a] += h;
            m[a] -= h;
            let (bp, bm) = (basis(3, p, None), basis(3, m, None));
            for k in 0..16 {
                let fd = (bp[k] - bm[k]) / (2.0 * h);
                assert!(
                    (fd - g[k][a]).abs() < 1e-8,
                    "k {k} axis {a}: {fd} vs {}",
                    g[k][a]
                );
            }
        }
    }

    #[test]
    fn degree_zero_is_the_dc_constant_and_higher_bands_are_unit_normalised() {
        let c = eval(0, [0.0, 0.0, 1.0], &[[1.0f64, 2.0, 3.0]]);
        assert!((c[0] - C0).abs() < 1e-15 && (c[2] - 3.0 * C0).abs() < 1e-15);
        // Monte-Carlo-free check: on the 6 axis directions and 8 diagonals the band-1 basis
        // satisfies sum_k b_k^2 = 3 C1^2 |d|^2 = 3/(4 pi).
        let s = 1.0 / 3f64.sqrt();
        for d in [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [s, s, -s]] {
            let b = basis(1, d, None);
            let band1: f64 = b[1..4].iter().map(|v| v * v).sum();
            assert!((band1 - 3.0 / (4.0 * std::f64::consts::PI)).abs() < 1e-12);
        }
    }
}
