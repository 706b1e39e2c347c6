//! `toposurfel train`: load a scene, run the whole method (warm-up, stage transition, stage-2
//! co-evolution with the proxy mesh; `--no-mesh-loop` stops after the warm-up) and write the
//! outputs of ARCHITECTURE.md, continue a stopped run with `--resume OUT` (from its last
//! checkpoint, in either stage), or start stage 2 from another run's warm-up (`--warmup-from`).

use anyhow::Context;
use clap::parser::ValueSource;
use clap::CommandFactory;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use train::{Preset, RunOptions, StepReport, TrainConfig};

/// Flags of `toposurfel train`.
#[derive(clap::Args)]
pub struct Args {
    /// Scene folder (COLMAP, Blender, instant-ngp or DTU layout); with --resume, default: the
    /// folder the run recorded.
    #[arg(short = 's', long, required_unless_present = "resume")]
    source: Option<PathBuf>,
    /// Output folder.
    #[arg(short = 'o', long, required_unless_present = "resume")]
    output: Option<PathBuf>,
    /// Continue the run in this output folder from its checkpoint.bin.
    #[arg(long, conflicts_with = "output")]
    resume: Option<PathBuf>,
    /// Start stage 2 from the finished warm-up of this earlier run (same warm-up settings; the
    /// stage-2 flags may differ), e.g. for ablations that share one warm-up.
    #[arg(long, conflicts_with = "resume")]
    warmup_from: Option<PathBuf>,
    /// Starting values for the configuration (flags given explicitly override them).
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// Skip the final TSDF mesh.
    #[arg(long)]
    no_mesh: bool,
    /// Do not write the HTML report (OUT/report/index.html, see `toposurfel report`) at the end.
    #[arg(long)]
    no_report: bool,
    /// Where the training iterations run: auto = wgpu on a hardware GPU, else cpu (the choice
    /// and its reason are printed).
    #[arg(long, value_enum, default_value_t = super::backend::Backend::Auto)]
    backend: super::backend::Backend,
    #[command(flatten)]
    config: TrainConfig,
}

/// The ids of the train flags the user typed (clap ids are the field names).
fn explicit_flags() -> Vec<String> {
    explicit_flags_of("train")
}

/// The ids of the flags given on the command line to `subcommand`.
pub(crate) fn explicit_flags_of(subcommand: &str) -> Vec<String> {
    let matches = crate::Cli::command().get_matches();
    let Some((name, m)) = matches.subcommand() else {
        return Vec::new();
    };
    if name != subcommand {
        return Vec::new();
    }
    m.ids()
        .filter(|id| m.value_source(id.as_str()) == Some(ValueSource::CommandLine))
        .map(|id| id.to_string())
        .collect()
}

/// Loads `source` the way a run with `config` sees it (resolution, split, background).
pub(crate) fn load(source: &Path, config: &TrainConfig) -> anyhow::Result<scene::Scene> {
    let options = scene::LoadOptions {
        resolution: config.resolution,
        eval: config.eval,
        background: if config.white_background {
            [1.0; 3]
        } else {
            [0.0; 3]
        },
        ..scene::LoadOptions::default()
    };
    scene::load_scene(source, &options).with_context(|| format!("loading {}", source.display()))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let bar = if std::io::stderr().is_terminal() {
        let b = ProgressBar::new(0);
        b.set_style(
            ProgressStyle::with_template(
                "{bar:30} {pos}/{len} [{elapsed_precise} < {eta_precise}] {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        Some(b)
    } else {
        None
    };
    let mut progress = |r: &StepReport, total: usize| {
        if let Some(b) = &bar {
            b.set_length(total as u64);
            b.set_position(r.iteration as u64);
            if r.iteration.is_multiple_of(10) {
                b.set_message(format!(
                    "loss {:.4}  PSNR {:.2}  surfels {}",
                    r.losses.total, r.psnr, r.surfels
                ));
            }
        }
    };
    let mut options = RunOptions {
        no_mesh: args.no_mesh,
        ..RunOptions::default()
    };
    let summary = if let Some(out) = &args.resume {
        let config = train::warmup::checkpoint_config(out)?;
        let source = super::run_source::resolve(out, args.source.as_deref())?;
        let scene = load(&source, &config)?;
        options.backend = super::backend::choose(args.backend)?;
        train::resume(&scene, out, &options, &mut progress)?
    } else {
        let out = args.output.as_deref().context("--output is required")?;
        let config = TrainConfig::resolve(args.preset, &args.config, &explicit_flags());
        config.validate()?;
        let source = args.source.as_deref().context("-s SCENE is required")?;
        let scene = load(source, &config)?;
        let neighbours = train::neighbour_report::NeighbourReport::new(&scene, &config);
        if let Some(w) = neighbours.warning(&config) {
            eprintln!("warning: {w}");
        }
        options.backend = super::backend::choose(args.backend)?;
        super::run_source::record(out, source)?;
        match &args.warmup_from {
            Some(warm) => train::from_warmup(&scene, config, warm, out, &options, &mut progress)?,
            None => train::warmup(&scene, config, out, &options, &mut progress)?,
        }
    };
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    println!("{}", serde_json::to_string_pretty(&summary)?);
    let out = args.resume.as_ref().or(args.output.as_ref());
    if let Some(out) = out.filter(|_| !args.no_report) {
        // The run's outputs are complete: a report that cannot be written is worth a warning,
        // not a failed run.
        let options = super::report::Options::default();
        let peak = super::report::peak_memory_mib();
        let source = args.source.as_deref();
        match super::report::write(out, source, &out.join("report"), &options, peak) {
            Ok(page) => eprintln!("report: {}", page.display()),
            Err(e) => eprintln!("warning: no report written: {}", crate::error_chain(&e)),
        }
    }
    Ok(())
}
