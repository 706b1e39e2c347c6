//! Runs that do not go through stage 2 in one piece, on the tiny sphere: `train --warmup-from`
//! (stage 2 from another run's finished warm-up gives the same result as the whole run from
//! scratch; a warm-up trained differently, or unfinished, is refused with the setting that
//! differs) and `train --resume` of a run stopped inside stage 2 (same result as uninterrupted).

use train::stage2::Stage2Config;
use train::synthetic::sphere_scene;
use train::{from_warmup, resume, warmup, RunOptions, TrainConfig};

fn config(no_mesh_loop: bool) -> TrainConfig {
    TrainConfig {
        iterations: 150,
        white_background: true,
        densify_from: 50,
        densify_until: 120,
        densify_interval: 50,
        single_view_from: 100,
        trim_interval: 0,
        opacity_reset_interval: 0,
        sh_degree_interval: 100,
        max_surfels: 4000,
        random_init_count: 800,
        checkpoint_interval: 0,
        mesh: train::MeshConfig {
            voxel_size: 0.06,
            mask_depth: true,
            ..train::MeshConfig::default()
        },
        stage2: Stage2Config {
            no_mesh_loop,
            stage2_iterations: 30,
            mesh_loss_from: 10,
            stage2_densify_until: 20,
            dpsr_res: 24,
            geo_interval: 10,
            freeze_rotation_for: 10,
            proxy_snapshot_interval: 0,
            ..Stage2Config::default()
        },
        ..TrainConfig::default()
    }
}

#[test]
fn stage_two_from_a_shared_warmup_equals_the_whole_run_and_mismatches_are_refused() {
    let (scene, _) = sphere_scene(8, 32, 300, 2);
    let mut quiet = |_: &train::StepReport, _: usize| {};
    let opts = RunOptions::default();
    let dirs: Vec<_> = (0..3).map(|_| tempfile::tempdir().expect("tmp")).collect();
    let (warm, whole, shared) = (dirs[0].path(), dirs[1].path(), dirs[2].path());
    warmup(&scene, config(true), warm, &opts, &mut quiet).expect("warm-up only");
    let a = warmup(&scene, config(false), whole, &opts, &mut quiet).expect("whole run");
    let b = from_warmup(&scene, config(false), warm, shared, &opts, &mut quiet).expect("shared");
    assert_eq!(a.iterations, 180);
    assert_eq!(b.iterations, 180);
    assert!(b.stage2.is_some());
    for f in [
        "mesh/final.ply",
        "mesh/initial.ply",
        "point_cloud/iteration_180/point_cloud.ply",
        "checkpoint.bin",
    ] {
        let read = |d: &std::path::Path| std::fs::read(d.join(f)).expect(f);
        assert!(read(whole) == read(shared), "{f} differs");
    }

    let other = tempfile::tempdir().expect("tmp");
    let reseeded = TrainConfig {
        seed: 7,
        ..config(false)
    };
    let e = from_warmup(&scene, reseeded, warm, other.path(), &opts, &mut quiet)
        .expect_err("a different seed is refused")
        .to_string();
    assert!(e.contains("`seed`") && e.contains("checkpoint.bin"), "{e}");

    let e = from_warmup(&scene, config(false), warm, warm, &opts, &mut quiet)
        .expect_err("the warm-up folder itself is refused")
        .to_string();
    assert!(e.contains("--resume"), "{e}");

    let unfinished = tempfile::tempdir().expect("tmp");
    let stop = RunOptions {
        stop_after: Some(40),
        ..RunOptions::default()
    };
    warmup(&scene, config(true), unfinished.path(), &stop, &mut quiet).expect("stopped");
    let e = from_warmup(
        &scene,
        config(false),
        unfinished.path(),
        other.path(),
        &opts,
        &mut quiet,
    )
    .expect_err("an unfinished warm-up is refused")
    .to_string();
    assert!(e.contains("iteration 40 of 150"), "{e}");
}

#[test]
fn a_run_stopped_inside_stage_two_resumes_to_the_uninterrupted_result() {
    let (scene, _) = sphere_scene(8, 32, 300, 2);
    let mut quiet = |_: &train::StepReport, _: usize| {};
    let opts = RunOptions::default();
    let (whole, parts) = (
        tempfile::tempdir().expect("tmp"),
        tempfile::tempdir().expect("tmp"),
    );
    let a = warmup(&scene, config(false), whole.path(), &opts, &mut quiet).expect("whole run");
    // Stage-2 iteration 15: after a mesh-guided round (10), mesh losses on, before the next.
    let stop = RunOptions {
        stop_after: Some(165),
        ..RunOptions::default()
    };
    let half = warmup(&scene, config(false), parts.path(), &stop, &mut quiet).expect("stopped");
    assert!(!half.finished && half.iterations == 165, "{half:?}");
    assert!(parts.path().join("checkpoint_stage2.bin").is_file());
    let b = resume(&scene, parts.path(), &opts, &mut quiet).expect("resumed");
    assert!(a.finished && b.finished && b.iterations == 180);
    let (sa, sb) = (a.stage2.expect("stage 2"), b.stage2.expect("stage 2"));
    assert_eq!(
        (
            sa.geo_pruned,
            sa.geo_densified,
            sa.surfels,
            sa.mesh_iterations
        ),
        (
            sb.geo_pruned,
            sb.geo_densified,
            sb.surfels,
            sb.mesh_iterations
        )
    );
    for f in [
        "mesh/final.ply",
        "point_cloud/iteration_180/point_cloud.ply",
        "checkpoint.bin",
    ] {
        let read = |d: &std::path::Path| std::fs::read(d.join(f)).expect(f);
        assert!(read(whole.path()) == read(parts.path()), "{f} differs");
    }
    // A fresh run in the same folder does not pick the stale stage-2 checkpoint up.
    warmup(&scene, config(false), parts.path(), &opts, &mut quiet).expect("again");
    let log = std::fs::read_to_string(parts.path().join("log.jsonl")).expect("log");
    assert!(
        log.contains("\"event\":\"transition\""),
        "no fresh transition"
    );
}
