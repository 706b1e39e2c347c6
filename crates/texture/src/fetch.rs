//! The texel fetch of one view: which texels each pixel reads and with which weights.
//!
//! For a fixed mesh and camera this is a sparse linear map from texels to pixels, so it is built
//! once per view ([`view_fetch`]) and then applied forward ([`render`]) and transposed
//! ([`render_backward`]) as often as the optimiser needs. Per pixel: the mesh rasteriser
//! (`mesh::raster::rasterize`, pixel centres, depth test) gives the visible face; the pixel's ray
//! meets the face's plane at a point whose barycentrics (perspective-correct by construction:
//! they are computed in camera space, in f64) interpolate the corner UVs; the UV is sampled
//! bilinearly with texel centres at half-integer coordinates and clamp-to-edge addressing. The
//! 2 x 2 footprint is stored as its top-left texel and two fractions (12 bytes per pixel), plus
//! the cosine between the ray and the face normal, which weights the initial bake, and whether
//! the pixel is on an edge (silhouette or depth discontinuity), where the bake and the loss
//! ignore it.
//!
//! Images and textures are HWC interleaved RGB (`data[(y * width + x) * 3 + c]`). [`render`] and
//! [`render_backward`] are generic over the float type: f32 for the optimiser, f64 for the
//! finite-difference test.

use crate::atlas::Atlas;
use crate::TextureError;
use mesh::raster::{camera_point, rasterize, NO_FACE};
use num_traits::Float;
use rayon::prelude::*;
use scene::Camera;

/// A square RGB texture, row-major HWC, values nominally in [0, 1].
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub size: u32,
    pub data: Vec<f32>,
}

impl Texture {
    /// A texture filled with one colour.
    pub fn filled(size: u32, rgb: [f32; 3]) -> Self {
        let n = size as usize * size as usize;
        Self {
            size,
            data: rgb.iter().copied().cycle().take(3 * n).collect(),
        }
    }

    /// The texture as 8-bit RGB (clamped, rounded).
    pub fn to_8bit(&self) -> Vec<u8> {
        to_8bit(&self.data)
    }
}

/// `[0, 1]` floats to 8-bit values (clamped, rounded to nearest).
pub fn to_8bit(values: &[f32]) -> Vec<u8> {
    values
        .iter()
        .map(|&c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect()
}

/// The texel fetch of one view (see the module docs). Entries are in increasing pixel order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ViewFetch {
    pub width: usize,
    pub height: usize,
    /// Texture side the footprints index into.
    pub size: u32,
    /// Row-major index of each covered pixel.
    pub pixel: Vec<u32>,
    /// Top-left texel `y0 * size + x0` of each pixel's 2 x 2 footprint.
    pub texel: Vec<u32>,
    /// Bilinear fractions `(fx, fy)` inside the footprint.
    pub frac: Vec<[f32; 2]>,
    /// `|cos|` of the angle between the pixel's ray and the face normal.
    pub cosine: Vec<f32>,
    /// Whether the pixel lies on an edge of the view: a 4-neighbour sees no face or a surface at
    /// a clearly different depth. Such pixels mix surfaces (or surface and background), which a
    /// renderer sampling pixel centres cannot express, so the bake and the loss skip them.
    pub edge: Vec<bool>,
}

impl ViewFetch {
    /// Number of covered pixels.
    pub fn len(&self) -> usize {
        self.pixel.len()
    }

    /// Whether no pixel sees the mesh.
    pub fn is_empty(&self) -> bool {
        self.pixel.is_empty()
    }

    /// The four texels of entry `k` and their bilinear weights.
    pub fn footprint(&self, k: usize) -> ([usize; 4], [f32; 4]) {
        let t = self.texel[k] as usize;
        let s = self.size as usize;
        let [fx, fy] = self.frac[k];
        (
            [t, t + 1, t + s, t + s + 1],
            [
                (1.0 - fx) * (1.0 - fy),
                fx * (1.0 - fy),
                (1.0 - fx) * fy,
                fx * fy,
            ],
        )
    }
}

/// Relative depth difference between 4-neighbours that marks a depth discontinuity.
const EDGE_DEPTH_JUMP: f32 = 0.03;

/// Top-left texel and fraction along one axis for texel coordinate `u` (clamp to edge).
fn axis(u: f64, size: u32) -> (u32, f32) {
    let x = u - 0.5;
    let last = f64::from(size - 1);
    if x.is_nan() || x <= 0.0 {
        (0, 0.0)
    } else if x >= last {
        (size - 2, 1.0)
    } else {
        let x0 = x.floor();
        (x0 as u32, (x - x0) as f32)
    }
}

/// Bilinear footprint (top-left texel, fractions) of texel coordinates `uv`.
pub fn footprint_at(uv: [f64; 2], size: u32) -> (u32, [f32; 2]) {
    let (x0, fx) = axis(uv[0], size);
    let (y0, fy) = axis(uv[1], size);
    (y0 * size + x0, [fx, fy])
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Barycentrics of the point where `ray` (camera space, from the origin) meets the plane of the
/// camera-space triangle `p`, clamped into the triangle, and `|cos|` of the incidence angle.
pub fn ray_barycentrics(p: [[f64; 3]; 3], ray: [f64; 3]) -> ([f64; 3], f64) {
    let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
    let nn = dot(n, n);
    let nr = dot(n, ray);
    if nn == 0.0 || nr == 0.0 || !(nn.is_finite() && nr.is_finite()) {
        return ([1.0 / 3.0; 3], 0.0);
    }
    let x = ray.map(|r| r * dot(n, p[0]) / nr);
    let b0 = dot(n, cross(sub(p[1], x), sub(p[2], x))) / nn;
    let b1 = dot(n, cross(sub(p[2], x), sub(p[0], x))) / nn;
    let b = [b0, b1, 1.0 - b0 - b1].map(|v| v.clamp(0.0, 1.0));
    let total = b[0] + b[1] + b[2];
    let cosine = (nr / (nn.sqrt() * dot(ray, ray).sqrt())).abs();
    (b.map(|v| v / total), cosine)
}

/// Builds the texel fetch of `camera`'s view of the mesh with `atlas` (see the module docs);
/// faces with a vertex nearer than `near` (camera z) are dropped, as the rasteriser does.
pub fn view_fetch(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    atlas: &Atlas,
    camera: &Camera,
    near: f64,
) -> Result<ViewFetch, TextureError> {
    crate::atlas::check_mesh(positions, triangles)?;
    if atlas.face_uv.len() != triangles.len() {
        return Err(TextureError::EmptyAtlas);
    }
    let raster = rasterize(positions, triangles, camera, near)?;
    let _span = tracing::trace_span!("texel_fetch").entered();
    let cam: Vec<[f64; 3]> = positions
        .iter()
        .map(|p| camera_point(camera, p.map(f64::from)))
        .collect();
    let (w, h) = (raster.width, raster.height);
    let size = atlas.size;
    let depth = &raster.depth;
    let ids = &raster.face_id;
    let is_edge = |n: usize| {
        let (i, j) = (n % w, n / w);
        let z = depth[n];
        let mut neighbours = [None; 4];
        if i > 0 {
            neighbours[0] = Some(n - 1);
        }
        if i + 1 < w {
            neighbours[1] = Some(n + 1);
        }
        if j > 0 {
            neighbours[2] = Some(n - w);
        }
        if j + 1 < h {
            neighbours[3] = Some(n + w);
        }
        neighbours.iter().any(|m| match *m {
            None => false,
            Some(m) => ids[m] == NO_FACE || (depth[m] - z).abs() > EDGE_DEPTH_JUMP * z,
        })
    };
    let entries: Vec<(u32, u32, [f32; 2], f32, bool)> = raster
        .face_id
        .par_iter()
        .enumerate()
        .filter(|(_, &f)| f != NO_FACE)
        .map(|(n, &f)| {
            let (i, j) = (n % w, n / w);
            let ray = [
                (i as f64 + 0.5 - camera.cx) / camera.fx,
                (j as f64 + 0.5 - camera.cy) / camera.fy,
                1.0,
            ];
            let p = triangles[f as usize].map(|v| cam[v as usize]);
            let (b, cosine) = ray_barycentrics(p, ray);
            let uvs = atlas.face_uvs(f as usize);
            let uv = [0, 1].map(|a| (0..3).map(|k| b[k] * f64::from(uvs[k][a])).sum::<f64>());
            let (texel, frac) = footprint_at(uv, size);
            (n as u32, texel, frac, cosine as f32, is_edge(n))
        })
        .collect();
    let mut fetch = ViewFetch {
        width: w,
        height: raster.height,
        size,
        pixel: Vec::with_capacity(entries.len()),
        texel: Vec::with_capacity(entries.len()),
        frac: Vec::with_capacity(entries.len()),
        cosine: Vec::with_capacity(entries.len()),
        edge: Vec::with_capacity(entries.len()),
    };
    for (p, t, f, c, e) in entries {
        fetch.pixel.push(p);
        fetch.texel.push(t);
        fetch.frac.push(f);
        fetch.cosine.push(c);
        fetch.edge.push(e);
    }
    Ok(fetch)
}

fn cst<T: Float>(x: f32) -> T {
    T::from(x).unwrap_or_else(T::zero)
}

/// Renders the view: `out` (HWC, `width * height * 3`) gets `background` where no face is seen
/// and the bilinear texel fetch elsewhere. `texture` is HWC `size * size * 3`.
pub fn render<T: Float + Send + Sync>(
    fetch: &ViewFetch,
    texture: &[T],
    background: [T; 3],
    out: &mut [T],
) {
    let colours: Vec<[T; 3]> = (0..fetch.len())
        .into_par_iter()
        .map(|k| {
            let (texels, weights) = fetch.footprint(k);
            let mut c = [T::zero(); 3];
            for (&t, &wt) in texels.iter().zip(&weights) {
                let wt = cst::<T>(wt);
                for ch in 0..3 {
                    c[ch] = c[ch] + wt * texture[3 * t + ch];
                }
            }
            c
        })
        .collect();
    for px in out.chunks_exact_mut(3) {
        px.copy_from_slice(&background);
    }
    for (&p, c) in fetch.pixel.iter().zip(&colours) {
        let p = p as usize;
        out[3 * p..3 * p + 3].copy_from_slice(c);
    }
}

/// Backward of [`render`]: adds `dL/dtexture` for the image gradient `grad_image` (HWC) into
/// `grad_texture`. Sequential in pixel order, so the sums do not depend on the thread count.
pub fn render_backward<T: Float>(fetch: &ViewFetch, grad_image: &[T], grad_texture: &mut [T]) {
    for k in 0..fetch.len() {
        let p = fetch.pixel[k] as usize;
        let g = &grad_image[3 * p..3 * p + 3];
        let (texels, weights) = fetch.footprint(k);
        for (&t, &wt) in texels.iter().zip(&weights) {
            let wt = cst::<T>(wt);
            for ch in 0..3 {
                grad_texture[3 * t + ch] = grad_texture[3 * t + ch] + wt * g[ch];
            }
        }
    }
}

/// The texels the non-edge pixels of a view read (each 2 x 2 footprint), sorted and
/// deduplicated.
pub fn touched_texels(fetch: &ViewFetch) -> Vec<u32> {
    let mut texels: Vec<u32> = (0..fetch.len())
        .filter(|&k| !fetch.edge[k])
        .flat_map(|k| fetch.footprint(k).0.map(|t| t as u32))
        .collect();
    texels.par_sort_unstable();
    texels.dedup();
    texels
}
