//! SSIM (the 3DGS/2DGS/PGSR variant) and PSNR, forward and backward.
//!
//! SSIM here is exactly `utils/loss_utils.ssim` of 3DGS: an 11x11 Gaussian window (sigma 1.5)
//! applied per channel as a "same" convolution with zero padding, constants C1 = 0.01^2 and
//! C2 = 0.03^2, and the mean of the SSIM map over every pixel and channel. Only this variant
//! reproduces the image numbers the surface-reconstruction papers report.
//!
//! The window is separable, so each of the five local moments (mu_a, mu_b, E[a^2], E[b^2], E[ab])
//! costs two 11-tap passes. The backward uses that a zero-padded "same" convolution with a
//! symmetric kernel is its own adjoint: `dL/da = G*g1 + 2 a (G*g11) + b (G*g12)` with g the
//! per-pixel partials of the map with respect to the three moments that involve `a`.
//!
//! Images are HWC interleaved (`data[(y * width + x) * channels + c]`). The kernels are generic
//! over `num_traits::Float` so the same code runs in f32 for training and in f64 for the
//! finite-difference tests. The window and the constants are `splat::ssim_window`'s, shared with
//! the wgpu twin.

use num_traits::Float;
use rayon::prelude::*;
use splat::ssim_window::{taps, C1, C2, RADIUS};

fn cast<T: Float>(v: f64) -> T {
    T::from(v).unwrap_or_else(T::zero)
}

/// Separable zero-padded Gaussian blur of an HWC image; `tmp` has the same length as `src`.
fn blur<T: Float + Send + Sync>(
    src: &[T],
    dst: &mut [T],
    tmp: &mut [T],
    width: usize,
    height: usize,
    channels: usize,
) {
    let w = taps::<T>();
    let row = width * channels;
    // Horizontal pass.
    tmp.par_chunks_mut(row)
        .zip(src.par_chunks(row))
        .for_each(|(out, inp)| {
            // Where the window is clipped, tap by tap; inside, the same sums in the same order
            // (taps left to right from zero) as contiguous passes over the row, which vectorise.
            let clipped = |x: usize| x < RADIUS || x + RADIUS >= width;
            for x in (0..width).filter(|&x| clipped(x)) {
                let lo = x.saturating_sub(RADIUS);
                let hi = (x + RADIUS).min(width - 1);
                for c in 0..channels {
                    let mut acc = T::zero();
                    for xs in lo..=hi {
                        acc = acc + w[xs + RADIUS - x] * inp[xs * channels + c];
                    }
                    out[x * channels + c] = acc;
                }
            }
            if width > 2 * RADIUS {
                let inner = &mut out[RADIUS * channels..(width - RADIUS) * channels];
                inner.fill(T::zero());
                for (k, &wk) in w.iter().enumerate() {
                    let src = &inp[k * channels..k * channels + inner.len()];
                    for (o, &i) in inner.iter_mut().zip(src) {
                        *o = *o + wk * i;
                    }
                }
            }
        });
    // Vertical pass.
    let tmp = &*tmp;
    dst.par_chunks_mut(row).enumerate().for_each(|(y, out)| {
        let lo = y.saturating_sub(RADIUS);
        let hi = (y + RADIUS).min(height - 1);
        out.fill(T::zero());
        for ys in lo..=hi {
            let wy = w[ys + RADIUS - y];
            let inp = &tmp[ys * row..(ys + 1) * row];
            for (o, i) in out.iter_mut().zip(inp) {
                *o = *o + wy * *i;
            }
        }
    });
}

/// The five local moments of a pair of images.
struct Moments<T> {
    mu_a: Vec<T>,
    mu_b: Vec<T>,
    aa: Vec<T>,
    bb: Vec<T>,
    ab: Vec<T>,
}

fn moments<T: Float + Send + Sync>(
    a: &[T],
    b: &[T],
    width: usize,
    height: usize,
    channels: usize,
) -> Moments<T> {
    let n = a.len();
    let mut tmp = vec![T::zero(); n];
    let mut prod = vec![T::zero(); n];
    let out = || vec![T::zero(); n];
    let (mut mu_a, mut mu_b, mut aa, mut bb, mut ab) = (out(), out(), out(), out(), out());
    blur(a, &mut mu_a, &mut tmp, width, height, channels);
    blur(b, &mut mu_b, &mut tmp, width, height, channels);
    let mut blur_of = |f: &dyn Fn(T, T) -> T, dst: &mut [T]| {
        for ((p, x), y) in prod.iter_mut().zip(a).zip(b) {
            *p = f(*x, *y);
        }
        blur(&prod, dst, &mut tmp, width, height, channels);
    };
    blur_of(&|x, _| x * x, &mut aa);
    blur_of(&|_, y| y * y, &mut bb);
    blur_of(&|x, y| x * y, &mut ab);
    Moments {
        mu_a,
        mu_b,
        aa,
        bb,
        ab,
    }
}

/// Whether the arguments describe a valid image pair.
fn check(a_len: usize, b_len: usize, width: usize, height: usize, channels: usize) -> bool {
    width > 0 && height > 0 && channels > 0 && a_len == width * height * channels && b_len == a_len
}

/// Mean SSIM of two HWC images (3DGS variant), generic over the float type. Returns NaN when
/// the buffer sizes do not match `width * height * channels`.
pub fn ssim_generic<T: Float + Send + Sync>(
    a: &[T],
    b: &[T],
    width: usize,
    height: usize,
    channels: usize,
) -> T {
    if !check(a.len(), b.len(), width, height, channels) {
        return T::nan();
    }
    let m = moments(a, b, width, height, channels);
    let (c1, c2) = (cast::<T>(C1), cast::<T>(C2));
    let two = cast::<T>(2.0);
    let sum = (0..a.len())
        .into_par_iter()
        .map(|i| {
            let (ma, mb) = (m.mu_a[i], m.mu_b[i]);
            let num = (two * ma * mb + c1) * (two * (m.ab[i] - ma * mb) + c2);
            let den = (ma * ma + mb * mb + c1) * (m.aa[i] - ma * ma + m.bb[i] - mb * mb + c2);
            (num / den).to_f64().unwrap_or(f64::NAN)
        })
        .sum::<f64>();
    cast(sum / a.len() as f64)
}

/// Mean SSIM of two HWC f32 images with values in [0, 1] (3DGS variant).
pub fn ssim(a: &[f32], b: &[f32], width: usize, height: usize, channels: usize) -> f32 {
    ssim_generic(a, b, width, height, channels)
}

/// Mean SSIM and its gradient with respect to `a`, written into `grad_a` (same length as `a`).
/// Returns NaN (and leaves `grad_a` untouched) when the sizes do not match.
pub fn ssim_backward<T: Float + Send + Sync>(
    a: &[T],
    b: &[T],
    width: usize,
    height: usize,
    channels: usize,
    grad_a: &mut [T],
) -> T {
    if !check(a.len(), b.len(), width, height, channels) || grad_a.len() != a.len() {
        return T::nan();
    }
    let m = moments(a, b, width, height, channels);
    let n = a.len();
    let (c1, c2) = (cast::<T>(C1), cast::<T>(C2));
    let two = cast::<T>(2.0);
    let inv_n = cast::<T>(1.0 / n as f64);
    // Per-pixel partials of (map / n) with respect to mu_a, E[a^2], E[ab].
    let mut g1 = vec![T::zero(); n];
    let mut g11 = vec![T::zero(); n];
    let mut g12 = vec![T::zero(); n];
    let sum = g1
        .par_iter_mut()
        .zip(g11.par_iter_mut())
        .zip(g12.par_iter_mut())
        .enumerate()
        .map(|(i, ((d1, d11), d12))| {
            let (ma, mb) = (m.mu_a[i], m.mu_b[i]);
            let a1 = two * ma * mb + c1;
            let a2 = two * (m.ab[i] - ma * mb) + c2;
            let b1 = ma * ma + mb * mb + c1;
            let b2 = m.aa[i] - ma * ma + m.bb[i] - mb * mb + c2;
            let s = a1 * a2 / (b1 * b2);
            // dS/dmu_a through all four factors.
            let ds_dma =
                (two * mb * a2 - two * mb * a1) / (b1 * b2) - s * (two * ma / b1 - two * ma / b2);
            *d1 = ds_dma * inv_n;
            *d11 = -s / b2 * inv_n;
            *d12 = two * a1 / (b1 * b2) * inv_n;
            s.to_f64().unwrap_or(f64::NAN)
        })
        .sum::<f64>();
    let mut tmp = vec![T::zero(); n];
    let mut f1 = vec![T::zero(); n];
    let mut f11 = vec![T::zero(); n];
    let mut f12 = vec![T::zero(); n];
    blur(&g1, &mut f1, &mut tmp, width, height, channels);
    blur(&g11, &mut f11, &mut tmp, width, height, channels);
    blur(&g12, &mut f12, &mut tmp, width, height, channels);
    grad_a.par_iter_mut().enumerate().for_each(|(i, g)| {
        *g = f1[i] + two * a[i] * f11[i] + b[i] * f12[i];
    });
    cast(sum / n as f64)
}

/// PSNR in dB of two images with values in [0, 1]: `20 log10(1 / sqrt(mean squared error))`
/// over every pixel and channel. Identical images give `f64::INFINITY`; mismatched sizes NaN.
pub fn psnr(a: &[f32], b: &[f32]) -> f64 {
    if a.len() != b.len() || a.is_empty() {
        return f64::NAN;
    }
    let sse: f64 = a
        .par_iter()
        .zip(b)
        .map(|(x, y)| {
            let d = f64::from(*x) - f64::from(*y);
            d * d
        })
        .sum();
    let mse = sse / a.len() as f64;
    -10.0 * mse.log10()
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::rng::Xoshiro256PlusPlus as Lcg;

    /// Direct 2-D zero-padded convolution SSIM in f64 (no separability), the reference.
    fn ssim_reference(a: &[f64], b: &[f64], w: usize, h: usize, c: usize) -> f64 {
        let t = taps::<f64>();
        let r = RADIUS as isize;
        let mut total = 0.0;
        for y in 0..h as isize {
            for x in 0..w as isize {
                for ch in 0..c {
                    let (mut ma, mut mb, mut aa, mut bb, mut ab) = (0.0, 0.0, 0.0, 0.0, 0.0);
                    for dy in -r..=r {
                        for dx in -r..=r {
                            let (xs, ys) = (x + dx, y + dy);
                            if xs < 0 || ys < 0 || xs >= w as isize || ys >= h as isize {
                                continue;
                            }
                            let wt = t[(dx + r) as usize] * t[(dy + r) as usize];
                            let i = (ys as usize * w + xs as usize) * c + ch;
                            ma += wt * a[i];
                            mb += wt * b[i];
                            aa += wt * a[i] * a[i];
                            bb += wt * b[i] * b[i];
                            ab += wt * a[i] * b[i];
                        }
                    }
                    let num = (2.0 * ma * mb + C1) * (2.0 * (ab - ma * mb) + C2);
                    let den = (ma * ma + mb * mb + C1) * (aa - ma * ma + bb - mb * mb + C2);
                    total += num / den;
                }
            }
        }
        total / (w * h * c) as f64
    }

    fn random_pair(w: usize, h: usize, c: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
        let mut rng = Lcg::new(seed);
        let a: Vec<f64> = (0..w * h * c).map(|_| rng.uniform()).collect();
        let b: Vec<f64> = a.iter().map(|v| 0.7 * v + 0.3 * rng.uniform()).collect();
        (a, b)
    }

    #[test]
    fn separable_ssim_matches_direct_convolution() {
        let (a, b) = random_pair(17, 13, 3, 1);
        let fast = ssim_generic(&a, &b, 17, 13, 3);
        let slow = ssim_reference(&a, &b, 17, 13, 3);
        assert!((fast - slow).abs() < 1e-12, "{fast} vs {slow}");
        assert!((ssim_generic(&a, &a, 17, 13, 3) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn ssim_gradient_matches_finite_differences() {
        let (w, h, c) = (14, 12, 2);
        let (a, b) = random_pair(w, h, c, 2);
        let mut grad = vec![f64::NAN; a.len()];
        let value = ssim_backward(&a, &b, w, h, c, &mut grad);
        assert!((value - ssim_generic(&a, &b, w, h, c)).abs() < 1e-14);
        let eps = 1e-6;
        let mut rng = Lcg::new(3);
        for _ in 0..40 {
            let i = (rng.uniform() * a.len() as f64) as usize % a.len();
            let mut p = a.clone();
            p[i] += eps;
            let mut m = a.clone();
            m[i] -= eps;
            let fd = (ssim_generic(&p, &b, w, h, c) - ssim_generic(&m, &b, w, h, c)) / (2.0 * eps);
            let err = (fd - grad[i]).abs() / fd.abs().max(1e-6);
            assert!(err < 1e-4, "pixel {i}: fd {fd} vs analytic {}", grad[i]);
        }
    }

    #[test]
    fn psnr_of_a_known_error() {
        let a = vec![0.5f32; 300];
        let b: Vec<f32> = a.iter().map(|v| v + 0.1).collect();
        assert!((psnr(&a, &b) - 20.0).abs() < 1e-4);
        assert!(psnr(&a, &a).is_infinite());
        assert!(psnr(&a, &b[..10]).is_nan());
        assert!(ssim(&a, &b[..10], 10, 10, 3).is_nan());
    }
}
