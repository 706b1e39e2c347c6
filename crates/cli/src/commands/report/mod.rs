//! `toposurfel report RUN`: a page a person can read to see whether a training run worked,
//! written into `RUN/report/` (or `-o DIR`) as one self-contained `index.html` (inline CSS and
//! SVG charts, no scripts, nothing fetched) and the PNG images beside it in `img/`.
//!
//! It shows the run summary (`metrics.json`), charts of the log (losses, PSNR, SSIM, surfel
//! count, step time, with the start of stage 2 marked), a few test views (training views when
//! there is no test split) as ground truth, render, error, rendered depth and normal, the final
//! mesh shaded from the same cameras, the step time per phase, and the configuration against
//! the defaults. When the scene has a ground truth (`SCENE/gt_mesh.ply`, from `toposurfel
//! synth`), it also scores the mesh (the chamfer protocol of `toposurfel eval`) and colours it
//! by signed distance. `train` writes the report at the end unless given `--no-report`.

mod charts;
mod config_diff;
mod facts;
mod gallery;
mod geometry;
mod html;
mod log;
mod mesh_views;
mod picture;
mod plots;
mod views;

use anyhow::Context;
use std::path::{Path, PathBuf};

/// Flags of `toposurfel report`.
#[derive(clap::Args)]
pub struct Args {
    /// A `train` output folder.
    pub run: PathBuf,
    /// Scene folder (default: the folder the run recorded).
    #[arg(short = 's', long = "source")]
    pub source: Option<PathBuf>,
    /// Output folder (default: RUN/report).
    #[arg(short = 'o', long)]
    pub output: Option<PathBuf>,
    /// Views shown, spread over the test split (the training split when there is none).
    #[arg(long, default_value_t = Options::default().views)]
    pub views: usize,
    /// Distance threshold of precision/recall/F against a ground truth, in scene units
    /// (synthetic scenes fit the unit sphere; the quality benchmarks use 0.01).
    #[arg(long, default_value_t = Options::default().threshold)]
    pub threshold: f64,
}

/// What the report shows; `train`'s end-of-run report uses the defaults.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    pub views: usize,
    pub threshold: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            views: 4,
            threshold: 0.01,
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let output = args.output.unwrap_or_else(|| args.run.join("report"));
    let options = Options {
        views: args.views,
        threshold: args.threshold,
    };
    let page = write(&args.run, args.source.as_deref(), &output, &options, None)?;
    println!("{}", page.display());
    Ok(())
}

/// The peak resident memory of this process so far (VmHWM, Linux), MiB.
pub fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Reads `path` as JSON; `None` when the file does not exist.
fn read_json(path: &Path) -> anyhow::Result<Option<serde_json::Value>> {
    match std::fs::read_to_string(path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .with_context(|| format!("{}: malformed JSON", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// The peak memory a run recorded: the quality benchmarks write `peak_rss_mib` into
/// `quality_row.json` beside the run.
fn recorded_peak_memory(run: &Path) -> Option<f64> {
    let row = read_json(&run.join("quality_row.json")).ok()??;
    row["peak_rss_mib"].as_f64()
}

/// The scores of `final_mesh` against `source/gt_mesh.ply`, when the scene has one. A failure
/// becomes a note on the page: the rest of the report is still worth reading.
fn score_against_gt(
    final_mesh: &mesh::Mesh,
    source: &Path,
    threshold: f64,
    notes: &mut Vec<String>,
) -> Option<geometry::GeometryScores> {
    let gt_path = source.join("gt_mesh.ply");
    if !gt_path.is_file() {
        return None;
    }
    if final_mesh.triangles.is_empty() {
        notes.push("The final mesh has no faces: nothing to score.".into());
        return None;
    }
    let scored = scene::load_cameras(source, &scene::LoadOptions::default())
        .with_context(|| format!("loading scene {}", source.display()))
        .and_then(|scene| {
            let observers = scene.train.into_iter().map(|v| v.camera).collect();
            geometry::score(final_mesh, &gt_path, observers, threshold)
        });
    match scored {
        Ok(s) => {
            notes.extend(s.note.clone());
            Some(s)
        }
        Err(e) => {
            notes.push(format!(
                "No scores against {}: {}",
                gt_path.display(),
                crate::error_chain(&e)
            ));
            None
        }
    }
}

/// Writes the report of run `run` into `output` and returns the page's path. `source` overrides
/// the scene folder the run recorded; `peak_memory` (MiB) is the training process's, when known.
pub fn write(
    run: &Path,
    source: Option<&Path>,
    output: &Path,
    options: &Options,
    peak_memory: Option<f64>,
) -> anyhow::Result<PathBuf> {
    if !run.is_dir() {
        anyhow::bail!(
            "{}: not a folder (expected a train output folder)",
            run.display()
        );
    }
    anyhow::ensure!(
        options.threshold.is_finite() && options.threshold > 0.0,
        "--threshold must be a positive number, got {}",
        options.threshold
    );
    let loaded = crate::commands::render::load_run(run, source)?;
    let config_path = run.join("config.json");
    let config = read_json(&config_path)?
        .with_context(|| format!("{}: not a train output folder", config_path.display()))?;
    let warmup = if config["stage2"]["no_warmup"].as_bool() == Some(true) {
        0
    } else {
        config["iterations"].as_u64().unwrap_or(0) as usize
    };
    let log = log::TrainLog::read(&run.join("log.jsonl"), warmup)?;
    let metrics = read_json(&run.join("metrics.json"))?;
    let mut notes = Vec::new();
    if metrics.is_none() {
        notes.push("No metrics.json: the run has not finished (or was stopped).".to_string());
    }

    let mesh_path = run.join("mesh").join("final.ply");
    let final_mesh = if mesh_path.is_file() {
        Some(
            mesh::io::read_mesh(&mesh_path)
                .with_context(|| format!("reading the final mesh {}", mesh_path.display()))?,
        )
    } else {
        notes.push(format!("No final mesh at {}.", mesh_path.display()));
        None
    };
    let scores = match &final_mesh {
        Some(m) => score_against_gt(m, &loaded.source, options.threshold, &mut notes),
        None => None,
    };

    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    // Absolute, so that `report .` still names the run.
    let run_path = std::fs::canonicalize(run).unwrap_or_else(|_| run.to_path_buf());
    let header = vec![
        ("run".to_string(), run_path.display().to_string()),
        ("scene".to_string(), loaded.source.display().to_string()),
        ("surfels".to_string(), loaded.ply.display().to_string()),
    ];
    let sh_degree = config["sh_degree"]
        .as_u64()
        .map_or(3, |d| d.min(3) as usize);
    let mesh_input = final_mesh.as_ref().map(|mesh| gallery::MeshInput {
        mesh,
        error: scores
            .as_ref()
            .and_then(|s| Some((s.vertex_distance.as_deref()?, s.scale))),
    });
    let proxies = gallery::proxy_snapshots(run);
    let gallery = gallery::write(
        loaded,
        sh_degree,
        options.views,
        mesh_input.as_ref(),
        &proxies,
        output,
    )?;
    let page = html::Page {
        title: format!(
            "toposurfel report: {}",
            run_path.file_name().map_or_else(
                || run_path.display().to_string(),
                |n| n.to_string_lossy().into_owned()
            )
        ),
        header,
        summary: facts::summary(
            metrics.as_ref(),
            &log,
            peak_memory.or_else(|| recorded_peak_memory(run)),
        ),
        geometry: scores.as_ref().map(facts::geometry).unwrap_or_default(),
        notes,
        charts: charts::charts(&log, metrics.as_ref())?,
        views_caption: gallery.caption,
        view_columns: gallery.columns,
        view_rows: gallery.rows,
        proxy_strip: gallery.proxy_strip,
        small_images: gallery.small,
        mesh_error_scale: scores
            .as_ref()
            .filter(|s| s.vertex_distance.is_some())
            .map(|s| s.scale),
        timings: facts::timings(&log),
        config: config_diff::compare(&config)?,
    };
    let path = output.join("index.html");
    std::fs::write(&path, html::render(&page))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}
