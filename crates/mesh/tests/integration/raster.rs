//! Mesh rasteriser: exact plane depths at pixel centres, occlusion and visibility, and the
//! backward from depth and normal gradients checked by finite differences in f64.

use glam::{DMat3, DVec3};
use mesh::raster::{rasterize, rasterize_backward, shade, shade_backward, RasterError, NO_FACE};
use scene::Camera;

use scene::rng::SplitMix64;

/// A camera at the origin looking along +z (world = camera axes), `w x h`, centred.
fn camera(w: u32, h: u32) -> Camera {
    Camera::new(
        "c",
        w,
        h,
        40.0,
        40.0,
        f64::from(w) / 2.0,
        f64::from(h) / 2.0,
        DMat3::IDENTITY,
        DVec3::ZERO,
    )
    .expect("camera")
}

/// A quad (two faces) in the plane through `c` spanned by `u`, `v`, counter-clockwise seen
/// along `-u x v`.
fn quad(c: [f32; 3], u: [f32; 3], v: [f32; 3]) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let p = |a: f32, b: f32| [0, 1, 2].map(|k| c[k] + a * u[k] + b * v[k]);
    (
        vec![p(-1.0, -1.0), p(1.0, -1.0), p(1.0, 1.0), p(-1.0, 1.0)],
        vec![[0, 1, 2], [0, 2, 3]],
    )
}

#[test]
fn tilted_plane_depth_is_exact_at_pixel_centres() {
    let cam = camera(32, 24);
    // Plane z = 2 + 0.3 x - 0.2 y (camera space), large enough to fill the view.
    let (p, t) = quad([0.0, 0.0, 2.0], [2.0, 0.0, 0.6], [0.0, 2.0, -0.4]);
    let out = rasterize(&p, &t, &cam, 1e-3).expect("raster");
    let mut covered = 0;
    for j in 0..24 {
        for i in 0..32 {
            let n = j * 32 + i;
            let f = out.face_id[n];
            if f == NO_FACE {
                continue;
            }
            covered += 1;
            let rx = (i as f64 + 0.5 - 16.0) / 40.0;
            let ry = (j as f64 + 0.5 - 12.0) / 40.0;
            // z = 2 + 0.3 z rx - 0.2 z ry.
            let z = 2.0 / (1.0 - 0.3 * rx + 0.2 * ry);
            assert!((f64::from(out.depth[n]) - z).abs() < 1e-5, "pixel {i},{j}");
            // u x v = (-1.2, 0.8, 4)... normal (up to length) of (0.3, -0.2, -1) flipped.
            let nz = out.normal[n];
            let len = (0.09f64 + 0.04 + 1.0).sqrt();
            let want = [-0.3 / len, 0.2 / len, 1.0 / len];
            for k in 0..3 {
                assert!((f64::from(nz[k]) - want[k]).abs() < 1e-5);
            }
        }
    }
    assert_eq!(covered, 32 * 24, "the plane fills the view");
    assert!(out.face_visible.iter().all(|&v| v));
}

#[test]
fn nearer_faces_occlude_and_visibility_is_reported() {
    let cam = camera(20, 20);
    let (mut p, mut t) = quad([0.0, 0.0, 3.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]);
    let (p2, t2) = quad([0.0, 0.0, 1.5], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]);
    let off = p.len() as u32;
    p.extend(p2);
    t.extend(t2.iter().map(|f| f.map(|v| v + off)));
    // A face entirely behind the camera is skipped.
    let (p3, t3) = quad([0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
    let off = p.len() as u32;
    p.extend(p3);
    t.extend(t3.iter().map(|f| f.map(|v| v + off)));
    let out = rasterize(&p, &t, &cam, 1e-3).expect("raster");
    let centre = 10 * 20 + 10;
    assert!(out.face_id[centre] >= 2 && out.face_id[centre] < 4);
    assert!((out.depth[centre] - 1.5).abs() < 1e-6);
    assert!((out.depth[0] - 3.0).abs() < 1e-6);
    assert_eq!(out.face_visible, vec![true, true, true, true, false, false]);
    // A view that misses the mesh: zero depth and normal, no face.
    let (p4, t4) = quad([10.0, 0.0, 3.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
    let miss = rasterize(&p4, &t4, &cam, 1e-3).expect("raster");
    assert!(miss.face_id.iter().all(|&f| f == NO_FACE));
    assert!(miss.depth.iter().all(|&d| d == 0.0));
}

#[test]
fn bad_input_is_an_error() {
    let cam = camera(8, 8);
    assert!(matches!(
        rasterize(&[[0.0; 3]; 2], &[[0, 1, 2]], &cam, 1e-3),
        Err(RasterError::BadIndex { .. })
    ));
    assert!(matches!(
        rasterize(&[[0.0; 3]; 3], &[[0, 1, 2]], &cam, 0.0),
        Err(RasterError::BadNear(_))
    ));
    let out = rasterize(&[[0.0; 3]; 3], &[[0, 1, 2]], &cam, 1e-3).expect("degenerate ok");
    assert!(rasterize_backward(&[[0.0; 3]; 3], &[[0, 1, 2]], &cam, &out, &[0.0; 3], &[]).is_err());
}

/// A bumpy closed-ish surface patch: a grid of faces over a height field, in front of a rotated
/// camera.
fn bumpy_mesh() -> (Vec<[f32; 3]>, Vec<[u32; 3]>, Camera) {
    let n = 7;
    let mut p = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (x, y) = (i as f32 / 3.0 - 1.0, j as f32 / 3.0 - 1.0);
            p.push([x, y, 0.2 * (2.0 * x).sin() * (1.5 * y).cos()]);
        }
    }
    let mut t = Vec::new();
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let a = (j * n + i) as u32;
            t.push([a, a + 1, a + n as u32 + 1]);
            t.push([a, a + n as u32 + 1, a + n as u32]);
        }
    }
    let rot = DMat3::from_rotation_x(0.3) * DMat3::from_rotation_y(-0.2);
    let centre = DVec3::new(0.4, -0.3, -3.0);
    let cam =
        Camera::new("b", 40, 32, 45.0, 45.0, 20.0, 16.0, rot, -(rot * centre)).expect("camera");
    (p, t, cam)
}

#[test]
fn backward_matches_finite_differences_in_f64() {
    let (p32, t, cam) = bumpy_mesh();
    let out = rasterize(&p32, &t, &cam, 1e-3).expect("raster");
    let covered = out.face_id.iter().filter(|&&f| f != NO_FACE).count();
    assert!(covered > 200, "the mesh is in view ({covered} pixels)");
    let mut rng = SplitMix64::new(11);
    let npx = out.face_id.len();
    let gd: Vec<f64> = (0..npx).map(|_| rng.next_f64() - 0.5).collect();
    let gn: Vec<[f64; 3]> = (0..npx)
        .map(|_| {
            [
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
            ]
        })
        .collect();
    let p: Vec<[f64; 3]> = p32.iter().map(|q| q.map(f64::from)).collect();
    // Fixed face ids: the backward's model (no silhouette term).
    let loss = |p: &[[f64; 3]]| -> f64 {
        let (d, n) = shade(p, &t, &cam, &out.face_id);
        (0..npx)
            .map(|k| gd[k] * d[k] + (0..3).map(|a| gn[k][a] * n[k][a]).sum::<f64>())
            .sum()
    };
    let g = shade_backward(&p, &t, &cam, &out.face_id, &gd, &gn);
    let h = 1e-6;
    for v in 0..p.len() {
        for a in 0..3 {
            let mut pp = p.clone();
            pp[v][a] += h;
            let mut pm = p.clone();
            pm[v][a] -= h;
            let fd = (loss(&pp) - loss(&pm)) / (2.0 * h);
            assert!(
                (fd - g[v][a]).abs() < 1e-5 * (1.0 + fd.abs()),
                "vertex {v} axis {a}: fd {fd} vs {}",
                g[v][a]
            );
        }
    }
    // The f32 path agrees with the f64 reference; the f32 outputs equal the f64 shading.
    let gd32: Vec<f32> = gd.iter().map(|&x| x as f32).collect();
    let gn32: Vec<[f32; 3]> = gn.iter().map(|x| x.map(|y| y as f32)).collect();
    let g32 = rasterize_backward(&p32, &t, &cam, &out, &gd32, &gn32).expect("backward");
    for (a, b) in g32.iter().zip(&g) {
        for k in 0..3 {
            assert!((f64::from(a[k]) - b[k]).abs() < 1e-3 * (1.0 + b[k].abs()));
        }
    }
    let (d, _) = shade(&p, &t, &cam, &out.face_id);
    for (a, b) in out.depth.iter().zip(&d) {
        assert!((f64::from(*a) - b).abs() < 1e-5);
    }
}
