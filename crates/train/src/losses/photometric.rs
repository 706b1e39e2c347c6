//! The photometric loss `L_rgb = (1 - lambda) L1 + lambda (1 - SSIM)` (lambda = 0.2 in 3DGS and
//! PGSR) and its gradient with respect to the rendered image; with per-image exposure
//! compensation ([`rgb_loss_exposed`]) the L1 term sees `exp(a) render + b` and SSIM the raw
//! render, as PGSR.

use super::ssim::{ssim_backward_with, SsimScratch};
use num_traits::Float;
use rayon::prelude::*;

/// Mean absolute difference of two equally sized buffers; NaN when the sizes differ or are 0.
pub fn l1<T: Float + Send + Sync>(a: &[T], b: &[T]) -> T {
    if a.len() != b.len() || a.is_empty() {
        return T::nan();
    }
    let sum: f64 = a
        .par_iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).abs().to_f64().unwrap_or(f64::NAN))
        .sum();
    T::from(sum / a.len() as f64).unwrap_or_else(T::nan)
}

/// Adds `scale * d L1 / d a` to `grad` (the subgradient 0 at ties).
pub fn l1_backward<T: Float + Send + Sync>(a: &[T], b: &[T], scale: T, grad: &mut [T]) {
    let k = scale / T::from(a.len().max(1)).unwrap_or_else(T::one);
    grad.par_iter_mut()
        .zip(a.par_iter().zip(b))
        .for_each(|(g, (x, y))| {
            let d = *x - *y;
            if d > T::zero() {
                *g = *g + k;
            } else if d < T::zero() {
                *g = *g - k;
            }
        });
}

/// The parts of the photometric loss of one view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RgbLoss<T> {
    pub l1: T,
    pub ssim: T,
    /// `(1 - lambda) l1 + lambda (1 - ssim)`.
    pub total: T,
}

/// `L_rgb` of a rendered HWC image against the ground truth, with `d L_rgb / d render` written
/// into `grad` (overwritten; same length as `render`). `ssim` holds SSIM's buffers (reused
/// between calls by the trainer). Sizes must agree; otherwise every field is NaN.
#[allow(clippy::too_many_arguments)]
pub fn rgb_loss<T: Float + Send + Sync>(
    render: &[T],
    gt: &[T],
    width: usize,
    height: usize,
    channels: usize,
    lambda_dssim: T,
    grad: &mut [T],
    ssim: &mut SsimScratch<T>,
) -> RgbLoss<T> {
    let nan = RgbLoss {
        l1: T::nan(),
        ssim: T::nan(),
        total: T::nan(),
    };
    if grad.len() != render.len() || gt.len() != render.len() {
        return nan;
    }
    let value = ssim_backward_with(render, gt, width, height, channels, ssim);
    if value.is_nan() {
        return nan;
    }
    let l1v = l1(render, gt);
    let one = T::one();
    grad.par_iter_mut()
        .zip(ssim.grad.par_iter())
        .for_each(|(g, s)| *g = -lambda_dssim * *s);
    l1_backward(render, gt, one - lambda_dssim, grad);
    let ssim = value;
    RgbLoss {
        l1: l1v,
        ssim,
        total: (one - lambda_dssim) * l1v + lambda_dssim * (one - ssim),
    }
}

/// [`rgb_loss`] with exposure compensation (PGSR): `(1 - lambda) L1(exp(a) render + b, gt) +
/// lambda (1 - SSIM(render, gt))`; `l1` of the result is that of the compensated image. Writes
/// `d L_rgb / d render` into `grad` and returns the loss with `[dL/da, dL/db]`. `ssim` holds
/// SSIM's buffers and `compensated` is a buffer of the render's length (it holds the compensated
/// image afterwards). Sizes must agree; otherwise every value is NaN.
#[allow(clippy::too_many_arguments)]
pub fn rgb_loss_exposed<T: Float + Send + Sync>(
    render: &[T],
    gt: &[T],
    width: usize,
    height: usize,
    channels: usize,
    lambda_dssim: T,
    exposure: [T; 2],
    grad: &mut [T],
    ssim: &mut SsimScratch<T>,
    compensated: &mut [T],
) -> (RgbLoss<T>, [T; 2]) {
    let nan = RgbLoss {
        l1: T::nan(),
        ssim: T::nan(),
        total: T::nan(),
    };
    let n = render.len();
    if grad.len() != n || gt.len() != n || compensated.len() != n {
        return (nan, [T::nan(); 2]);
    }
    let value = ssim_backward_with(render, gt, width, height, channels, ssim);
    if value.is_nan() {
        return (nan, [T::nan(); 2]);
    }
    let [a, b] = exposure;
    crate::exposure::apply(render, a, b, compensated);
    let l1v = l1(compensated, gt);
    let one = T::one();
    grad.par_iter_mut()
        .zip(ssim.grad.par_iter())
        .for_each(|(g, s)| *g = -lambda_dssim * *s);
    // The SSIM gradient's buffer now holds d L_rgb / d compensated (the L1 part only).
    let d_compensated = &mut ssim.grad;
    d_compensated.fill(T::zero());
    l1_backward(compensated, gt, one - lambda_dssim, d_compensated);
    let d_ab = crate::exposure::backward(render, a, d_compensated, grad);
    (
        RgbLoss {
            l1: l1v,
            ssim: value,
            total: (one - lambda_dssim) * l1v + lambda_dssim * (one - value),
        },
        d_ab,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::rng::Xoshiro256PlusPlus;

    #[test]
    fn rgb_loss_gradient_matches_finite_differences() {
        let (w, h, c) = (12, 9, 3);
        let mut rng = Xoshiro256PlusPlus::new(5);
        let gt: Vec<f64> = (0..w * h * c).map(|_| rng.uniform()).collect();
        let render: Vec<f64> = gt.iter().map(|v| v + 0.2 * (rng.uniform() - 0.5)).collect();
        let mut grad = vec![f64::NAN; render.len()];
        let mut scratch = SsimScratch::default();
        let value = |r: &[f64]| {
            let mut g = vec![0.0; r.len()];
            let mut s = SsimScratch::default();
            rgb_loss(r, &gt, w, h, c, 0.2, &mut g, &mut s).total
        };
        let loss = rgb_loss(&render, &gt, w, h, c, 0.2, &mut grad, &mut scratch);
        assert!((loss.total - (0.8 * loss.l1 + 0.2 * (1.0 - loss.ssim))).abs() < 1e-15);
        let eps = 1e-7;
        for i in (0..render.len()).step_by(7) {
            let mut p = render.clone();
            p[i] += eps;
            let mut m = render.clone();
            m[i] -= eps;
            let fd = (value(&p) - value(&m)) / (2.0 * eps);
            let err = (fd - grad[i]).abs() / fd.abs().max(1e-5);
            assert!(err < 1e-4, "element {i}: fd {fd} vs analytic {}", grad[i]);
        }
    }

    #[test]
    fn exposed_rgb_loss_gradient_matches_finite_differences() {
        let (w, h, c) = (10, 8, 3);
        let mut rng = Xoshiro256PlusPlus::new(6);
        let gt: Vec<f64> = (0..w * h * c).map(|_| rng.uniform()).collect();
        let render: Vec<f64> = gt.iter().map(|v| v + 0.2 * (rng.uniform() - 0.5)).collect();
        let n = render.len();
        let value = |r: &[f64], ab: [f64; 2]| {
            let (mut g, mut s, mut k) = (vec![0.0; n], SsimScratch::default(), vec![0.0; n]);
            rgb_loss_exposed(r, &gt, w, h, c, 0.2, ab, &mut g, &mut s, &mut k)
                .0
                .total
        };
        let ab = [0.15, -0.04];
        let (mut grad, mut scratch, mut comp) =
            (vec![f64::NAN; n], SsimScratch::default(), vec![f64::NAN; n]);
        let (loss, d_ab) = rgb_loss_exposed(
            &render,
            &gt,
            w,
            h,
            c,
            0.2,
            ab,
            &mut grad,
            &mut scratch,
            &mut comp,
        );
        assert!((loss.l1 - l1(&comp, &gt)).abs() < 1e-15);
        let mut g0 = vec![0.0; n];
        let mut s0 = SsimScratch::default();
        let raw = rgb_loss(&render, &gt, w, h, c, 0.2, &mut g0, &mut s0);
        assert!(
            (loss.ssim - raw.ssim).abs() < 1e-15,
            "SSIM uses the raw render"
        );
        let eps = 1e-7;
        let err = |fd: f64, an: f64| (fd - an).abs() / fd.abs().max(1e-5);
        for k in 0..2 {
            let (mut p, mut m) = (ab, ab);
            p[k] += eps;
            m[k] -= eps;
            let fd = (value(&render, p) - value(&render, m)) / (2.0 * eps);
            assert!(
                err(fd, d_ab[k]) < 1e-4,
                "exposure {k}: fd {fd} vs {}",
                d_ab[k]
            );
        }
        for i in (0..n).step_by(7) {
            let (mut p, mut m) = (render.clone(), render.clone());
            p[i] += eps;
            m[i] -= eps;
            let fd = (value(&p, ab) - value(&m, ab)) / (2.0 * eps);
            assert!(
                err(fd, grad[i]) < 1e-4,
                "element {i}: fd {fd} vs {}",
                grad[i]
            );
        }
    }

    #[test]
    fn mismatched_sizes_give_nan() {
        let a = vec![0.5f32; 12];
        let mut g = vec![0.0f32; 12];
        let mut s = SsimScratch::default();
        assert!(l1(&a, &a[..6]).is_nan());
        let r = rgb_loss(&a, &a[..6], 2, 2, 3, 0.2, &mut g, &mut s);
        assert!(r.total.is_nan());
        let r = rgb_loss(&a, &a, 2, 2, 3, 0.2, &mut g, &mut s);
        assert!(r.total.abs() < 1e-6 && (r.ssim - 1.0).abs() < 1e-6);
    }
}
