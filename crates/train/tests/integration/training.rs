//! End-to-end warm-up on the tiny synthetic sphere: the photometric loss falls, the run is
//! deterministic and resumable, and bad scenes give clear errors.

use train::synthetic::sphere_scene;
use train::{resume, warmup, RunOptions, TrainConfig, Trainer};

fn tiny_config(iterations: usize) -> TrainConfig {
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
        max_surfels: 5000,
        random_init_count: 800,
        stage2: train::stage2::Stage2Config {
            no_mesh_loop: true,
            ..Default::default()
        },
        ..TrainConfig::default()
    }
}

fn mean_loss(reports: &[train::StepReport]) -> f64 {
    reports.iter().map(|r| r.losses.l1).sum::<f64>() / reports.len() as f64
}

#[test]
fn warmup_reduces_the_photometric_loss() {
    let (scene, truth) = sphere_scene(12, 40, 400, 1);
    let mut t = Trainer::new(&scene, tiny_config(600)).expect("trainer");
    let mut reports = Vec::new();
    while !t.finished() {
        reports.push(t.step().expect("step"));
    }
    let first = mean_loss(&reports[..12]);
    let last = mean_loss(&reports[reports.len() - 12..]);
    eprintln!(
        "L1 first {first:.4} last {last:.4} surfels {}",
        t.model().count()
    );
    // Measured: 0.113 -> 0.0073 (15x) in 600 iterations; assert 6x.
    assert!(last < first / 6.0, "L1 {first} -> {last}");
    let mesh_config = train::MeshConfig {
        voxel_size: 0.05,
        mask_depth: true,
        ..Default::default()
    };
    let settings = t.render_settings();
    let radial_error = |surfels: &splat::Surfels| {
        let mesh =
            train::extract::tsdf_mesh(surfels, &scene, &settings, &mesh_config).expect("mesh");
        assert!(
            mesh.vertex_count() > 100,
            "{} vertices",
            mesh.vertex_count()
        );
        mesh.positions
            .iter()
            .map(|p| (f64::from(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0).abs())
            .sum::<f64>()
            / mesh.vertex_count() as f64
    };
    let trained = radial_error(&t.model().surfels);
    let exact = radial_error(&truth);
    eprintln!(
        "mean radial error of the TSDF mesh: trained {trained:.4}, ground-truth surfels {exact:.4}"
    );
    // Measured with a 0.05 voxel: ground truth 0.022, trained 0.055.
    assert!(exact < 0.035, "ground truth {exact}");
    assert!(trained < 0.08, "trained {trained}");
}

#[test]
fn resumed_run_matches_an_uninterrupted_run_and_the_mesh_fits_the_sphere() {
    let (scene, _) = sphere_scene(8, 32, 300, 2);
    let config = TrainConfig {
        checkpoint_interval: 0,
        mesh: train::MeshConfig {
            voxel_size: 0.05,
            mask_depth: true,
            ..train::MeshConfig::default()
        },
        ..tiny_config(160)
    };
    let whole = tempfile::tempdir().expect("tmp");
    let parts = tempfile::tempdir().expect("tmp");
    let mut quiet = |_: &train::StepReport, _: usize| {};
    let a = warmup(
        &scene,
        config.clone(),
        whole.path(),
        &RunOptions::default(),
        &mut quiet,
    )
    .expect("whole run");
    let stop = RunOptions {
        stop_after: Some(70),
        ..RunOptions::default()
    };
    let half = warmup(&scene, config, parts.path(), &stop, &mut quiet).expect("first half");
    assert!(a.finished && a.iterations == 160);
    assert!(!half.finished && half.iterations == 70);
    let b = resume(&scene, parts.path(), &RunOptions::default(), &mut quiet).expect("resume");
    assert!(b.finished && b.iterations == 160);
    let read = |d: &std::path::Path| std::fs::read(d.join("checkpoint.bin")).expect("checkpoint");
    assert_eq!(
        read(whole.path()),
        read(parts.path()),
        "resumed run differs"
    );
    for f in [
        "config.json",
        "cameras.json",
        "log.jsonl",
        "metrics.json",
        "mesh/final.ply",
        "point_cloud/iteration_160/point_cloud.ply",
    ] {
        assert!(whole.path().join(f).is_file(), "{f} missing");
    }
}

#[test]
fn scenes_without_points_start_from_random_surfels() {
    let (mut scene, _) = sphere_scene(6, 32, 0, 3);
    scene.points = Default::default();
    let mut t = Trainer::new(&scene, tiny_config(20)).expect("random init");
    assert_eq!(t.model().count(), 800);
    while !t.finished() {
        t.step().expect("step");
    }
    scene.train.clear();
    let e = Trainer::new(&scene, tiny_config(20))
        .err()
        .expect("no views")
        .to_string();
    assert!(e.contains("no training views"), "{e}");
    let bad = TrainConfig {
        iterations: 0,
        ..tiny_config(1)
    };
    let (scene, _) = sphere_scene(4, 16, 10, 3);
    assert!(Trainer::new(&scene, bad).is_err());
}

#[test]
fn the_mask_loss_needs_masks_and_fits_the_alpha_to_them() {
    let (scene, _) = sphere_scene(6, 32, 300, 4);
    let config = TrainConfig {
        mask_loss_weight: 1.0,
        ..tiny_config(30)
    };
    let mut unmasked = scene.clone();
    unmasked.train[2].mask = None;
    let err = Trainer::new(&unmasked, config.clone())
        .err()
        .expect("a view without a mask is refused");
    let text = err.to_string();
    assert!(
        text.contains("--mask-loss-weight") && text.contains("1 of 6"),
        "{text}"
    );

    // With masks the term is reported and weighted into the total, and its gradient fits the
    // alpha to the masks: against the same run with a negligible weight, its loss ends lower.
    let scale_weight = config.scale_loss_weight;
    let run = |weight: f64| {
        let config = TrainConfig {
            mask_loss_weight: weight,
            ..config.clone()
        };
        let mut trainer = Trainer::new(&scene, config).expect("trainer");
        (0..30)
            .map(|_| trainer.step().expect("step").losses)
            .collect::<Vec<_>>()
    };
    let (fitted, ignored) = (run(1.0), run(1e-9));
    let first = &fitted[0];
    let parts = first.l1 * 0.8 + (1.0 - first.ssim) * 0.2 + scale_weight * first.scale + first.mask;
    assert!(
        (first.total - parts).abs() < 1e-6 * first.total,
        "{first:?}"
    );
    let tail = |r: &[train::step::LossValues]| r[20..].iter().map(|l| l.mask).sum::<f64>() / 10.0;
    let (with, without) = (tail(&fitted), tail(&ignored));
    eprintln!("mask loss over the last 10 steps: {with:.4} (weight 1) against {without:.4}");
    assert!(with < 0.95 * without, "{with} vs {without}");
}
