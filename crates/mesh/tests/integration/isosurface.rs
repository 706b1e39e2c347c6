//! Marching cubes: watertight and consistently oriented on random and smooth fields, exact
//! vertices, masked blocks, and the backward to grid values checked by finite differences.

use mesh::isosurface::{
    marching_cubes, marching_cubes_masked, marching_cubes_padded, vertex_positions,
    vertex_positions_backward, IsoMesh,
};

use crate::common;
use crate::common::signed_volume;
use scene::rng::SplitMix64;

/// Asserts no face repeats a vertex, then that the mesh is closed and consistently oriented;
/// returns the Euler characteristic.
fn assert_closed_oriented(m: &IsoMesh) -> i64 {
    for t in &m.triangles {
        assert!(
            t[0] != t[1] && t[1] != t[2] && t[0] != t[2],
            "degenerate index triple"
        );
    }
    common::assert_closed_oriented(m)
}

fn grid(dims: [usize; 3], mut f: impl FnMut(f64, f64, f64) -> f64) -> Vec<f32> {
    let mut v = Vec::with_capacity(dims.iter().product());
    for i in 0..dims[0] {
        for j in 0..dims[1] {
            for k in 0..dims[2] {
                v.push(f(i as f64, j as f64, k as f64) as f32);
            }
        }
    }
    v
}

#[test]
fn random_fields_padded_are_closed_and_oriented() {
    let mut rng = SplitMix64::new(1);
    for dims in [[5usize, 6, 7], [9, 9, 9], [12, 4, 10]] {
        for _ in 0..6 {
            let v = grid(dims, |_, _, _| rng.next_f64() - 0.5);
            let m = marching_cubes_padded(&v, dims, 0.0, 1.0).expect("valid");
            assert!(!m.triangles.is_empty());
            assert_closed_oriented(&m);
        }
    }
}

#[test]
fn sphere_is_a_closed_outward_sphere_with_exact_vertices() {
    let dims = [20usize, 22, 18];
    let c = [9.5, 10.2, 8.7];
    let r = 6.3;
    let f = |x: f64, y: f64, z: f64| {
        ((x - c[0]).powi(2) + (y - c[1]).powi(2) + (z - c[2]).powi(2)).sqrt() - r
    };
    let v = grid(dims, f);
    let m = marching_cubes(&v, dims, 0.0).expect("valid");
    assert_eq!(
        assert_closed_oriented(&m),
        2,
        "a sphere has Euler characteristic 2"
    );
    // Outward orientation: positive signed volume close to the ball's.
    let vol = signed_volume(&m);
    let ball = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    assert!((vol - ball).abs() < 0.03 * ball, "volume {vol} vs {ball}");
    // Vertices lie on grid edges at the linear crossing.
    for (p, e) in m.positions.iter().zip(&m.crossings) {
        let a = usize::from(e.axis);
        for d in 0..3 {
            let expect = e.node0[d] as f32 + if d == a { e.t } else { 0.0 };
            assert!((p[d] - expect).abs() < 1e-5);
        }
        let q = p.map(f64::from);
        assert!(f(q[0], q[1], q[2]).abs() < 0.1, "vertex off the sphere");
    }
}

#[test]
fn smooth_field_with_handles_is_closed() {
    // A periodic field cut by the boundary: padding closes it.
    let dims = [24usize, 24, 24];
    let v = grid(dims, |x, y, z| {
        (x * 0.6).sin() * (y * 0.5).cos() + (z * 0.45).sin() * 0.8 - 0.1
    });
    let m = marching_cubes_padded(&v, dims, 0.0, 1.0).expect("valid");
    assert!(m.triangles.len() > 1000);
    assert_closed_oriented(&m);
}

#[test]
fn masked_block_skips_cells_and_keeps_used_vertices_only() {
    let dims = [10usize, 10, 10];
    let v = grid(dims, |x, y, z| {
        ((x - 4.5).powi(2) + (y - 4.5).powi(2) + (z - 4.5).powi(2)).sqrt() - 3.2
    });
    let full = marching_cubes(&v, dims, 0.0).expect("valid");
    let all = vec![true; v.len()];
    assert_eq!(
        marching_cubes_masked(&v, &all, dims, 0.0).expect("valid"),
        full
    );
    // Invalidate the half x >= 6: only cells entirely in x <= 5 remain.
    let valid: Vec<bool> = (0..v.len()).map(|n| n / 100 < 6).collect();
    let half = marching_cubes_masked(&v, &valid, dims, 0.0).expect("valid");
    assert!(!half.triangles.is_empty() && half.triangles.len() < full.triangles.len());
    let mut used = vec![false; half.vertex_count()];
    for t in &half.triangles {
        for &i in t {
            used[i as usize] = true;
        }
    }
    assert!(used.iter().all(|&u| u), "no unused vertices");
    assert!(half.positions.iter().all(|p| p[0] <= 5.0));
    // NaN nodes act like masked ones.
    let mut nan = v.clone();
    for (n, x) in nan.iter_mut().enumerate() {
        if !valid[n] {
            *x = f32::NAN;
        }
    }
    assert_eq!(marching_cubes(&nan, dims, 0.0).expect("valid"), half);
}

#[test]
fn bad_input_is_an_error_or_empty() {
    assert!(marching_cubes(&[0.0; 7], [2, 2, 2], 0.0).is_err());
    assert!(marching_cubes(&[0.0; 8], [2, 2, 2], f32::NAN).is_err());
    assert!(marching_cubes_masked(&[0.0; 8], &[true; 3], [2, 2, 2], 0.0).is_err());
    let m = marching_cubes(&[1.0; 27], [3, 3, 3], 0.0).expect("valid");
    assert!(m.triangles.is_empty() && m.positions.is_empty());
    assert!(marching_cubes(&[], [0, 4, 4], 0.0)
        .expect("valid")
        .triangles
        .is_empty());
}

#[test]
fn backward_matches_finite_differences_in_f64() {
    let dims = [6usize, 7, 5];
    let mut rng = SplitMix64::new(42);
    let v32 = grid(dims, |_, _, _| rng.next_f64() - 0.5);
    let (iso, pad) = (0.05, 0.7);
    let m = marching_cubes_padded(&v32, dims, iso as f32, pad as f32).expect("valid");
    let v: Vec<f64> = v32.iter().map(|&x| f64::from(x)).collect();
    // Loss: sum of weights . positions with fixed random weights.
    let w: Vec<[f64; 3]> = m
        .crossings
        .iter()
        .map(|_| {
            [
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
            ]
        })
        .collect();
    let loss = |vals: &[f64]| -> f64 {
        vertex_positions(&m.crossings, vals, iso, pad)
            .iter()
            .zip(&w)
            .map(|(p, w)| p[0] * w[0] + p[1] * w[1] + p[2] * w[2])
            .sum()
    };
    let mut grad = vec![0.0; v.len()];
    vertex_positions_backward(&m.crossings, &v, iso, pad, &w, &mut grad);
    let h = 1e-7;
    let mut checked = 0;
    for n in 0..v.len() {
        let mut a = v.clone();
        a[n] += h;
        let mut b = v.clone();
        b[n] -= h;
        let fd = (loss(&a) - loss(&b)) / (2.0 * h);
        assert!(
            (fd - grad[n]).abs() < 1e-5 * (1.0 + fd.abs()),
            "node {n}: fd {fd} vs {}",
            grad[n]
        );
        checked += usize::from(grad[n] != 0.0);
    }
    assert!(checked > 10);
    // The recomputed positions equal the f32 extraction.
    for (p, q) in vertex_positions(&m.crossings, &v, iso, pad)
        .iter()
        .zip(&m.positions)
    {
        for d in 0..3 {
            assert!((p[d] - f64::from(q[d])).abs() < 1e-5);
        }
    }
}
