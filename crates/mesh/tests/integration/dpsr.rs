//! DPSR: agreement with the independent numpy reference, the backward against finite
//! differences in f64, and clear errors on bad input.

use mesh::dpsr::{prior::surface_prior_keep, DpsrError, DpsrSolver};
use std::path::Path;

use scene::rng::SplitMix64;

/// Tiny `.npy` reader for little-endian float64 C-order arrays.
fn read_npy_f64(path: &Path) -> (Vec<usize>, Vec<f64>) {
    let bytes = std::fs::read(path).expect("npy file");
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let (len, start) = if bytes[6] == 1 {
        (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
    } else {
        (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        )
    };
    let header = std::str::from_utf8(&bytes[start..start + len]).expect("ascii header");
    assert!(header.contains("'<f8'") && header.contains("'fortran_order': False"));
    let shape_str = &header[header.find("'shape': (").expect("shape") + 10..];
    let shape: Vec<usize> = shape_str[..shape_str.find(')').expect("shape end")]
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let data = bytes[start + len..]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    (shape, data)
}

struct Fixture {
    points: Vec<[f64; 3]>,
    vectors: Vec<[f64; 3]>,
}

fn fixture(test: &str) -> Option<(Fixture, std::path::PathBuf)> {
    let dir = scene::test_data::data_path(test, "reference_fixtures/dpsr")?;
    let pts = mesh::io::read_points_ply(&dir.join("points.ply")).expect("points.ply");
    let normals = pts.normals.as_ref().expect("normals");
    let w = pts.extra("w").expect("weights");
    let points = pts.positions.iter().map(|p| p.map(f64::from)).collect();
    let vectors = normals
        .iter()
        .zip(w)
        .map(|(n, &w)| n.map(|x| f64::from(x) * f64::from(w)))
        .collect();
    Some((Fixture { points, vectors }, dir))
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn matches_numpy_reference_r32() {
    let Some((fx, dir)) = fixture("matches_numpy_reference_r32") else {
        return;
    };
    for (sigma, file) in [(0.0, "phi_R32.npy"), (2.0, "phi_R32_sigma2.npy")] {
        let (shape, want) = read_npy_f64(&dir.join(file));
        assert_eq!(shape, vec![32, 32, 32]);
        let mut solver = DpsrSolver::<f64>::new(32, sigma).expect("solver");
        let phi = solver
            .forward(&fx.points, &fx.vectors)
            .expect("forward")
            .to_vec();
        let err = max_abs_diff(&phi, &want);
        assert!(err < 1e-9, "sigma {sigma}: max abs error {err}");
        assert_eq!(phi[0], 0.5);
        if sigma == 0.0 {
            let (shift, corner) = solver.shift_and_corner().expect("saved");
            assert!((shift - 0.03804386036365805).abs() < 1e-12, "shift {shift}");
            assert!(
                (corner - -0.04353123068550143).abs() < 1e-12,
                "corner {corner}"
            );
        }
        // The f32 solver agrees to single precision.
        let p32: Vec<[f32; 3]> = fx.points.iter().map(|p| p.map(|x| x as f32)).collect();
        let v32: Vec<[f32; 3]> = fx.vectors.iter().map(|p| p.map(|x| x as f32)).collect();
        let mut s32 = DpsrSolver::<f32>::new(32, sigma).expect("solver");
        let phi32: Vec<f64> = s32
            .forward(&p32, &v32)
            .expect("forward")
            .iter()
            .map(|&x| f64::from(x))
            .collect();
        let err32 = max_abs_diff(&phi32, &want);
        assert!(err32 < 2e-5, "f32 sigma {sigma}: max abs error {err32}");
    }
}

/// Points on a small sphere with outward normals and a random weight.
fn sphere_points(n: usize, rng: &mut SplitMix64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut p = Vec::new();
    let mut v = Vec::new();
    for _ in 0..n {
        let z = 2.0 * rng.next_f64() - 1.0;
        let a = std::f64::consts::TAU * rng.next_f64();
        let s = (1.0 - z * z).sqrt();
        let dir = [s * a.cos(), s * a.sin(), z];
        p.push(
            dir.map(|d| 0.5 + 0.3 * d)
                .map(|x| x + 0.01 * (rng.next_f64() - 0.5)),
        );
        let w = 0.5 + rng.next_f64();
        v.push(dir.map(|d| w * d));
    }
    (p, v)
}

fn fd_check(r: usize, sigma: f64, with_prior: bool, n_fd: usize) {
    let mut rng = SplitMix64::new(7 + r as u64);
    let (p, v) = sphere_points(40, &mut rng);
    let mut solver = DpsrSolver::<f64>::new(r, sigma).expect("solver");
    if with_prior {
        let verts: Vec<[f64; 3]> = p.iter().step_by(2).copied().collect();
        solver
            .set_surface_prior(Some(surface_prior_keep(&verts, r)))
            .expect("prior");
    }
    let n = r * r * r;
    let w: Vec<f64> = (0..n).map(|_| rng.next_f64() - 0.5).collect();
    let mut loss = |p: &[[f64; 3]], v: &[[f64; 3]]| -> f64 {
        let phi = solver.forward(p, v).expect("forward");
        phi.iter().zip(&w).map(|(a, b)| a * b).sum()
    };
    let base = loss(&p, &v);
    assert!(base.is_finite());
    let mut solver2 = DpsrSolver::<f64>::new(r, sigma).expect("solver");
    if with_prior {
        let verts: Vec<[f64; 3]> = p.iter().step_by(2).copied().collect();
        solver2
            .set_surface_prior(Some(surface_prior_keep(&verts, r)))
            .expect("prior");
    }
    solver2.forward(&p, &v).expect("forward");
    let g = solver2.backward(&p, &v, &w).expect("backward");
    let h = 1e-6;
    for idx in 0..n_fd {
        for a in 0..3 {
            for which in 0..2 {
                let (mut pp, mut vp) = (p.clone(), v.clone());
                let (mut pm, mut vm) = (p.clone(), v.clone());
                if which == 0 {
                    pp[idx][a] += h;
                    pm[idx][a] -= h;
                } else {
                    vp[idx][a] += h;
                    vm[idx][a] -= h;
                }
                let fd = (loss(&pp, &vp) - loss(&pm, &vm)) / (2.0 * h);
                let an = if which == 0 {
                    g.points[idx][a]
                } else {
                    g.vectors[idx][a]
                };
                assert!(
                    (fd - an).abs() < 1e-6 * (1.0 + fd.abs()),
                    "R {r} sigma {sigma} prior {with_prior}: point {idx} axis {a} {}: fd {fd} vs {an}",
                    ["position", "vector"][which]
                );
            }
        }
    }
}

#[test]
fn backward_matches_finite_differences_even_r() {
    fd_check(8, 0.0, false, 6);
}

#[test]
fn backward_matches_finite_differences_odd_r_sigma_and_prior() {
    fd_check(7, 1.5, false, 4);
    fd_check(8, 1.0, true, 4);
}

#[test]
fn bad_input_gives_errors() {
    assert!(matches!(
        DpsrSolver::<f32>::new(2, 0.0),
        Err(DpsrError::Resolution(2))
    ));
    assert!(matches!(
        DpsrSolver::<f32>::new(8, f64::NAN),
        Err(DpsrError::Sigma(_))
    ));
    let mut s = DpsrSolver::<f32>::new(8, 0.0).expect("solver");
    assert_eq!(s.forward(&[], &[]).err(), Some(DpsrError::EmptyPoints));
    assert!(matches!(
        s.forward(&[[0.5; 3]], &[[1.0; 3], [0.0; 3]]),
        Err(DpsrError::LengthMismatch { .. })
    ));
    assert_eq!(
        s.forward(&[[0.5, f32::NAN, 0.5]], &[[1.0; 3]]).err(),
        Some(DpsrError::NonFinite { index: 0 })
    );
    assert_eq!(
        s.forward(&[[0.5; 3], [1.5, 0.5, 0.5]], &[[1.0; 3]; 2])
            .err(),
        Some(DpsrError::OutsideUnitCube { index: 1 })
    );
    assert_eq!(
        s.forward(&[[0.5; 3]], &[[0.0; 3]]).err(),
        Some(DpsrError::Degenerate)
    );
    assert_eq!(
        s.backward(&[[0.5; 3]], &[[1.0; 3]], &[0.0; 512]).err(),
        Some(DpsrError::NoForward)
    );
}
