//! The multi-view losses inside the trainer: they run on a scene whose views have PGSR
//! neighbours, a run continued from a saved state matches an uninterrupted one (the neighbour
//! and the NCC samples come from the checkpointed generator), and the cost of a step with and
//! without them.

use std::time::Instant;
use train::synthetic::sphere_scene;
use train::{TrainConfig, Trainer};

fn config(iterations: usize) -> TrainConfig {
    TrainConfig {
        iterations,
        white_background: true,
        densify_from: 10,
        densify_until: 40,
        densify_interval: 10,
        single_view_from: 5,
        multi_view_from: 0,
        trim_interval: 0,
        opacity_reset_interval: 0,
        sh_degree_interval: 20,
        max_surfels: 5000,
        ..TrainConfig::default()
    }
}

/// 80 training views: dense enough on the 3.5-radius camera sphere for PGSR neighbours
/// (angle < 30 degrees, distance < 1.5).
fn scene(size: u32) -> scene::Scene {
    sphere_scene(80, size, 400, 5).0
}

#[test]
fn multi_view_losses_run_and_a_resumed_run_matches() {
    let scene = scene(32);
    let cams: Vec<&scene::Camera> = scene.train.iter().map(|v| &v.camera).collect();
    let neighbours = scene::neighbours(cams, &scene::NeighbourParams::default());
    let with = neighbours.iter().filter(|n| !n.is_empty()).count();
    assert!(with * 2 > scene.train.len(), "{with} views with neighbours");

    let steps = 40;
    let mut whole = Trainer::new(&scene, config(steps)).expect("trainer");
    let mut reports = Vec::new();
    while !whole.finished() {
        reports.push(whole.step().expect("step"));
    }
    let geo = reports.iter().filter(|r| r.losses.geometric > 0.0).count();
    let ncc = reports.iter().filter(|r| r.losses.ncc > 0.0).count();
    eprintln!("{steps} steps: {geo} with L_geo > 0, {ncc} with L_ncc > 0");
    assert!(geo > steps / 4 && ncc > steps / 4, "geo {geo} ncc {ncc}");
    assert!(reports
        .iter()
        .all(|r| r.losses.geometric < 1.0 && r.losses.ncc < 2.0));

    let mut first = Trainer::new(&scene, config(steps)).expect("trainer");
    for _ in 0..steps / 2 {
        first.step().expect("step");
    }
    let mut second = Trainer::from_state(&scene, config(steps), first.state.clone());
    while !second.finished() {
        second.step().expect("step");
    }
    assert!(
        second.state == whole.state,
        "the continued run differs from the uninterrupted one"
    );
}

#[test]
fn step_cost_with_and_without_multi_view() {
    let scene = scene(64);
    let time = |multi_view: bool| {
        let c = TrainConfig {
            multi_view_from: if multi_view { 0 } else { usize::MAX },
            densify_until: 0,
            ..config(12)
        };
        let mut t = Trainer::new(&scene, c).expect("trainer");
        // Warm the caches (edge weights, grey images) before timing.
        for _ in 0..2 {
            t.step().expect("step");
        }
        let start = Instant::now();
        let (mut n, mut losses) = (0, 0.0);
        while !t.finished() {
            losses += t.step().expect("step").times.losses;
            n += 1;
        }
        let per_step = |s: f64| s * 1e3 / f64::from(n);
        (per_step(start.elapsed().as_secs_f64()), per_step(losses))
    };
    let (off, on) = (time(false), time(true));
    eprintln!(
        "64 px, 80 views: step {:.2} ms (losses {:.2}) without multi-view, {:.2} ms (losses {:.2}) with",
        off.0, off.1, on.0, on.1
    );
    assert!(off.0 > 0.0 && on.0 > 0.0);
}
