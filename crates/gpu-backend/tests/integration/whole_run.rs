//! Whole runs on the wgpu backend against the same runs on the CPU, on the tiny synthetic sphere.
//! One run of both stages (16 views at 48 px): densification, opacity reset, trimming, the
//! single-view and scale losses, then stage 2, the model crossing to the host and back at each
//! density event. The two runs differ only by float rounding (the kernels match their CPU twins
//! within 1e-5 or so), which training amplifies, so the comparison is of the results: test PSNR,
//! final-mesh Chamfer, the proxy. Step by step over short runs with `--exposure`, the multi-view
//! losses and the mask loss, of the losses and learnt exposures. And resumed runs, in either
//! stage, against uninterrupted ones, byte for byte. Since both backends execute the trainer's
//! one `StepPlan`, a term's parity is a kernel's (tested beside it); these runs check the
//! composition.

use gpu::testing::test_context;
use gpu_backend::WgpuBackend;
use train::stage2::Stage2Config;
use train::synthetic::{sphere_chamfer, sphere_scene};
use train::{warmup, RunOptions, RunSummary, TrainConfig, Trainer};

fn config() -> TrainConfig {
    TrainConfig {
        iterations: 600,
        white_background: true,
        densify_from: 50,
        densify_until: 450,
        densify_interval: 50,
        opacity_reset_interval: 300,
        single_view_from: 100,
        trim_interval: 200,
        trim_until: 500,
        sh_degree_interval: 100,
        multi_view_geo_weight: 0.0,
        multi_view_ncc_weight: 0.0,
        max_surfels: 20_000,
        checkpoint_interval: 0,
        log_interval: 50,
        mesh: train::MeshConfig {
            voxel_size: 0.03,
            mask_depth: true,
            ..train::MeshConfig::default()
        },
        stage2: Stage2Config {
            no_mesh_loop: true,
            ..Stage2Config::default()
        },
        ..TrainConfig::default()
    }
}

/// A whole run of `config` on the CPU or the device: its summary, its final mesh's Chamfer
/// distance to the sphere, the seconds it took, and its output folder.
fn run(
    scene: &scene::Scene,
    config: TrainConfig,
    device: bool,
) -> (RunSummary, f64, f64, tempfile::TempDir) {
    let dir = tempfile::tempdir().expect("tmp");
    let options = RunOptions {
        backend: device.then_some(WgpuBackend::open as train::BackendFactory),
        ..RunOptions::default()
    };
    let mut quiet = |_: &train::StepReport, _: usize| {};
    let t = std::time::Instant::now();
    let s = warmup(scene, config, dir.path(), &options, &mut quiet).expect("run");
    let seconds = t.elapsed().as_secs_f64();
    let m = mesh::io::read_mesh(&dir.path().join("mesh/final.ply")).expect("final mesh");
    let (acc, comp) = sphere_chamfer(&m);
    (s, 0.5 * (acc + comp), seconds, dir)
}

/// Trainers of `config` on the CPU and on the device, for step-by-step comparisons.
fn trainer_pair(scene: &scene::Scene, config: TrainConfig) -> (Trainer<'_>, Trainer<'_>) {
    let cpu = Trainer::new(scene, config.clone()).expect("cpu trainer");
    let device = WgpuBackend::open().expect("device");
    let gpu = Trainer::new(scene, config)
        .expect("trainer")
        .with_backend(device)
        .expect("device trainer");
    (cpu, gpu)
}

#[test]
fn device_steps_with_the_multi_view_losses_follow_the_cpu_steps() {
    let Some(ctx) = test_context() else { return };
    drop(ctx);
    let (scene, _) = sphere_scene(8, 32, 300, 5);
    // Neighbour limits wide enough that every view has one.
    let config = TrainConfig {
        iterations: 12,
        multi_view_geo_weight: 0.2,
        multi_view_ncc_weight: 0.15,
        multi_view_max_angle: 180.0,
        multi_view_min_distance: 0.0,
        multi_view_max_distance: 100.0,
        multi_view_from: 0,
        densify_from: 100,
        trim_interval: 0,
        single_view_from: 0,
        ..config()
    };
    let (mut cpu, mut gpu) = trainer_pair(&scene, config);
    let (mut geo, mut ncc, mut total) = (Vec::new(), Vec::new(), 0.0f64);
    while !cpu.finished() {
        let a = cpu.step().expect("cpu step");
        let b = gpu.step().expect("gpu step");
        // Same views and neighbours as long as both draw the same NCC samples.
        assert_eq!(a.view, b.view);
        let rel = |x: f64, y: f64| (x - y).abs() / x.abs().max(1e-12);
        if a.losses.geometric > 0.0 {
            geo.push(rel(a.losses.geometric, b.losses.geometric));
            ncc.push(rel(a.losses.ncc, b.losses.ncc));
        }
        total = total.max(rel(a.losses.total, b.losses.total));
    }
    let active = geo.len();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::INFINITY)
    };
    let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let (geo_worst, ncc_worst) = (worst(&geo), worst(&ncc));
    let (geo_median, ncc_median) = (median(&mut geo), median(&mut ncc));
    eprintln!(
        "{active} steps with multi-view terms; relative differences median / worst: geometric \
         {geo_median:.2e} / {geo_worst:.2e}, ncc {ncc_median:.2e} / {ncc_worst:.2e}, total {total:.2e}"
    );
    // Measured on lavapipe at the default 0.1 px^2 dilation: medians 2.9e-4 (geometric) and
    // 1.1e-4 (ncc); single views reach 9.9e-4 and 1.8e-3, where NCC samples sit on the edges of
    // the sharper splats (the first two steps agree to 6e-6, so the steps do not drift apart).
    // At 3DGS's 0.3 the worst were 3.7e-5 and 8.0e-5. A systematic difference moves the medians.
    assert!(active >= 8, "{active}");
    assert!(
        geo_median < 1e-3 && ncc_median < 1e-3,
        "{geo_median} {ncc_median}"
    );
    assert!(
        geo_worst < 4e-3 && ncc_worst < 4e-3 && total < 1e-4,
        "{geo_worst} {ncc_worst} {total}"
    );
}

#[test]
fn device_steps_with_the_mask_loss_follow_the_cpu_steps() {
    let Some(ctx) = test_context() else { return };
    drop(ctx);
    let (scene, _) = sphere_scene(8, 32, 300, 6);
    assert!(scene.train.iter().all(|v| v.mask.is_some()));
    // A heavy weight, so the mask's gradient moves the surfels visibly: a device step that
    // dropped it would leave the later steps' losses apart from the CPU's.
    let config = TrainConfig {
        iterations: 16,
        mask_loss_weight: 2.0,
        densify_from: 100,
        trim_interval: 0,
        ..config()
    };
    let (mut cpu, mut gpu) = trainer_pair(&scene, config);
    let (mut mask, mut total) = (0.0f64, 0.0f64);
    let (mut first, mut last) = (0.0, 0.0);
    while !cpu.finished() {
        let a = cpu.step().expect("cpu step");
        let b = gpu.step().expect("gpu step");
        assert_eq!(a.view, b.view);
        assert!(a.losses.mask > 0.0 && b.losses.mask > 0.0, "{a:?} {b:?}");
        let rel = |x: f64, y: f64| (x - y).abs() / x.abs().max(1e-12);
        mask = mask.max(rel(a.losses.mask, b.losses.mask));
        total = total.max(rel(a.losses.total, b.losses.total));
        if a.iteration == 1 {
            first = a.losses.mask;
        }
        last = a.losses.mask;
    }
    eprintln!(
        "mask loss {first:.4} -> {last:.4} over 16 steps; worst relative difference cpu/gpu: \
         mask {mask:.2e}, total {total:.2e}"
    );
    assert!(
        last < first,
        "the mask loss did not fall: {first} -> {last}"
    );
    assert!(mask < 1e-4 && total < 1e-4, "{mask} {total}");
}

#[test]
fn device_steps_with_exposure_follow_the_cpu_steps() {
    let Some(ctx) = test_context() else { return };
    drop(ctx);
    let (scene, _) = sphere_scene(8, 32, 300, 3);
    let config = TrainConfig {
        iterations: 40,
        exposure: true,
        densify_from: 20,
        densify_interval: 20,
        trim_interval: 0,
        single_view_from: 10,
        ..config()
    };
    let (mut cpu, mut gpu) = trainer_pair(&scene, config);
    let mut worst = 0.0f64;
    while !cpu.finished() {
        let a = cpu.step().expect("cpu step");
        let b = gpu.step().expect("gpu step");
        assert_eq!(a.view, b.view);
        let rel = (a.losses.total - b.losses.total).abs() / a.losses.total;
        worst = worst.max(rel);
        assert!(
            (a.losses.l1 - b.losses.l1).abs() < 1e-2 * a.losses.l1,
            "{a:?} {b:?}"
        );
        assert!((a.psnr - b.psnr).abs() < 0.1, "{a:?} {b:?}");
    }
    gpu.sync().expect("sync");
    let (ea, eb) = (&cpu.state.exposure, &gpu.state.exposure);
    assert_eq!(ea.step, eb.step);
    let moved = ea.ab.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    let diff = ea
        .ab
        .iter()
        .zip(&eb.ab)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    eprintln!("loss: worst relative difference {worst:.2e}; exposure moved {moved:.2e}, differs by {diff:.2e}");
    // Measured on lavapipe: losses within 1.3e-5, exposures within 1.6e-5 of a 5.9e-3 move.
    assert!(moved > 1e-3, "the exposures did not move: {moved}");
    assert!(diff < 0.01 * moved, "exposure {diff} of {moved}");
    assert!(worst < 1e-3, "{worst}");
}

#[test]
fn a_resumed_wgpu_warmup_equals_the_uninterrupted_one() {
    let Some(ctx) = test_context() else { return };
    drop(ctx);
    let (scene, _) = sphere_scene(8, 32, 300, 2);
    // Densification at 50 and 100 (the model crosses to the host and back) and a stop between.
    let config = TrainConfig {
        iterations: 120,
        densify_from: 40,
        densify_interval: 50,
        trim_interval: 0,
        single_view_from: 60,
        ..config()
    };
    let options = RunOptions {
        no_mesh: true,
        backend: Some(WgpuBackend::open),
        ..RunOptions::default()
    };
    let mut quiet = |_: &train::StepReport, _: usize| {};
    let whole = tempfile::tempdir().expect("tmp");
    let parts = tempfile::tempdir().expect("tmp");
    warmup(&scene, config.clone(), whole.path(), &options, &mut quiet).expect("whole run");
    let stop = RunOptions {
        stop_after: Some(75),
        ..options
    };
    let half = warmup(&scene, config, parts.path(), &stop, &mut quiet).expect("first half");
    assert!(!half.finished && half.iterations == 75);
    train::resume(&scene, parts.path(), &options, &mut quiet).expect("resume");
    let read = |d: &std::path::Path| std::fs::read(d.join("checkpoint.bin")).expect("checkpoint");
    // Same bytes: the device's sums have a fixed order, so the run is deterministic, and the
    // checkpoint holds everything the device state is rebuilt from.
    assert!(
        read(whole.path()) == read(parts.path()),
        "resumed run differs"
    );
}

#[test]
fn a_run_with_stage_2_on_wgpu_matches_the_cpu_run() {
    let Some(ctx) = test_context() else { return };
    drop(ctx);
    let (scene, _) = sphere_scene(16, 48, 400, 4);
    // The warm-up resets opacity and trims once each, as a longer warm-up would; stage 2 has
    // four mesh-guided density rounds and 175 iterations with the mesh losses. Lavapipe's time
    // goes mostly by dispatch (about a millisecond each, some 300 per stage-2 iteration) and
    // then by surfel, so the run is short and capped at 6000 surfels: the composition under
    // test does not change with either.
    let config = TrainConfig {
        iterations: 300,
        max_surfels: 6000,
        densify_until: 250,
        opacity_reset_interval: 150,
        trim_interval: 100,
        trim_until: 250,
        stage2: Stage2Config {
            stage2_iterations: 200,
            mesh_loss_from: 25,
            stage2_densify_until: 100,
            dpsr_res: 32,
            geo_interval: 25,
            freeze_rotation_for: 25,
            proxy_snapshot_interval: 200,
            ..Stage2Config::default()
        },
        ..config()
    };
    let go = |device: bool| {
        let (s, chamfer, seconds, dir) = run(&scene, config.clone(), device);
        let path = dir.path().join("mesh/proxy_iteration_200.ply");
        let proxy = mesh::io::read_mesh(&path).expect("proxy snapshot");
        let watertight = mesh::cleanup::edge_manifold_report(&proxy).is_watertight();
        (s, chamfer, proxy.face_count(), watertight, seconds)
    };
    let (cpu, cpu_chamfer, cpu_faces, cpu_tight, cpu_s) = go(false);
    let (gpu, gpu_chamfer, gpu_faces, gpu_tight, gpu_s) = go(true);
    let s2 = |s: &RunSummary| s.stage2.clone().expect("stage 2 ran");
    let psnr = |s: &RunSummary| s.test_psnr.expect("test views");
    eprintln!(
        "cpu: PSNR {:.3}, chamfer {cpu_chamfer:.5}, {} surfels, proxy {cpu_faces} faces, {} mesh \
         iterations, {cpu_s:.1} s\ngpu: PSNR {:.3}, chamfer {gpu_chamfer:.5}, {} surfels, proxy \
         {gpu_faces} faces, {} mesh iterations, {gpu_s:.1} s",
        psnr(&cpu),
        cpu.surfels,
        s2(&cpu).mesh_iterations,
        psnr(&gpu),
        gpu.surfels,
        s2(&gpu).mesh_iterations,
    );
    // Measured on lavapipe (with the reset and the trim, which cost this short run quality but
    // check that both backends cross them alike): PSNR 17.55 (cpu) / 17.48 (gpu), Chamfer
    // 0.1224 / 0.1214, 6000 surfels each, proxies of 9204 / 9344 faces, 175 mesh iterations
    // each; 3.4 s on the cpu, 60 s on lavapipe (2 cores). With 300 stage-2 iterations the same
    // run agreed as closely (Chamfer 0.0970 / 0.1000) in 147 s, as did 20,000 surfels (0.0773 /
    // 0.0743) in 140-180 s.
    assert!(gpu.finished && gpu.iterations == 500);
    assert_eq!(s2(&gpu).mesh_iterations, s2(&cpu).mesh_iterations);
    assert!(s2(&gpu).mesh_iterations >= 150);
    assert!(cpu_tight && gpu_tight && gpu_faces > 100);
    assert!((psnr(&gpu) - psnr(&cpu)).abs() < 0.5);
    assert!(
        (gpu_chamfer - cpu_chamfer).abs() < 0.1 * cpu_chamfer,
        "{gpu_chamfer} vs {cpu_chamfer}"
    );
}

#[test]
fn a_wgpu_run_stopped_inside_stage_two_resumes_to_the_uninterrupted_result() {
    let Some(ctx) = test_context() else { return };
    drop(ctx);
    let (scene, _) = sphere_scene(8, 32, 300, 2);
    let config = TrainConfig {
        iterations: 150,
        densify_until: 120,
        trim_interval: 0,
        opacity_reset_interval: 0,
        max_surfels: 4000,
        stage2: Stage2Config {
            stage2_iterations: 30,
            mesh_loss_from: 10,
            stage2_densify_until: 20,
            dpsr_res: 24,
            geo_interval: 10,
            freeze_rotation_for: 10,
            proxy_snapshot_interval: 0,
            ..Stage2Config::default()
        },
        ..config()
    };
    let options = RunOptions {
        backend: Some(WgpuBackend::open),
        ..RunOptions::default()
    };
    let mut quiet = |_: &train::StepReport, _: usize| {};
    let (whole, parts) = (
        tempfile::tempdir().expect("tmp"),
        tempfile::tempdir().expect("tmp"),
    );
    let a = warmup(&scene, config.clone(), whole.path(), &options, &mut quiet).expect("whole");
    // Stage-2 iteration 15: after a mesh-guided round (10), mesh losses on, before the next.
    let stop = RunOptions {
        stop_after: Some(165),
        ..options
    };
    let half = warmup(&scene, config, parts.path(), &stop, &mut quiet).expect("stopped");
    assert!(!half.finished && half.iterations == 165, "{half:?}");
    let b = train::resume(&scene, parts.path(), &options, &mut quiet).expect("resumed");
    assert!(a.finished && b.finished && b.iterations == 180);
    assert!(b.backend.starts_with("wgpu"), "{}", b.backend);
    let s2 = a.stage2.expect("stage 2");
    assert!(s2.mesh_iterations >= 15, "{s2:?}");
    for f in [
        "mesh/final.ply",
        "point_cloud/iteration_180/point_cloud.ply",
        "checkpoint.bin",
    ] {
        let read = |d: &std::path::Path| std::fs::read(d.join(f)).expect(f);
        assert!(read(whole.path()) == read(parts.path()), "{f} differs");
    }
}
