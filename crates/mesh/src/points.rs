//! Weighted oriented points from surfels (the DPSR input), and the fixed unit-cube normalisation,
//! each with its backward.
//!
//! Reading of ALGORITHM.md section 5: a surfel's normal axis is the rotation column of its
//! smallest scale; its two *tangent* axes are the other two columns, in increasing axis order
//! (for a 2D surfel whose third scale is the tiny one, these are axes 0 and 1, exactly the
//! paper's `o_k in {(+-2,0,0), (0,+-2,0)}`). So `p_k = mu + R (S o_k)` is `mu +- 2 s_a R_a` for
//! each tangent axis `a`. Modes:
//! - [`SampleMode::Paper`]: 5 points per surfel, weight `alpha` at the centre and `0.5 alpha` at
//!   the 4 offsets;
//! - [`SampleMode::CentreOnly`] (the authors' code): the centre, weight `alpha / max alpha` (the
//!   max over the kept surfels; its dependence on the argmax surfel is differentiated too).
//!
//! Every sample carries the oriented normal `sign_i n_i` and the vector `w sign_i n_i`. Surfels
//! with `alpha <= min_opacity` (0.05 in the method) are skipped. Inputs are activated opacities
//! (the caller chains through the sigmoid) and unnormalised quaternions (w, x, y, z). The argmin
//! axis choice is piecewise constant and gets no gradient.

use num_traits::Float;

/// Opacity threshold of the method.
pub const MIN_OPACITY: f64 = 0.05;

/// How many points a surfel gives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleMode {
    Paper,
    CentreOnly,
}

/// Surfel arrays (structure of arrays), all of the same length.
#[derive(Clone, Copy, Debug)]
pub struct SurfelArrays<'a, T> {
    pub means: &'a [[T; 3]],
    pub rotations: &'a [[T; 4]],
    pub log_scales: &'a [[T; 3]],
    pub opacities: &'a [T],
    /// +1 or -1 per surfel: the orientation of its normal.
    pub normal_signs: &'a [T],
}

/// The sampled points.
#[derive(Clone, Debug, PartialEq)]
pub struct OrientedPoints<T> {
    pub positions: Vec<[T; 3]>,
    /// Oriented unit normals.
    pub normals: Vec<[T; 3]>,
    pub weights: Vec<T>,
    /// `weight * normal`, the DPSR input.
    pub vectors: Vec<[T; 3]>,
    /// Surfel of each point.
    pub surfel: Vec<u32>,
    /// Offset of each point: 0 centre, 1..=4 the tangent offsets `(+a, -a, +b, -b)`.
    pub offset: Vec<u8>,
}

/// Gradients w.r.t. the surfel arrays.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfelGrads<T> {
    pub means: Vec<[T; 3]>,
    pub rotations: Vec<[T; 4]>,
    pub log_scales: Vec<[T; 3]>,
    pub opacities: Vec<T>,
}

/// Why points cannot be sampled.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PointsError {
    #[error("surfel arrays disagree in length ({0})")]
    LengthMismatch(&'static str),
    #[error("gradient arrays do not match the sampled points")]
    GradLength,
}

fn cst<T: Float>(x: f64) -> T {
    T::from(x).unwrap_or_else(T::zero)
}

/// Normalised quaternion and its norm (identity for a zero quaternion).
fn unit_quat<T: Float>(q: [T; 4]) -> ([T; 4], T) {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n > T::zero() && n.is_finite() {
        (q.map(|x| x / n), n)
    } else {
        ([T::one(), T::zero(), T::zero(), T::zero()], T::one())
    }
}

/// Column `a` of the rotation of the unit quaternion `(w, x, y, z)`.
fn column<T: Float>(q: [T; 4], a: usize) -> [T; 3] {
    let [w, x, y, z] = q;
    let (one, two) = (T::one(), cst::<T>(2.0));
    match a {
        0 => [
            one - two * (y * y + z * z),
            two * (x * y + w * z),
            two * (x * z - w * y),
        ],
        1 => [
            two * (x * y - w * z),
            one - two * (x * x + z * z),
            two * (y * z + w * x),
        ],
        _ => [
            two * (x * z + w * y),
            two * (y * z - w * x),
            one - two * (x * x + y * y),
        ],
    }
}

/// `d column_a / d (w, x, y, z)` of a unit quaternion, as 4 vectors.
fn column_jacobian<T: Float>(q: [T; 4], a: usize) -> [[T; 3]; 4] {
    let [w, x, y, z] = q;
    let (t, f, o) = (cst::<T>(2.0), cst::<T>(4.0), T::zero());
    match a {
        0 => [
            [o, t * z, -t * y],
            [o, t * y, t * z],
            [-f * y, t * x, -t * w],
            [-f * z, t * w, t * x],
        ],
        1 => [
            [-t * z, o, t * x],
            [t * y, -f * x, t * w],
            [t * x, o, t * z],
            [-t * w, -f * z, t * y],
        ],
        _ => [
            [t * y, -t * x, o],
            [t * z, -t * w, -f * x],
            [t * w, t * z, -f * y],
            [t * x, t * y, o],
        ],
    }
}

/// Adds to `gq` (w.r.t. the unnormalised quaternion) the gradient of `g . column_a`.
fn column_backward<T: Float>(q: [T; 4], a: usize, g: [T; 3], gq: &mut [T; 4]) {
    let (u, n) = unit_quat(q);
    let jac = column_jacobian(u, a);
    let gu = jac.map(|d| d[0] * g[0] + d[1] * g[1] + d[2] * g[2]);
    let dot = (0..4).fold(T::zero(), |s, m| s + gu[m] * u[m]);
    for m in 0..4 {
        gq[m] = gq[m] + (gu[m] - u[m] * dot) / n;
    }
}

/// Normal axis (smallest scale) and tangent axes of a surfel.
fn axes<T: Float>(ls: [T; 3]) -> (usize, [usize; 2]) {
    let n = (0..3).fold(0, |m, a| if ls[a] < ls[m] { a } else { m });
    let t = match n {
        0 => [1, 2],
        1 => [0, 2],
        _ => [0, 1],
    };
    (n, t)
}

fn check<T>(s: &SurfelArrays<'_, T>) -> Result<(), PointsError> {
    let n = s.means.len();
    for (len, what) in [
        (s.rotations.len(), "rotations"),
        (s.log_scales.len(), "log_scales"),
        (s.opacities.len(), "opacities"),
        (s.normal_signs.len(), "normal_signs"),
    ] {
        if len != n {
            return Err(PointsError::LengthMismatch(what));
        }
    }
    Ok(())
}

/// Kept surfels and the max opacity among them.
fn kept<T: Float>(s: &SurfelArrays<'_, T>, min_opacity: T) -> (Vec<usize>, T, usize) {
    let keep: Vec<usize> = (0..s.means.len())
        .filter(|&i| s.opacities[i] > min_opacity && s.means[i].iter().all(|x| x.is_finite()))
        .collect();
    let (mut max, mut arg) = (T::zero(), usize::MAX);
    for &i in &keep {
        if s.opacities[i] > max {
            max = s.opacities[i];
            arg = i;
        }
    }
    (keep, max, arg)
}

/// Samples the oriented points of `surfels` (see the module docs).
pub fn sample_points<T: Float>(
    surfels: &SurfelArrays<'_, T>,
    mode: SampleMode,
    min_opacity: T,
) -> Result<OrientedPoints<T>, PointsError> {
    check(surfels)?;
    let (keep, max, _) = kept(surfels, min_opacity);
    let mut out = OrientedPoints {
        positions: Vec::new(),
        normals: Vec::new(),
        weights: Vec::new(),
        vectors: Vec::new(),
        surfel: Vec::new(),
        offset: Vec::new(),
    };
    let two = cst::<T>(2.0);
    for &i in &keep {
        let (u, _) = unit_quat(surfels.rotations[i]);
        let (na, ta) = axes(surfels.log_scales[i]);
        let sign = surfels.normal_signs[i];
        let normal = column(u, na).map(|x| sign * x);
        let alpha = surfels.opacities[i];
        let mu = surfels.means[i];
        let mut push = |p: [T; 3], w: T, k: u8| {
            out.positions.push(p);
            out.normals.push(normal);
            out.weights.push(w);
            out.vectors.push(normal.map(|x| w * x));
            out.surfel.push(i as u32);
            out.offset.push(k);
        };
        match mode {
            SampleMode::CentreOnly => push(mu, alpha / max, 0),
            SampleMode::Paper => {
                push(mu, alpha, 0);
                for (m, &a) in ta.iter().enumerate() {
                    let s = surfels.log_scales[i][a].exp();
                    let col = column(u, a);
                    for (side, c) in [(0u8, two), (1, -two)] {
                        let p = [0, 1, 2].map(|d| mu[d] + c * s * col[d]);
                        push(p, alpha * cst(0.5), 1 + 2 * m as u8 + side);
                    }
                }
            }
        }
    }
    Ok(out)
}

/// Backward of [`sample_points`]: gradients w.r.t. the surfels given `dL/dpositions` and
/// `dL/dvectors` of the sampled points (`points` from the same call).
pub fn sample_points_backward<T: Float>(
    surfels: &SurfelArrays<'_, T>,
    mode: SampleMode,
    min_opacity: T,
    points: &OrientedPoints<T>,
    grad_positions: &[[T; 3]],
    grad_vectors: &[[T; 3]],
) -> Result<SurfelGrads<T>, PointsError> {
    check(surfels)?;
    let np = points.positions.len();
    if grad_positions.len() != np || grad_vectors.len() != np || points.surfel.len() != np {
        return Err(PointsError::GradLength);
    }
    let n = surfels.means.len();
    let mut g = SurfelGrads {
        means: vec![[T::zero(); 3]; n],
        rotations: vec![[T::zero(); 4]; n],
        log_scales: vec![[T::zero(); 3]; n],
        opacities: vec![T::zero(); n],
    };
    let (_, max, arg) = kept(surfels, min_opacity);
    let two = cst::<T>(2.0);
    for (k, (gp, gv)) in grad_positions.iter().zip(grad_vectors).enumerate() {
        let i = points.surfel[k] as usize;
        if i >= n {
            return Err(PointsError::GradLength);
        }
        let q = surfels.rotations[i];
        let (u, _) = unit_quat(q);
        let (na, ta) = axes(surfels.log_scales[i]);
        let sign = surfels.normal_signs[i];
        let w = points.weights[k];
        let alpha = surfels.opacities[i];
        // vector = w sign col_n.
        let col_n = column(u, na);
        let gw = (0..3).fold(T::zero(), |s, d| s + gv[d] * sign * col_n[d]);
        column_backward(q, na, gv.map(|x| x * w * sign), &mut g.rotations[i]);
        match mode {
            SampleMode::CentreOnly => {
                // w = alpha / max: d/dalpha_i = 1/max, d/dmax = -alpha/max^2.
                g.opacities[i] = g.opacities[i] + gw / max;
                if arg < n {
                    g.opacities[arg] = g.opacities[arg] - gw * alpha / (max * max);
                }
            }
            SampleMode::Paper => {
                let dw = if points.offset[k] == 0 {
                    T::one()
                } else {
                    cst(0.5)
                };
                g.opacities[i] = g.opacities[i] + gw * dw;
            }
        }
        for d in 0..3 {
            g.means[i][d] = g.means[i][d] + gp[d];
        }
        if points.offset[k] > 0 {
            let m = usize::from((points.offset[k] - 1) / 2);
            let c = if (points.offset[k] - 1).is_multiple_of(2) {
                two
            } else {
                -two
            };
            let a = ta[m];
            let s = surfels.log_scales[i][a].exp();
            let col = column(u, a);
            // p = mu + c s col_a: d/dlog s = c s col_a; d/dcol_a = c s.
            let dot = (0..3).fold(T::zero(), |acc, d| acc + gp[d] * col[d]);
            g.log_scales[i][a] = g.log_scales[i][a] + c * s * dot;
            column_backward(q, a, gp.map(|x| x * c * s), &mut g.rotations[i]);
        }
    }
    Ok(g)
}

/// The fixed cube points are normalised with: `p' = (x - centre) / (2 half) + 0.5`, clamped to
/// `[1e-6, 1 - 1e-6]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnitCube {
    pub centre: [f64; 3],
    pub half: f64,
}

/// Padding of the cube around the bounding box (fraction of the largest extent, each side).
pub const CUBE_PADDING: f64 = 0.10;
/// Unit-cube coordinates are clamped to `[CLAMP, 1 - CLAMP]`.
pub const CLAMP: f64 = 1e-6;

impl UnitCube {
    /// The cube of a bounding box: centre = box centre, `half = 0.5 max_extent (1 + 2 padding)`.
    /// `None` for a non-finite or empty (zero-extent) box.
    pub fn from_bounds(lo: [f64; 3], hi: [f64; 3], padding: f64) -> Option<Self> {
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
        let half = 0.5 * extent * (1.0 + 2.0 * padding);
        let centre = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        (half.is_finite() && half > 0.0 && centre.iter().all(|c| c.is_finite()))
            .then_some(Self { centre, half })
    }

    /// The cube of a point set's bounding box with the method's 10% padding.
    pub fn around<T: Float>(points: &[[T; 3]]) -> Option<Self> {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points {
            for a in 0..3 {
                let x = p[a].to_f64().unwrap_or(f64::NAN);
                if !x.is_finite() {
                    return None;
                }
                lo[a] = lo[a].min(x);
                hi[a] = hi[a].max(x);
            }
        }
        Self::from_bounds(lo, hi, CUBE_PADDING)
    }

    /// Normalised point (clamped) of `x`.
    pub fn forward<T: Float>(&self, x: [T; 3]) -> [T; 3] {
        let s = cst::<T>(0.5 / self.half);
        [0, 1, 2].map(|a| {
            ((x[a] - cst(self.centre[a])) * s + cst(0.5))
                .max(cst(CLAMP))
                .min(cst(1.0 - CLAMP))
        })
    }

    /// `dL/dx` from `dL/dp'` (zero where the clamp is active).
    pub fn backward<T: Float>(&self, x: [T; 3], grad: [T; 3]) -> [T; 3] {
        let s = cst::<T>(0.5 / self.half);
        [0, 1, 2].map(|a| {
            let p = (x[a] - cst(self.centre[a])) * s + cst(0.5);
            if p > cst(CLAMP) && p < cst(1.0 - CLAMP) {
                grad[a] * s
            } else {
                T::zero()
            }
        })
    }

    /// Back from the unit cube to input coordinates.
    pub fn inverse<T: Float>(&self, p: [T; 3]) -> [T; 3] {
        let s = cst::<T>(2.0 * self.half);
        [0, 1, 2].map(|a| (p[a] - cst(0.5)) * s + cst(self.centre[a]))
    }
}
