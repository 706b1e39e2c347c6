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

/// Buffers of [`ssim_backward_with`], kept between calls so that a training step does not map
/// and fault in a dozen image-sized allocations (sized on use, never shrunk).
#[derive(Clone, Debug)]
pub struct SsimScratch<T> {
    /// Horizontal passes of the five moments, `MOMENTS` images back to back.
    moments: Vec<T>,
    /// Per-pixel partials of the map with respect to mu_a, E[a^2] and E[ab], back to back.
    partials: Vec<T>,
    /// Horizontal passes of the three partials, back to back.
    blurred_partials: Vec<T>,
    /// dSSIM / da after [`ssim_backward_with`].
    pub grad: Vec<T>,
    row_sums: Vec<f64>,
}

impl<T> Default for SsimScratch<T> {
    fn default() -> Self {
        Self {
            moments: Vec::new(),
            partials: Vec::new(),
            blurred_partials: Vec::new(),
            grad: Vec::new(),
            row_sums: Vec::new(),
        }
    }
}

/// The five local moments, in the order of [`SsimScratch::moments`]: mu_a, mu_b, E[a^2],
/// E[b^2], E[ab].
const MOMENTS: usize = 5;

/// The 11 window taps.
type Taps<T> = [T; 2 * RADIUS + 1];

/// One row's work (its arguments, a tuple) run through `scene::simd`, built for the widest
/// instruction set the CPU has (the blurs are FMA-free adds and multiplies, so every level gives
/// the same bits). The row functions are `#[inline(always)]` and reached through this trait, not
/// a closure or a fn value: those stay functions of their own, built for the baseline.
trait Row {
    fn run(self);
}

struct OnLanes<R>(R);

impl<R: Row> pulp::WithSimd for OnLanes<R> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        self.0.run()
    }
}

impl<T: Float> Row for MomentsRow<'_, T> {
    #[inline(always)]
    fn run(self) {
        moments_row(self)
    }
}

impl<T: Float> Row for ColumnRow<'_, T, &mut f64> {
    #[inline(always)]
    fn run(self) {
        map_row(self)
    }
}

impl<T: Float> Row for ColumnRow<'_, T, PartialsOut<'_, T>> {
    #[inline(always)]
    fn run(self) {
        partials_row(self)
    }
}

impl<T: Float> Row for PartialsBlurRow<'_, T> {
    #[inline(always)]
    fn run(self) {
        partials_blur_row(self)
    }
}

impl<T: Float> Row for ColumnRow<'_, T, GradientOut<'_, T>> {
    #[inline(always)]
    fn run(self) {
        gradient_row(self)
    }
}

/// Grows `buf` to at least `len` values (a shorter request keeps the longer buffer).
fn ensure<T: Float>(buf: &mut Vec<T>, len: usize) {
    if buf.len() < len {
        buf.resize(len, T::zero());
    }
}

/// The horizontal pass of the zero-padded Gaussian blur over one HWC row `src` into `out`.
/// Where the window is clipped, tap by tap; inside, contiguous passes over the row in the same
/// order (taps left to right from zero), which vectorise.
#[inline(always)]
fn blur_row<T: Float>(w: &Taps<T>, width: usize, channels: usize, src: &[T], out: &mut [T]) {
    let clipped = |x: usize| x < RADIUS || x + RADIUS >= width;
    for x in (0..width).filter(|&x| clipped(x)) {
        let lo = x.saturating_sub(RADIUS);
        let hi = (x + RADIUS).min(width - 1);
        for c in 0..channels {
            let mut acc = T::zero();
            for xs in lo..=hi {
                acc = acc + w[xs + RADIUS - x] * src[xs * channels + c];
            }
            out[x * channels + c] = acc;
        }
    }
    if width > 2 * RADIUS {
        let inner = &mut out[RADIUS * channels..(width - RADIUS) * channels];
        inner.fill(T::zero());
        for (k, &wk) in w.iter().enumerate() {
            let src = &src[k * channels..k * channels + inner.len()];
            for (o, &i) in inner.iter_mut().zip(src) {
                *o = *o + wk * i;
            }
        }
    }
}

/// The vertical pass of the blur for output row `y` of the images stored back to back in
/// `images` (each `row * height`), one output row per image back to back in `out`.
#[inline(always)]
fn blur_column<T: Float>(
    w: &Taps<T>,
    images: &[T],
    row: usize,
    height: usize,
    y: usize,
    out: &mut [T],
) {
    let plane = row * height;
    let lo = y.saturating_sub(RADIUS);
    let hi = (y + RADIUS).min(height - 1);
    out.fill(T::zero());
    for (k, o) in out.chunks_exact_mut(row).enumerate() {
        let image = &images[k * plane..(k + 1) * plane];
        for ys in lo..=hi {
            let wy = w[ys + RADIUS - y];
            for (o, i) in o.iter_mut().zip(&image[ys * row..(ys + 1) * row]) {
                *o = *o + wy * *i;
            }
        }
    }
}

/// Splits `buf` (at least `K * len` long) into its first `K` chunks of `len`.
#[inline(always)]
fn split<T, const K: usize>(buf: &mut [T], len: usize) -> [&mut [T]; K] {
    let mut chunks = buf.chunks_exact_mut(len);
    std::array::from_fn(|_| chunks.next().expect("buffer holds K chunks"))
}

/// The arguments of [`moments_row`]: taps, width, channels, the row of `a` and of `b`, a
/// buffer of three rows for the products, the five output rows.
type MomentsRow<'a, T> = (
    &'a Taps<T>,
    usize,
    usize,
    &'a [T],
    &'a [T],
    &'a mut [T],
    [&'a mut [T]; MOMENTS],
);

/// The horizontal passes of one row's five moments.
#[inline(always)]
fn moments_row<T: Float>((w, width, channels, ia, ib, products, out): MomentsRow<'_, T>) {
    let row = ia.len();
    let [pa, pb, pab] = split::<T, 3>(products, row);
    for (((x, z), (qa, qb)), q) in ia
        .iter()
        .zip(ib)
        .zip(pa.iter_mut().zip(pb.iter_mut()))
        .zip(pab.iter_mut())
    {
        (*qa, *qb, *q) = (*x * *x, *z * *z, *x * *z);
    }
    let [ra, rb, raa, rbb, rab] = out;
    blur_row(w, width, channels, ia, ra);
    blur_row(w, width, channels, ib, rb);
    blur_row(w, width, channels, pa, raa);
    blur_row(w, width, channels, pb, rbb);
    blur_row(w, width, channels, pab, rab);
}

/// The horizontal passes of the five moments of `a` and `b` into `moments`.
fn horizontal_moments<T: Float + Send + Sync>(
    a: &[T],
    b: &[T],
    width: usize,
    height: usize,
    channels: usize,
    moments: &mut Vec<T>,
) {
    let w = taps::<T>();
    let row = width * channels;
    let n = row * height;
    ensure(moments, MOMENTS * n);
    let [ha, hb, haa, hbb, hab] = split::<T, MOMENTS>(moments, n);
    ha.par_chunks_mut(row)
        .zip(hb.par_chunks_mut(row))
        .zip(haa.par_chunks_mut(row))
        .zip(hbb.par_chunks_mut(row))
        .zip(hab.par_chunks_mut(row))
        .enumerate()
        .for_each_init(
            || vec![T::zero(); 3 * row],
            |products, (y, ((((ra, rb), raa), rbb), rab))| {
                let (ia, ib) = (&a[y * row..(y + 1) * row], &b[y * row..(y + 1) * row]);
                let rows = [ra, rb, raa, rbb, rab];
                let args = (&w, width, channels, ia, ib, &mut products[..], rows);
                scene::simd::run(OnLanes(args));
            },
        );
}

/// The SSIM map at one pixel and channel from its five blurred moments, with the factors
/// `[a1, a2, b1, b2]` of `a1 a2 / (b1 b2)`.
#[inline(always)]
fn map_value<T: Float>(m: [T; MOMENTS]) -> (T, [T; 4]) {
    let [ma, mb, aa, bb, ab] = m;
    let (c1, c2) = (cast::<T>(C1), cast::<T>(C2));
    let two = cast::<T>(2.0);
    let a1 = two * ma * mb + c1;
    let a2 = two * (ab - ma * mb) + c2;
    let b1 = ma * ma + mb * mb + c1;
    let b2 = aa - ma * ma + bb - mb * mb + c2;
    (a1 * a2 / (b1 * b2), [a1, a2, b1, b2])
}

/// Whether the arguments describe a valid image pair.
fn check(a_len: usize, b_len: usize, width: usize, height: usize, channels: usize) -> bool {
    width > 0 && height > 0 && channels > 0 && a_len == width * height * channels && b_len == a_len
}

/// The arguments of the vertical passes: taps, the horizontal passes, row length, height,
/// the output row, a buffer of one row per image, and what the row produces.
type ColumnRow<'a, T, O> = (&'a Taps<T>, &'a [T], usize, usize, usize, &'a mut [T], O);

/// One row of the moments' vertical pass and the sum of its SSIM map into `sum`.
#[inline(always)]
fn map_row<T: Float>((w, moments, row, height, y, m, sum): ColumnRow<'_, T, &mut f64>) {
    blur_column(w, moments, row, height, y, m);
    let mut total = 0.0;
    for i in 0..row {
        let (s, _) = map_value(std::array::from_fn(|k| m[k * row + i]));
        total += s.to_f64().unwrap_or(f64::NAN);
    }
    *sum = total;
}

/// What [`partials_row`] produces: the row's map sum, its three partial rows and `1 / n`.
type PartialsOut<'a, T> = (&'a mut f64, [&'a mut [T]; 3], T);

/// One row of the moments' vertical pass: the map's partials (over `n`) with respect to mu_a,
/// E[a^2] and E[ab] into the three partial rows, and the map's sum.
#[inline(always)]
fn partials_row<T: Float>(
    (w, moments, row, height, y, m, (sum, g, inv_n)): ColumnRow<'_, T, PartialsOut<'_, T>>,
) {
    let two = cast::<T>(2.0);
    blur_column(w, moments, row, height, y, m);
    let [g1, g11, g12] = g;
    let mut total = 0.0;
    for i in 0..row {
        let mv: [T; MOMENTS] = std::array::from_fn(|k| m[k * row + i]);
        let (ma, mb) = (mv[0], mv[1]);
        let (s, [a1, a2, b1, b2]) = map_value(mv);
        // dS/dmu_a through all four factors.
        let ds_dma =
            (two * mb * a2 - two * mb * a1) / (b1 * b2) - s * (two * ma / b1 - two * ma / b2);
        g1[i] = ds_dma * inv_n;
        g11[i] = -s / b2 * inv_n;
        g12[i] = two * a1 / (b1 * b2) * inv_n;
        total += s.to_f64().unwrap_or(f64::NAN);
    }
    *sum = total;
}

/// The arguments of [`partials_blur_row`]: taps, width, channels, the partials' rows, the
/// output rows.
type PartialsBlurRow<'a, T> = (&'a Taps<T>, usize, usize, [&'a [T]; 3], [&'a mut [T]; 3]);

/// One row of the partials' horizontal passes.
#[inline(always)]
fn partials_blur_row<T: Float>((w, width, channels, p, r): PartialsBlurRow<'_, T>) {
    let [r1, r11, r12] = r;
    blur_row(w, width, channels, p[0], r1);
    blur_row(w, width, channels, p[1], r11);
    blur_row(w, width, channels, p[2], r12);
}

/// What [`gradient_row`] reads and writes: the rows of `a` and `b`, the gradient's row.
type GradientOut<'a, T> = (&'a [T], &'a [T], &'a mut [T]);

/// One row of the gradient: the partials' vertical passes, then `G*g1 + 2 a (G*g11) +
/// b (G*g12)` with the rows of `a` and `b`.
#[inline(always)]
fn gradient_row<T: Float>(
    (w, blurred, row, height, y, f, (ia, ib, g)): ColumnRow<'_, T, GradientOut<'_, T>>,
) {
    let two = cast::<T>(2.0);
    blur_column(w, blurred, row, height, y, f);
    for i in 0..row {
        g[i] = f[i] + two * ia[i] * f[row + i] + ib[i] * f[2 * row + i];
    }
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
    let mut scratch = SsimScratch::default();
    let row = width * channels;
    horizontal_moments(a, b, width, height, channels, &mut scratch.moments);
    let w = taps::<T>();
    scratch.row_sums.resize(height, 0.0);
    let moments = &scratch.moments[..];
    scratch.row_sums.par_iter_mut().enumerate().for_each_init(
        || vec![T::zero(); MOMENTS * row],
        |m, (y, sum)| {
            let args = (&w, moments, row, height, y, &mut m[..], sum);
            scene::simd::run(OnLanes(args));
        },
    );
    // Row sums added in row order: the same value whatever the thread count.
    let sum: f64 = scratch.row_sums.iter().sum();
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
    if grad_a.len() != a.len() {
        return T::nan();
    }
    let mut scratch = SsimScratch::default();
    let value = ssim_backward_with(a, b, width, height, channels, &mut scratch);
    if !value.is_nan() {
        grad_a.copy_from_slice(&scratch.grad);
    }
    value
}

/// Mean SSIM and its gradient with respect to `a`, left in `scratch.grad`, with `scratch`'s
/// buffers reused. Returns NaN when the sizes do not match.
pub fn ssim_backward_with<T: Float + Send + Sync>(
    a: &[T],
    b: &[T],
    width: usize,
    height: usize,
    channels: usize,
    scratch: &mut SsimScratch<T>,
) -> T {
    if !check(a.len(), b.len(), width, height, channels) {
        return T::nan();
    }
    let n = a.len();
    let row = width * channels;
    let inv_n = cast::<T>(1.0 / n as f64);
    let w = taps::<T>();
    horizontal_moments(a, b, width, height, channels, &mut scratch.moments);
    // The map's partials, three images back to back, each row's written by the row that owns
    // them.
    ensure(&mut scratch.partials, 3 * n);
    let [d1, d11, d12] = split::<T, 3>(&mut scratch.partials, n);
    scratch.row_sums.resize(height, 0.0);
    let moments = &scratch.moments[..];
    scratch
        .row_sums
        .par_iter_mut()
        .zip(d1.par_chunks_mut(row))
        .zip(d11.par_chunks_mut(row))
        .zip(d12.par_chunks_mut(row))
        .enumerate()
        .for_each_init(
            || vec![T::zero(); MOMENTS * row],
            |m, (y, (((sum, g1), g11), g12))| {
                let g = [g1, g11, g12];
                let args = (&w, moments, row, height, y, &mut m[..], (sum, g, inv_n));
                scene::simd::run(OnLanes(args));
            },
        );
    let sum: f64 = scratch.row_sums.iter().sum();
    // The blur is its own adjoint: dL/da = G*g1 + 2 a (G*g11) + b (G*g12).
    ensure(&mut scratch.blurred_partials, 3 * n);
    let partials = &scratch.partials[..];
    let [h1, h11, h12] = split::<T, 3>(&mut scratch.blurred_partials, n);
    h1.par_chunks_mut(row)
        .zip(h11.par_chunks_mut(row))
        .zip(h12.par_chunks_mut(row))
        .enumerate()
        .for_each(|(y, ((r1, r11), r12))| {
            let at = |k: usize| &partials[k * n + y * row..k * n + (y + 1) * row];
            let args = (&w, width, channels, [at(0), at(1), at(2)], [r1, r11, r12]);
            scene::simd::run(OnLanes(args));
        });
    scratch.grad.resize(n, T::zero());
    let blurred = &scratch.blurred_partials[..3 * n];
    scratch.grad.par_chunks_mut(row).enumerate().for_each_init(
        || vec![T::zero(); 3 * row],
        |f, (y, g)| {
            let (ia, ib) = (&a[y * row..(y + 1) * row], &b[y * row..(y + 1) * row]);
            let args = (&w, blurred, row, height, y, &mut f[..], (ia, ib, g));
            scene::simd::run(OnLanes(args));
        },
    );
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
