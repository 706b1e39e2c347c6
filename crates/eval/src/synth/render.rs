//! Exact CPU ray casting of one view: rays through pixel centres (plus an `aa x aa` stratified
//! grid of sub-pixel rays for coverage), rows in parallel. Colour is the mean shaded albedo of
//! the sub-rays that hit (straight, not premultiplied, alpha), alpha the share that hit, depth the
//! camera-space z of the centre ray (0 where it misses).

use super::appearance::Appearance;
use super::bvh::Bvh;
use mesh::Mesh;
use rayon::prelude::*;
use scene::Camera;

/// A rendered view: RGBA interleaved in [0, 1] and camera-space depth, row-major.
pub struct RenderedView {
    pub rgba: Vec<f32>,
    pub depth: Vec<f32>,
}

/// Renders `camera`'s view of `mesh` with `aa * aa` rays per pixel for colour and coverage;
/// `appearance` gives each face its material.
pub fn render_view(
    bvh: &Bvh,
    mesh: &Mesh,
    appearance: &Appearance,
    camera: &Camera,
    aa: u32,
) -> RenderedView {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut rgba = vec![0.0f32; w * h * 4];
    let mut depth = vec![0.0f32; w * h];
    let origin = camera.centre().to_array();
    let r_t = camera.rotation.transpose();
    let aa = aa.max(1);
    let ray = |u: f64, v: f64| -> ([f64; 3], Option<super::bvh::Hit>) {
        let d = (r_t * camera.ray_camera(u, v)).to_array();
        (d, bvh.intersect(origin, d, 1e-9, f64::INFINITY))
    };
    rgba.par_chunks_mut(w * 4)
        .zip(depth.par_chunks_mut(w))
        .enumerate()
        .for_each(|(j, (row, drow))| {
            for i in 0..w {
                // Depth: the centre ray; its direction has camera z = 1, so t is the depth.
                let [cu, cv] = Camera::pixel_centre(i as u32, j as u32);
                if let (_, Some(hit)) = ray(cu, cv) {
                    drow[i] = hit.t as f32;
                }
                let mut sum = [0.0; 3];
                let mut hits = 0u32;
                for sy in 0..aa {
                    for sx in 0..aa {
                        let u = i as f64 + (f64::from(sx) + 0.5) / f64::from(aa);
                        let v = j as f64 + (f64::from(sy) + 0.5) / f64::from(aa);
                        if let (d, Some(hit)) = ray(u, v) {
                            let p = std::array::from_fn(|k| origin[k] + hit.t * d[k]);
                            let c = appearance.colour(mesh, hit.face as usize, hit.u, hit.v, p);
                            sum = std::array::from_fn(|k| sum[k] + c[k]);
                            hits += 1;
                        }
                    }
                }
                if hits > 0 {
                    let px = &mut row[i * 4..i * 4 + 4];
                    for k in 0..3 {
                        px[k] = (sum[k] / f64::from(hits)) as f32;
                    }
                    px[3] = hits as f32 / (aa * aa) as f32;
                }
            }
        });
    RenderedView { rgba, depth }
}
