//! Stage-2 benchmarks: one co-evolution iteration (render, image losses, the proxy chain points
//! -> DPSR -> marching cubes, the mesh raster and losses, the render and mesh-side backwards,
//! Adam) on the synthetic surfel sphere, the same `Trainer::step_mesh` on the CPU backend and on
//! the wgpu one side by side. The mesh-guided rounds every `geo_interval`
//! iterations are not part of it. `_256_r64` runs here; `_800x600_300k_r512` is the H100
//! size (49 training views).

use eval::bench::Benchmark;
use mesh::points::{SampleMode, UnitCube};
use train::backend::{MeshLoopSetup, MeshTerms};
use train::stage2::coevolution::CoTimes;
use train::stage2::orientation::Orientation;
use train::stage2::Stage2Config;
use train::trainer::{PhaseTimes, StepReport};
use train::{TrainConfig, TrainError, Trainer};

fn setup(
    [width, height]: [u32; 2],
    points: usize,
    res: usize,
    device: bool,
) -> Result<Box<dyn FnMut()>, TrainError> {
    let (scene, _) = train::synthetic::sphere_scene_sized(49, [width, height], points, 7);
    // The trainer borrows its scene for as long as the benchmark closure lives.
    let scene: &'static scene::Scene = Box::leak(Box::new(scene));
    let s2 = Stage2Config {
        dpsr_res: res,
        mesh_loss_from: 0,
        ..Stage2Config::default()
    };
    let config = TrainConfig {
        white_background: true,
        multi_view_geo_weight: 0.0,
        multi_view_ncc_weight: 0.0,
        single_view_from: 0,
        densify_from: usize::MAX,
        trim_interval: 0,
        stage2: s2.clone(),
        ..TrainConfig::default()
    };
    let cube = UnitCube::from_bounds([-1.2; 3], [1.2; 3], mesh::points::CUBE_PADDING)
        .ok_or_else(|| TrainError::Mesh("no cube".into()))?;
    let mode = if s2.points_per_surfel == 1 {
        SampleMode::CentreOnly
    } else {
        SampleMode::Paper
    };
    let mut trainer = Trainer::new(scene, config)?;
    if device {
        let dev = gpu_backend::WgpuBackend::open()?;
        eprintln!("{}", dev.describe());
        trainer = trainer.with_backend(dev)?;
    }
    let orientation = Orientation::new(trainer.model().count());
    let setup = MeshLoopSetup {
        res,
        sigma: s2.dpsr_sigma,
        cube,
        mode,
        min_opacity: s2.point_min_opacity,
        prior: None,
    };
    trainer.start_mesh_loop(&setup, &orientation.signs, &orientation.view_acc)?;
    let terms = MeshTerms {
        active: true,
        depth_weight: s2.mesh_depth_weight as f32,
        normal_weight: s2.mesh_normal_weight as f32,
        form: s2.mesh_depth_loss,
        detach_surfel_side: s2.detach_surfel_side,
        extent: scene.extent as f32,
        freeze_rotation: false,
    };
    let mut phases = PhaseLog::default();
    Ok(Box::new(move || match trainer.step_mesh(Some(terms)) {
        Ok(report) => phases.add(&report),
        Err(e) => eprintln!("stage-2 step failed: {e}"),
    }))
}

/// Per-phase means over the benchmark's steps (warm-up included), printed to stderr when the
/// benchmark is done, so a slower step says where it lost its time.
#[derive(Default)]
struct PhaseLog {
    steps: usize,
    times: PhaseTimes,
    mesh: CoTimes,
}

impl PhaseLog {
    fn add(&mut self, r: &StepReport) {
        self.steps += 1;
        let (t, o) = (&mut self.times, &r.times);
        t.render += o.render;
        t.losses += o.losses;
        t.backward += o.backward;
        t.optimiser += o.optimiser;
        t.density += o.density;
        self.mesh.add(&r.mesh_times);
    }
}

impl Drop for PhaseLog {
    fn drop(&mut self) {
        if self.steps == 0 {
            return;
        }
        let ms = |s: f64| 1e3 * s / self.steps as f64;
        let (t, m) = (&self.times, &self.mesh);
        eprintln!(
            "  mean ms over {} steps: render {:.1}, losses {:.1} (mesh: points+dpsr {:.1}, \
             marching cubes {:.1}, raster {:.1}, loss {:.1}, backward {:.1}), backward {:.1}, \
             optimiser {:.1}",
            self.steps,
            ms(t.render),
            ms(t.losses),
            ms(m.points_and_dpsr),
            ms(m.marching_cubes),
            ms(m.mesh_raster),
            ms(m.mesh_loss),
            ms(m.backward),
            ms(t.backward),
            ms(t.optimiser),
        );
    }
}

fn bench(
    name: &'static str,
    size: &'static str,
    dims: [u32; 2],
    points: usize,
    res: usize,
    device: bool,
) -> Benchmark {
    Benchmark {
        name,
        size,
        repeats: if res >= 512 { 3 } else { 10 },
        setup: Box::new(move || match setup(dims, points, res, device) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("{name}: skipped ({e}); the time is of an empty run");
                Box::new(|| {})
            }
        }),
    }
}

/// Appends the stage-2 step benchmarks.
pub fn register(list: &mut Vec<Benchmark>) {
    let small = ("256x256, 49 views, 3k surfels, R=64", [256, 256], 3000, 64);
    let big = (
        "800x600, 49 views, 300k surfels, R=512",
        [800, 600],
        300_000,
        512,
    );
    for (name, (size, dims, points, res), device) in [
        ("train_stage2_step_256_r64_cpu", small, false),
        ("train_stage2_step_256_r64_wgpu", small, true),
        ("train_stage2_step_800x600_300k_r512_cpu", big, false),
        ("train_stage2_step_800x600_300k_r512_wgpu", big, true),
    ] {
        list.push(bench(name, size, dims, points, res, device));
    }
}
