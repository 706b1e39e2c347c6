//! Stage 2 of TopoSurfel (ALGORITHM.md sections 4-7): the stage transition and the co-evolution
//! of the surfels with their differentiable proxy mesh.
//!
//! [`run`] takes the finished warm-up trainer and
//! 1. fuses the initial mesh (TSDF of the rendered plane depth, `mesh/initial.ply`), repairs it,
//!    and re-initialises one surfel per face (a random subset of `max_surfels` faces when the
//!    mesh has more), keeping far opaque warm-up surfels as background when the hybrid rule says
//!    so (the decision is logged);
//! 2. trains a fresh [`Trainer`] over the new surfels with the stage's schedule (iterations,
//!    position decay and densification counted from the stage start, no opacity reset), whose
//!    steps carry the stage's [`MeshTerms`] (on the CPU, [`coevolution::CoEvolution`]): proxy
//!    mesh, mesh losses and their gradients through the whole chain, rotation freeze;
//! 3. every `geo_interval` iterations rebuilds the proxy of the current surfels, finds the
//!    nearest faces, prunes and densifies guided by the mesh ([`geo_density`]), and refreshes
//!    the DPSR normal orientation ([`orientation`]);
//! 4. writes proxy snapshots and, with `--final-mesh proxy`, returns the proxy at the final
//!    resolution (the TSDF final mesh is made by the caller from the returned trainer).
//!
//! Resumption: `checkpoint.bin` keeps the end of the warm-up while stage 2 runs, and every
//! `checkpoint_interval` stage-2 iterations (and at its end) [`checkpoint`] saves the stage's
//! state beside it, so `--resume` continues from there with the same result as an uninterrupted
//! run (same seed and thread count).

pub mod checkpoint;
pub mod coevolution;
pub mod config;
pub mod geo_density;
pub mod orientation;
pub mod proxy;
pub mod reinit;

pub use config::{FinalMesh, Hybrid, NormalFlip, Stage2Config};

use crate::backend::{Backend, MeshLoopSetup, MeshTerms};
use crate::config::TrainConfig;
use crate::error::TrainError;
use crate::extract::tsdf_mesh;
use crate::model::Model;
use crate::trainer::{Trainer, TrainerState};
use crate::warmup::Progress;
use coevolution::{proxy_inputs, CoTimes};
use mesh::points::{SampleMode, UnitCube, CUBE_PADDING};
use mesh::Mesh;
use orientation::{Orientation, Reference, RefreshParams};
use proxy::ProxyChain;
use scene::rng::Xoshiro256PlusPlus;
use scene::Scene;
use serde_json::json;
use splat::surfels::sigmoid;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

/// Decay of the view statistics at each orientation refresh (the code's 0.5).
const VIEW_DECAY: f32 = 0.5;
/// Mesh-guided densification skips faces whose nearest surfel is within E / this.
const GEO_DENSIFY_DIVISOR: f64 = 500.0;

/// Mean seconds of one mesh-loss iteration of stage 2, by phase.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct IterationTimes {
    /// Surfel render(s) of the view (and the neighbour for multi-view).
    pub render: f64,
    pub points_and_dpsr: f64,
    pub marching_cubes: f64,
    pub mesh_raster: f64,
    pub mesh_loss: f64,
    /// Mesh-side backward: rasteriser, marching cubes, DPSR, point sampling.
    pub mesh_backward: f64,
    /// Surfel renderer backward (and the scale loss).
    pub render_backward: f64,
    pub optimiser: f64,
    /// Whole step, measured around it.
    pub total: f64,
}

/// What stage 2 did.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Stage2Summary {
    pub iterations: usize,
    pub surfels: usize,
    pub max_surfels_seen: usize,
    pub initial_mesh_faces: usize,
    /// Holes of the initial mesh closed by the repair, and boundary edges it left open.
    pub initial_holes_closed: usize,
    pub initial_holes_open_edges: usize,
    pub reinit_surfels: usize,
    pub background_surfels: usize,
    pub hybrid: bool,
    /// Opacity-weighted share of the opaque warm-up surfels within beta E of the initial mesh.
    pub hybrid_coverage: f64,
    pub transition_seconds: f64,
    pub seconds: f64,
    pub geo_densified: usize,
    pub geo_pruned: usize,
    pub proxy_faces: usize,
    /// Mean over the iterations with the mesh losses on (since the last resume).
    pub mean_times: IterationTimes,
    pub mesh_iterations: usize,
}

/// The finished stage: its trainer (surfels for the final TSDF mesh), the final proxy mesh with
/// `--final-mesh proxy`, and the summary; `stopped` when it stopped early (`stop_after`).
pub struct Stage2Outcome<'a> {
    pub trainer: Trainer<'a>,
    pub final_proxy: Option<Mesh>,
    pub summary: Stage2Summary,
    pub stopped: bool,
}

/// The warm-up configuration as seen by the stage-2 trainer: the stage's length and
/// densification stop, no opacity reset, the depth losses on from the start.
pub fn stage_config(config: &TrainConfig) -> TrainConfig {
    let s = &config.stage2;
    TrainConfig {
        iterations: s.stage2_iterations.max(1),
        densify_until: s.stage2_densify_until,
        trim_until: config.trim_until.min(s.stage2_densify_until),
        opacity_reset_interval: 0,
        single_view_from: 0,
        multi_view_from: 0,
        ..config.clone()
    }
}

fn mesh_error(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Mesh(format!("{}: {e}", path.display()))
}

fn write_mesh(path: &Path, mesh: &Mesh) -> Result<(), TrainError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    }
    mesh::io::write_mesh_ply(path, mesh).map_err(|e| mesh_error(path, e))
}

fn refresh_params(s: &Stage2Config, decay: f32) -> RefreshParams {
    RefreshParams {
        mode: s.normal_flip,
        gamma: s.orientation_gamma as f32,
        tau_cos: s.orientation_tau_cos as f32,
        decay,
    }
}

fn sample_mode(s: &Stage2Config) -> SampleMode {
    if s.points_per_surfel == 1 {
        SampleMode::CentreOnly
    } else {
        SampleMode::Paper
    }
}

/// The unit cube of the initial mesh, or of the opaque surfels without one.
fn unit_cube(initial: Option<&Mesh>, model: &Model, min_opacity: f64) -> Option<UnitCube> {
    if let Some((lo, hi)) = initial.and_then(Mesh::bounds) {
        return UnitCube::from_bounds(lo.map(f64::from), hi.map(f64::from), CUBE_PADDING);
    }
    let s = &model.surfels;
    let pts: Vec<[f32; 3]> = (0..s.count())
        .filter(|&i| f64::from(sigmoid(s.opacity_logits[i])) > min_opacity)
        .map(|i| s.means[i])
        .collect();
    UnitCube::around(if pts.is_empty() { &s.means } else { &pts })
}

struct Transition {
    initial: Option<Mesh>,
    model: Model,
    summary: Stage2Summary,
}

fn transition(warm: &Trainer, scene: &Scene, out: &Path) -> Result<Transition, TrainError> {
    let _span = tracing::trace_span!("stage2_transition").entered();
    let config = warm.config();
    let s = &config.stage2;
    let e = scene.extent;
    let mut summary = Stage2Summary::default();
    let warm_surfels = &warm.model().surfels;
    if s.no_warmup {
        let mut model = Model::new(warm_surfels.clone());
        model.sh_degree = warm.model().sh_degree;
        summary.reinit_surfels = model.count();
        return Ok(Transition {
            initial: None,
            model,
            summary,
        });
    }
    let raw = tsdf_mesh(warm_surfels, scene, &warm.render_settings(), &config.mesh)?;
    let initial = if s.no_repair {
        raw
    } else {
        let (mesh, holes) = reinit::repair(&raw, e, s.repair_max_hole_edges);
        summary.initial_holes_closed = holes.closed;
        summary.initial_holes_open_edges = holes.open_edges;
        mesh
    };
    if initial.face_count() == 0 {
        return Err(TrainError::Mesh(
            "the initial TSDF mesh after the warm-up is empty: nothing to re-initialise from"
                .into(),
        ));
    }
    write_mesh(&out.join("mesh").join("initial.ply"), &initial)?;
    summary.initial_mesh_faces = initial.face_count();
    let surfels = if s.no_hybrid_init {
        summary.reinit_surfels = warm_surfels.count();
        warm_surfels.clone()
    } else {
        let all = reinit::surfels_from_mesh(&initial, e);
        // One surfel per face, within the surfel budget (a fine TSDF voxel gives many faces).
        let mut rng = Xoshiro256PlusPlus::new(config.seed ^ 0x5245_494e_4954);
        let keep = reinit::subsample(all.count(), config.max_surfels, &mut rng);
        let mut mesh_surfels = reinit::select(&all, &keep);
        summary.reinit_surfels = mesh_surfels.count();
        let index = mesh::spatial::FaceIndex::new(&initial)
            .ok_or_else(|| TrainError::Mesh("initial mesh without faces".into()))?;
        let choice = reinit::choose_background(
            warm_surfels,
            &index,
            s.hybrid,
            s.hybrid_beta * e,
            (10.0 * config.opacity_cull) as f32,
            s.hybrid_coverage,
        );
        let background = reinit::select(warm_surfels, &choice.background);
        summary.hybrid = choice.hybrid;
        summary.hybrid_coverage = choice.coverage;
        summary.background_surfels = background.count();
        let m = &mut mesh_surfels;
        m.means.extend_from_slice(&background.means);
        m.rotations.extend_from_slice(&background.rotations);
        m.log_scales.extend_from_slice(&background.log_scales);
        m.opacity_logits
            .extend_from_slice(&background.opacity_logits);
        m.sh.extend_from_slice(&background.sh);
        mesh_surfels
    };
    let mut model = Model::new(surfels);
    model.sh_degree = warm.model().sh_degree;
    Ok(Transition {
        initial: Some(initial),
        model,
        summary,
    })
}

/// Where stage 2 starts: fresh from the transition, or from its checkpoint.
struct Start {
    initial: Option<Mesh>,
    cube: UnitCube,
    rng: Xoshiro256PlusPlus,
    orientation: Option<Orientation>,
    state: TrainerState,
    summary: Stage2Summary,
}

/// The transition (logged), or the stage-2 checkpoint in `out` when there is one.
fn start(
    warm: &Trainer,
    scene: &Scene,
    out: &Path,
    log: &mut dyn Write,
    log_path: &Path,
) -> Result<Start, TrainError> {
    let config = warm.config();
    let s2 = &config.stage2;
    if let Some(c) = checkpoint::load(out)? {
        let expected = serde_json::to_value(stage_config(config)).ok();
        if serde_json::to_value(&c.config).ok() != expected {
            return Err(TrainError::Config(format!(
                "{}: saved by a run with other settings than {}; remove it to restart stage 2",
                checkpoint::path(out).display(),
                out.join("checkpoint.bin").display()
            )));
        }
        tracing::info!(iteration = c.state.iteration, "stage 2 resumed");
        return Ok(Start {
            initial: c.initial,
            cube: c.cube,
            rng: c.rng,
            orientation: Some(c.orientation),
            state: c.state,
            summary: c.summary,
        });
    }
    let Transition {
        initial,
        model,
        summary,
    } = transition(warm, scene, out)?;
    let line = json!({
        "stage": 2, "event": "transition", "initial_mesh_faces": summary.initial_mesh_faces,
        "holes_closed": summary.initial_holes_closed,
        "open_boundary_edges": summary.initial_holes_open_edges,
        "reinit_surfels": summary.reinit_surfels, "hybrid": summary.hybrid,
        "hybrid_mode": s2.hybrid, "hybrid_coverage": summary.hybrid_coverage,
        "background_surfels": summary.background_surfels, "surfels": model.count(),
    });
    writeln!(log, "{line}").map_err(|err| TrainError::io(log_path, err))?;
    tracing::info!(
        hybrid = summary.hybrid,
        coverage = summary.hybrid_coverage,
        background = summary.background_surfels,
        "stage 2 re-initialisation"
    );
    let cube = unit_cube(initial.as_ref(), &model, s2.point_min_opacity)
        .ok_or_else(|| TrainError::Mesh("no finite bounds for the DPSR unit cube".into()))?;
    Ok(Start {
        initial,
        cube,
        rng: Xoshiro256PlusPlus::new(config.seed ^ 0x5354_4147_4532),
        orientation: None,
        state: TrainerState {
            model,
            rng: Xoshiro256PlusPlus::new(config.seed.wrapping_add(2)),
            iteration: 0,
            order: Vec::new(),
            exposure: warm.state.exposure.clone(),
        },
        summary,
    })
}

/// Runs the transition and stage 2 after the finished warm-up `warm` (see the module docs) on
/// `backend` (the warm-up's, handed over), appending log lines to `log` (`log_path` names it
/// in errors); stops after `stop_after` stage-2 iterations when given, leaving its checkpoint.
#[allow(clippy::too_many_arguments)] // the run's context, each used
pub fn run<'a>(
    warm: &Trainer<'a>,
    scene: &'a Scene,
    out: &Path,
    progress: &mut dyn Progress,
    log: &mut dyn Write,
    log_path: &Path,
    stop_after: Option<usize>,
    backend: Box<dyn Backend>,
) -> Result<Stage2Outcome<'a>, TrainError> {
    let begin = Instant::now();
    let config = warm.config().clone();
    let s2 = config.stage2.clone();
    let e = scene.extent;
    let Start {
        initial,
        cube,
        mut rng,
        orientation,
        state,
        mut summary,
    } = start(warm, scene, out, log, log_path)?;
    let prior = initial
        .as_ref()
        .filter(|_| !s2.no_surface_prior)
        .map(|m| m.positions.as_slice());
    let setup = |res: usize| MeshLoopSetup {
        res,
        sigma: s2.dpsr_sigma,
        cube,
        mode: sample_mode(&s2),
        min_opacity: s2.point_min_opacity,
        prior,
    };
    let reference = initial.as_ref().and_then(Reference::new);
    // The host's orientation rows; the backend keeps its own copy for the steps.
    let mut orientation = match orientation {
        Some(o) => o,
        None => {
            let mut o = Orientation::new(state.model.count());
            o.refresh(
                &state.model.surfels,
                reference.as_ref(),
                &refresh_params(&s2, 1.0),
                &mut rng,
            );
            summary.max_surfels_seen = state.model.count();
            summary.transition_seconds = begin.elapsed().as_secs_f64();
            o
        }
    };
    let mut trainer =
        Trainer::from_state(scene, stage_config(&config), state).with_backend(backend)?;
    trainer.start_mesh_loop(
        &setup(s2.dpsr_res),
        &orientation.signs,
        &orientation.view_acc,
    )?;
    let mut proxy_faces = 0;
    let total = trainer.config().iterations;
    let mut sums = IterationTimes::default();
    let mut co_sums = CoTimes::default();
    let mut timed = 0usize;
    let seconds_before = summary.seconds;
    let save = |trainer: &mut Trainer,
                orientation: &mut Orientation,
                rng: &Xoshiro256PlusPlus,
                summary: &Stage2Summary| {
        pull(trainer, orientation)?;
        let mut summary = summary.clone();
        summary.seconds = seconds_before + begin.elapsed().as_secs_f64();
        checkpoint::save(
            out,
            &checkpoint::Stage2Checkpoint {
                config: trainer.config().clone(),
                state: trainer.state.clone(),
                initial: initial.as_ref().map(|m| Mesh {
                    positions: m.positions.clone(),
                    triangles: m.triangles.clone(),
                    ..Mesh::default()
                }),
                cube,
                rng: rng.clone(),
                orientation: orientation.clone(),
                summary,
            },
        )
    };
    while !trainer.finished() {
        if stop_after.is_some_and(|s| trainer.iteration() >= s) {
            save(&mut trainer, &mut orientation, &rng, &summary)?;
            return Ok(Stage2Outcome {
                trainer,
                final_proxy: None,
                summary,
                stopped: true,
            });
        }
        let t = Instant::now();
        let r = trainer.step_mesh(Some(mesh_terms(&s2, e, trainer.iteration() + 1)))?;
        if let Some(old) = &r.pre_density_means {
            // The backend accumulated this step's view directions over the old rows.
            orientation.view_acc = trainer.download_view_acc()?;
            orientation.remap(old, &trainer.model().surfels.means);
            trainer.upload_orientation(&orientation.signs, &orientation.view_acc)?;
        }
        let step_seconds = t.elapsed().as_secs_f64();
        let k = r.iteration;
        if r.proxy_faces > 0 {
            proxy_faces = r.proxy_faces;
        }
        if r.mesh.count > 0 {
            summary.mesh_iterations += 1;
            timed += 1;
            sums.render += r.times.render;
            sums.render_backward += r.times.backward;
            sums.optimiser += r.times.optimiser;
            sums.total += step_seconds;
            co_sums.add(&r.mesh_times);
        }
        if k % s2.geo_interval == 0 {
            pull(&mut trainer, &mut orientation)?;
            let camera = &scene.train[r.view].camera;
            let proxy = if s2.no_geo_density {
                None
            } else {
                proxy_with_visibility(&mut trainer, camera)?
            };
            if let Some((m, _)) = &proxy {
                proxy_faces = m.face_count();
            }
            geo_step(
                &mut trainer,
                &mut orientation,
                &reference,
                scene,
                proxy,
                &mut rng,
                &mut summary,
            )?;
            trainer.upload_model()?;
            trainer.upload_orientation(&orientation.signs, &orientation.view_acc)?;
        }
        if s2.proxy_snapshot_interval > 0 && k % s2.proxy_snapshot_interval == 0 {
            let snapshot = trainer.proxy_mesh()?.unwrap_or_default();
            let path = out.join("mesh").join(format!("proxy_iteration_{k}.ply"));
            write_mesh(&path, &snapshot)?;
        }
        summary.max_surfels_seen = summary.max_surfels_seen.max(trainer.model().count());
        progress.step(&r, total);
        if k % config.log_interval == 0 || k == total || r.densify.is_some() {
            let line = json!({
                "stage": 2, "iteration": k, "view": r.view, "loss": r.losses.total,
                "l1": r.losses.l1, "ssim": r.losses.ssim, "scale": r.losses.scale,
                "single_view": r.losses.single_view, "multi_view_geo": r.losses.geometric,
                "multi_view_ncc": r.losses.ncc, "mask": r.losses.mask, "mesh_depth": r.mesh.depth,
                "mesh_normal": r.mesh.normal, "mesh_pixels": r.mesh.count, "psnr": r.psnr,
                "surfels": r.surfels, "proxy_faces": proxy_faces,
                "densify": r.densify.map(|d| json!({"cloned": d.cloned, "split": d.split, "pruned": d.pruned})),
                "trimmed": r.trimmed, "seconds": r.times, "proxy_seconds": r.mesh_times,
            });
            writeln!(log, "{line}").map_err(|err| TrainError::io(log_path, err))?;
        }
        if (config.checkpoint_interval > 0 && k % config.checkpoint_interval == 0) || k == total {
            save(&mut trainer, &mut orientation, &rng, &summary)?;
        }
    }
    pull(&mut trainer, &mut orientation)?;
    // The final mesh and the evaluation run on the CPU from the synced state.
    drop(trainer.take_backend()?);
    let n = timed.max(1) as f64;
    summary.mean_times = IterationTimes {
        render: sums.render / n,
        points_and_dpsr: co_sums.points_and_dpsr / n,
        marching_cubes: co_sums.marching_cubes / n,
        mesh_raster: co_sums.mesh_raster / n,
        mesh_loss: co_sums.mesh_loss / n,
        mesh_backward: co_sums.backward / n,
        render_backward: sums.render_backward / n,
        optimiser: sums.optimiser / n,
        total: sums.total / n,
    };
    let dir = out.join("point_cloud").join(format!(
        "iteration_{}",
        warm.iteration() + trainer.iteration()
    ));
    std::fs::create_dir_all(&dir).map_err(|err| TrainError::io(&dir, err))?;
    let path = dir.join("point_cloud.ply");
    splat::ply::write_surfels(&path, &trainer.model().surfels)
        .map_err(|err| mesh_error(&path, err))?;
    let final_proxy = if s2.final_mesh == FinalMesh::Proxy {
        let res = if s2.final_proxy_res > 0 {
            s2.final_proxy_res
        } else {
            s2.dpsr_res
        };
        let fin = setup(res);
        let mut chain = ProxyChain::<f32>::from_setup(&fin)
            .map_err(|err| TrainError::Mesh(format!("proxy mesh at R = {res}: {err}")))?;
        let built = chain
            .build(&proxy_inputs(trainer.model(), &orientation.signs))
            .map_err(|err| TrainError::Mesh(format!("final proxy mesh: {err}")))?;
        if !built || chain.triangles().is_empty() {
            return Err(TrainError::Mesh("the final proxy mesh is empty".into()));
        }
        Some(crate::extract::clean_mesh(
            &chain.mesh(),
            config.mesh.clusters,
            scene,
        )?)
    } else {
        None
    };
    summary.iterations = trainer.iteration();
    summary.surfels = trainer.model().count();
    summary.proxy_faces = proxy_faces;
    summary.seconds = seconds_before + begin.elapsed().as_secs_f64();
    Ok(Stage2Outcome {
        trainer,
        final_proxy,
        summary,
        stopped: false,
    })
}

/// One round of mesh-guided evolution on the current surfels: with `proxy` (the proxy mesh of
/// the current surfels and the visibility of its faces in the last view), nearest faces, prune
/// and densify (unless `--no-geo-density`); then the orientation refresh.
fn geo_step(
    trainer: &mut Trainer,
    orientation: &mut Orientation,
    reference: &Option<Reference>,
    scene: &Scene,
    proxy: Option<(Mesh, Vec<bool>)>,
    rng: &mut Xoshiro256PlusPlus,
    summary: &mut Stage2Summary,
) -> Result<(), TrainError> {
    let _span = tracing::trace_span!("stage2_geo_step").entered();
    let s2 = trainer.config().stage2.clone();
    let e = scene.extent;
    let max_surfels = trainer.config().max_surfels;
    if let (false, Some((proxy, visible))) = (s2.no_geo_density, proxy) {
        let model = &mut trainer.state.model;
        if let Some(nearest) = geo_density::correspondences(model, &proxy, s2.exact_nearest) {
            let keep = geo_density::prune_mask(
                model,
                &nearest,
                s2.geo_prune_distance * e,
                s2.geo_prune_opacity as f32,
            );
            let pruned = keep.iter().filter(|&&k| !k).count();
            if pruned > 0 && pruned < model.count() {
                model.retain(&keep);
                orientation.retain(&keep);
                summary.geo_pruned += pruned;
            }
            let kept: Vec<_> = if pruned > 0 && pruned < keep.len() {
                nearest
                    .iter()
                    .zip(&keep)
                    .filter(|(_, &k)| k)
                    .map(|(n, _)| *n)
                    .collect()
            } else {
                nearest
            };
            let new = geo_density::densify_surfels(
                model,
                &proxy,
                &kept,
                &visible,
                e / GEO_DENSIFY_DIVISOR,
                max_surfels.saturating_sub(model.count()),
            );
            model.append(&new);
            orientation.extend(new.count());
            summary.geo_densified += new.count();
        }
    }
    orientation.refresh(
        &trainer.model().surfels,
        reference.as_ref(),
        &refresh_params(&s2, VIEW_DECAY),
        rng,
    );
    Ok(())
}

/// Stage 2's terms at stage-2 iteration `k`.
fn mesh_terms(s2: &Stage2Config, extent: f64, k: usize) -> MeshTerms {
    let weighted = s2.mesh_depth_weight > 0.0 || s2.mesh_normal_weight > 0.0;
    MeshTerms {
        active: k > s2.mesh_loss_from && weighted,
        depth_weight: s2.mesh_depth_weight as f32,
        normal_weight: s2.mesh_normal_weight as f32,
        form: s2.mesh_depth_loss,
        detach_surfel_side: s2.detach_surfel_side,
        extent: extent as f32,
        freeze_rotation: k <= s2.freeze_rotation_for,
    }
}

/// Brings the host's model and orientation statistics up to date with the backend.
fn pull(trainer: &mut Trainer, orientation: &mut Orientation) -> Result<(), TrainError> {
    trainer.sync()?;
    orientation.view_acc = trainer.download_view_acc()?;
    Ok(())
}

/// The backend's proxy of the current surfels and its faces' visibility in `camera`
/// (rasterised on the host), `None` when the proxy is empty.
fn proxy_with_visibility(
    trainer: &mut Trainer,
    camera: &scene::Camera,
) -> Result<Option<(Mesh, Vec<bool>)>, TrainError> {
    let Some(m) = trainer.proxy_mesh()? else {
        return Ok(None);
    };
    if m.face_count() == 0 {
        return Ok(None);
    }
    let r = mesh::raster::rasterize(&m.positions, &m.triangles, camera, coevolution::MESH_NEAR)
        .map_err(|err| TrainError::Mesh(format!("proxy mesh raster: {err}")))?;
    Ok(Some((m, r.face_visible)))
}
