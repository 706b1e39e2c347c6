//! The mesh panels of one view: the final mesh shaded with the project's mesh rasteriser
//! (`mesh::raster`, the one stage 2 trains through), and the same mesh coloured by each
//! vertex's signed distance to the ground truth.
//!
//! Shading is a headlight: brightness is the cosine between the face normal and the pixel's ray.
//! Faces seen from behind (the rasteriser does not cull; a hole or an inverted face shows the
//! inside) are tinted orange so that they stand out. The error colouring interpolates the vertex
//! distances with the pixel's barycentric coordinates on its face (computed from the hit point
//! `depth * ray`), through the blue-white-red map saturating at `scale`, and keeps a little of
//! the shading so the shape stays readable.

use super::picture::{diverging, shaded, Picture};
use glam::DVec3;
use mesh::raster::{camera_point, rasterize, NO_FACE};
use mesh::Mesh;
use scene::Camera;

/// Clay colour of front faces.
const FRONT: [f32; 3] = [0.85, 0.83, 0.78];
/// Colour of faces seen from behind.
const BACK: [f32; 3] = [0.95, 0.55, 0.15];
const WHITE: [f32; 3] = [1.0; 3];

/// `mesh` shaded from `camera`.
pub fn shaded_mesh(mesh: &Mesh, camera: &Camera) -> anyhow::Result<Picture> {
    paint(mesh, camera, |_, _, facing| {
        if facing >= 0.0 {
            shaded(FRONT, 0.2 + 0.8 * facing)
        } else {
            shaded(BACK, 0.3 + 0.7 * -facing)
        }
    })
}

/// `mesh` from `camera`, coloured by `vertex_distance` (signed, negative inside) on the
/// diverging map saturating at `scale`.
pub fn error_mesh(
    mesh: &Mesh,
    vertex_distance: &[f64],
    scale: f64,
    camera: &Camera,
) -> anyhow::Result<Picture> {
    anyhow::ensure!(
        vertex_distance.len() == mesh.positions.len(),
        "{} vertex distances for {} vertices",
        vertex_distance.len(),
        mesh.positions.len()
    );
    paint(mesh, camera, |face, weights, facing| {
        let t = mesh.triangles[face];
        let d: f64 = (0..3)
            .map(|k| weights[k] * vertex_distance[t[k] as usize])
            .sum();
        shaded(diverging((d / scale) as f32), 0.55 + 0.45 * facing.abs())
    })
}

/// Rasterises `mesh` into `camera` and colours each covered pixel by
/// `colour(face, barycentric weights, facing)`, where `facing` is the cosine between the face's
/// outward normal and the direction to the camera (negative: seen from behind); white elsewhere.
fn paint(
    mesh: &Mesh,
    camera: &Camera,
    colour: impl Fn(usize, [f64; 3], f32) -> [f32; 3],
) -> anyhow::Result<Picture> {
    let raster = rasterize(
        &mesh.positions,
        &mesh.triangles,
        camera,
        train::stage2::coevolution::MESH_NEAR,
    )?;
    let cam: Vec<DVec3> = mesh
        .positions
        .iter()
        .map(|p| DVec3::from_array(camera_point(camera, p.map(f64::from))))
        .collect();
    let w = raster.width;
    Ok(Picture::from_fn(camera.width, camera.height, |n| {
        let face = raster.face_id[n];
        if face == NO_FACE {
            return WHITE;
        }
        let ray = DVec3::new(
            ((n % w) as f64 + 0.5 - camera.cx) / camera.fx,
            ((n / w) as f64 + 0.5 - camera.cy) / camera.fy,
            1.0,
        );
        let normal = DVec3::from_array(raster.normal[n].map(f64::from));
        let facing = -normal.dot(ray.normalize()) as f32;
        let corners = mesh.triangles[face as usize].map(|v| cam[v as usize]);
        let weights = barycentric(corners, ray * f64::from(raster.depth[n]));
        colour(face as usize, weights, facing)
    }))
}

/// Barycentric coordinates of `p` (on the plane of the triangle) in the triangle `t`; equal
/// weights for a degenerate triangle.
fn barycentric(t: [DVec3; 3], p: DVec3) -> [f64; 3] {
    let (e1, e2, ep) = (t[1] - t[0], t[2] - t[0], p - t[0]);
    let (d11, d12, d22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
    let (dp1, dp2) = (ep.dot(e1), ep.dot(e2));
    let det = d11 * d22 - d12 * d12;
    if det.abs() <= f64::EPSILON * d11 * d22 {
        return [1.0 / 3.0; 3];
    }
    let b1 = (d22 * dp1 - d12 * dp2) / det;
    let b2 = (d11 * dp2 - d12 * dp1) / det;
    [1.0 - b1 - b2, b1, b2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    #[test]
    fn barycentric_weights_of_a_report_pixel_recover_the_point() {
        let t = [
            DVec3::new(0.0, 0.0, 2.0),
            DVec3::new(1.0, 0.0, 2.5),
            DVec3::new(0.0, 1.0, 3.0),
        ];
        let w = [0.2, 0.3, 0.5];
        let p = t[0] * w[0] + t[1] * w[1] + t[2] * w[2];
        let got = barycentric(t, p);
        assert!((0..3).all(|k| (got[k] - w[k]).abs() < 1e-12), "{got:?}");
    }

    #[test]
    fn a_cube_in_front_of_the_camera_is_shaded_and_coloured_where_it_is_seen() {
        let camera = Camera::new(
            "front",
            32,
            32,
            40.0,
            40.0,
            16.0,
            16.0,
            DMat3::IDENTITY,
            DVec3::new(0.0, 0.0, 3.0),
        )
        .expect("camera");
        let cube = Mesh::cuboid([-0.5; 3], [0.5; 3]);
        let shaded = shaded_mesh(&cube, &camera).expect("shaded");
        let centre = (16 * 32 + 16) * 3;
        assert!(shaded.rgb[centre..centre + 3]
            .iter()
            .all(|&c| c > 150 && c < 255));
        assert_eq!(&shaded.rgb[..3], &[255, 255, 255], "corner is background");
        // Every vertex 0.1 outside: the seen face is red (more red than blue).
        let outside = vec![0.1; cube.positions.len()];
        let coloured = error_mesh(&cube, &outside, 0.1, &camera).expect("coloured");
        let px = &coloured.rgb[centre..centre + 3];
        assert!(px[0] > px[2] + 50, "{px:?}");
    }
}
