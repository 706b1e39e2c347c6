//! Training benchmarks: one warm-up iteration (render, losses incl. multi-view, backward, Adam,
//! density bookkeeping) on the synthetic surfel sphere of `train::synthetic` at 256^2 and 400^2,
//! 24 training views, initialised from 3,000 noisy surface points, `fast` preset values.

use eval::bench::Benchmark;
use train::{Preset, TrainConfig, Trainer};

fn warmup_step(size: u32) -> Box<dyn FnMut()> {
    let (scene, _) = train::synthetic::sphere_scene(30, size, 3000, 7);
    // The trainer borrows its scene for as long as the benchmark closure lives: leak it (once
    // per benchmark process).
    let scene: &'static scene::Scene = Box::leak(Box::new(scene));
    let mut config = TrainConfig::resolve(Some(Preset::Fast), &TrainConfig::default(), &[]);
    config.resolution = i32::try_from(size).unwrap_or(256);
    config.white_background = true;
    match Trainer::new(scene, config) {
        Ok(mut trainer) => Box::new(move || {
            if let Err(e) = trainer.step() {
                eprintln!("train step failed: {e}");
            }
        }),
        Err(e) => {
            eprintln!("cannot start the trainer: {e}");
            Box::new(|| {})
        }
    }
}

pub fn register(list: &mut Vec<Benchmark>) {
    list.push(Benchmark {
        name: "train_warmup_step_256",
        size: "256x256, 24 views, ~3k surfels",
        repeats: 20,
        setup: Box::new(|| warmup_step(256)),
    });
    list.push(Benchmark {
        name: "train_warmup_step_400",
        size: "400x400, 24 views, ~3k surfels",
        repeats: 20,
        setup: Box::new(|| warmup_step(400)),
    });
}
