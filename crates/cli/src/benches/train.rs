//! Training benchmarks: one warm-up iteration (render, losses incl. multi-view, backward, Adam,
//! density bookkeeping) on the synthetic surfel sphere of `train::synthetic` at 256^2 and 400^2,
//! 24 training views, initialised from 3,000 noisy surface points, `fast` preset values. The
//! `_cpu` / `_wgpu` pairs run the same iteration without the multi-view losses (which the wgpu
//! trainer does not have) on each backend, side by side; `_800x600_300k` is the H100 size
//! (49 training views, DTU's count).

use eval::bench::Benchmark;
use train::{Preset, TrainConfig, Trainer};

/// Which trainer a benchmark steps.
#[derive(Clone, Copy, PartialEq)]
enum Backend {
    /// The CPU trainer with the preset's multi-view losses.
    Cpu,
    /// The CPU trainer, multi-view losses off.
    CpuSingleView,
    /// The wgpu trainer (multi-view losses off).
    Wgpu,
}

fn warmup_step(size: u32, backend: Backend) -> Box<dyn FnMut()> {
    warmup_step_sized([size, size], 30, 3000, backend)
}

/// One warm-up step on `views` views of `width x height` with `points` initial surfels.
fn warmup_step_sized(
    [width, height]: [u32; 2],
    views: usize,
    points: usize,
    backend: Backend,
) -> Box<dyn FnMut()> {
    let (scene, _) = train::synthetic::sphere_scene_sized(views, [width, height], points, 7);
    // The trainer borrows its scene for as long as the benchmark closure lives: leak it (once
    // per benchmark process).
    let scene: &'static scene::Scene = Box::leak(Box::new(scene));
    let mut config = TrainConfig::resolve(Some(Preset::Fast), &TrainConfig::default(), &[]);
    config.resolution = i32::try_from(width).unwrap_or(256);
    config.white_background = true;
    if backend != Backend::Cpu {
        config.multi_view_geo_weight = 0.0;
        config.multi_view_ncc_weight = 0.0;
    }
    let trainer = Trainer::new(scene, config).and_then(|t| match backend {
        Backend::Wgpu => {
            let device = gpu_backend::WgpuBackend::open()?;
            eprintln!("{}", device.describe());
            t.with_backend(device)
        }
        _ => Ok(t),
    });
    match trainer {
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
        setup: Box::new(|| warmup_step(256, Backend::Cpu)),
    });
    list.push(Benchmark {
        name: "train_warmup_step_400",
        size: "400x400, 24 views, ~3k surfels",
        repeats: 20,
        setup: Box::new(|| warmup_step(400, Backend::Cpu)),
    });
    list.push(Benchmark {
        name: "train_step_sv_256_cpu",
        size: "256x256, 24 views, ~3k surfels",
        repeats: 20,
        setup: Box::new(|| warmup_step(256, Backend::CpuSingleView)),
    });
    list.push(Benchmark {
        name: "train_step_sv_256_wgpu",
        size: "256x256, 24 views, ~3k surfels",
        repeats: 20,
        setup: Box::new(|| warmup_step(256, Backend::Wgpu)),
    });
    // The H100 size: the warm-up step at 800x600 with 300k surfels (49 views, DTU's).
    let big = "800x600, 49 views, 300k surfels";
    list.push(Benchmark {
        name: "train_step_sv_800x600_300k_cpu",
        size: big,
        repeats: 5,
        setup: Box::new(|| warmup_step_sized([800, 600], 49, 300_000, Backend::CpuSingleView)),
    });
    list.push(Benchmark {
        name: "train_step_sv_800x600_300k_wgpu",
        size: big,
        repeats: 5,
        setup: Box::new(|| warmup_step_sized([800, 600], 49, 300_000, Backend::Wgpu)),
    });
}
