//! Per-surfel projection (forward and backward): activations, SH colour, 3D covariance
//! `R S S^T R^T`, EWA 2D covariance `J W Sigma W^T J^T + s I` (`s` the settings' dilation, 3DGS 0.3) with 3DGS's clamping of x/z and
//! y/z to 1.3 tan(half fov), conic, 3-sigma radius, and PGSR's camera-facing normal and plane
//! distance. [`geometry`] is the one forward both passes use, so the backward differentiates
//! exactly what the forward computed (including the clamp: a clamped ratio has zero derivative,
//! unlike 3DGS's approximate z term).
//!
//! Pixel positions are in pixel-index coordinates (see `camera_f`).

use crate::camera_f::{cast, CameraF};
use crate::composite::{IsectGrad, FEAT};
use crate::params::SurfelParams;
use crate::render::{RenderSettings, RenderState, SurfelGrads};
use crate::sh;
use crate::surfels::SH_COEFFS;
use crate::tiles;
use crate::Real;
use rayon::prelude::*;

/// A projected splat as the compositor reads it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Splat<F> {
    /// Centre in pixel-index coordinates.
    pub xy: [F; 2],
    /// Inverse 2D covariance (a, b, c): power = -0.5 (a dx^2 + c dy^2) - b dx dy.
    pub conic: [F; 3],
    pub opacity: F,
    /// Composited features: rgb (clamped at 0), camera-space normal, plane distance.
    pub feat: [F; FEAT],
    /// Camera-space z (sort key).
    pub depth: F,
    /// Inclusive pixel box `[x0, x1, y0, y1]` outside which `alpha < 1/255` for sure (empty when
    /// x0 > x1): pixels there are skipped without changing any result.
    pub bbox: [i32; 4],
    /// `ceil(3 sqrt(lambda_max))`, 0 when culled.
    pub radius: u32,
}

const EMPTY_BOX: [i32; 4] = [0, -1, 0, -1];

/// Every forward intermediate of one surfel.
struct Geometry<F> {
    p_c: [F; 3],
    qn: [F; 4],
    q_len: F,
    rot: [[F; 3]; 3],
    scale: [F; 3],
    m: [[F; 3]; 3],
    sigma: [[F; 3]; 3],
    clamp_x: Option<F>,
    clamp_y: Option<F>,
    /// `T = J W`, 2 x 3.
    t: [[F; 3]; 2],
    cov: [F; 3],
    det: F,
    /// Opacity factor `sqrt(det_raw / det)` of [`RenderSettings::opacity_compensation`] (1 when
    /// off), with `det_raw` the determinant before the dilation.
    compensation: F,
    conic: [F; 3],
    axis: usize,
    sign: F,
    n_c: [F; 3],
    dist: F,
    dir: [F; 3],
    dir_len: F,
    color_raw: [F; 3],
}

fn dot3<F: Real>(a: [F; 3], b: [F; 3]) -> F {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Standard rotation matrix of a unit quaternion (w, x, y, z), row-major.
fn rotation<F: Real>(q: [F; 4]) -> [[F; 3]; 3] {
    let [w, x, y, z] = q;
    let one = F::one();
    let two: F = cast(2.0);
    [
        [
            one - two * (y * y + z * z),
            two * (x * y - w * z),
            two * (x * z + w * y),
        ],
        [
            two * (x * y + w * z),
            one - two * (x * x + z * z),
            two * (y * z - w * x),
        ],
        [
            two * (x * z - w * y),
            two * (y * z + w * x),
            one - two * (x * x + y * y),
        ],
    ]
}

/// Backward of [`rotation`]: `dL/dq` for `dL/dR`.
fn rotation_backward<F: Real>(q: [F; 4], d: &[[F; 3]; 3]) -> [F; 4] {
    let [w, x, y, z] = q;
    let two: F = cast(2.0);
    let four: F = cast(4.0);
    let dw =
        two * (-z * d[0][1] + y * d[0][2] + z * d[1][0] - x * d[1][2] - y * d[2][0] + x * d[2][1]);
    let dx = two
        * (y * d[0][1] + z * d[0][2] + y * d[1][0] - w * d[1][2] + z * d[2][0] + w * d[2][1])
        - four * x * (d[1][1] + d[2][2]);
    let dy = two
        * (x * d[0][1] + w * d[0][2] + x * d[1][0] + z * d[1][2] - w * d[2][0] + z * d[2][1])
        - four * y * (d[0][0] + d[2][2]);
    let dz = two
        * (-w * d[0][1] + x * d[0][2] + w * d[1][0] + y * d[1][2] + x * d[2][0] + y * d[2][1])
        - four * z * (d[0][0] + d[1][1]);
    [dw, dx, dy, dz]
}

fn sigmoid<F: Real>(x: F) -> F {
    F::one() / (F::one() + (-x).exp())
}

/// Clamps `ratio` to `[-lim, lim]`; `None` when inside (derivative 1), `Some(clamped)` otherwise.
fn clamp_ratio<F: Real>(ratio: F, lim: F) -> Option<F> {
    if ratio > lim {
        Some(lim)
    } else if ratio < -lim {
        Some(-lim)
    } else {
        None
    }
}

/// Forward intermediates of surfel `i`; `None` when culled (behind the near plane or a singular
/// 2D covariance).
fn geometry<F: Real>(
    i: usize,
    params: &SurfelParams<'_, F>,
    cam: &CameraF<F>,
    settings: &RenderSettings,
) -> Option<Geometry<F>> {
    let mean = params.means[i];
    let p_c = cam.camera_from_world(mean);
    let near: F = cast(f64::from(settings.near));
    // Written negated so a NaN depth is culled too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(p_c[2] > near) {
        return None;
    }
    let q = params.rotations[i];
    let q_len = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let qn = q.map(|v| v / q_len);
    let rot = rotation(qn);
    let ls = params.log_scales[i];
    let scale = ls.map(F::exp);
    // Explicit loops rather than nested `array::map` closures, which are not always inlined.
    let mut m = [[F::zero(); 3]; 3];
    let mut sigma = [[F::zero(); 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            m[r][c] = rot[r][c] * scale[c];
        }
    }
    for r in 0..3 {
        for c in 0..3 {
            sigma[r][c] = dot3(m[r], m[c]);
        }
    }
    let z = p_c[2];
    let lim = cast::<F>(1.3);
    let clamp_x = clamp_ratio(p_c[0] / z, lim * cam.tan_half_fov_x);
    let clamp_y = clamp_ratio(p_c[1] / z, lim * cam.tan_half_fov_y);
    let rx = clamp_x.unwrap_or(p_c[0] / z);
    let ry = clamp_y.unwrap_or(p_c[1] / z);
    let zero = F::zero();
    let j = [
        [cam.fx / z, zero, -cam.fx * rx / z],
        [zero, cam.fy / z, -cam.fy * ry / z],
    ];
    let w = &cam.rot;
    let mut t = [[zero; 3]; 2];
    let mut ts = [[zero; 3]; 2];
    for r in 0..2 {
        for c in 0..3 {
            t[r][c] = j[r][0] * w[0][c] + j[r][1] * w[1][c] + j[r][2] * w[2][c];
        }
    }
    for r in 0..2 {
        for c in 0..3 {
            ts[r][c] = dot3(t[r], [sigma[0][c], sigma[1][c], sigma[2][c]]);
        }
    }
    let low_pass: F = cast(f64::from(settings.dilation));
    let cov = [
        dot3(ts[0], t[0]) + low_pass,
        dot3(ts[0], t[1]),
        dot3(ts[1], t[1]) + low_pass,
    ];
    let det = cov[0] * cov[2] - cov[1] * cov[1];
    if det == zero || !det.is_finite() {
        return None;
    }
    let conic = [cov[2] / det, -cov[1] / det, cov[0] / det];
    let compensation = if settings.opacity_compensation {
        let det_raw = (cov[0] - low_pass) * (cov[2] - low_pass) - cov[1] * cov[1];
        (det_raw.max(zero) / det).sqrt()
    } else {
        F::one()
    };
    let mut axis = 0;
    for k in 1..3 {
        if ls[k] < ls[axis] {
            axis = k;
        }
    }
    let n_w = [rot[0][axis], rot[1][axis], rot[2][axis]];
    let n0 = cam.camera_from_world_vector(n_w);
    let sign = if dot3(n0, p_c) > zero {
        -F::one()
    } else {
        F::one()
    };
    let n_c = n0.map(|v| v * sign);
    let dist = -dot3(n_c, p_c);
    let v = [0, 1, 2].map(|k| mean[k] - cam.centre[k]);
    let dir_len = dot3(v, v).sqrt();
    let dir = v.map(|c| c / dir_len);
    let base = i * SH_COEFFS;
    let raw = sh::eval(settings.sh_degree, dir, &params.sh[base..base + SH_COEFFS]);
    let half: F = cast(0.5);
    Some(Geometry {
        p_c,
        qn,
        q_len,
        rot,
        scale,
        m,
        sigma,
        clamp_x,
        clamp_y,
        t,
        cov,
        det,
        compensation,
        conic,
        axis,
        sign,
        n_c,
        dist,
        dir,
        dir_len,
        color_raw: raw.map(|c| c + half),
    })
}

/// Projects surfel `i`.
fn project_one<F: Real>(
    i: usize,
    params: &SurfelParams<'_, F>,
    cam: &CameraF<F>,
    settings: &RenderSettings,
) -> Splat<F> {
    let Some(g) = geometry(i, params, cam, settings) else {
        return Splat {
            bbox: EMPTY_BOX,
            ..Splat::default()
        };
    };
    let half: F = cast(0.5);
    let mid = half * (g.cov[0] + g.cov[2]);
    let lambda = mid + (mid * mid - g.det).max(cast(0.1)).sqrt();
    let radius = (cast::<F>(3.0) * lambda.sqrt())
        .ceil()
        .to_u32()
        .unwrap_or(0);
    let z = g.p_c[2];
    let xy = [
        cam.fx * g.p_c[0] / z + cam.px,
        cam.fy * g.p_c[1] / z + cam.py,
    ];
    let tiles_x = cam.width.div_ceil(crate::render::TILE);
    let tiles_y = cam.height.div_ceil(crate::render::TILE);
    let [x0, x1, y0, y1] = tiles::tile_rect(xy, radius, tiles_x, tiles_y);
    if radius == 0 || (x1 - x0) * (y1 - y0) == 0 {
        return Splat {
            bbox: EMPTY_BOX,
            ..Splat::default()
        };
    }
    let opacity = sigmoid(params.opacity_logits[i]) * g.compensation;
    // alpha >= 1/255 needs d^T conic d <= k = 2 ln(255 o); the ellipse's x extent is sqrt(k cov_xx).
    let k = cast::<F>(2.0) * (cast::<F>(255.0) * opacity).ln();
    let bbox = if k > F::zero() {
        let margin = |v: F| v * cast(1.001) + cast(0.01);
        let ex = margin((k * g.cov[0]).sqrt());
        let ey = margin((k * g.cov[2]).sqrt());
        let lo = |v: F| v.ceil().to_i32().unwrap_or(i32::MIN).max(-1);
        let hi = |v: F| v.floor().to_i32().unwrap_or(i32::MAX).min(i32::MAX - 1);
        [
            lo(xy[0] - ex),
            hi(xy[0] + ex),
            lo(xy[1] - ey),
            hi(xy[1] + ey),
        ]
    } else {
        EMPTY_BOX
    };
    let color = g.color_raw.map(|c| c.max(F::zero()));
    Splat {
        xy,
        conic: g.conic,
        opacity,
        feat: [
            color[0], color[1], color[2], g.n_c[0], g.n_c[1], g.n_c[2], g.dist,
        ],
        depth: z,
        bbox,
        radius,
    }
}

/// Projects every surfel into `out` (resized), in parallel.
pub fn project_all<F: Real>(
    params: &SurfelParams<'_, F>,
    cam: &CameraF<F>,
    settings: &RenderSettings,
    out: &mut Vec<Splat<F>>,
) {
    let _span = tracing::trace_span!("splat_project").entered();
    out.clear();
    out.resize(params.count(), Splat::default());
    out.par_iter_mut()
        .enumerate()
        .with_min_len(1024)
        .for_each(|(i, s)| *s = project_one(i, params, cam, settings));
}

/// Backward of surfel `i` given its summed compositing gradient `g`; writes its parameter
/// gradients (`d_sh` is its `SH_COEFFS` slice, zeroed on entry).
#[allow(clippy::too_many_arguments)]
fn backward_one<F: Real>(
    i: usize,
    params: &SurfelParams<'_, F>,
    cam: &CameraF<F>,
    settings: &RenderSettings,
    g: &IsectGrad<F>,
    d_mean: &mut [F; 3],
    d_quat: &mut [F; 4],
    d_log_scale: &mut [F; 3],
    d_logit: &mut F,
    d_sh: &mut [[F; 3]],
) {
    let Some(geo) = geometry(i, params, cam, settings) else {
        return;
    };
    let zero = F::zero();
    let two: F = cast(2.0);
    let z = geo.p_c[2];
    let mut dp = [zero; 3];
    let mut dm = [zero; 3];
    // Colour: clamp at 0, SH, view direction.
    let d_color = [0, 1, 2].map(|c| {
        if geo.color_raw[c] < zero {
            zero
        } else {
            g.feat[c]
        }
    });
    let base = i * SH_COEFFS;
    let d_dir = sh::backward(
        settings.sh_degree,
        geo.dir,
        &params.sh[base..base + SH_COEFFS],
        d_color,
        d_sh,
    );
    let dd = dot3(geo.dir, d_dir);
    for k in 0..3 {
        dm[k] = (d_dir[k] - geo.dir[k] * dd) / geo.dir_len;
    }
    // Opacity: the splat's is o * compensation.
    let o = sigmoid(params.opacity_logits[i]);
    *d_logit = g.opacity * geo.compensation * o * (F::one() - o);
    // Normal and plane distance: dist = -(n_c . p_c), n_c = sign W n_w.
    let mut d_nc = [g.feat[3], g.feat[4], g.feat[5]];
    let d_dist = g.feat[6];
    for k in 0..3 {
        d_nc[k] = d_nc[k] - d_dist * geo.p_c[k];
        dp[k] = dp[k] - d_dist * geo.n_c[k];
    }
    let d_nw = cam.world_from_camera_vector(d_nc).map(|v| v * geo.sign);
    let mut d_rot = [[zero; 3]; 3];
    for r in 0..3 {
        d_rot[r][geo.axis] = d_nw[r];
    }
    // Mean in pixels.
    let [gx, gy] = g.xy;
    dp[0] = dp[0] + gx * cam.fx / z;
    dp[1] = dp[1] + gy * cam.fy / z;
    dp[2] = dp[2] - (gx * cam.fx * geo.p_c[0] + gy * cam.fy * geo.p_c[1]) / (z * z);
    // Conic from the 2D covariance.
    let [a, b, c] = geo.cov;
    let det2 = geo.det * geo.det;
    let [dca, dcb, dcc] = g.conic;
    let da = dca * (-c * c / det2) + dcb * (b * c / det2) + dcc * (-b * b / det2);
    let db = dca * (two * b * c / det2)
        + dcb * (-F::one() / geo.det - two * b * b / det2)
        + dcc * (two * a * b / det2);
    let dc = dca * (-b * b / det2) + dcb * (a * b / det2) + dcc * (-a * a / det2);
    let [da, db, dc] = if settings.opacity_compensation && geo.compensation > zero {
        // compensation^2 = det_raw / det with det_raw = (a - s)(c - s) - b^2, det = ac - b^2.
        let s: F = cast(f64::from(settings.dilation));
        let det_raw = (a - s) * (c - s) - b * b;
        let d_sq = g.opacity * o / (two * geo.compensation);
        [
            da + d_sq * ((c - s) / geo.det - det_raw * c / det2),
            db + d_sq * (two * b * (det_raw / det2 - F::one() / geo.det)),
            dc + d_sq * ((a - s) / geo.det - det_raw * a / det2),
        ]
    } else {
        [da, db, dc]
    };
    // cov2 = T Sigma T^T: with G = [[da, db/2], [db/2, dc]], dT = 2 G T Sigma, dSigma = T^T G T.
    let half: F = cast(0.5);
    let gm = [[da, half * db], [half * db, dc]];
    let t = &geo.t;
    let mut gt = [[zero; 3]; 2];
    for r in 0..2 {
        for k in 0..3 {
            gt[r][k] = gm[r][0] * t[0][k] + gm[r][1] * t[1][k];
        }
    }
    let mut d_t = [[zero; 3]; 2];
    for r in 0..2 {
        for k in 0..3 {
            let mut s = zero;
            for l in 0..3 {
                s = s + gt[r][l] * geo.sigma[l][k];
            }
            d_t[r][k] = two * s;
        }
    }
    let mut d_sigma = [[zero; 3]; 3];
    for r in 0..3 {
        for k in 0..3 {
            d_sigma[r][k] = t[0][r] * gt[0][k] + t[1][r] * gt[1][k];
        }
    }
    // T = J W -> dJ = dT W^T.
    let w = &cam.rot;
    let mut d_j = [[zero; 3]; 2];
    for r in 0..2 {
        for k in 0..3 {
            d_j[r][k] = dot3(d_t[r], w[k]);
        }
    }
    dp[2] = dp[2] - d_j[0][0] * cam.fx / (z * z) - d_j[1][1] * cam.fy / (z * z);
    // J02 = -fx rx / z with rx = x/z (free) or a clamped constant.
    match geo.clamp_x {
        None => {
            dp[0] = dp[0] - d_j[0][2] * cam.fx / (z * z);
            dp[2] = dp[2] + d_j[0][2] * two * cam.fx * geo.p_c[0] / (z * z * z);
        }
        Some(rx) => dp[2] = dp[2] + d_j[0][2] * cam.fx * rx / (z * z),
    }
    match geo.clamp_y {
        None => {
            dp[1] = dp[1] - d_j[1][2] * cam.fy / (z * z);
            dp[2] = dp[2] + d_j[1][2] * two * cam.fy * geo.p_c[1] / (z * z * z);
        }
        Some(ry) => dp[2] = dp[2] + d_j[1][2] * cam.fy * ry / (z * z),
    }
    // Sigma = M M^T (dSigma symmetric): dM = 2 dSigma M; M = R S.
    for r in 0..3 {
        for k in 0..3 {
            let mut s = zero;
            for l in 0..3 {
                s = s + d_sigma[r][l] * geo.m[l][k];
            }
            let d_mrk = two * s;
            d_rot[r][k] = d_rot[r][k] + d_mrk * geo.scale[k];
            d_log_scale[k] = d_log_scale[k] + d_mrk * geo.rot[r][k] * geo.scale[k];
        }
    }
    let d_qn = rotation_backward(geo.qn, &d_rot);
    let qd = geo.qn[0] * d_qn[0] + geo.qn[1] * d_qn[1] + geo.qn[2] * d_qn[2] + geo.qn[3] * d_qn[3];
    for k in 0..4 {
        d_quat[k] = (d_qn[k] - geo.qn[k] * qd) / geo.q_len;
    }
    let d_mw = cam.world_from_camera_vector(dp);
    for k in 0..3 {
        d_mean[k] = dm[k] + d_mw[k];
    }
}

/// Reduces the per-intersection gradients per surfel (in list order: deterministic) and runs the
/// projection backward of every surfel in parallel.
pub fn backward_all<F: Real>(
    params: &SurfelParams<'_, F>,
    cam: &CameraF<F>,
    settings: &RenderSettings,
    state: &RenderState<F>,
    isect: &[IsectGrad<F>],
    per_surfel: &mut Vec<IsectGrad<F>>,
    out: &mut SurfelGrads<F>,
) {
    let _span = tracing::trace_span!("splat_project_backward").entered();
    let n = params.count();
    per_surfel.clear();
    per_surfel.resize(n, IsectGrad::default());
    for (&s, g) in state.bins.surfel_from_isect.iter().zip(isect) {
        per_surfel[s as usize].add(g);
    }
    let sx: F = cast(0.5 * cam.width as f64);
    let sy: F = cast(0.5 * cam.height as f64);
    let SurfelGrads {
        means,
        rotations,
        log_scales,
        opacity_logits,
        sh,
        mean2d,
        mean2d_abs,
    } = out;
    means
        .par_iter_mut()
        .zip(rotations.par_iter_mut())
        .zip(log_scales.par_iter_mut())
        .zip(opacity_logits.par_iter_mut())
        .zip(sh.par_chunks_mut(SH_COEFFS))
        .zip(mean2d.par_iter_mut().zip(mean2d_abs.par_iter_mut()))
        .enumerate()
        .with_min_len(512)
        .for_each(|(i, (((((dm, dq), ds), dl), dsh), (m2, m2a)))| {
            let z = F::zero();
            // `out` is reused between calls: every entry is written, culled surfels' with 0.
            (*dm, *dq, *ds, *dl, *m2, *m2a) = ([z; 3], [z; 4], [z; 3], z, [z; 2], [z; 2]);
            dsh.fill([z; 3]);
            let g = &per_surfel[i];
            if state.splats[i].radius == 0 {
                return;
            }
            *m2 = [g.xy[0] * sx, g.xy[1] * sy];
            *m2a = [g.xy_abs[0] * sx, g.xy_abs[1] * sy];
            backward_one(i, params, cam, settings, g, dm, dq, ds, dl, dsh);
        });
}
