//! Per-image exposure compensation end to end on the tiny synthetic sphere: images brightened or
//! darkened by known factors are explained by the learnt exposure (and the L1 ends lower than
//! without it), a resumed run is byte-identical, the exposure survives the stage transition,
//! and only the tnt preset turns it on.

use train::synthetic::sphere_scene;
use train::{resume, warmup, Preset, RunOptions, TrainConfig, Trainer};

fn tiny_config(iterations: usize, exposure: bool) -> TrainConfig {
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
        exposure,
        stage2: train::stage2::Stage2Config {
            no_mesh_loop: true,
            ..Default::default()
        },
        ..TrainConfig::default()
    }
}

/// The sphere scene with training image `i` multiplied by `exp(a_i)` (not clamped, so the white
/// background of image `i` is `exp(a_i)` and pins the absolute exposure). Returns the true `a`.
fn exposed_scene(views: usize, size: u32, seed: u64) -> (scene::Scene, Vec<f64>) {
    let (mut scene, _) = sphere_scene(views, size, 400, seed);
    let n = scene.train.len();
    // A permutation of evenly spaced values in [-0.3, 0.3], so a is unrelated to view order.
    let truth: Vec<f64> = (0..n)
        .map(|i| -0.3 + 0.6 * ((i * 5) % n) as f64 / (n - 1) as f64)
        .collect();
    for (v, a) in scene.train.iter_mut().zip(&truth) {
        let k = a.exp() as f32;
        v.image.data.iter_mut().for_each(|x| *x *= k);
    }
    (scene, truth)
}

fn correlation(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    sxy / (sxx * syy).sqrt()
}

/// Mean over the training views of the L1 between the image and the render, compensated by the
/// learnt exposure when the trainer has one.
fn train_l1(t: &Trainer, scene: &scene::Scene) -> f64 {
    let settings = t.render_settings();
    let mut state = splat::RenderState::default();
    let mut sum = 0.0;
    for (i, v) in scene.train.iter().enumerate() {
        let out =
            splat::render(&t.model().surfels, &v.camera, &settings, &mut state).expect("render");
        let mut img = out.rgb.clone();
        if t.config().exposure {
            let [a, b] = t.state.exposure.get(i);
            train::exposure::apply(&out.rgb, a, b, &mut img);
        }
        sum += f64::from(train::losses::l1(&img, &v.image.data));
    }
    sum / scene.train.len() as f64
}

#[test]
fn learnt_exposure_matches_the_applied_one_and_lowers_the_l1() {
    let (scene, truth) = exposed_scene(12, 40, 1);
    let iterations = 600;
    let run = |exposure: bool| {
        let mut t = Trainer::new(&scene, tiny_config(iterations, exposure)).expect("trainer");
        while !t.finished() {
            t.step().expect("step");
        }
        let l1 = train_l1(&t, &scene);
        (t, l1)
    };
    let t0 = std::time::Instant::now();
    let (on, l1_on) = run(true);
    let (off, l1_off) = run(false);
    let seconds = t0.elapsed().as_secs_f64();
    assert!(off.state.exposure.is_empty());
    let learnt: Vec<f64> = (0..truth.len())
        .map(|i| f64::from(on.state.exposure.get(i)[0]))
        .collect();
    let b: Vec<f64> = (0..truth.len())
        .map(|i| f64::from(on.state.exposure.get(i)[1]))
        .collect();
    let r = correlation(&learnt, &truth);
    let mae = learnt
        .iter()
        .zip(&truth)
        .map(|(l, t)| (l - t).abs())
        .sum::<f64>()
        / truth.len() as f64;
    let max_b = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    // a and b trade off on a nearly two-valued image; the gain of white, ln(exp(a) + b), is what
    // the white background pins to the true a.
    let white = learnt
        .iter()
        .zip(&b)
        .zip(&truth)
        .map(|((a, b), t)| ((a.exp() + b).ln() - t).abs())
        .sum::<f64>()
        / truth.len() as f64;
    eprintln!(
        "{} views, {iterations} iterations each run ({seconds:.1} s both): correlation(a, true) \
         {r:.4}, mean |a - true| {mae:.4}, max |b| {max_b:.4}, mean |ln(exp(a) + b) - true| \
         {white:.4}; train L1 with exposure {l1_on:.4}, \
         without {l1_off:.4}",
        truth.len()
    );
    eprintln!("true a   {truth:.3?}\nlearnt a {learnt:.3?}");
    // Measured (600 iterations, lr 1e-3): correlation 0.996, mean |a - true| 0.075 (a is about
    // 0.55 of the truth, b makes up the rest), white-gain error 0.005, L1 0.0138 vs 0.1145.
    assert!(r > 0.9, "correlation {r}");
    assert!(mae < 0.15, "mean |a - true| {mae}");
    assert!(white < 0.03, "mean white-gain error {white}");
    assert!(
        l1_on < 0.5 * l1_off,
        "L1 with exposure {l1_on}, without {l1_off}"
    );
}

#[test]
fn resumed_run_with_exposure_is_byte_identical_and_writes_exposure_json() {
    let (scene, _) = exposed_scene(8, 32, 2);
    let config = TrainConfig {
        checkpoint_interval: 0,
        ..tiny_config(160, true)
    };
    let whole = tempfile::tempdir().expect("tmp");
    let parts = tempfile::tempdir().expect("tmp");
    let mut quiet = |_: &train::StepReport, _: usize| {};
    let no_mesh = RunOptions {
        no_mesh: true,
        ..RunOptions::default()
    };
    warmup(&scene, config.clone(), whole.path(), &no_mesh, &mut quiet).expect("whole run");
    let stop = RunOptions {
        stop_after: Some(70),
        ..no_mesh.clone()
    };
    let half = warmup(&scene, config, parts.path(), &stop, &mut quiet).expect("first half");
    assert!(!half.finished);
    let (_, mid) = train::checkpoint::load(&parts.path().join("checkpoint.bin")).expect("load");
    assert_eq!(mid.exposure.step, 70);
    assert!(mid.exposure.ab.iter().any(|x| *x != 0.0));
    resume(&scene, parts.path(), &no_mesh, &mut quiet).expect("resume");
    let read = |d: &std::path::Path, f: &str| std::fs::read(d.join(f)).expect(f);
    assert_eq!(
        read(whole.path(), "checkpoint.bin"),
        read(parts.path(), "checkpoint.bin"),
        "resumed run differs"
    );
    assert_eq!(
        read(whole.path(), "exposure.json"),
        read(parts.path(), "exposure.json")
    );
    let json: serde_json::Value =
        serde_json::from_slice(&read(whole.path(), "exposure.json")).expect("exposure.json");
    let map = json.as_object().expect("object");
    assert_eq!(map.len(), scene.train.len());
    let first = &map[&scene.train[0].camera.name];
    assert_eq!(first.as_array().map(Vec::len), Some(2));
}

#[test]
fn exposure_is_carried_into_stage_2() {
    let (scene, _) = exposed_scene(12, 40, 3);
    let stage2 = 20;
    let config = TrainConfig {
        checkpoint_interval: 0,
        mesh: train::MeshConfig {
            voxel_size: 0.06,
            mask_depth: true,
            ..train::MeshConfig::default()
        },
        stage2: train::stage2::Stage2Config {
            stage2_iterations: stage2,
            mesh_loss_from: 10,
            stage2_densify_until: 0,
            dpsr_res: 32,
            geo_interval: 1000,
            proxy_snapshot_interval: 0,
            ..train::stage2::Stage2Config::default()
        },
        ..tiny_config(300, true)
    };
    let dir = tempfile::tempdir().expect("tmp");
    let mut quiet = |_: &train::StepReport, _: usize| {};
    let options = RunOptions {
        no_mesh: true,
        ..RunOptions::default()
    };
    let s = warmup(&scene, config, dir.path(), &options, &mut quiet).expect("run");
    assert!(s.stage2.is_some());
    // checkpoint.bin holds the end of the warm-up; exposure.json the end of stage 2.
    let (_, warm) = train::checkpoint::load(&dir.path().join("checkpoint.bin")).expect("load");
    let text = std::fs::read(dir.path().join("exposure.json")).expect("exposure.json");
    let json: serde_json::Value = serde_json::from_slice(&text).expect("json");
    let (mut moved, mut size) = (0.0f64, 0.0f64);
    for (i, v) in scene.train.iter().enumerate() {
        let a_warm = f64::from(warm.exposure.get(i)[0]);
        let a_end = json[&v.camera.name][0].as_f64().expect("a");
        moved = moved.max((a_end - a_warm).abs());
        size = size.max(a_warm.abs());
    }
    eprintln!("largest |a| after the warm-up {size:.4}, largest change in stage 2 {moved:.4}");
    // Measured: largest |a| 0.089 after 300 warm-up steps, largest change 0.007 in 20 stage-2
    // steps (lr 1e-3); a stage 2 that restarted from a = 0 would change a by about |a|.
    assert!(size > 0.05, "the warm-up learnt no exposure: {size}");
    assert!(
        moved < 0.5 * size,
        "stage 2 restarted the exposure: {moved} vs {size}"
    );
}

#[test]
fn only_the_tnt_preset_turns_exposure_on_and_old_configs_default_off() {
    for p in [
        Preset::Fast,
        Preset::NerfSynthetic,
        Preset::Dtu,
        Preset::Mip360,
    ] {
        assert!(!p.config().exposure, "{p:?}");
    }
    let tnt = Preset::Tnt.config();
    assert!(tnt.exposure && tnt.exposure_lr == 1e-3);
    let old: TrainConfig = serde_json::from_str(r#"{"iterations": 7}"#).expect("parse");
    assert!(!old.exposure && old.exposure_lr == 1e-3);
    let bad = TrainConfig {
        exposure_lr: -1.0,
        ..TrainConfig::default()
    };
    assert!(bad.validate().is_err());
}
