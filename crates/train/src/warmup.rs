//! `warmup`: the whole run (stage 1, then stage 2 unless `--no-mesh-loop`, see [`crate::stage2`])
//! with its outputs (ARCHITECTURE.md layout): `config.json`,
//! `cameras.json`, `log.jsonl` (one line per logged iteration), `checkpoint.bin` and surfel PLYs
//! at every checkpoint, `metrics.json` and `mesh/final.ply` at the end (and `exposure.json`,
//! image name -> `[a, b]`, with `--exposure`). `resume` continues from `checkpoint.bin` and
//! reaches the same result as an uninterrupted run. The metrics render every view without
//! exposure compensation.

use crate::checkpoint;
use crate::config::TrainConfig;
use crate::error::TrainError;
use crate::extract::tsdf_mesh;
use crate::losses::{psnr, ssim};
use crate::trainer::{StepReport, Trainer};
use scene::Scene;
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What the caller sees after each step (the CLI draws a progress bar from it).
pub trait Progress {
    fn step(&mut self, report: &StepReport, total: usize);
}

impl<F: FnMut(&StepReport, usize)> Progress for F {
    fn step(&mut self, report: &StepReport, total: usize) {
        self(report, total)
    }
}

/// Options of one run besides the configuration.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Stop (after writing a checkpoint) once this many iterations are done; `None` = run to the
    /// end. Used to test resumption; a killed process resumes from its last checkpoint instead.
    pub stop_after: Option<usize>,
    /// Skip the final TSDF mesh.
    pub no_mesh: bool,
    /// Run the iterations of both stages on this backend (`None`: the CPU's). The final mesh
    /// and the evaluation run on the CPU from the synced model.
    pub backend: Option<crate::backend::BackendFactory>,
}

/// Final numbers of a run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunSummary {
    /// Iterations of both stages.
    pub iterations: usize,
    pub surfels: usize,
    pub train_seconds: f64,
    pub test_psnr: Option<f64>,
    pub test_ssim: Option<f64>,
    pub train_psnr: f64,
    pub mesh: Option<PathBuf>,
    pub mesh_vertices: usize,
    pub mesh_faces: usize,
    pub finished: bool,
    /// Where the training iterations ran (`cpu`, or the device backend and its adapter).
    pub backend: String,
    /// The instruction set of the CPU's lane kernels (`splat::simd::Level::name`).
    pub simd: String,
    /// Stage 2 (absent with `--no-mesh-loop` or before it ran).
    pub stage2: Option<crate::stage2::Stage2Summary>,
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), TrainError> {
    let text = serde_json::to_string_pretty(value).unwrap_or_default();
    std::fs::write(path, text + "\n").map_err(|e| TrainError::io(path, e))
}

fn write_point_cloud(out: &Path, trainer: &Trainer) -> Result<(), TrainError> {
    let dir = out
        .join("point_cloud")
        .join(format!("iteration_{}", trainer.iteration()));
    std::fs::create_dir_all(&dir).map_err(|e| TrainError::io(&dir, e))?;
    let path = dir.join("point_cloud.ply");
    splat::ply::write_surfels(&path, &trainer.model().surfels)
        .map_err(|e| TrainError::Mesh(format!("{}: {e}", path.display())))
}

/// Mean PSNR and SSIM of `surfels` over `views`.
pub fn evaluate(
    trainer: &Trainer,
    views: &[scene::View],
) -> Result<Option<(f64, f64)>, TrainError> {
    if views.is_empty() {
        return Ok(None);
    }
    let settings = trainer.render_settings();
    let mut state = splat::RenderState::default();
    let (mut p, mut s) = (0.0, 0.0);
    for v in views {
        let out = splat::render(&trainer.model().surfels, &v.camera, &settings, &mut state)?;
        let rgb: Vec<f32> = out.rgb.iter().map(|x| x.clamp(0.0, 1.0)).collect();
        p += psnr(&rgb, &v.image.data);
        s += f64::from(ssim(&rgb, &v.image.data, out.width, out.height, 3));
    }
    let n = views.len() as f64;
    Ok(Some((p / n, s / n)))
}

/// Runs the warm-up from scratch into `out`.
pub fn warmup(
    scene: &Scene,
    config: TrainConfig,
    out: &Path,
    options: &RunOptions,
    progress: &mut dyn Progress,
) -> Result<RunSummary, TrainError> {
    start_outputs(scene, &config, out)?;
    let trainer = Trainer::new(scene, config)?;
    run(trainer, scene, out, options, progress)
}

/// Starts a run in `out` from the finished warm-up of another run (`warm_run/checkpoint.bin`),
/// so that ablations of stage 2 share one warm-up. `config` must agree with the warm-up's own
/// configuration in everything but the stage-2 settings (the error names the first difference);
/// the result is then the same as a run of `config` from scratch.
pub fn from_warmup(
    scene: &Scene,
    config: TrainConfig,
    warm_run: &Path,
    out: &Path,
    options: &RunOptions,
    progress: &mut dyn Progress,
) -> Result<RunSummary, TrainError> {
    let path = warm_run.join("checkpoint.bin");
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    };
    if same(warm_run, out) {
        return Err(TrainError::Config(format!(
            "--warmup-from {} is the output folder itself: use --resume to continue that run",
            warm_run.display()
        )));
    }
    let (warm_config, state) = checkpoint::load(&path)?;
    if let Some(field) = warmup_difference(&warm_config, &config) {
        return Err(TrainError::Config(format!(
            "{}: the warm-up was trained with a different `{field}` than this run asks for",
            path.display()
        )));
    }
    if state.iteration < warm_config.iterations || warm_config.stage2.no_warmup {
        return Err(TrainError::Config(format!(
            "{}: the warm-up stopped at iteration {} of {}; finish it first (train --resume)",
            path.display(),
            state.iteration,
            warm_config.iterations
        )));
    }
    start_outputs(scene, &config, out)?;
    let trainer = Trainer::from_state(scene, config, state);
    run(trainer, scene, out, options, progress)
}

/// The first warm-up setting in which `a` and `b` differ (`None`: same warm-up). Stage-2
/// settings, the checkpoint and log intervals do not change the warm-up's result.
fn warmup_difference(a: &TrainConfig, b: &TrainConfig) -> Option<String> {
    let strip = |c: &TrainConfig| {
        let mut v = serde_json::to_value(c).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            for key in ["stage2", "checkpoint_interval", "log_interval", "mesh"] {
                o.remove(key);
            }
        }
        v
    };
    let (va, vb) = (strip(a), strip(b));
    let (Some(oa), Some(ob)) = (va.as_object(), vb.as_object()) else {
        return Some("configuration".into());
    };
    oa.keys()
        .chain(ob.keys())
        .find(|k| oa.get(*k) != ob.get(*k))
        .cloned()
}

/// Creates `out` with `config.json`, `cameras.json` and an empty `log.jsonl`.
fn start_outputs(scene: &Scene, config: &TrainConfig, out: &Path) -> Result<(), TrainError> {
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    crate::stage2::checkpoint::remove(out)?;
    let config_json = serde_json::to_value(config).unwrap_or_default();
    write_json(&out.join("config.json"), &config_json)?;
    let cameras: Vec<serde_json::Value> = scene
        .train
        .iter()
        .map(|v| json!({"split": "train", "camera": v.camera}))
        .chain(
            scene
                .test
                .iter()
                .map(|v| json!({"split": "test", "camera": v.camera})),
        )
        .collect();
    write_json(
        &out.join("cameras.json"),
        &serde_json::Value::Array(cameras),
    )?;
    let log = out.join("log.jsonl");
    std::fs::write(&log, "").map_err(|e| TrainError::io(&log, e))?;
    Ok(())
}

/// Continues the run saved in `out/checkpoint.bin` (its configuration included).
pub fn resume(
    scene: &Scene,
    out: &Path,
    options: &RunOptions,
    progress: &mut dyn Progress,
) -> Result<RunSummary, TrainError> {
    let (config, state) = checkpoint::load(&out.join("checkpoint.bin"))?;
    let trainer = Trainer::from_state(scene, config, state);
    run(trainer, scene, out, options, progress)
}

/// The configuration stored in a run's checkpoint (to reload its scene the same way).
pub fn checkpoint_config(out: &Path) -> Result<TrainConfig, TrainError> {
    Ok(checkpoint::load(&out.join("checkpoint.bin"))?.0)
}

fn run<'a>(
    mut trainer: Trainer<'a>,
    scene: &'a Scene,
    out: &Path,
    options: &RunOptions,
    progress: &mut dyn Progress,
) -> Result<RunSummary, TrainError> {
    let log_path = out.join("log.jsonl");
    let mut log = std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(&log_path)
        .map_err(|e| TrainError::io(&log_path, e))?;
    let start = Instant::now();
    let total = trainer.config().iterations;
    let warmup_left = !trainer.finished() && !trainer.config().stage2.no_warmup;
    let stage2_left = !trainer.config().stage2.no_mesh_loop;
    let mut backend = match options.backend {
        Some(make) if warmup_left || stage2_left => Some(make()?),
        _ => None,
    };
    let backend_name = backend
        .as_ref()
        .map_or_else(|| trainer.backend(), |b| b.describe());
    if warmup_left {
        if let Some(b) = backend.take() {
            trainer = trainer.with_backend(b)?;
        }
    }
    let save = |trainer: &mut Trainer| -> Result<(), TrainError> {
        trainer.sync()?;
        checkpoint::save(
            &out.join("checkpoint.bin"),
            trainer.config(),
            &trainer.state,
        )?;
        write_point_cloud(out, trainer)
    };
    while !trainer.finished() && !trainer.config().stage2.no_warmup {
        if options.stop_after.is_some_and(|s| trainer.iteration() >= s) {
            save(&mut trainer)?;
            let mut s = summary(&trainer, None, false, 0.0);
            s.backend = backend_name.clone();
            return Ok(s);
        }
        let r = trainer.step()?;
        progress.step(&r, total);
        let c = trainer.config();
        if r.iteration % c.log_interval == 0 || r.iteration == total || r.densify.is_some() {
            let line = json!({
                "iteration": r.iteration, "view": r.view, "loss": r.losses.total,
                "l1": r.losses.l1, "ssim": r.losses.ssim, "scale": r.losses.scale,
                "single_view": r.losses.single_view, "multi_view_geo": r.losses.geometric,
                "multi_view_ncc": r.losses.ncc, "mask": r.losses.mask, "psnr": r.psnr, "surfels": r.surfels,
                "densify": r.densify.map(|d| json!({"cloned": d.cloned, "split": d.split, "pruned": d.pruned})),
                "trimmed": r.trimmed, "seconds": r.times,
            });
            writeln!(log, "{line}").map_err(|e| TrainError::io(&log_path, e))?;
        }
        if c.checkpoint_interval > 0 && r.iteration % c.checkpoint_interval == 0 {
            save(&mut trainer)?;
        }
    }
    save(&mut trainer)?;
    // Stage 2 takes the backend over; the final mesh and the evaluation run on the CPU.
    let backend = match backend {
        Some(b) => b,
        None => trainer.take_backend()?,
    };
    let (mut final_proxy, mut stage2) = (None, None);
    let warmup_iterations = trainer.iteration();
    if !trainer.config().stage2.no_mesh_loop {
        let stop = options
            .stop_after
            .map(|s| s.saturating_sub(warmup_iterations));
        let done = crate::stage2::run(
            &trainer, scene, out, progress, &mut log, &log_path, stop, backend,
        )?;
        if done.stopped {
            let mut s = summary(&done.trainer, None, false, 0.0);
            s.backend = backend_name.clone();
            s.iterations = warmup_iterations + done.trainer.iteration();
            return Ok(s);
        }
        trainer = done.trainer;
        final_proxy = done.final_proxy;
        stage2 = Some(done.summary);
    }
    let train_seconds = start.elapsed().as_secs_f64();
    let mut mesh_path = None;
    let (mut nv, mut nf) = (0, 0);
    if !options.no_mesh {
        let mesh = match final_proxy {
            Some(m) => m,
            None => tsdf_mesh(
                &trainer.model().surfels,
                scene,
                &trainer.render_settings(),
                &trainer.config().mesh,
            )?,
        };
        let dir = out.join("mesh");
        std::fs::create_dir_all(&dir).map_err(|e| TrainError::io(&dir, e))?;
        let path = dir.join("final.ply");
        mesh::io::write_mesh_ply(&path, &mesh)
            .map_err(|e| TrainError::Mesh(format!("{}: {e}", path.display())))?;
        (nv, nf) = (mesh.vertex_count(), mesh.face_count());
        mesh_path = Some(path);
    }
    let mut s = summary(&trainer, mesh_path, true, train_seconds);
    s.mesh_vertices = nv;
    s.mesh_faces = nf;
    s.backend = backend_name.clone();
    s.iterations = warmup_iterations + stage2.as_ref().map_or(0, |x| x.iterations);
    s.stage2 = stage2;
    if let Some((p, q)) = evaluate(&trainer, &scene.test)? {
        s.test_psnr = Some(p);
        s.test_ssim = Some(q);
    }
    s.train_psnr = evaluate(&trainer, &scene.train)?.map_or(f64::NAN, |x| x.0);
    write_json(
        &out.join("metrics.json"),
        &serde_json::to_value(&s).unwrap_or_default(),
    )?;
    if trainer.config().exposure {
        let names = scene.train.iter().map(|v| v.camera.name.as_str());
        write_json(
            &out.join("exposure.json"),
            &trainer.state.exposure.to_json(names),
        )?;
    }
    Ok(s)
}

fn summary(
    trainer: &Trainer,
    mesh: Option<PathBuf>,
    finished: bool,
    train_seconds: f64,
) -> RunSummary {
    RunSummary {
        iterations: trainer.iteration(),
        surfels: trainer.model().count(),
        train_seconds,
        test_psnr: None,
        test_ssim: None,
        train_psnr: f64::NAN,
        mesh,
        mesh_vertices: 0,
        mesh_faces: 0,
        finished,
        backend: "cpu".into(),
        simd: splat::simd::level().name().into(),
        stage2: None,
    }
}
