//! Stage 2 end to end on the tiny synthetic sphere, and the gradient that reaches the surfels
//! through the mesh losses against finite differences in f64 (the same generic kernels as
//! training: point sampling, unit cube, DPSR, marching cubes, mesh shading, mesh losses).

use mesh::points::{SampleMode, UnitCube};
use mesh::raster::{rasterize, shade, shade_backward, NO_FACE};
use mesh::supervision::MeshDepthLoss;
use mesh::supervision::{mesh_losses, MeshLossGrads, MeshLossInputs};
use scene::rng::SplitMix64;
use train::stage2::proxy::{ProxyChain, ProxyInputs};
use train::stage2::Stage2Config;
use train::synthetic::{look_at, quaternion_from_z, sphere_chamfer, sphere_scene};
use train::{warmup, RunOptions, TrainConfig};

/// Surfel parameters in f64.
#[derive(Clone)]
struct Params {
    means: Vec<[f64; 3]>,
    rotations: Vec<[f64; 4]>,
    log_scales: Vec<[f64; 3]>,
    logits: Vec<f64>,
    signs: Vec<f64>,
}

impl Params {
    fn inputs(&self) -> ProxyInputs<'_, f64> {
        ProxyInputs {
            means: &self.means,
            rotations: &self.rotations,
            log_scales: &self.log_scales,
            opacity_logits: &self.logits,
            normal_signs: &self.signs,
        }
    }
}

struct Fixed {
    triangles: Vec<[u32; 3]>,
    face_id: Vec<u32>,
    surfel_depth: Vec<f64>,
    surfel_normal: Vec<f64>,
}

/// The mesh-side loss of the chain for `p`, with the pixel faces of `fixed` (the topology must
/// not change under the perturbation).
fn loss(p: &Params, chain: &mut ProxyChain<f64>, fixed: &Fixed, cam: &scene::Camera) -> f64 {
    assert!(chain.build(&p.inputs()).expect("build"));
    assert_eq!(chain.triangles(), &fixed.triangles[..], "topology changed");
    let (depth, normal) = shade(chain.vertices(), chain.triangles(), cam, &fixed.face_id);
    let inputs = MeshLossInputs {
        surfel_depth: &fixed.surfel_depth,
        surfel_normal: &fixed.surfel_normal,
        mesh_depth: &depth,
        mesh_normal: &normal,
        extent: 3.0,
        form: MeshDepthLoss::Code,
    };
    let v = mesh_losses(&inputs, 0.7, 0.4, &mut MeshLossGrads::default());
    0.7 * v.depth + 0.4 * v.normal
}

#[test]
fn mesh_loss_gradient_reaching_the_surfels_matches_finite_differences() {
    let mut rng = SplitMix64::new(5);
    let n = 90;
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let ax = [0.9, 0.7, 0.8];
    let mut p = Params {
        means: Vec::new(),
        rotations: Vec::new(),
        log_scales: Vec::new(),
        logits: Vec::new(),
        signs: Vec::new(),
    };
    for i in 0..n {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let r = (1.0 - y * y).sqrt();
        let d = [
            r * (golden * i as f64).cos(),
            y,
            r * (golden * i as f64).sin(),
        ];
        p.means
            .push([0, 1, 2].map(|k| ax[k] * d[k] + 0.02 * (rng.next_f64() - 0.5)));
        let g = [0, 1, 2].map(|k| d[k] / ax[k]);
        let l = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        let q = quaternion_from_z(g.map(|x| x / l)).map(f64::from);
        p.rotations
            .push([0, 1, 2, 3].map(|k| q[k] + 0.05 * (rng.next_f64() - 0.5)));
        p.log_scales.push([
            -1.8 + 0.2 * rng.next_f64(),
            -1.9 + 0.2 * rng.next_f64(),
            -5.0,
        ]);
        p.logits.push(2.0 * rng.next_f64() - 0.5);
        p.signs.push(1.0);
    }
    let cube = UnitCube::around(&p.means).expect("cube");
    let cam = look_at("fd", glam::DVec3::new(0.6, 0.8, 2.6), 28).expect("camera");
    for mode in [SampleMode::Paper, SampleMode::CentreOnly] {
        let mut chain = ProxyChain::<f64>::new(16, 0.0, cube, mode, 0.05, None).expect("chain");
        assert!(chain.build(&p.inputs()).expect("build"));
        let v32: Vec<[f32; 3]> = chain
            .vertices()
            .iter()
            .map(|v| v.map(|x| x as f32))
            .collect();
        let raster = rasterize(&v32, chain.triangles(), &cam, 1e-3).expect("raster");
        let covered = raster.face_id.iter().filter(|&&f| f != NO_FACE).count();
        assert!(covered > 100, "{mode:?}: {covered} pixels on the proxy");
        let npx = raster.face_id.len();
        let fixed = Fixed {
            triangles: chain.triangles().to_vec(),
            face_id: raster.face_id.clone(),
            surfel_depth: raster
                .depth
                .iter()
                .map(|&z| f64::from(z) * (1.0 + 0.2 * (rng.next_f64() - 0.5)))
                .collect(),
            surfel_normal: (0..3 * npx).map(|_| rng.next_f64() - 0.5).collect(),
        };
        // Analytic: mesh losses -> shading -> proxy chain.
        let (depth, normal) = shade(chain.vertices(), chain.triangles(), &cam, &fixed.face_id);
        let inputs = MeshLossInputs {
            surfel_depth: &fixed.surfel_depth,
            surfel_normal: &fixed.surfel_normal,
            mesh_depth: &depth,
            mesh_normal: &normal,
            extent: 3.0,
            form: MeshDepthLoss::Code,
        };
        let mut g = MeshLossGrads::default();
        mesh_losses(&inputs, 0.7, 0.4, &mut g);
        let gv = shade_backward(
            chain.vertices(),
            chain.triangles(),
            &cam,
            &fixed.face_id,
            &g.mesh_depth,
            &g.mesh_normal,
        );
        let grads = chain.backward(&p.inputs(), &gv).expect("backward");
        let h = 1e-6;
        let mut checked = 0;
        let mut nonzero = 0;
        let mut check = |fd: f64, an: f64, what: String| {
            assert!(
                (fd - an).abs() < 1e-5 * (1.0 + fd.abs()),
                "{mode:?} {what}: fd {fd} vs analytic {an}"
            );
            checked += 1;
            nonzero += usize::from(fd.abs() > 1e-7);
        };
        let mut fd = |f: &dyn Fn(&mut Params, f64)| {
            let (mut a, mut b) = (p.clone(), p.clone());
            f(&mut a, h);
            f(&mut b, -h);
            (loss(&a, &mut chain, &fixed, &cam) - loss(&b, &mut chain, &fixed, &cam)) / (2.0 * h)
        };
        for i in (0..n).step_by(7) {
            for d in 0..3 {
                let v = fd(&|q, e| q.means[i][d] += e);
                check(v, grads.means[i][d], format!("mean {i}.{d}"));
                let v = fd(&|q, e| q.log_scales[i][d] += e);
                check(v, grads.log_scales[i][d], format!("log-scale {i}.{d}"));
            }
            for d in 0..4 {
                let v = fd(&|q, e| q.rotations[i][d] += e);
                check(v, grads.rotations[i][d], format!("rotation {i}.{d}"));
            }
            let v = fd(&|q, e| q.logits[i] += e);
            check(v, grads.opacity_logits[i], format!("opacity logit {i}"));
        }
        assert!(
            checked > 100 && nonzero > 30,
            "{checked} checked, {nonzero} nonzero"
        );
    }
}

fn base_config(iterations: usize) -> TrainConfig {
    TrainConfig {
        iterations,
        white_background: true,
        densify_from: 50,
        densify_until: 450,
        densify_interval: 50,
        single_view_from: 100,
        trim_interval: 0,
        opacity_reset_interval: 0,
        sh_degree_interval: 100,
        max_surfels: 20_000,
        checkpoint_interval: 0,
        log_interval: 10,
        // sphere_scene's images come from splat's renderer at 3DGS's dilation; a model trained
        // with another one cannot reproduce them (at the trainer's 0.1 the warm-up's Chamfer
        // triples, 0.0129 -> 0.0389).
        screen_dilation: splat::DILATION_3DGS,
        mesh: train::MeshConfig {
            voxel_size: 0.03,
            mask_depth: true,
            ..train::MeshConfig::default()
        },
        ..TrainConfig::default()
    }
}

#[test]
fn full_pipeline_on_the_sphere_beats_no_mesh_loop_and_is_finite_watertight_bounded() {
    let (scene, _) = sphere_scene(16, 48, 400, 4);
    let (warm, stage2) = (500, 1500);
    let mut quiet = |_: &train::StepReport, _: usize| {};
    // Baseline: the warm-up alone for as many iterations as both stages together.
    let base_dir = tempfile::tempdir().expect("tmp");
    let base = TrainConfig {
        stage2: Stage2Config {
            no_mesh_loop: true,
            ..Stage2Config::default()
        },
        ..base_config(warm + stage2)
    };
    let t = std::time::Instant::now();
    let a = warmup(
        &scene,
        base,
        base_dir.path(),
        &RunOptions::default(),
        &mut quiet,
    )
    .expect("no-mesh-loop run");
    let base_seconds = t.elapsed().as_secs_f64();
    let full_dir = tempfile::tempdir().expect("tmp");
    let full = TrainConfig {
        stage2: Stage2Config {
            stage2_iterations: stage2,
            mesh_loss_from: 50,
            stage2_densify_until: 250,
            dpsr_res: 48,
            geo_interval: 50,
            freeze_rotation_for: 50,
            proxy_snapshot_interval: 500,
            ..Stage2Config::default()
        },
        ..base_config(warm)
    };
    let t = std::time::Instant::now();
    let b = warmup(
        &scene,
        full,
        full_dir.path(),
        &RunOptions::default(),
        &mut quiet,
    )
    .expect("full run");
    let full_seconds = t.elapsed().as_secs_f64();
    let s2 = b.stage2.clone().expect("stage 2 ran");
    assert_eq!(b.iterations, warm + stage2);
    assert!(a.stage2.is_none());
    let read = |d: &std::path::Path, f: &str| mesh::io::read_mesh(&d.join(f)).expect(f);
    let (acc_a, comp_a) = sphere_chamfer(&read(base_dir.path(), "mesh/final.ply"));
    let (acc_b, comp_b) = sphere_chamfer(&read(full_dir.path(), "mesh/final.ply"));
    let (ca, cb) = (0.5 * (acc_a + comp_a), 0.5 * (acc_b + comp_b));
    eprintln!(
        "no-mesh-loop: chamfer {ca:.4} (acc {acc_a:.4}, comp {comp_a:.4}) in {base_seconds:.1} s; \
         full: chamfer {cb:.4} (acc {acc_b:.4}, comp {comp_b:.4}) in {full_seconds:.1} s"
    );
    eprintln!("stage 2: {}", serde_json::to_string(&s2).expect("json"));
    // Outputs of the stage.
    let initial = read(full_dir.path(), "mesh/initial.ply");
    assert!(
        initial.face_count() > 100,
        "initial mesh {}",
        initial.face_count()
    );
    assert!(
        train::stage2::reinit::mean_outwardness(&initial) > 0.5,
        "the initial mesh faces outward"
    );
    for k in [500, 1000, 1500] {
        let proxy = read(full_dir.path(), &format!("mesh/proxy_iteration_{k}.ply"));
        let (acc, comp) = sphere_chamfer(&proxy);
        eprintln!(
            "proxy {k}: {} faces, completeness {comp:.4}, accuracy {acc:.4}",
            proxy.face_count()
        );
        let report = mesh::cleanup::edge_manifold_report(&proxy);
        assert!(
            proxy.face_count() > 100 && report.is_watertight(),
            "proxy {k}: {} faces, {report:?}",
            proxy.face_count()
        );
        // The surface prior closes the field to "outside" away from the initial mesh, so the
        // proxy is a thin closed shell around the sphere (outer and inner surface).
        assert!(comp < 0.06, "proxy {k} does not cover the sphere: {comp}");
    }
    // Bounded surfel count, no hybrid background on an object scene.
    assert!(!s2.hybrid && s2.background_surfels == 0, "{s2:?}");
    assert!(
        s2.max_surfels_seen <= 20_000,
        "{} surfels",
        s2.max_surfels_seen
    );
    assert!(
        s2.mesh_iterations > 200,
        "{} mesh iterations",
        s2.mesh_iterations
    );
    // Every logged stage-2 value is finite (a non-finite one would have stopped the run).
    let log = std::fs::read_to_string(full_dir.path().join("log.jsonl")).expect("log");
    let mut mesh_lines = 0;
    for line in log.lines().filter(|l| l.contains("\"stage\":2")) {
        let v: serde_json::Value = serde_json::from_str(line).expect("json line");
        if let Some(d) = v["mesh_depth"].as_f64() {
            assert!(
                d.is_finite() && v["loss"].as_f64().is_some_and(f64::is_finite),
                "{line}"
            );
            mesh_lines += usize::from(v["mesh_pixels"].as_u64().unwrap_or(0) > 0);
        }
    }
    assert!(mesh_lines > 20, "{mesh_lines} logged mesh-loss lines");
    // The mesh loop beats the warm-up alone at the same iteration count. Measured on 2 threads:
    // 0.0111 (acc 0.0124, comp 0.0099) against 0.0129 (acc 0.0141, comp 0.0116), 14% lower.
    // Most of the gain is the rendered surface moving towards the proxy, which is built from the
    // surfel centres (completeness 0.004) where the plane depth of the TSDF sits outside them.
    // With a stage 2 of 300 iterations the re-initialisation had not recovered and the full run
    // was 9% worse (the re-initialised surfels start at opacity 0.1), so stage 2 runs three
    // times the warm-up here; the paper gives the two stages 10k iterations each.
    assert!(ca < 0.05 && cb < 0.05, "chamfer {ca} vs {cb}");
    assert!(
        cb < ca * 0.95,
        "full {cb} is not 5% below no-mesh-loop {ca}"
    );
}
