//! The `fast` preset's multi-view schedule on a synthesised dense rig (a torus knot on the
//! hemisphere rig, every view with PGSR neighbours, no SfM points, so training starts from
//! random surfels as on a Blender scene): the preset's defaults must train as well early on as
//! the same run without the multi-view losses. The same run with the losses on from iteration 0
//! is the failure the schedule exists for; it is run too and must be far worse, so this test can
//! tell the two apart.

use eval::synth::{shapes, synthesize, Rig, SynthOptions};
use train::{Preset, TrainConfig, Trainer};

/// PSNR over the training views, averaged over the states after each of `checkpoints` steps
/// of `config` (one checkpoint alone is noisy: densification moves it by a dB).
fn train_psnr(scene: &scene::Scene, config: TrainConfig, checkpoints: &[usize]) -> f64 {
    let mut t = Trainer::new(scene, config).expect("trainer");
    let mut sum = 0.0;
    for &at in checkpoints {
        while t.iteration() < at {
            let r = t.step().expect("step");
            assert!(r.losses.total.is_finite(), "iteration {}", r.iteration);
        }
        sum += train::warmup::evaluate(&t, &scene.train)
            .expect("evaluate")
            .expect("views")
            .0;
    }
    sum / checkpoints.len() as f64
}

#[test]
fn fast_preset_defaults_keep_the_multi_view_losses_from_wrecking_a_random_start() {
    let dir = tempfile::tempdir().expect("tempdir");
    let options = SynthOptions {
        train_views: 60,
        test_views: 1,
        resolution: 64,
        points: 0,
        ..SynthOptions::for_rig(Rig::Hemisphere {
            min_elevation_deg: 10.0,
        })
    };
    let knot = shapes::builtin_shape("torus-knot").expect("shape");
    synthesize(&knot, &options, dir.path()).expect("synth");
    let load = scene::LoadOptions {
        background: [1.0; 3],
        ..scene::LoadOptions::default()
    };
    let scene = scene::load_scene(dir.path(), &load).expect("scene");
    assert!(scene.points.positions.is_empty(), "a random start");
    let cams: Vec<&scene::Camera> = scene.train.iter().map(|v| &v.camera).collect();
    let neighbours = scene::neighbours(cams, &Preset::Fast.config().neighbour_params());
    assert!(neighbours.iter().all(|n| !n.is_empty()), "a dense rig");

    let preset = TrainConfig {
        white_background: true,
        ..Preset::Fast.config()
    };
    let at = [150, 200, 250, 300];
    let off = TrainConfig {
        multi_view_geo_weight: 0.0,
        multi_view_ncc_weight: 0.0,
        ..preset.clone()
    };
    let from_zero = TrainConfig {
        multi_view_from: 0,
        ..preset.clone()
    };
    let p_default = train_psnr(&scene, preset, &at);
    let p_off = train_psnr(&scene, off, &at);
    let p_zero = train_psnr(&scene, from_zero, &at);
    eprintln!(
        "train PSNR at {at:?}: defaults {p_default:.2}, multi-view off {p_off:.2}, from 0 {p_zero:.2}"
    );
    // Measured (2 threads): defaults 21.21, off 21.21 (the same run until iteration 1000), from 0
    // 18.53 dB.
    assert!(
        p_default > p_off - 0.5,
        "defaults {p_default:.2} dB against {p_off:.2} dB without the multi-view losses"
    );
    assert!(
        p_zero < p_off - 2.0,
        "from iteration 0 {p_zero:.2} dB against {p_off:.2} dB: the rig no longer shows the failure"
    );
}
