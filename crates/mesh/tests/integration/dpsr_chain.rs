//! The proxy-mesh chain differentiated end to end in f64: surfel point sampling, then
//! points -> unit cube -> scatter -> spectral solve -> marching cubes -> rasterised depth and
//! normal, against finite differences (topology and pixel faces held fixed, as the backward
//! assumes).

use glam::{DMat3, DVec3};
use mesh::dpsr::DpsrSolver;
use mesh::isosurface::{marching_cubes_padded, vertex_positions, vertex_positions_backward};
use mesh::points::{sample_points, sample_points_backward, SampleMode, SurfelArrays, UnitCube};
use mesh::raster::{rasterize, shade, shade_backward, NO_FACE};
use scene::Camera;

use scene::rng::SplitMix64;

#[test]
fn point_sampling_backward_matches_finite_differences() {
    let mut rng = SplitMix64::new(21);
    let n = 6;
    let means: Vec<[f64; 3]> = (0..n)
        .map(|_| [rng.next_f64(), rng.next_f64(), rng.next_f64()])
        .collect();
    let rotations: Vec<[f64; 4]> = (0..n)
        .map(|_| {
            [
                rng.next_f64() + 0.2,
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
            ]
        })
        .collect();
    let log_scales: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let mut s = [
                rng.next_f64() - 2.0,
                rng.next_f64() - 2.0,
                rng.next_f64() - 2.0,
            ];
            s[i % 3] -= 2.0; // a clear normal axis, different per surfel
            s
        })
        .collect();
    let mut opacities: Vec<f64> = (0..n).map(|_| 0.1 + 0.8 * rng.next_f64()).collect();
    opacities[2] = 0.01; // filtered out
    let signs: Vec<f64> = (0..n)
        .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
        .collect();
    for mode in [SampleMode::Paper, SampleMode::CentreOnly] {
        let arrays = |m: &[[f64; 3]], q: &[[f64; 4]], s: &[[f64; 3]], o: &[f64]| {
            let a = SurfelArrays {
                means: m,
                rotations: q,
                log_scales: s,
                opacities: o,
                normal_signs: &signs,
            };
            sample_points(&a, mode, 0.05).expect("sample")
        };
        let pts = arrays(&means, &rotations, &log_scales, &opacities);
        let per = if mode == SampleMode::Paper { 5 } else { 1 };
        assert_eq!(pts.positions.len(), (n - 1) * per);
        let wp: Vec<[f64; 3]> = pts
            .positions
            .iter()
            .map(|_| {
                [
                    rng.next_f64() - 0.5,
                    rng.next_f64() - 0.5,
                    rng.next_f64() - 0.5,
                ]
            })
            .collect();
        let wv: Vec<[f64; 3]> = pts
            .positions
            .iter()
            .map(|_| {
                [
                    rng.next_f64() - 0.5,
                    rng.next_f64() - 0.5,
                    rng.next_f64() - 0.5,
                ]
            })
            .collect();
        let loss = |m: &[[f64; 3]], q: &[[f64; 4]], s: &[[f64; 3]], o: &[f64]| -> f64 {
            let p = arrays(m, q, s, o);
            p.positions
                .iter()
                .zip(&wp)
                .chain(p.vectors.iter().zip(&wv))
                .map(|(a, b)| a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
                .sum()
        };
        let a = SurfelArrays {
            means: &means,
            rotations: &rotations,
            log_scales: &log_scales,
            opacities: &opacities,
            normal_signs: &signs,
        };
        let g = sample_points_backward(&a, mode, 0.05, &pts, &wp, &wv).expect("backward");
        let h = 1e-6;
        let close = |fd: f64, an: f64, what: &str| {
            assert!(
                (fd - an).abs() < 1e-6 * (1.0 + fd.abs()),
                "{mode:?} {what}: fd {fd} vs {an}"
            );
        };
        for i in 0..n {
            for d in 0..3 {
                let (mut mp, mut mm) = (means.clone(), means.clone());
                mp[i][d] += h;
                mm[i][d] -= h;
                close(
                    (loss(&mp, &rotations, &log_scales, &opacities)
                        - loss(&mm, &rotations, &log_scales, &opacities))
                        / (2.0 * h),
                    g.means[i][d],
                    "mean",
                );
                let (mut sp, mut sm) = (log_scales.clone(), log_scales.clone());
                sp[i][d] += h;
                sm[i][d] -= h;
                close(
                    (loss(&means, &rotations, &sp, &opacities)
                        - loss(&means, &rotations, &sm, &opacities))
                        / (2.0 * h),
                    g.log_scales[i][d],
                    "log-scale",
                );
            }
            for d in 0..4 {
                let (mut qp, mut qm) = (rotations.clone(), rotations.clone());
                qp[i][d] += h;
                qm[i][d] -= h;
                close(
                    (loss(&means, &qp, &log_scales, &opacities)
                        - loss(&means, &qm, &log_scales, &opacities))
                        / (2.0 * h),
                    g.rotations[i][d],
                    "rotation",
                );
            }
            let (mut op, mut om) = (opacities.clone(), opacities.clone());
            op[i] += h;
            om[i] -= h;
            close(
                (loss(&means, &rotations, &log_scales, &op)
                    - loss(&means, &rotations, &log_scales, &om))
                    / (2.0 * h),
                g.opacities[i],
                "opacity",
            );
        }
    }
}

/// Everything the chain keeps fixed: MC topology and per-pixel faces.
struct Fixed {
    crossings: Vec<mesh::isosurface::EdgeCrossing>,
    triangles: Vec<[u32; 3]>,
    face_id: Vec<u32>,
}

const R: usize = 16;

fn camera() -> Camera {
    // Looking at the unit cube's centre from -z, slightly rotated.
    let rot = DMat3::from_rotation_y(0.25) * DMat3::from_rotation_x(-0.15);
    let centre = DVec3::new(0.5, 0.5, 0.5) - rot.transpose() * DVec3::new(0.0, 0.0, 2.2);
    Camera::new(
        "chain",
        36,
        30,
        50.0,
        50.0,
        18.0,
        15.0,
        rot,
        -(rot * centre),
    )
    .expect("camera")
}

/// Loss of the chain for world points `x` and normals `n` (weights 1), with fixed topology.
fn chain_loss(
    x: &[[f64; 3]],
    n: &[[f64; 3]],
    cube: &UnitCube,
    fixed: &Fixed,
    gd: &[f64],
    gn: &[[f64; 3]],
) -> f64 {
    let cam = camera();
    let p: Vec<[f64; 3]> = x.iter().map(|&q| cube.forward(q)).collect();
    let mut solver = DpsrSolver::<f64>::new(R, 0.0).expect("solver");
    let phi = solver.forward(&p, n).expect("forward");
    let v: Vec<[f64; 3]> = vertex_positions(&fixed.crossings, phi, 0.0, 0.5)
        .iter()
        .map(|q| q.map(|c| c / R as f64))
        .collect();
    let (d, nn) = shade(&v, &fixed.triangles, &cam, &fixed.face_id);
    (0..d.len())
        .map(|k| gd[k] * d[k] + (0..3).map(|a| gn[k][a] * nn[k][a]).sum::<f64>())
        .sum()
}

#[test]
fn chain_backward_matches_finite_differences_in_f64() {
    let mut rng = SplitMix64::new(8);
    // Points on an ellipsoid with outward normals, in world units around (2, -1, 0.5).
    let c = [2.0, -1.0, 0.5];
    let ax = [0.8, 0.6, 0.7];
    let (mut x, mut nrm) = (Vec::new(), Vec::new());
    for _ in 0..150 {
        let z = 2.0 * rng.next_f64() - 1.0;
        let a = std::f64::consts::TAU * rng.next_f64();
        let s = (1.0 - z * z).sqrt();
        let d = [s * a.cos(), s * a.sin(), z];
        x.push([0, 1, 2].map(|k| c[k] + ax[k] * d[k]));
        let g = [0, 1, 2].map(|k| d[k] / ax[k]);
        let l = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        nrm.push(g.map(|q| q / l));
    }
    let cube = UnitCube::around(&x).expect("cube");
    // Topology from the forward pass.
    let p: Vec<[f64; 3]> = x.iter().map(|&q| cube.forward(q)).collect();
    let mut solver = DpsrSolver::<f64>::new(R, 0.0).expect("solver");
    let phi = solver.forward(&p, &nrm).expect("forward").to_vec();
    let phi32: Vec<f32> = phi.iter().map(|&v| v as f32).collect();
    let iso = marching_cubes_padded(&phi32, [R; 3], 0.0, 0.5).expect("mc");
    assert!(iso.triangles.len() > 100);
    let cam = camera();
    let v32: Vec<[f32; 3]> = iso
        .positions
        .iter()
        .map(|q| q.map(|c| c / R as f32))
        .collect();
    let raster = rasterize(&v32, &iso.triangles, &cam, 1e-3).expect("raster");
    let covered = raster.face_id.iter().filter(|&&f| f != NO_FACE).count();
    assert!(covered > 150, "mesh in view: {covered} pixels");
    let fixed = Fixed {
        crossings: iso.crossings.clone(),
        triangles: iso.triangles.clone(),
        face_id: raster.face_id.clone(),
    };
    let npx = fixed.face_id.len();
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
    // Analytic backward: raster -> MC -> solve -> normalise.
    let v: Vec<[f64; 3]> = vertex_positions(&fixed.crossings, &phi, 0.0, 0.5)
        .iter()
        .map(|q| q.map(|c| c / R as f64))
        .collect();
    let gv = shade_backward(&v, &fixed.triangles, &cam, &fixed.face_id, &gd, &gn);
    let gv_grid: Vec<[f64; 3]> = gv.iter().map(|g| g.map(|c| c / R as f64)).collect();
    let mut gphi = vec![0.0; phi.len()];
    vertex_positions_backward(&fixed.crossings, &phi, 0.0, 0.5, &gv_grid, &mut gphi);
    let g = solver.backward(&p, &nrm, &gphi).expect("backward");
    let gx: Vec<[f64; 3]> = x
        .iter()
        .zip(&g.points)
        .map(|(&q, &gp)| cube.backward(q, gp))
        .collect();
    let h = 1e-6;
    let mut nonzero = 0;
    for i in (0..x.len()).step_by(15) {
        for a in 0..3 {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[i][a] += h;
            xm[i][a] -= h;
            let fd = (chain_loss(&xp, &nrm, &cube, &fixed, &gd, &gn)
                - chain_loss(&xm, &nrm, &cube, &fixed, &gd, &gn))
                / (2.0 * h);
            assert!(
                (fd - gx[i][a]).abs() < 1e-5 * (1.0 + fd.abs()),
                "point {i} axis {a}: fd {fd} vs {}",
                gx[i][a]
            );
            let (mut np, mut nm) = (nrm.clone(), nrm.clone());
            np[i][a] += h;
            nm[i][a] -= h;
            let fd = (chain_loss(&x, &np, &cube, &fixed, &gd, &gn)
                - chain_loss(&x, &nm, &cube, &fixed, &gd, &gn))
                / (2.0 * h);
            assert!(
                (fd - g.vectors[i][a]).abs() < 1e-5 * (1.0 + fd.abs()),
                "normal {i} axis {a}: fd {fd} vs {}",
                g.vectors[i][a]
            );
            nonzero += usize::from(fd.abs() > 1e-8);
        }
    }
    assert!(nonzero > 5, "the loss depends on the points");
}
