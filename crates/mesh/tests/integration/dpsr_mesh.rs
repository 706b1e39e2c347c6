//! Points -> DPSR -> marching cubes: a sphere gives a closed outward sphere, the field's mesh
//! matches the numpy reference's, spot and the Stanford bunny are reconstructed at R = 128 within
//! a measured Chamfer distance, and degenerate inputs give errors or empty meshes.

use mesh::dpsr::{poisson_mesh, DpsrError, PoissonOptions};
use mesh::spatial::FaceIndex;
use mesh::Mesh;

use crate::common::{assert_closed_oriented, signed_volume};
use scene::rng::SplitMix64;

/// `n` points on the mesh by area, with the faces' unit normals.
fn sample_on_mesh(m: &Mesh, n: usize, rng: &mut SplitMix64) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let mut cdf = Vec::with_capacity(m.face_count());
    let mut total = 0.0;
    for f in 0..m.face_count() {
        let s = m.face_normal_scaled(f).map(f64::from);
        total += (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        cdf.push(total);
    }
    let (mut p, mut nr) = (Vec::new(), Vec::new());
    for _ in 0..n {
        let x = rng.next_f64() * total;
        let f = cdf.partition_point(|&c| c < x).min(m.face_count() - 1);
        let [a, b, c] = m.triangles[f].map(|v| m.positions[v as usize].map(f64::from));
        let (mut u, mut v) = (rng.next_f64(), rng.next_f64());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        p.push([0, 1, 2].map(|d| (a[d] + u * (b[d] - a[d]) + v * (c[d] - a[d])) as f32));
        let s = m.face_normal_scaled(f);
        let l = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        nr.push(s.map(|x| x / l));
    }
    (p, nr)
}

/// Symmetric Chamfer distance (mean of both directions' mean point-to-mesh distance).
fn chamfer(a: &Mesh, b: &Mesh, n: usize) -> f64 {
    let mut rng = SplitMix64::new(99);
    let one_way = |from: &Mesh, to: &Mesh, rng: &mut SplitMix64| {
        let (pts, _) = sample_on_mesh(from, n, rng);
        let index = FaceIndex::new(to).expect("faces");
        let d = index.nearest_faces(&pts, true);
        d.iter().map(|x| x.distance).sum::<f64>() / d.len() as f64
    };
    0.5 * (one_way(a, b, &mut rng) + one_way(b, a, &mut rng))
}

#[test]
fn sphere_points_give_a_closed_outward_sphere() {
    let mut rng = SplitMix64::new(5);
    let (c, r, res) = ([0.3, -1.2, 2.0], 0.8, 48);
    let (mut p, mut n) = (Vec::new(), Vec::new());
    for _ in 0..20_000 {
        let z = 2.0 * rng.next_f64() - 1.0;
        let a = std::f64::consts::TAU * rng.next_f64();
        let s = (1.0 - z * z).sqrt();
        let d = [s * a.cos(), s * a.sin(), z];
        p.push([0, 1, 2].map(|k| (c[k] + r * d[k]) as f32));
        n.push(d.map(|x| x as f32));
    }
    let m = poisson_mesh(
        &p,
        &n,
        None,
        &PoissonOptions {
            res,
            ..PoissonOptions::default()
        },
    )
    .expect("mesh");
    assert_closed_oriented(&m);
    let radii: Vec<f64> = m
        .positions
        .iter()
        .map(|q| {
            (0..3)
                .map(|k| (f64::from(q[k]) - c[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let mean = radii.iter().sum::<f64>() / radii.len() as f64;
    // One voxel in input units: the cube spans 2 r (1 + 0.2) over R nodes.
    let voxel = 2.0 * r * 1.2 / res as f64;
    assert!(
        (mean - r).abs() < voxel,
        "mean radius {mean} vs {r} (voxel {voxel})"
    );
    let vol = signed_volume(&m);
    let ball = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    assert!(
        vol > 0.0 && (vol - ball).abs() < 0.15 * ball,
        "volume {vol} vs {ball}"
    );
}

#[test]
fn field_mesh_matches_the_numpy_reference_mesh() {
    let Some(dir) = scene::test_data::data_path(
        "field_mesh_matches_the_numpy_reference_mesh",
        "reference_fixtures/dpsr",
    ) else {
        return;
    };
    let pts = mesh::io::read_points_ply(&dir.join("points.ply")).expect("points");
    let w = pts.extra("w").expect("w").to_vec();
    let normals = pts.normals.clone().expect("normals");
    let opts = PoissonOptions {
        res: 32,
        sigma: 0.0,
        normalize: false,
    };
    let ours = poisson_mesh(&pts.positions, &normals, Some(&w), &opts).expect("mesh");
    let want = mesh::io::read_mesh(&dir.join("mesh_R32.ply")).expect("mesh_R32.ply");
    assert_closed_oriented(&ours);
    // Vertices are the same edge crossings (node i at i/R, no R-1 offset).
    assert_eq!(ours.vertex_count(), want.vertex_count());
    let found = mesh::spatial::nearest_points(&ours.positions, &want.positions).expect("points");
    let worst = found.iter().map(|x| x.1).fold(0.0, f64::max);
    assert!(worst < 1e-5, "worst vertex distance {worst}");
    assert!((signed_volume(&ours) - signed_volume(&want)).abs() < 1e-3 * signed_volume(&want));
}

fn reconstruct_gt(test: &str, file: &str, threshold: f64) {
    let Some(path) = scene::test_data::data_path(test, &format!("meshes/{file}")) else {
        return;
    };
    let gt = mesh::io::read_mesh(&path).expect("ground-truth mesh");
    let mut rng = SplitMix64::new(17);
    let (p, n) = sample_on_mesh(&gt, 200_000, &mut rng);
    let m = poisson_mesh(&p, &n, None, &PoissonOptions::default()).expect("mesh");
    assert_closed_oriented(&m);
    let (lo, hi) = gt.bounds().expect("bounds");
    let diag = (0..3)
        .map(|k| f64::from(hi[k] - lo[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    let cd = chamfer(&m, &gt, 50_000) / diag;
    eprintln!("{file}: R=128 Chamfer / bbox diagonal = {cd:.2e}");
    assert!(cd < threshold, "{file}: Chamfer/diag {cd}");
}

#[test]
fn spot_at_r128_is_close_to_ground_truth() {
    reconstruct_gt("spot_at_r128_is_close_to_ground_truth", "spot.obj", 3e-4);
}

#[test]
fn bunny_at_r128_is_close_to_ground_truth() {
    reconstruct_gt(
        "bunny_at_r128_is_close_to_ground_truth",
        "stanford-bunny.obj",
        5e-4,
    );
}

#[test]
fn degenerate_inputs_give_errors_or_empty_meshes() {
    let opts = PoissonOptions {
        res: 16,
        ..PoissonOptions::default()
    };
    assert_eq!(
        poisson_mesh(&[], &[], None, &opts).err(),
        Some(DpsrError::EmptyPoints)
    );
    let p = [[0.1f32, 0.2, 0.3], [0.4, f32::NAN, 0.1]];
    let n = [[0.0f32, 0.0, 1.0]; 2];
    assert_eq!(
        poisson_mesh(&p, &n, None, &opts).err(),
        Some(DpsrError::NonFinite { index: 1 })
    );
    // All points outside the unit cube without normalisation.
    let far = [[2.0f32, 2.0, 2.0], [3.0, 2.5, 2.0]];
    assert!(matches!(
        poisson_mesh(
            &far,
            &n,
            None,
            &PoissonOptions {
                normalize: false,
                ..opts
            }
        ),
        Err(DpsrError::OutsideUnitCube { .. })
    ));
    // A single point: zero-extent cube.
    assert_eq!(
        poisson_mesh(&p[..1], &n[..1], None, &opts).err(),
        Some(DpsrError::Degenerate)
    );
    // Zero weights: degenerate field.
    let q = [[0.2f32, 0.3, 0.4], [0.6, 0.7, 0.5]];
    assert_eq!(
        poisson_mesh(&q, &n, Some(&[0.0, 0.0]), &opts).err(),
        Some(DpsrError::Degenerate)
    );
    // A field without a sign change at 0 (a plane of points with tiny weights facing one way,
    // whose field stays on one side): whatever the field, no panic, and a closed mesh if any.
    let mut rng = SplitMix64::new(3);
    let plane: Vec<[f32; 3]> = (0..500)
        .map(|_| [rng.next_f64() as f32, rng.next_f64() as f32, 0.5])
        .collect();
    let up = vec![[0.0f32, 0.0, 1.0]; plane.len()];
    let m = poisson_mesh(
        &plane,
        &up,
        None,
        &PoissonOptions {
            normalize: false,
            ..opts
        },
    )
    .expect("solves");
    assert_closed_oriented(&m);
}
