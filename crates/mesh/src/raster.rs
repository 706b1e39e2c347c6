//! Mesh rasteriser for a [`scene::Camera`]: per-pixel face id, camera-space depth, flat camera-
//! space face normal and per-face visibility, with the backward from depth and normal gradients
//! to vertex positions.
//!
//! Conventions (those of `scene::camera`): pixel (column i, row j) is sampled at its centre
//! `(i + 0.5, j + 0.5)` in continuous coordinates; depth is camera-space z. The depth at a pixel is
//! that of the point where the pixel's ray `r = ((u - cx)/fx, (v - cy)/fy, 1)` meets the face's
//! plane, `z = (n . p0) / (n . r)` with `n = (p1 - p0) x (p2 - p0)` in camera space: exactly the
//! perspective-correct barycentric interpolation of z, in a form with a simple derivative. The
//! normal is `n / |n|` (outward for counter-clockwise faces; not flipped toward the camera). No
//! face culling; faces with a vertex at `z <= near` are skipped (no clipping). Off-mesh pixels
//! have face [`NO_FACE`], depth 0 and normal 0. A pixel centre on a shared edge is covered by both
//! faces and the depth test keeps the nearer (the lower id on a tie), so the result does not depend
//! on thread count.
//!
//! Coverage is found in f64 in parallel over bands of rows (faces are binned per band first);
//! depth, normal and their backward are generic over the float type ([`shade`],
//! [`shade_backward`]) so the f64 chain test and the f32 training path share one code. Gradients
//! do not include the silhouette (coverage) term: faces are fixed per pixel.

use num_traits::Float;
use rayon::prelude::*;
use scene::Camera;

/// Face id of a pixel that sees no face.
pub const NO_FACE: u32 = u32::MAX;
/// Rows per parallel band.
const BAND_ROWS: usize = 8;

/// What one camera sees of a mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct RasterOutput {
    pub width: usize,
    pub height: usize,
    /// Row-major `height x width`.
    pub face_id: Vec<u32>,
    pub depth: Vec<f32>,
    pub normal: Vec<[f32; 3]>,
    /// Per face: whether it owns at least one pixel.
    pub face_visible: Vec<bool>,
}

/// Why a mesh cannot be rasterised.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RasterError {
    #[error("face {face} refers to vertex {vertex} of {count}")]
    BadIndex {
        face: usize,
        vertex: u32,
        count: usize,
    },
    #[error("{what} has {got} entries, expected {expected}")]
    LengthMismatch {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("near plane {0} must be finite and > 0")]
    BadNear(f64),
}

fn cst<T: Float>(x: f64) -> T {
    T::from(x).unwrap_or_else(T::zero)
}

fn sub<T: Float>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot<T: Float>(a: [T; 3], b: [T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross<T: Float>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `p_cam = R p + t` in type `T`.
pub fn camera_point<T: Float>(camera: &Camera, p: [T; 3]) -> [T; 3] {
    let r = camera.rotation.to_cols_array(); // column-major
    let t = camera.translation.to_array();
    [0, 1, 2].map(|row| {
        (0..3).fold(cst::<T>(t[row]), |acc, col| {
            acc + cst::<T>(r[col * 3 + row]) * p[col]
        })
    })
}

/// `R^T g` (the adjoint of [`camera_point`] for a gradient `g`).
fn world_gradient<T: Float>(camera: &Camera, g: [T; 3]) -> [T; 3] {
    let r = camera.rotation.to_cols_array();
    [0, 1, 2].map(|col| {
        (0..3).fold(T::zero(), |acc, row| {
            acc + cst::<T>(r[col * 3 + row]) * g[row]
        })
    })
}

/// Ray with z = 1 through the centre of pixel `(i, j)`.
fn pixel_ray<T: Float>(camera: &Camera, i: usize, j: usize) -> [T; 3] {
    [
        cst((i as f64 + 0.5 - camera.cx) / camera.fx),
        cst((j as f64 + 0.5 - camera.cy) / camera.fy),
        T::one(),
    ]
}

/// Depth and unit normal of the face `p` (camera space) along `ray`.
pub fn shade_pixel<T: Float>(p: [[T; 3]; 3], ray: [T; 3]) -> (T, [T; 3]) {
    let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
    let z = dot(n, p[0]) / dot(n, ray);
    let len = dot(n, n).sqrt();
    (z, n.map(|x| x / len))
}

/// Gradient w.r.t. the three camera-space vertices of `g_z z + g_n . normal` at one pixel.
pub fn shade_pixel_backward<T: Float>(
    p: [[T; 3]; 3],
    ray: [T; 3],
    g_z: T,
    g_n: [T; 3],
) -> [[T; 3]; 3] {
    let e1 = sub(p[1], p[0]);
    let e2 = sub(p[2], p[0]);
    let n = cross(e1, e2);
    let b = dot(n, ray);
    let z = dot(n, p[0]) / b;
    let len = dot(n, n).sqrt();
    let unit = n.map(|x| x / len);
    let proj = dot(unit, g_n);
    // dz/dn = (p0 - z r) / b; d unit/dn = (I - u u^T) / |n|.
    let gn = [0, 1, 2].map(|a| g_z * (p[0][a] - z * ray[a]) / b + (g_n[a] - unit[a] * proj) / len);
    let ge1 = cross(e2, gn);
    let ge2 = cross(gn, e1);
    let gp0_direct = n.map(|x| g_z * x / b);
    [[0, 1, 2].map(|a| gp0_direct[a] - ge1[a] - ge2[a]), ge1, ge2]
}

fn check_mesh(positions: usize, triangles: &[[u32; 3]]) -> Result<(), RasterError> {
    for (face, t) in triangles.iter().enumerate() {
        for &vertex in t {
            if vertex as usize >= positions {
                return Err(RasterError::BadIndex {
                    face,
                    vertex,
                    count: positions,
                });
            }
        }
    }
    Ok(())
}

/// Which face each pixel sees (the nearest covering face), row-major.
fn coverage(cam_pos: &[[f64; 3]], triangles: &[[u32; 3]], camera: &Camera, near: f64) -> Vec<u32> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let bands = h.div_ceil(BAND_ROWS);
    let mut binned: Vec<Vec<u32>> = vec![Vec::new(); bands];
    let mut screen = vec![[0.0f64; 2]; cam_pos.len()];
    for (s, p) in screen.iter_mut().zip(cam_pos) {
        *s = [
            camera.fx * p[0] / p[2] + camera.cx,
            camera.fy * p[1] / p[2] + camera.cy,
        ];
    }
    // Pixel-centre index range [lo, hi] covered by [a, b] in continuous coordinates.
    let range = |a: f64, b: f64, n: usize| -> Option<(usize, usize)> {
        let lo = (a - 0.5).ceil().max(0.0);
        let hi = (b - 0.5).floor().min(n as f64 - 1.0);
        (lo <= hi).then_some((lo as usize, hi as usize))
    };
    let mut boxes = vec![None; triangles.len()];
    for (f, t) in triangles.iter().enumerate() {
        // Written so that a NaN depth also counts as behind the near plane.
        if t.iter().any(|&v| {
            cam_pos[v as usize][2].partial_cmp(&near) != Some(std::cmp::Ordering::Greater)
        }) {
            continue;
        }
        let s = t.map(|v| screen[v as usize]);
        let (umin, umax) = (
            s[0][0].min(s[1][0]).min(s[2][0]),
            s[0][0].max(s[1][0]).max(s[2][0]),
        );
        let (vmin, vmax) = (
            s[0][1].min(s[1][1]).min(s[2][1]),
            s[0][1].max(s[1][1]).max(s[2][1]),
        );
        if let (Some(cols), Some(rows)) = (range(umin, umax, w), range(vmin, vmax, h)) {
            boxes[f] = Some((cols, rows));
            for band in binned
                .iter_mut()
                .take(rows.1 / BAND_ROWS + 1)
                .skip(rows.0 / BAND_ROWS)
            {
                band.push(f as u32);
            }
        }
    }
    let mut ids = vec![NO_FACE; w * h];
    ids.par_chunks_mut(BAND_ROWS * w)
        .zip(&binned)
        .enumerate()
        .for_each(|(band, (ids, faces))| {
            let row0 = band * BAND_ROWS;
            let mut depth = vec![f64::INFINITY; ids.len()];
            for &f in faces {
                let Some(((c0, c1), (r0, r1))) = boxes[f as usize] else {
                    continue;
                };
                let t = triangles[f as usize];
                let s = t.map(|v| screen[v as usize]);
                let p = t.map(|v| cam_pos[v as usize]);
                let area = (s[1][0] - s[0][0]) * (s[2][1] - s[0][1])
                    - (s[1][1] - s[0][1]) * (s[2][0] - s[0][0]);
                if area == 0.0 || !area.is_finite() {
                    continue;
                }
                let rows_here = r0.max(row0)..=r1.min(row0 + ids.len() / w - 1);
                for j in rows_here {
                    let y = j as f64 + 0.5;
                    for i in c0..=c1 {
                        let x = i as f64 + 0.5;
                        let e = |a: [f64; 2], b: [f64; 2]| {
                            (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
                        };
                        let w0 = e(s[1], s[2]) * area.signum();
                        let w1 = e(s[2], s[0]) * area.signum();
                        let w2 = e(s[0], s[1]) * area.signum();
                        if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                            continue;
                        }
                        let (z, _) = shade_pixel(p, pixel_ray::<f64>(camera, i, j));
                        let local = (j - row0) * w + i;
                        if z > 0.0 && (z < depth[local] || (z == depth[local] && f < ids[local])) {
                            depth[local] = z;
                            ids[local] = f;
                        }
                    }
                }
            }
        });
    ids
}

/// Depth and normal of every pixel for given face ids (generic; off-mesh pixels get zeros).
pub fn shade<T: Float + Send + Sync>(
    positions: &[[T; 3]],
    triangles: &[[u32; 3]],
    camera: &Camera,
    face_id: &[u32],
) -> (Vec<T>, Vec<[T; 3]>) {
    let w = camera.width as usize;
    let cam: Vec<[T; 3]> = positions.iter().map(|&p| camera_point(camera, p)).collect();
    face_id
        .par_iter()
        .enumerate()
        .map(|(n, &f)| {
            if f == NO_FACE {
                return (T::zero(), [T::zero(); 3]);
            }
            let p = triangles[f as usize].map(|v| cam[v as usize]);
            shade_pixel(p, pixel_ray(camera, n % w, n / w))
        })
        .unzip()
}

/// Gradient w.r.t. world vertex positions of `sum_px g_depth z + g_normal . normal` for given
/// face ids.
pub fn shade_backward<T: Float + Send + Sync>(
    positions: &[[T; 3]],
    triangles: &[[u32; 3]],
    camera: &Camera,
    face_id: &[u32],
    grad_depth: &[T],
    grad_normal: &[[T; 3]],
) -> Vec<[T; 3]> {
    let w = camera.width as usize;
    let cam: Vec<[T; 3]> = positions.iter().map(|&p| camera_point(camera, p)).collect();
    let per_pixel: Vec<[[T; 3]; 3]> = face_id
        .par_iter()
        .enumerate()
        .map(|(n, &f)| {
            if f == NO_FACE {
                return [[T::zero(); 3]; 3];
            }
            let p = triangles[f as usize].map(|v| cam[v as usize]);
            shade_pixel_backward(
                p,
                pixel_ray(camera, n % w, n / w),
                grad_depth[n],
                grad_normal[n],
            )
        })
        .collect();
    let mut grad_cam = vec![[T::zero(); 3]; positions.len()];
    for (&f, g) in face_id.iter().zip(&per_pixel) {
        if f == NO_FACE {
            continue;
        }
        for (c, &v) in triangles[f as usize].iter().enumerate() {
            let gv = &mut grad_cam[v as usize];
            for a in 0..3 {
                gv[a] = gv[a] + g[c][a];
            }
        }
    }
    grad_cam
        .into_iter()
        .map(|g| world_gradient(camera, g))
        .collect()
}

/// Rasterises a world-space mesh into `camera` (see the module docs); `near` is the near plane
/// (camera z) below which faces are dropped.
pub fn rasterize(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    camera: &Camera,
    near: f64,
) -> Result<RasterOutput, RasterError> {
    if !(near.is_finite() && near > 0.0) {
        return Err(RasterError::BadNear(near));
    }
    check_mesh(positions.len(), triangles)?;
    let _span = tracing::trace_span!("mesh_rasterize").entered();
    let world: Vec<[f64; 3]> = positions.iter().map(|p| p.map(f64::from)).collect();
    let cam: Vec<[f64; 3]> = world.iter().map(|&p| camera_point(camera, p)).collect();
    let face_id = coverage(&cam, triangles, camera, near);
    let (depth, normal) = shade(&world, triangles, camera, &face_id);
    let mut face_visible = vec![false; triangles.len()];
    for &f in &face_id {
        if f != NO_FACE {
            face_visible[f as usize] = true;
        }
    }
    Ok(RasterOutput {
        width: camera.width as usize,
        height: camera.height as usize,
        depth: depth.into_iter().map(|z| z as f32).collect(),
        normal: normal.into_iter().map(|n| n.map(|x| x as f32)).collect(),
        face_id,
        face_visible,
    })
}

/// Backward of [`rasterize`]: `dL/dpositions` (world) from `dL/ddepth` and `dL/dnormal` per pixel.
pub fn rasterize_backward(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    camera: &Camera,
    raster: &RasterOutput,
    grad_depth: &[f32],
    grad_normal: &[[f32; 3]],
) -> Result<Vec<[f32; 3]>, RasterError> {
    check_mesh(positions.len(), triangles)?;
    let n = raster.face_id.len();
    for (what, got) in [
        ("depth gradient", grad_depth.len()),
        ("normal gradient", grad_normal.len()),
    ] {
        if got != n {
            return Err(RasterError::LengthMismatch {
                what,
                expected: n,
                got,
            });
        }
    }
    if let Some(&f) = raster
        .face_id
        .iter()
        .find(|&&f| f != NO_FACE && f as usize >= triangles.len())
    {
        return Err(RasterError::BadIndex {
            face: f as usize,
            vertex: 0,
            count: positions.len(),
        });
    }
    let _span = tracing::trace_span!("mesh_rasterize_backward").entered();
    let world: Vec<[f64; 3]> = positions.iter().map(|p| p.map(f64::from)).collect();
    let gd: Vec<f64> = grad_depth.iter().map(|&x| f64::from(x)).collect();
    let gn: Vec<[f64; 3]> = grad_normal.iter().map(|g| g.map(f64::from)).collect();
    let g = shade_backward(&world, triangles, camera, &raster.face_id, &gd, &gn);
    Ok(g.into_iter().map(|v| v.map(|x| x as f32)).collect())
}
