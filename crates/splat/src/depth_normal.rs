//! `depth_normal`: the normal of the back-projected plane-depth map (PGSR's `depth_to_normal`),
//! forward and backward.
//!
//! Each pixel is lifted to `P = depth * r` with the same pixel-centre rays as the plane depth
//! (`CameraF::pixel_ray`), in camera space. For interior pixels the normal is
//! `normalize(cross(P(x, y+1) - P(x, y-1), P(x+1, y) - P(x-1, y)))` (bottom-top cross right-left,
//! PGSR's order), which faces the camera like the rendered normals; border pixels get 0;
//! normalisation divides by `max(|c|, 1e-12)` as `torch.nn.functional.normalize`. The multiplication
//! by the detached rendered alpha (ALGORITHM.md) is left to the caller: it is a constant factor.

use crate::camera_f::{cast, CameraF};
use crate::render::RenderError;
use crate::Real;
use rayon::prelude::*;

/// Floor of the cross product's length in the normalisation.
pub const EPS: f64 = 1e-12;

fn check(name: &'static str, got: usize, expected: usize) -> Result<(), RenderError> {
    if got == expected {
        Ok(())
    } else {
        Err(RenderError::GradientSize {
            name,
            got,
            expected,
        })
    }
}

fn point<F: Real>(depth: &[F], cam: &CameraF<F>, x: usize, y: usize) -> [F; 3] {
    let d = depth[y * cam.width + x];
    let r = cam.pixel_ray(x, y);
    [d * r[0], d * r[1], d]
}

fn sub<F: Real>(a: [F; 3], b: [F; 3]) -> [F; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross<F: Real>(a: [F; 3], b: [F; 3]) -> [F; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The two difference vectors (vertical, horizontal) at interior pixel (x, y).
fn diffs<F: Real>(depth: &[F], cam: &CameraF<F>, x: usize, y: usize) -> ([F; 3], [F; 3]) {
    let a = sub(point(depth, cam, x, y + 1), point(depth, cam, x, y - 1));
    let b = sub(point(depth, cam, x + 1, y), point(depth, cam, x - 1, y));
    (a, b)
}

/// Normal map (H x W x 3, row-major) of a plane-depth map (H x W).
pub fn depth_normal<F: Real>(depth: &[F], cam: &CameraF<F>) -> Result<Vec<F>, RenderError> {
    let mut out = Vec::new();
    depth_normal_into(depth, cam, &mut out)?;
    Ok(out)
}

/// [`depth_normal`] into `out` (resized; its buffer reused between calls).
pub fn depth_normal_into<F: Real>(
    depth: &[F],
    cam: &CameraF<F>,
    out: &mut Vec<F>,
) -> Result<(), RenderError> {
    let (w, h) = (cam.width, cam.height);
    check("depth", depth.len(), w * h)?;
    out.resize(3 * w * h, F::zero());
    if w == 0 {
        return Ok(());
    }
    out.par_chunks_mut(3 * w).enumerate().for_each(|(y, row)| {
        if y == 0 || y + 1 >= h {
            row.fill(F::zero());
            return;
        }
        for x in [0, w - 1] {
            row[3 * x..3 * x + 3].fill(F::zero());
        }
        for x in 1..w.saturating_sub(1) {
            let (a, b) = diffs(depth, cam, x, y);
            let c = cross(a, b);
            let len = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
                .sqrt()
                .max(cast(EPS));
            for k in 0..3 {
                row[3 * x + k] = c[k] / len;
            }
        }
    });
    Ok(())
}

/// Backward of [`depth_normal`]: `dL/d depth` (H x W) for `d_normal` (H x W x 3).
pub fn depth_normal_backward<F: Real>(
    depth: &[F],
    cam: &CameraF<F>,
    d_normal: &[F],
) -> Result<Vec<F>, RenderError> {
    let mut out = Vec::new();
    depth_normal_backward_into(depth, cam, d_normal, &mut Vec::new(), &mut out)?;
    Ok(out)
}

/// Per pixel, the gradients of its vertical and horizontal difference vectors
/// ([`depth_normal_backward_into`]'s scratch).
pub type DifferenceGrads<F> = Vec<[[F; 3]; 2]>;

/// [`depth_normal_backward`] into `out` (resized), with `dab` a scratch buffer; both reused
/// between calls.
pub fn depth_normal_backward_into<F: Real>(
    depth: &[F],
    cam: &CameraF<F>,
    d_normal: &[F],
    dab: &mut DifferenceGrads<F>,
    out: &mut Vec<F>,
) -> Result<(), RenderError> {
    let (w, h) = (cam.width, cam.height);
    check("depth", depth.len(), w * h)?;
    check("d_normal", d_normal.len(), 3 * w * h)?;
    let zero = F::zero();
    // Per interior pixel: gradients of its vertical (a) and horizontal (b) difference vectors;
    // zero on the border.
    dab.resize(w * h, [[zero; 3]; 2]);
    out.resize(w * h, zero);
    if w == 0 {
        return Ok(());
    }
    dab.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        if y == 0 || y + 1 >= h {
            row.fill([[zero; 3]; 2]);
            return;
        }
        row[0] = [[zero; 3]; 2];
        row[w - 1] = [[zero; 3]; 2];
        for x in 1..w.saturating_sub(1) {
            let (a, b) = diffs(depth, cam, x, y);
            let c = cross(a, b);
            let norm = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
            let p = y * w + x;
            let g = [d_normal[3 * p], d_normal[3 * p + 1], d_normal[3 * p + 2]];
            let dc = if norm > cast(EPS) {
                let n = c.map(|v| v / norm);
                let gn = g[0] * n[0] + g[1] * n[1] + g[2] * n[2];
                [0, 1, 2].map(|k| (g[k] - n[k] * gn) / norm)
            } else {
                g.map(|v| v / cast(EPS))
            };
            // c = a x b: dL/da = b x dc, dL/db = dc x a.
            row[x] = [cross(b, dc), cross(dc, a)];
        }
    });
    let dab = &dab[..];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            // P(x, y) enters a of (x, y-1) with +, a of (x, y+1) with -, b of (x-1, y) with +,
            // b of (x+1, y) with -.
            let mut dp = [zero; 3];
            let mut add = |v: [F; 3], s: F| {
                for k in 0..3 {
                    dp[k] = dp[k] + s * v[k];
                }
            };
            if y >= 1 {
                add(dab[(y - 1) * w + x][0], F::one());
            }
            if y + 1 < h {
                add(dab[(y + 1) * w + x][0], -F::one());
            }
            if x >= 1 {
                add(dab[y * w + x - 1][1], F::one());
            }
            if x + 1 < w {
                add(dab[y * w + x + 1][1], -F::one());
            }
            let r = cam.pixel_ray(x, y);
            *o = dp[0] * r[0] + dp[1] * r[1] + dp[2];
        }
    });
    Ok(())
}
