//! The mask loss: binary cross-entropy between the render's alpha and the view's object mask
//! (Blender alpha, DTU `mask/`), as NeuS supervises its weight sum, for captures whose masks are
//! known (`train --mask-loss-weight`; the paper trains without masks, so it is off by default).
//! Here, below the trainer and the wgpu kernels, so that both evaluate the same term with the
//! same clamp (`gpu::mask_loss` is the device's twin):
//!
//! `L_mask = mean_p -(m_p ln a_p + (1 - m_p) ln(1 - a_p))`, `a_p = clamp(alpha_p, eps, 1 - eps)`,
//!
//! over every pixel, with `eps` = [`ALPHA_CLAMP`]. As torch's `clip`, the clamp passes no gradient
//! where it is active: a pixel already opaque beyond `1 - eps` (the compositor stops at a
//! transmittance of 1e-4) or empty below `eps` is left alone.

use num_traits::Float;

/// `eps` of the alpha clamp (NeuS's `weights_sum.clip(1e-3, 1 - 1e-3)`).
pub const ALPHA_CLAMP: f64 = 1e-3;

/// `L_mask` of `alpha` against `mask` (one value per pixel each); writes `weight dL_mask/d alpha`
/// into `d_alpha` (resized to the pixel count) and returns the unweighted loss. No pixels: 0.
pub fn mask_loss<T: Float>(alpha: &[T], mask: &[T], weight: T, d_alpha: &mut Vec<T>) -> T {
    let n = alpha.len().min(mask.len());
    d_alpha.clear();
    d_alpha.resize(alpha.len(), T::zero());
    if n == 0 {
        return T::zero();
    }
    let eps = T::from(ALPHA_CLAMP).unwrap_or_else(T::epsilon);
    let (lo, hi) = (eps, T::one() - eps);
    let inv = T::one() / T::from(n).unwrap_or_else(T::one);
    let mut sum = T::zero();
    for ((&a, &m), g) in alpha.iter().zip(mask).zip(d_alpha.iter_mut()) {
        let clamped = a.max(lo).min(hi);
        let one_minus = T::one() - clamped;
        sum = sum - (m * clamped.ln() + (T::one() - m) * one_minus.ln());
        if a > lo && a < hi {
            // d/da -(m ln a + (1 - m) ln(1 - a)) = -m / a + (1 - m) / (1 - a)
            *g = weight * inv * ((T::one() - m) / one_minus - m / clamped);
        }
    }
    sum * inv
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::rng::SplitMix64;

    #[test]
    fn mask_loss_gradient_matches_finite_differences() {
        let mut rng = SplitMix64::new(5);
        let n = 40;
        // Away from the clamp's kinks, plus pixels inside the clamped ranges.
        let mut alpha: Vec<f64> = (0..n).map(|_| 0.02 + 0.96 * rng.next_f64()).collect();
        alpha[3] = 1e-4;
        alpha[7] = 0.99995;
        let mask: Vec<f64> = (0..n)
            .map(|i| {
                if i % 3 == 0 {
                    rng.next_f64()
                } else {
                    (i % 2) as f64
                }
            })
            .collect();
        let mut grad = Vec::new();
        mask_loss(&alpha, &mask, 0.7, &mut grad);
        let mut sink = Vec::new();
        let h = 1e-6;
        for i in 0..n {
            let (mut p, mut m) = (alpha.clone(), alpha.clone());
            p[i] += h;
            m[i] -= h;
            let fd = 0.7
                * (mask_loss(&p, &mask, 1.0, &mut sink) - mask_loss(&m, &mask, 1.0, &mut sink))
                / (2.0 * h);
            assert!(
                (fd - grad[i]).abs() < 1e-6,
                "pixel {i}: fd {fd} vs {}",
                grad[i]
            );
        }
        assert_eq!(
            (grad[3], grad[7]),
            (0.0, 0.0),
            "the clamp passes no gradient"
        );
    }

    #[test]
    fn mask_loss_is_the_mean_cross_entropy_and_zero_for_no_pixels() {
        // Two pixels: alpha 0.5 under mask 1 and alpha 0.9 under mask 0.
        let mut grad = Vec::new();
        let l = mask_loss(&[0.5f64, 0.9], &[1.0, 0.0], 1.0, &mut grad);
        let expected = (-(0.5f64.ln()) - 0.1f64.ln()) / 2.0;
        assert!((l - expected).abs() < 1e-12, "{l} vs {expected}");
        // A matching mask costs only the clamp's floor.
        let l = mask_loss(&[0.9999f64, 0.0], &[1.0, 0.0], 1.0, &mut grad);
        assert!((l + (1.0 - ALPHA_CLAMP).ln()).abs() < 1e-12);
        assert_eq!(mask_loss::<f64>(&[], &[], 1.0, &mut grad), 0.0);
        assert!(grad.is_empty());
    }
}
