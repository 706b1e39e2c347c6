//! TSDF tests: exact depth maps of analytic shapes fused from many views must give a closed mesh
//! within a voxel of the true surface, with the right colours; frame checks and masking.

use super::*;
use crate::cleanup::{connected_components, edge_manifold_report};
use glam::{DMat3, DVec3};
use scene::Camera;

/// Camera at `centre` looking at the origin, `size` x `size` pixels, horizontal FOV 50 degrees.
pub(crate) fn look_at(centre: DVec3, size: u32) -> Camera {
    let z = (-centre).normalize();
    let up = if z.z.abs() > 0.9 { DVec3::X } else { DVec3::Z };
    let x = z.cross(up).normalize();
    let y = z.cross(x);
    let rotation = DMat3::from_cols(x, y, z).transpose();
    let f = f64::from(size) / (2.0 * 25f64.to_radians().tan());
    let half = f64::from(size) / 2.0;
    Camera::new(
        "v",
        size,
        size,
        f,
        f,
        half,
        half,
        rotation,
        -(rotation * centre),
    )
    .expect("valid camera")
}

/// `n` camera centres spread over a sphere of radius `r` (Fibonacci lattice).
pub(crate) fn ring(n: usize, r: f64) -> Vec<DVec3> {
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let phi = i as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
            let s = (1.0 - z * z).sqrt();
            DVec3::new(s * phi.cos(), s * phi.sin(), z) * r
        })
        .collect()
}

/// Renders camera-space depth and colour of a shape given by its ray intersection
/// (`hit(origin, dir) -> ray parameter`), colour `(p + 1) / 2` of the hit point.
pub(crate) fn render(
    cam: &Camera,
    hit: &dyn Fn(DVec3, DVec3) -> Option<f64>,
) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (cam.width, cam.height);
    let mut depth = Vec::with_capacity((w * h) as usize);
    let mut color = Vec::with_capacity(3 * (w * h) as usize);
    let o = cam.centre();
    for j in 0..h {
        for i in 0..w {
            let [u, v] = Camera::pixel_centre(i, j);
            // World direction of the camera ray with camera z = 1: the ray parameter is the depth.
            let d = cam.rotation.transpose() * cam.ray_camera(u, v);
            match hit(o, d) {
                Some(s) => {
                    depth.push(s as f32);
                    let p = o + d * s;
                    color.extend([p.x, p.y, p.z].map(|x| ((x + 1.0) / 2.0) as f32));
                }
                None => {
                    depth.push(0.0);
                    color.extend([0.0; 3]);
                }
            }
        }
    }
    (depth, color)
}

pub(crate) fn sphere_hit(o: DVec3, d: DVec3) -> Option<f64> {
    let (a, b, c) = (d.dot(d), 2.0 * o.dot(d), o.dot(o) - 1.0);
    let disc = b * b - 4.0 * a * c;
    (disc >= 0.0)
        .then(|| (-b - disc.sqrt()) / (2.0 * a))
        .filter(|&s| s > 0.0)
}

fn box_hit(half: f64) -> impl Fn(DVec3, DVec3) -> Option<f64> {
    move |o, d| {
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for a in 0..3 {
            let (lo, hi) = ((-half - o[a]) / d[a], (half - o[a]) / d[a]);
            t0 = t0.max(lo.min(hi));
            t1 = t1.min(lo.max(hi));
        }
        (t0 <= t1 && t0 > 0.0).then_some(t0)
    }
}

fn fuse(
    hit: &dyn Fn(DVec3, DVec3) -> Option<f64>,
    views: usize,
    size: u32,
    voxel: f32,
) -> TsdfVolume {
    let mut vol = TsdfVolume::new(TsdfParams::new(voxel)).expect("params");
    for c in ring(views, 3.0) {
        let cam = look_at(c, size);
        let (depth, color) = render(&cam, hit);
        vol.integrate(&DepthFrame {
            camera: &cam,
            depth: &depth,
            color: Some(&color),
            mask: None,
        })
        .expect("integrates");
    }
    vol
}

#[test]
fn fused_sphere_is_closed_and_within_a_voxel() {
    let voxel = 0.03;
    let vol = fuse(&sphere_hit, 20, 128, voxel);
    let m = vol.extract_mesh();
    assert!(m.face_count() > 5000, "{} faces", m.face_count());
    let err: Vec<f64> = m
        .positions
        .iter()
        .map(|p| (glam::Vec3::from(*p).as_dvec3().length() - 1.0).abs())
        .collect();
    let mean = err.iter().sum::<f64>() / err.len() as f64;
    let max = err.iter().copied().fold(0.0, f64::max);
    let v = f64::from(voxel);
    assert!(
        max < v && mean < 0.2 * v,
        "mean {mean}, max {max}, voxel {v}"
    );
    // Welding across blocks gives one closed, consistently oriented surface.
    let report = edge_manifold_report(&m);
    assert!(
        report.is_watertight() && report.is_consistently_oriented(),
        "{report:?}"
    );
    assert_eq!(connected_components(&m).1, 1);
    // Outward faces: positive signed volume close to 4/3 pi.
    let volume: f64 = m
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| glam::Vec3::from(m.positions[i as usize]).as_dvec3());
            a.dot(b.cross(c)) / 6.0
        })
        .sum();
    assert!(
        (volume / (4.0 / 3.0 * std::f64::consts::PI) - 1.0).abs() < 0.03,
        "{volume}"
    );
    // Colours are the averaged (p + 1) / 2 of the surface.
    let colors = m.colors.as_ref().expect("colours");
    let cerr = m
        .positions
        .iter()
        .zip(colors)
        .map(|(p, c)| {
            (0..3)
                .map(|a| (f64::from(c[a]) - (f64::from(p[a]) + 1.0) / 2.0).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(cerr < 2.0 * v, "colour error {cerr}");
}

#[test]
fn fused_box_is_within_a_voxel_of_its_faces() {
    let voxel = 0.03;
    let half = 0.6;
    let vol = fuse(&box_hit(half), 20, 96, voxel);
    let m = vol.extract_mesh();
    // Distance of each vertex to the box surface (exact for points inside or outside).
    let dist = |p: [f32; 3]| {
        let q = p.map(|x| f64::from(x).abs() - half);
        let outside = q.iter().map(|x| x.max(0.0).powi(2)).sum::<f64>().sqrt();
        outside
            + q.iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
                .min(0.0)
                .abs()
    };
    let err: Vec<f64> = m.positions.iter().map(|&p| dist(p)).collect();
    let mean = err.iter().sum::<f64>() / err.len() as f64;
    let max = err.iter().copied().fold(0.0, f64::max);
    let v = f64::from(voxel);
    // Projective distances bulge at convex edges (voxels beside an edge see the adjacent face
    // from grazing views; Open3D behaves the same), so the one-voxel bound is checked on the
    // faces away from the edges and the edges only get a looser bound.
    let near_edge = |p: [f32; 3]| {
        p.iter()
            .filter(|x| f64::from(x.abs()) > half - 3.0 * v)
            .count()
            >= 2
    };
    let face_max = m
        .positions
        .iter()
        .filter(|&&p| !near_edge(p))
        .map(|&p| dist(p))
        .fold(0.0, f64::max);
    assert!(
        face_max < v && mean < 0.25 * v,
        "mean {mean}, max on faces {face_max}"
    );
    assert!(max < 4.0 * v, "max {max}");
    // Cells with an unobserved corner are skipped (as in Open3D): at the box corners a few voxels
    // are never seen in front of the surface, which leaves tiny holes there and nowhere else.
    let mut uses = std::collections::HashMap::new();
    for t in &m.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *uses.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    let boundary: Vec<u32> = uses
        .iter()
        .filter(|(_, &n)| n == 1)
        .map(|(e, _)| e.0)
        .collect();
    assert!(boundary.len() < 40, "{} boundary edges", boundary.len());
    let near_corner = |p: [f32; 3]| p.iter().all(|x| f64::from(x.abs()) > half - 3.0 * v);
    assert!(boundary
        .iter()
        .all(|&i| near_corner(m.positions[i as usize])));
    assert_eq!(edge_manifold_report(&m).non_manifold_edges, 0);
}

#[test]
fn masks_depth_truncation_and_frame_sizes() {
    let cam = look_at(DVec3::new(0.0, -3.0, 0.0), 32);
    let (depth, _) = render(&cam, &sphere_hit);
    let mut params = TsdfParams::new(0.05);
    params.depth_trunc = 1.5; // the sphere is at depth >= 2
    let mut vol = TsdfVolume::new(params).expect("params");
    let frame = DepthFrame {
        camera: &cam,
        depth: &depth,
        color: None,
        mask: None,
    };
    vol.integrate(&frame).expect("integrates");
    assert_eq!(vol.block_count(), 0);
    let mut vol = TsdfVolume::new(TsdfParams::new(0.05)).expect("params");
    let mask = vec![false; depth.len()];
    vol.integrate(&DepthFrame {
        mask: Some(&mask),
        ..frame
    })
    .expect("integrates");
    assert_eq!(vol.block_count(), 0);
    vol.integrate(&frame).expect("integrates");
    assert!(vol.block_count() > 0 && vol.observed_voxels() > 0);
    // A voxel at the surface point facing the camera has tsdf near 0; one in front is positive.
    let idx = |p: DVec3| (p / 0.05 - 0.5).round().as_ivec3().to_array();
    let (t, w, _) = vol
        .voxel(idx(DVec3::new(0.0, -1.0, 0.0)))
        .expect("allocated");
    assert!(t.abs() < 0.5 && w == 1.0, "tsdf {t}");
    let (t, _, _) = vol
        .voxel(idx(DVec3::new(0.0, -1.15, 0.0)))
        .expect("allocated");
    assert!(t > 0.5, "tsdf {t}");
    let e = vol
        .integrate(&DepthFrame {
            depth: &depth[1..],
            ..frame
        })
        .expect_err("size");
    assert!(
        e.to_string()
            .contains("depth has 1023 entries, expected 1024"),
        "{e}"
    );
    let bad = vec![0.0; 5];
    assert!(vol
        .integrate(&DepthFrame {
            color: Some(&bad),
            ..frame
        })
        .is_err());
    assert!(TsdfVolume::new(TsdfParams::new(0.0)).is_err());
    assert!(TsdfVolume::new(TsdfParams {
        sdf_trunc: f32::NAN,
        ..TsdfParams::new(0.1)
    })
    .is_err());
}
