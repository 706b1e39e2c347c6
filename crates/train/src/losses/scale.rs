//! The flattening loss of PGSR: `L_s = mean over visible surfels of min_axis(exp(s))`, which
//! drives the smallest axis of every full 3-D Gaussian toward zero so it behaves as a surfel.

use num_traits::Float;

/// `L_s` over the surfels with `visible[i]`, and `weight * dL_s/ds` added into `grad`.
/// Returns 0 (and adds nothing) when no surfel is visible.
pub fn scale_loss<T: Float>(
    log_scales: &[[T; 3]],
    visible: &[bool],
    weight: T,
    grad: &mut [[T; 3]],
) -> T {
    let count = visible.iter().filter(|v| **v).count();
    if count == 0 {
        return T::zero();
    }
    let inv = T::one() / T::from(count).unwrap_or_else(T::one);
    let mut sum = T::zero();
    for ((s, v), g) in log_scales.iter().zip(visible).zip(grad.iter_mut()) {
        if !*v {
            continue;
        }
        let k = min_axis(s);
        let e = s[k].exp();
        sum = sum + e;
        g[k] = g[k] + weight * e * inv;
    }
    sum * inv
}

/// Index of the smallest component (the first on ties).
pub fn min_axis<T: Float>(s: &[T; 3]) -> usize {
    let mut k = 0;
    for j in 1..3 {
        if s[j] < s[k] {
            k = j;
        }
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_loss_gradient_matches_finite_differences() {
        let s = vec![[-1.0, -3.0, 0.5], [0.2, 0.1, -0.4], [-2.0, -2.5, -2.2]];
        let vis = vec![true, false, true];
        let mut grad = vec![[0.0f64; 3]; 3];
        let l = scale_loss(&s, &vis, 2.0, &mut grad);
        assert!((l - ((-3.0f64).exp() + (-2.5f64).exp()) / 2.0).abs() < 1e-14);
        let eps = 1e-6;
        for i in 0..3 {
            for j in 0..3 {
                let mut p = s.clone();
                p[i][j] += eps;
                let mut m = s.clone();
                m[i][j] -= eps;
                let mut sink = vec![[0.0; 3]; 3];
                let fd = 2.0
                    * (scale_loss(&p, &vis, 1.0, &mut sink) - scale_loss(&m, &vis, 1.0, &mut sink))
                    / (2.0 * eps);
                assert!(
                    (fd - grad[i][j]).abs() < 1e-8,
                    "{i},{j}: {fd} vs {}",
                    grad[i][j]
                );
            }
        }
        assert_eq!(scale_loss(&s, &[false; 3], 1.0, &mut grad), 0.0);
    }
}
