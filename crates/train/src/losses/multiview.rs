//! PGSR's multi-view losses (ALGORITHM.md section 2) between the render of a reference view and
//! the render of one neighbour view: a geometric forward-backward reprojection term on the plane
//! depths and a photometric NCC term on homography-warped grey patches. Each is a forward with an
//! explicit backward over flat row-major buffers, generic over the float type so the tests check
//! them by finite differences in f64.
//!
//! Frames and coordinates (the renderer's, see `splat::camera_f`):
//! - pixels are in *pixel-index* coordinates: the centre of pixel (column i, row j) is (i, j), and
//!   [`Pinhole`](splat::multiview::Pinhole) holds the principal point in those coordinates,
//!   `(cx - 0.5, cy - 0.5)`. `K` below is the intrinsics matrix in these coordinates. The two-view
//!   geometry, the pixel sampling, the grey images and the terms' constants are
//!   `splat::multiview`'s, shared with the wgpu kernels.
//! - [`ViewPair`] holds the relative pose `neighbour_from_reference`: a point `X_r` in the
//!   reference camera frame is `X_n = R X_r + t` in the neighbour camera frame (OpenCV axes, z
//!   forward; `R = R_n R_r^T`, `t = t_n - R t_r` from the two `camera_from_world` poses).
//! - the rendered normal `n` and plane distance `d` are the reference render's, in the reference
//!   camera frame: alpha-blended, facing the camera, describing the plane `n . X = -d` (so the
//!   plane depth is `z = d / -(n . r)`). The blend scales `n` and `d` alike; the plane, hence the
//!   homography, does not depend on that scale, so `n` is used unnormalised, as PGSR does.
//!
//! Geometric term, per reference pixel `x` with plane depth `z > 0`: `X_r = z K_r^-1 x`, `X_n = R
//! X_r + t`; the mask needs `X_n.z > 0.1` and the projection `u = pi_n(X_n)` inside `[0, W_n - 1] x
//! [0, H_n - 1]`; the neighbour's plane depth is sampled bilinearly, `z_n = D_n(u)`, the point
//! `Y_n = z_n X_n / X_n.z` on the neighbour's ray is taken back, `Y_r = R^T (Y_n - t)`, and
//! reprojected, `x' = pi_r(Y_r)`; `e = |x' - x|` in pixels, kept when `e < 1`.
//! `L_geo = mean_mask(exp(-e).detach() * e)`. Gradients reach the reference depth (through `X_n`,
//! the sample position and the ray) and the neighbour depth (through the four bilinear taps).
//!
//! NCC term, on the geometric mask's pixels (at most `max_samples`, drawn without replacement
//! from the trainer's generator): 7x7 patches of the grey reference image around the pixel's
//! position at the grey image's scale, each patch point warped by the plane-induced homography
//! `H = K_n (R - t n^T / d) K_r^-1` (intrinsics at the grey scale) and sampled bilinearly in the
//! neighbour's grey image (zero outside, as `grid_sample`). With sums over the 49 points,
//! `cov = sum (r - mean r)(s - mean s)` and likewise the variances,
//! `ncc = clamp(1 - cov^2 / (var_r var_s + 1e-8), 0, 2)` (PGSR's `lncc`); samples with `ncc < 0.9`
//! are kept and `L_ncc = mean_kept(ncc * exp(-e))`. The images and the reference patch carry no
//! gradient: it reaches `n` and `d` through the warped positions.
//!
//! Choices where PGSR is loose: the bounds test keeps the four bilinear taps inside the image
//! (PGSR tests `(0, W)` and clamps at the border); pixels of depth 0 (nothing drawn) are skipped;
//! a sample with `d <= 0` or with a patch point warped behind the neighbour is dropped from the
//! NCC term; the reference pixel's position in a grey image of another size follows the corner
//! convention (`k (x + 0.5) - 0.5`, PGSR: `x / ncc_scale`).

use num_traits::Float;
use rayon::prelude::*;
use splat::multiview::{
    check_len, GeoPixel, MultiViewError, PixelSample, ViewPair, MIN_NEIGHBOUR_Z, MIN_Z, NCC_EPS,
    NCC_KEEP_BELOW, PATCH_EDGE, PATCH_POINTS, PATCH_RADIUS,
};
use splat::Real;

/// Default of the forward-backward error threshold in pixels (PGSR `pixel_noise_th`).
pub const DEFAULT_MAX_ERROR: f64 = 1.0;
/// PGSR's cap on the NCC samples per iteration.
pub const DEFAULT_MAX_SAMPLES: usize = 102_400;

fn c<T: Float>(v: f64) -> T {
    T::from(v).unwrap_or_else(T::nan)
}

fn dot<T: Float>(a: [T; 3], b: [T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Value of the geometric term.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeometricLoss<T> {
    /// `L_geo` (0 when no pixel passes the mask).
    pub value: T,
    /// Pixels in the mask.
    pub count: usize,
}

/// The geometric term of one reference pixel (index coordinates `x`, `y`, depth `z`).
// Negated comparisons reject NaN along with the out-of-range values.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
fn geo_pixel<T: Real>(
    pair: &ViewPair<T>,
    x: T,
    y: T,
    z: T,
    neighbour_depth: &[T],
    max_error: T,
) -> GeoPixel<T> {
    let invalid = GeoPixel::default();
    let nb = &pair.neighbour;
    let (w, h) = (nb.width, nb.height);
    if !(z > T::zero()) || w < 2 || h < 2 {
        return invalid;
    }
    let a = pair.reference.ray(x, y);
    let b = pair.rotate(a);
    let t = pair.translation;
    let p = [0, 1, 2].map(|i| z * b[i] + t[i]);
    if !(p[2] > c(MIN_NEIGHBOUR_Z)) {
        return invalid;
    }
    let [u, v] = nb.project(p);
    let (wm, hm) = (c::<T>((w - 1) as f64), c::<T>((h - 1) as f64));
    if !(u >= T::zero() && u <= wm && v >= T::zero() && v <= hm) {
        return invalid;
    }
    // In bounds, so the casts succeed; the top-left tap stays one short of the last row/column.
    let x0 = u.floor().to_usize().unwrap_or(0).min(w - 2);
    let y0 = v.floor().to_usize().unwrap_or(0).min(h - 2);
    let fx = u - c(x0 as f64);
    let fy = v - c(y0 as f64);
    let tap = y0 * w + x0;
    let (d00, d10) = (neighbour_depth[tap], neighbour_depth[tap + 1]);
    let (d01, d11) = (neighbour_depth[tap + w], neighbour_depth[tap + w + 1]);
    let one = T::one();
    let zs = (one - fx) * (one - fy) * d00
        + fx * (one - fy) * d10
        + (one - fx) * fy * d01
        + fx * fy * d11;
    let gu = (one - fy) * (d10 - d00) + fy * (d11 - d01);
    let gv = (one - fx) * (d01 - d00) + fx * (d11 - d10);
    let ray = [p[0] / p[2], p[1] / p[2], one];
    let yn = ray.map(|r| r * zs);
    let yr = pair.rotate_back([0, 1, 2].map(|i| yn[i] - t[i]));
    if !(yr[2] > c(MIN_Z)) {
        return invalid;
    }
    let [xr, yrp] = pair.reference.project(yr);
    let (ex, ey) = (xr - x, yrp - y);
    let e = (ex * ex + ey * ey).sqrt();
    if !(e < max_error) {
        return invalid;
    }
    // Forward-mode derivatives of e along z_ref and along the sampled depth z_n.
    let duv = nb.project_dir(p, b);
    let dzs = gu * duv[0] + gv * duv[1];
    let dray = [0, 1, 2].map(|i| (b[i] - ray[i] * b[2]) / p[2]);
    let dyn_dz = [0, 1, 2].map(|i| dray[i] * zs + ray[i] * dzs);
    let de = |dyn_: [T; 3]| {
        let d = pair.reference.project_dir(yr, pair.rotate_back(dyn_));
        if e > T::zero() {
            (ex * d[0] + ey * d[1]) / e
        } else {
            T::zero()
        }
    };
    GeoPixel {
        valid: true,
        error: e,
        weight: (-e).exp(),
        d_reference: de(dyn_dz),
        d_sample: de(ray),
        tap,
        frac: [fx, fy],
    }
}

/// `L_geo` of the reference plane depth `reference_depth` (reference size) against the
/// neighbour's `neighbour_depth` (neighbour size); adds `scale * dL/d depth` into
/// `grad_reference` and `grad_neighbour` (same sizes). `pixels` is resized to the reference
/// size and holds, afterwards, the per-pixel mask and weights the NCC term uses.
#[allow(clippy::too_many_arguments)]
pub fn geometric_loss<T: Real>(
    pair: &ViewPair<T>,
    reference_depth: &[T],
    neighbour_depth: &[T],
    max_error: T,
    scale: T,
    grad_reference: &mut [T],
    grad_neighbour: &mut [T],
    pixels: &mut Vec<GeoPixel<T>>,
) -> Result<GeometricLoss<T>, MultiViewError> {
    let (wr, hr) = (pair.reference.width, pair.reference.height);
    let nn = pair.neighbour.width * pair.neighbour.height;
    check_len("reference depth", reference_depth.len(), wr * hr)?;
    check_len("neighbour depth", neighbour_depth.len(), nn)?;
    check_len("reference depth gradient", grad_reference.len(), wr * hr)?;
    check_len("neighbour depth gradient", grad_neighbour.len(), nn)?;
    let _span = tracing::trace_span!("multiview_geometric").entered();
    pixels.resize(wr * hr, GeoPixel::default());
    pixels
        .par_chunks_mut(wr.max(1))
        .enumerate()
        .for_each(|(row, out)| {
            let y = c::<T>(row as f64);
            for (col, px) in out.iter_mut().enumerate() {
                let z = reference_depth[row * wr + col];
                *px = geo_pixel(pair, c(col as f64), y, z, neighbour_depth, max_error);
            }
        });
    let (mut count, mut sum) = (0usize, 0.0f64);
    for p in pixels.iter().filter(|p| p.valid) {
        count += 1;
        sum += (p.weight * p.error).to_f64().unwrap_or(f64::NAN);
    }
    if count == 0 {
        return Ok(GeometricLoss {
            value: T::zero(),
            count,
        });
    }
    let inv = T::one() / c(count as f64);
    let k = scale * inv;
    grad_reference
        .par_iter_mut()
        .zip(pixels.par_iter())
        .for_each(|(g, p)| {
            if p.valid {
                *g = *g + k * p.weight * p.d_reference;
            }
        });
    let w = pair.neighbour.width;
    let one = T::one();
    for p in pixels.iter().filter(|p| p.valid) {
        let g = k * p.weight * p.d_sample;
        let [fx, fy] = p.frac;
        grad_neighbour[p.tap] = grad_neighbour[p.tap] + g * (one - fx) * (one - fy);
        grad_neighbour[p.tap + 1] = grad_neighbour[p.tap + 1] + g * fx * (one - fy);
        grad_neighbour[p.tap + w] = grad_neighbour[p.tap + w] + g * (one - fx) * fy;
        grad_neighbour[p.tap + w + 1] = grad_neighbour[p.tap + w + 1] + g * fx * fy;
    }
    Ok(GeometricLoss {
        value: c::<T>(sum) * inv,
        count,
    })
}

/// Bilinear sample of a single-channel image at index coordinates (u, v), zero outside, with
/// its derivatives along u and v.
fn bilinear_zero<T: Float>(img: &[T], w: usize, h: usize, u: T, v: T) -> [T; 3] {
    let zero = T::zero();
    let (lo, hi_u, hi_v) = (c::<T>(-1.0), c::<T>(w as f64), c::<T>(h as f64));
    if !(u > lo && u < hi_u && v > lo && v < hi_v) {
        return [zero; 3];
    }
    let (fu, fv) = (u.floor(), v.floor());
    let (x0, y0) = (fu.to_i64().unwrap_or(-1), fv.to_i64().unwrap_or(-1));
    let (fx, fy) = (u - fu, v - fv);
    let at = |x: i64, y: i64| match (usize::try_from(x), usize::try_from(y)) {
        (Ok(x), Ok(y)) if x < w && y < h => img[y * w + x],
        _ => zero,
    };
    let (i00, i10, i01, i11) = (
        at(x0, y0),
        at(x0 + 1, y0),
        at(x0, y0 + 1),
        at(x0 + 1, y0 + 1),
    );
    let one = T::one();
    [
        (one - fx) * (one - fy) * i00
            + fx * (one - fy) * i10
            + (one - fx) * fy * i01
            + fx * fy * i11,
        (one - fy) * (i10 - i00) + fy * (i11 - i01),
        (one - fx) * (i01 - i00) + fx * (i11 - i10),
    ]
}

/// The inputs of the NCC term.
#[derive(Clone, Copy, Debug)]
pub struct NccInputs<'a, T> {
    /// The pair at the grey images' sizes (see [`ViewPair::resized`]).
    pub grey_pair: &'a ViewPair<T>,
    /// Grey reference image, `grey_pair.reference` size.
    pub reference_grey: &'a [T],
    /// Grey neighbour image, `grey_pair.neighbour` size.
    pub neighbour_grey: &'a [T],
    /// Size of the reference render whose pixels the samples index.
    pub render_width: usize,
    pub render_height: usize,
    /// The reference render's blended camera-space normal (HWC, 3 channels) and plane distance.
    pub normal: &'a [T],
    pub distance: &'a [T],
}

/// Per-sample state of the NCC term (scratch; [`ncc_loss`] overwrites every entry).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NccSample<T> {
    /// The sample is usable (positive distance, every warped point in front of the neighbour).
    pub valid: bool,
    /// The clamped NCC of the sample.
    pub ncc: T,
    d_normal: [T; 3],
    d_distance: T,
}

/// Value of the NCC term.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NccLoss<T> {
    /// `L_ncc` (0 when no sample is kept).
    pub value: T,
    /// Samples kept (`ncc < 0.9`).
    pub count: usize,
}

/// The NCC of one sample and its derivatives with respect to the pixel's normal and distance.
// Negated comparisons reject NaN along with the out-of-range values.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
fn ncc_sample<T: Real>(inputs: &NccInputs<'_, T>, pixel: usize) -> NccSample<T> {
    let invalid = NccSample::default();
    let pair = inputs.grey_pair;
    let (rp, np) = (&pair.reference, &pair.neighbour);
    let rw = inputs.render_width;
    let n = [0, 1, 2].map(|k| inputs.normal[3 * pixel + k]);
    let d = inputs.distance[pixel];
    if !(d > T::zero()) || !n.iter().all(|v| v.is_finite()) {
        return invalid;
    }
    let half = c::<T>(0.5);
    let sx = c::<T>(rp.width as f64) / c(rw as f64);
    let sy = c::<T>(rp.height as f64) / c(inputs.render_height as f64);
    let uc = sx * (c::<T>((pixel % rw) as f64) + half) - half;
    let vc = sy * (c::<T>((pixel / rw) as f64) + half) - half;
    let t = pair.translation;
    let zero = T::zero();
    let mut r = [zero; PATCH_POINTS];
    let mut s = [zero; PATCH_POINTS];
    // Per point: d s/du, d s/dv, then the warp's q, and n . a.
    let mut gs = [[zero; 2]; PATCH_POINTS];
    let mut q = [[zero; 3]; PATCH_POINTS];
    let mut rays = [[zero; 3]; PATCH_POINTS];
    for k in 0..PATCH_POINTS {
        let ox = c::<T>((k % PATCH_EDGE) as f64 - f64::from(PATCH_RADIUS));
        let oy = c::<T>((k / PATCH_EDGE) as f64 - f64::from(PATCH_RADIUS));
        let (u, v) = (uc + ox, vc + oy);
        r[k] = bilinear_zero(inputs.reference_grey, rp.width, rp.height, u, v)[0];
        let a = rp.ray(u, v);
        let na = dot(n, a) / d;
        let b = pair.rotate(a);
        let m = [0, 1, 2].map(|i| b[i] - t[i] * na);
        let qk = [
            np.fx * m[0] + np.px * m[2],
            np.fy * m[1] + np.py * m[2],
            m[2],
        ];
        if !(qk[2] > c(MIN_Z)) {
            return invalid;
        }
        let [sv, su, svv] = bilinear_zero(
            inputs.neighbour_grey,
            np.width,
            np.height,
            qk[0] / qk[2],
            qk[1] / qk[2],
        );
        s[k] = sv;
        gs[k] = [su, svv];
        q[k] = qk;
        rays[k] = a;
    }
    let count = c::<T>(PATCH_POINTS as f64);
    let (mut sr, mut ss) = (zero, zero);
    for k in 0..PATCH_POINTS {
        sr = sr + r[k];
        ss = ss + s[k];
    }
    let (mr, ms) = (sr / count, ss / count);
    let (mut cross, mut var_r, mut var_s) = (zero, zero, zero);
    for k in 0..PATCH_POINTS {
        cross = cross + (r[k] - mr) * (s[k] - ms);
        var_r = var_r + (r[k] - mr) * (r[k] - mr);
        var_s = var_s + (s[k] - ms) * (s[k] - ms);
    }
    let den = var_r * var_s + c(NCC_EPS);
    let raw = T::one() - cross * cross / den;
    let two = c::<T>(2.0);
    let ncc = raw.max(zero).min(two);
    let mut d_normal = [zero; 3];
    let mut d_distance = zero;
    if raw > zero && raw < two {
        for k in 0..PATCH_POINTS {
            // d ncc / d s_k = -(2 cov (r_k - mean r) / den - 2 cov^2 var_r (s_k - mean s) / den^2).
            let g = -(two * cross * (r[k] - mr) / den
                - two * cross * cross * var_r * (s[k] - ms) / (den * den));
            let (gu, gv) = (g * gs[k][0], g * gs[k][1]);
            let qk = q[k];
            let iq = T::one() / qk[2];
            let gq = [gu * iq, gv * iq, -(gu * qk[0] + gv * qk[1]) * iq * iq];
            let gm = [
                np.fx * gq[0],
                np.fy * gq[1],
                np.px * gq[0] + np.py * gq[1] + gq[2],
            ];
            // m = R a - t (n . a) / d.
            let gt = dot(gm, t);
            let a = rays[k];
            for i in 0..3 {
                d_normal[i] = d_normal[i] - gt * a[i] / d;
            }
            d_distance = d_distance + gt * dot(n, a) / (d * d);
        }
    }
    NccSample {
        valid: true,
        ncc,
        d_normal,
        d_distance,
    }
}

/// `L_ncc` over `samples` (pixels of the reference render with their geometric weights); adds
/// `scale * dL/d normal` into `grad_normal` (HWC, 3 channels) and `scale * dL/d distance` into
/// `grad_distance`. `records` is scratch, resized to the sample count.
pub fn ncc_loss<T: Real>(
    inputs: &NccInputs<'_, T>,
    samples: &[PixelSample<T>],
    scale: T,
    grad_normal: &mut [T],
    grad_distance: &mut [T],
    records: &mut Vec<NccSample<T>>,
) -> Result<NccLoss<T>, MultiViewError> {
    let (w, h) = (inputs.render_width, inputs.render_height);
    let pair = inputs.grey_pair;
    let (rp, np) = (&pair.reference, &pair.neighbour);
    check_len(
        "reference grey",
        inputs.reference_grey.len(),
        rp.width * rp.height,
    )?;
    check_len(
        "neighbour grey",
        inputs.neighbour_grey.len(),
        np.width * np.height,
    )?;
    check_len("normal", inputs.normal.len(), 3 * w * h)?;
    check_len("distance", inputs.distance.len(), w * h)?;
    check_len("normal gradient", grad_normal.len(), 3 * w * h)?;
    check_len("distance gradient", grad_distance.len(), w * h)?;
    if let Some(s) = samples.iter().find(|s| s.pixel as usize >= w * h) {
        return Err(MultiViewError::SampleOutOfRange {
            pixel: s.pixel as usize,
            width: w,
            height: h,
        });
    }
    let _span = tracing::trace_span!("multiview_ncc", samples = samples.len()).entered();
    records.resize(samples.len(), NccSample::default());
    records
        .par_iter_mut()
        .zip(samples.par_iter())
        .for_each(|(rec, s)| *rec = ncc_sample(inputs, s.pixel as usize));
    let keep = |rec: &NccSample<T>| rec.valid && rec.ncc < c(NCC_KEEP_BELOW);
    let (mut count, mut sum) = (0usize, 0.0f64);
    for (rec, s) in records.iter().zip(samples) {
        if keep(rec) {
            count += 1;
            sum += (rec.ncc * s.weight).to_f64().unwrap_or(f64::NAN);
        }
    }
    if count == 0 {
        return Ok(NccLoss {
            value: T::zero(),
            count,
        });
    }
    let inv = T::one() / c(count as f64);
    for (rec, s) in records.iter().zip(samples) {
        if keep(rec) {
            let p = s.pixel as usize;
            let k = scale * s.weight * inv;
            for i in 0..3 {
                grad_normal[3 * p + i] = grad_normal[3 * p + i] + k * rec.d_normal[i];
            }
            grad_distance[p] = grad_distance[p] + k * rec.d_distance;
        }
    }
    Ok(NccLoss {
        value: c::<T>(sum) * inv,
        count,
    })
}

/// Reusable buffers of the multi-view losses.
#[derive(Clone, Debug, Default)]
pub struct MultiViewScratch<T> {
    pub geo: Vec<GeoPixel<T>>,
    pub samples: Vec<PixelSample<T>>,
    pub ncc: Vec<NccSample<T>>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DMat3, DVec3};
    use scene::rng::Xoshiro256PlusPlus;
    use scene::Camera;
    use splat::multiview::{grey_image, grey_size, sample_pixels};

    /// A `width` x `height` camera at `centre` looking at `target` (OpenCV axes).
    fn look_at(centre: DVec3, target: DVec3, width: u32, height: u32, f: f64) -> Camera {
        let z = (target - centre).normalize();
        let x = z.cross(DVec3::Y).normalize();
        let y = z.cross(x);
        let rotation = DMat3::from_cols(x, y, z).transpose();
        let (cx, cy) = (f64::from(width) / 2.0, f64::from(height) / 2.0);
        Camera::new(
            "c",
            width,
            height,
            f,
            f,
            cx,
            cy,
            rotation,
            -(rotation * centre),
        )
        .expect("valid camera")
    }

    /// A textured plane through the origin, facing cameras on the -z side.
    struct Plane {
        normal: DVec3,
        t1: DVec3,
        t2: DVec3,
    }

    impl Plane {
        fn new() -> Self {
            let normal = DVec3::new(0.15, -0.2, -1.0).normalize();
            let t1 = normal.cross(DVec3::Y).normalize();
            let t2 = normal.cross(t1);
            Self { normal, t1, t2 }
        }

        /// Camera z of the plane along the ray through pixel-index coordinates (i, j).
        fn depth(&self, cam: &Camera, i: f64, j: f64) -> f64 {
            let ray = cam.ray_camera(i + 0.5, j + 0.5);
            let dir = cam.rotation.transpose() * ray;
            let o = cam.centre();
            -self.normal.dot(o) / self.normal.dot(dir)
        }

        /// Smooth procedural texture (periods of a few pixels at the test cameras' scale).
        fn texture(&self, p: DVec3) -> f64 {
            let (s, t) = (p.dot(self.t1), p.dot(self.t2));
            0.5 + 0.2 * (2.0 * std::f64::consts::PI * s / 0.45).sin()
                + 0.15 * (2.0 * std::f64::consts::PI * t / 0.6 + 1.3 * s).cos()
        }

        fn depth_map(&self, cam: &Camera) -> Vec<f64> {
            let (w, h) = (cam.width as usize, cam.height as usize);
            (0..w * h)
                .map(|p| self.depth(cam, (p % w) as f64, (p / w) as f64))
                .collect()
        }

        fn grey(&self, cam: &Camera) -> Vec<f64> {
            let (w, h) = (cam.width as usize, cam.height as usize);
            (0..w * h)
                .map(|p| {
                    let (i, j) = ((p % w) as f64, (p / w) as f64);
                    let z = self.depth(cam, i, j);
                    self.texture(cam.unproject(i + 0.5, j + 0.5, z))
                })
                .collect()
        }

        /// The reference camera's normal map (facing it) and plane distance map.
        fn normal_distance(&self, cam: &Camera) -> (Vec<f64>, Vec<f64>) {
            let n = cam.rotation * self.normal;
            // The plane n . X = -d in camera space, with X = t at the world origin.
            let d = -n.dot(cam.translation);
            let (n, d) = if d < 0.0 { (-n, -d) } else { (n, d) };
            let count = (cam.width * cam.height) as usize;
            let normal = (0..3 * count).map(|k| n[k % 3]).collect();
            (normal, vec![d; count])
        }
    }

    /// The reference camera (focal `f`) and its neighbour (focal `f_neighbour`).
    fn cameras(width: u32, height: u32, f: f64, f_neighbour: f64) -> (Camera, Camera) {
        let target = DVec3::ZERO;
        (
            look_at(DVec3::new(0.0, 0.0, -3.0), target, width, height, f),
            look_at(
                DVec3::new(0.45, 0.1, -2.9),
                target,
                width,
                height,
                f_neighbour,
            ),
        )
    }

    fn geo(
        pair: &ViewPair<f64>,
        r: &[f64],
        n: &[f64],
        pixels: &mut Vec<GeoPixel<f64>>,
    ) -> (GeometricLoss<f64>, Vec<f64>, Vec<f64>) {
        let mut gr = vec![0.0; r.len()];
        let mut gn = vec![0.0; n.len()];
        let l = geometric_loss(pair, r, n, DEFAULT_MAX_ERROR, 1.0, &mut gr, &mut gn, pixels)
            .expect("sizes match");
        (l, gr, gn)
    }

    /// `mean_mask(w e)` with the weights `w` held fixed (the detached weight of the loss).
    fn detached_geo(pair: &ViewPair<f64>, r: &[f64], n: &[f64], weights: &[f64]) -> f64 {
        let w = pair.reference.width;
        let mut sum = 0.0;
        let mut count = 0;
        for (p, &z) in r.iter().enumerate() {
            let g = geo_pixel(
                pair,
                (p % w) as f64,
                (p / w) as f64,
                z,
                n,
                DEFAULT_MAX_ERROR,
            );
            if g.valid {
                sum += weights[p] * g.error;
                count += 1;
            }
        }
        sum / f64::from(count)
    }

    #[test]
    fn geometric_gradient_matches_finite_differences() {
        let (rc, nc) = cameras(16, 12, 14.0, 14.0);
        let plane = Plane::new();
        let pair = ViewPair::<f64>::new(&rc, &nc);
        // Exact plane depths plus smooth perturbations, so errors are nonzero but below 1 px.
        let r: Vec<f64> = plane
            .depth_map(&rc)
            .iter()
            .enumerate()
            .map(|(p, z)| z * (1.0 + 0.01 * (0.7 * p as f64).sin()))
            .collect();
        let n: Vec<f64> = plane
            .depth_map(&nc)
            .iter()
            .enumerate()
            .map(|(p, z)| z * (1.0 + 0.01 * (1.3 * p as f64).cos()))
            .collect();
        let mut pixels = Vec::new();
        let (l, gr, gn) = geo(&pair, &r, &n, &mut pixels);
        assert!(l.count > 100, "{} pixels in the mask", l.count);
        assert!(l.value > 1e-3, "loss {}", l.value);
        let weights: Vec<f64> = pixels.iter().map(|p| p.weight).collect();
        assert!((detached_geo(&pair, &r, &n, &weights) - l.value).abs() < 1e-12);
        let eps = 1e-6;
        let fd = |r: &[f64], n: &[f64], i: usize, on_reference: bool| {
            let (mut rp, mut rm, mut np, mut nm) = (r.to_vec(), r.to_vec(), n.to_vec(), n.to_vec());
            if on_reference {
                rp[i] += eps;
                rm[i] -= eps;
            } else {
                np[i] += eps;
                nm[i] -= eps;
            }
            (detached_geo(&pair, &rp, &np, &weights) - detached_geo(&pair, &rm, &nm, &weights))
                / (2.0 * eps)
        };
        let mut checked = 0;
        for i in 0..r.len() {
            for (on_reference, g) in [(true, gr[i]), (false, gn[i])] {
                let f = fd(&r, &n, i, on_reference);
                assert!(
                    (f - g).abs() < 1e-6 + 1e-5 * f.abs(),
                    "pixel {i} reference {on_reference}: fd {f} analytic {g}"
                );
                checked += usize::from(g != 0.0);
            }
        }
        assert!(checked > 200, "{checked} nonzero gradients");
    }

    #[test]
    fn exact_plane_gives_zero_losses_and_perturbations_raise_them() {
        // The neighbour sees more of the plane, so every reference patch warps inside it.
        let (rc, nc) = cameras(48, 40, 40.0, 28.0);
        let plane = Plane::new();
        let pair = ViewPair::<f64>::new(&rc, &nc);
        let (rd, nd) = (plane.depth_map(&rc), plane.depth_map(&nc));
        let mut pixels = Vec::new();
        let (exact, _, _) = geo(&pair, &rd, &nd, &mut pixels);
        assert!(exact.count > 1000, "{} pixels", exact.count);
        // Only the bilinear interpolation of the (1/linear) depth map separates it from 0.
        assert!(exact.value < 1e-3, "exact L_geo {}", exact.value);
        let far: Vec<f64> = rd.iter().map(|z| z * 1.03).collect();
        let (moved, _, _) = geo(&pair, &far, &nd, &mut Vec::new());
        assert!(moved.value > 0.05, "perturbed L_geo {}", moved.value);

        let (rg, ng) = (plane.grey(&rc), plane.grey(&nc));
        let (normal, distance) = plane.normal_distance(&rc);
        let mut samples = Vec::new();
        sample_pixels(
            &pixels,
            DEFAULT_MAX_SAMPLES,
            &mut Xoshiro256PlusPlus::new(1),
            &mut samples,
        );
        // Patches reaching over the reference border see zeros there (grid_sample padding).
        let inside = |p: u32| {
            let (x, y) = (p % 48, p / 48);
            (3..45).contains(&x) && (3..37).contains(&y)
        };
        samples.retain(|s| inside(s.pixel));
        let ncc_at = |grey_pair: &ViewPair<f64>, rg: &[f64], ng: &[f64], distance: &[f64]| {
            let inputs = NccInputs {
                grey_pair,
                reference_grey: rg,
                neighbour_grey: ng,
                render_width: 48,
                render_height: 40,
                normal: &normal,
                distance,
            };
            let mut gn = vec![0.0; normal.len()];
            let mut gd = vec![0.0; distance.len()];
            ncc_loss(&inputs, &samples, 1.0, &mut gn, &mut gd, &mut Vec::new()).expect("sizes")
        };
        let ncc = |distance: &[f64]| ncc_at(&pair, &rg, &ng, distance);
        let exact_ncc = ncc(&distance);
        assert!(exact_ncc.count > 1000, "{} samples kept", exact_ncc.count);
        assert!(exact_ncc.value < 0.02, "exact L_ncc {}", exact_ncc.value);
        let wrong: Vec<f64> = distance.iter().map(|d| d * 1.2).collect();
        let moved_ncc = ncc(&wrong);
        // Grey images at twice the render size (ncc_scale 0.5): the same plane must still match.
        let (rc2, nc2) = (rc.resized(96, 80), nc.resized(96, 80));
        let pair2 = pair.resized((96, 80), (96, 80));
        let fine = ncc_at(&pair2, &plane.grey(&rc2), &plane.grey(&nc2), &distance);
        assert!(
            fine.count > 1000 && fine.value < 0.02,
            "ncc_scale 0.5: {fine:?}"
        );
        eprintln!(
            "L_geo exact {:.2e} (+3% depth {:.3}); L_ncc exact {:.2e} (+20% distance {:.3}), \
             at 2x grey size {:.2e}",
            exact.value, moved.value, exact_ncc.value, moved_ncc.value, fine.value
        );
        assert!(
            moved_ncc.value > 5.0 * exact_ncc.value + 0.02,
            "L_ncc {} -> {}",
            exact_ncc.value,
            moved_ncc.value
        );
    }

    #[test]
    fn ncc_gradient_matches_finite_differences() {
        let (rc, nc) = cameras(16, 12, 14.0, 14.0);
        let plane = Plane::new();
        let pair = ViewPair::<f64>::new(&rc, &nc);
        let (rg, ng) = (plane.grey(&rc), plane.grey(&nc));
        let (mut normal, mut distance) = plane.normal_distance(&rc);
        // A slightly wrong, pixel-varying plane keeps the NCC away from 0 and the clamp.
        for (k, v) in normal.iter_mut().enumerate() {
            *v *= 1.0 + 0.05 * (0.9 * k as f64).sin();
        }
        for (p, d) in distance.iter_mut().enumerate() {
            *d *= 1.0 + 0.04 * (1.7 * p as f64).cos();
        }
        let pixels: Vec<u32> = vec![20, 37, 50, 85, 90, 101, 134, 150];
        let samples: Vec<PixelSample<f64>> = pixels
            .iter()
            .enumerate()
            .map(|(i, &pixel)| PixelSample {
                pixel,
                weight: 0.5 + 0.05 * i as f64,
            })
            .collect();
        let eval = |normal: &[f64], distance: &[f64]| {
            let inputs = NccInputs {
                grey_pair: &pair,
                reference_grey: &rg,
                neighbour_grey: &ng,
                render_width: 16,
                render_height: 12,
                normal,
                distance,
            };
            let mut gn = vec![0.0; normal.len()];
            let mut gd = vec![0.0; distance.len()];
            let l =
                ncc_loss(&inputs, &samples, 1.0, &mut gn, &mut gd, &mut Vec::new()).expect("sizes");
            (l, gn, gd)
        };
        let (l, gn, gd) = eval(&normal, &distance);
        assert_eq!(l.count, samples.len(), "every sample kept: {l:?}");
        assert!(l.value > 0.01, "{l:?}");
        let eps = 1e-6;
        for &p in &pixels {
            let p = p as usize;
            for k in 0..4 {
                let (mut np, mut nm) = (normal.clone(), normal.clone());
                let (mut dp, mut dm) = (distance.clone(), distance.clone());
                let g = if k < 3 {
                    np[3 * p + k] += eps;
                    nm[3 * p + k] -= eps;
                    gn[3 * p + k]
                } else {
                    dp[p] += eps;
                    dm[p] -= eps;
                    gd[p]
                };
                let f = (eval(&np, &dp).0.value - eval(&nm, &dm).0.value) / (2.0 * eps);
                assert!(
                    (f - g).abs() < 1e-6 + 1e-4 * f.abs(),
                    "pixel {p} input {k}: fd {f} analytic {g}"
                );
                assert!(g != 0.0, "pixel {p} input {k}: zero gradient");
            }
        }
    }

    #[test]
    fn sampling_is_deterministic_capped_and_bad_buffers_are_errors() {
        let px = |valid| GeoPixel {
            valid,
            weight: 1.0,
            ..GeoPixel::default()
        };
        let pixels: Vec<GeoPixel<f64>> = (0..100).map(|i| px(i % 3 != 0)).collect();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        sample_pixels(&pixels, 10, &mut Xoshiro256PlusPlus::new(4), &mut a);
        sample_pixels(&pixels, 10, &mut Xoshiro256PlusPlus::new(4), &mut b);
        assert_eq!(a, b);
        assert_eq!(a.len(), 10);
        assert!(a.windows(2).all(|w| w[0].pixel < w[1].pixel));
        assert!(a.iter().all(|s| s.pixel % 3 != 0));
        sample_pixels(&pixels, 1000, &mut Xoshiro256PlusPlus::new(4), &mut a);
        assert_eq!(a.len(), 66);

        let (rc, nc) = cameras(16, 12, 14.0, 14.0);
        let pair = ViewPair::<f64>::new(&rc, &nc);
        let mut g = vec![0.0; 16 * 12];
        let err = geometric_loss(
            &pair,
            &[1.0; 5],
            &g.clone(),
            1.0,
            1.0,
            &mut g.clone(),
            &mut g,
            &mut Vec::new(),
        );
        assert!(matches!(
            err,
            Err(MultiViewError::BufferSize { got: 5, .. })
        ));
        let mut grey = Vec::new();
        assert!(grey_image(&[0.5f64; 7], 2, 1, 2, 1, &mut grey).is_err());
        grey_image(&[0.2f64, 0.4, 0.6, 1.0, 1.0, 1.0], 2, 1, 4, 2, &mut grey).expect("ok");
        let dark = 0.299 * 0.2 + 0.587 * 0.4 + 0.114 * 0.6;
        assert!((grey[0] - dark).abs() < 1e-12 && (grey[3] - 1.0).abs() < 1e-12);
        assert_eq!(grey_size(64, 48, 0.5), (128, 96));
    }
}
