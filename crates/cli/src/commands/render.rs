//! `toposurfel render`: renders a 3DGS-convention surfel PLY into every camera of a scene split
//! and writes `DIR/rgb/NAME.png` (colour clamped to [0, 1], 8-bit sRGB values as stored), and with
//! `--save-depth` also `DIR/depth/NAME.npy` (float32 plane depth, H x W, 0 where empty) and
//! `DIR/alpha/NAME.npy` (float32 accumulated opacity). Only camera files and image headers are
//! read (`scene::load_cameras`), never the pixels.
//!
//! With `-m OUT` (a `train` output folder) it renders the run's latest surfels with the run's
//! resolution, background and split, also writes the split's ground-truth images to `DIR/gt/`,
//! and scores the 8-bit renders against them (PSNR/SSIM as 3DGS's `metrics.py`) into
//! `DIR/metrics.json` (default `DIR` = `OUT/render_SPLIT`).

use anyhow::Context;
use scene::LoadOptions;
use splat::{render, RenderSettings, RenderState};
use std::path::{Path, PathBuf};

/// Which split to render.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Split {
    Train,
    Test,
}

/// Flags of `toposurfel render`.
#[derive(clap::Args)]
pub struct Args {
    /// Surfels in the 3DGS PLY convention.
    #[arg(long, required_unless_present = "model", conflicts_with = "model")]
    pub ply: Option<PathBuf>,
    /// A `train` output folder: render its latest surfels with its settings and score them.
    #[arg(short = 'm', long)]
    pub model: Option<PathBuf>,
    /// Scene folder (COLMAP, DTU, Blender or instant-ngp layout; detected); with -m, default:
    /// the folder the run recorded.
    #[arg(short = 's', long = "source", required_unless_present = "model")]
    pub source: Option<PathBuf>,
    /// Split to render.
    #[arg(long, value_enum, default_value = "test")]
    pub split: Split,
    /// Output folder (default with -m: MODEL/render_SPLIT).
    #[arg(short = 'o', long, required_unless_present = "model")]
    pub output: Option<PathBuf>,
    /// Background colour `r,g,b` in [0, 1].
    #[arg(long, value_parser = super::parse_rgb, default_value = "1,1,1")]
    pub bg: [f32; 3],
    /// Also write float32 `.npy` plane depth and alpha maps.
    #[arg(long)]
    pub save_depth: bool,
    /// Downscale: 1, 2, 4, 8, -1 (width at most 1600) or a larger width cap.
    #[arg(short = 'r', long, default_value_t = 1, allow_hyphen_values = true)]
    pub resolution: i32,
    /// Hold out every 8th image as the test split (COLMAP, DTU, instant-ngp).
    #[arg(long)]
    pub eval: bool,
    /// Active SH degree (0..=3).
    #[arg(long, default_value_t = 3)]
    pub sh_degree: usize,
    /// With --ply: the 2D covariance dilation in px^2 the surfels were trained with (ours 0.1;
    /// 3DGS and PGSR 0.3); with -m the run's own value is used.
    #[arg(long, default_value_t = RenderSettings::default().dilation)]
    pub screen_dilation: f32,
    /// With --ply: whether the surfels were trained with opacity compensation; with -m the
    /// run's own setting is used.
    #[arg(long, default_value_t = RenderSettings::default().opacity_compensation,
          num_args = 0..=1, default_missing_value = "true", action = clap::ArgAction::Set)]
    pub opacity_compensation: bool,
}

/// Writes a little-endian float32 `.npy` array of shape (h, w).
fn write_npy(path: &Path, h: usize, w: usize, data: &[f32]) -> anyhow::Result<()> {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({h}, {w}), }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is padded to a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = Vec::with_capacity(10 + header.len() + 4 * data.len());
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// A file stem safe to write: the camera name without folders or extension.
fn stem(name: &str) -> String {
    let base = Path::new(name)
        .file_stem()
        .map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned());
    base.replace(['/', '\\'], "_")
}

/// The settings of a `train` run that decide what its views look like, and its latest surfels.
struct RunSettings {
    ply: PathBuf,
    config: super::run_config::RunConfig,
}

/// The latest `point_cloud/iteration_N/point_cloud.ply` of a run and its `config.json` settings.
fn run_settings(model: &Path) -> anyhow::Result<RunSettings> {
    let config = super::run_config::read(model)?;
    let clouds = model.join("point_cloud");
    let latest = std::fs::read_dir(&clouds)
        .with_context(|| format!("{}: no surfels saved by the run", clouds.display()))?
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let n = name.strip_prefix("iteration_")?.parse::<usize>().ok()?;
            let ply = e.path().join("point_cloud.ply");
            ply.is_file().then_some((n, ply))
        })
        .max_by_key(|(n, _)| *n);
    let (_, ply) =
        latest.with_context(|| format!("{}: no iteration_N/point_cloud.ply", clouds.display()))?;
    Ok(RunSettings { ply, config })
}

fn to_8bit(values: &[f32]) -> Vec<u8> {
    values
        .iter()
        .map(|&c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect()
}

fn from_8bit(pixels: &[u8], width: u32, height: u32) -> eval::image_metrics::RgbImage {
    eval::image_metrics::RgbImage {
        width: width as usize,
        height: height as usize,
        data: pixels.iter().map(|&p| f64::from(p) / 255.0).collect(),
    }
}

fn save_png(path: &Path, pixels: &[u8], width: u32, height: u32) -> anyhow::Result<()> {
    image::save_buffer(path, pixels, width, height, image::ExtendedColorType::Rgb8)
        .with_context(|| format!("writing {}", path.display()))
}

/// `render -m`: the run's split rendered with its settings, ground truth beside it, and scores.
fn create_depth_dirs(output: &Path) -> anyhow::Result<()> {
    for d in ["depth", "alpha"] {
        let p = output.join(d);
        std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
    }
    Ok(())
}

/// `OUT/depth/NAME.npy` and `OUT/alpha/NAME.npy` of one render (`--save-depth`).
fn write_depth_maps(
    output: &Path,
    name: &str,
    out: &splat::RenderOutput<f32>,
) -> anyhow::Result<()> {
    for (dir, map) in [("depth", &out.depth), ("alpha", &out.alpha)] {
        write_npy(
            &output.join(dir).join(format!("{name}.npy")),
            out.height,
            out.width,
            map,
        )?;
    }
    Ok(())
}

/// A `train` run ready to render: its latest surfels, the settings that decide what its views
/// look like and its scene's cameras as the run saw them (resolution, split, background); no
/// pixels are decoded yet. `render -m` and `report` both start from it.
pub(crate) struct LoadedRun {
    pub(crate) ply: PathBuf,
    pub(crate) surfels: splat::Surfels,
    background: [f32; 3],
    pub(crate) source: PathBuf,
    pub(crate) cameras: scene::SceneCameras,
    dilation: f32,
    opacity_compensation: bool,
}

impl LoadedRun {
    /// The run's render settings with SH degree `sh_degree`.
    pub(crate) fn settings(&self, sh_degree: usize) -> RenderSettings {
        RenderSettings {
            background: self.background,
            sh_degree,
            near: 0.2,
            dilation: self.dilation,
            opacity_compensation: self.opacity_compensation,
        }
    }
}

/// Loads run `model` (its scene: `source`, else the folder the run recorded).
pub(crate) fn load_run(model: &Path, source: Option<&Path>) -> anyhow::Result<LoadedRun> {
    let run = run_settings(model)?;
    let surfels = splat::ply::read_surfels(&run.ply)
        .with_context(|| format!("reading surfels {}", run.ply.display()))?;
    let options = run.config.load_options();
    let background = options.background;
    let source = super::run_source::resolve(model, source)?;
    let cameras = scene::load_cameras(&source, &options)
        .with_context(|| format!("loading scene {}", source.display()))?;
    Ok(LoadedRun {
        ply: run.ply,
        surfels,
        background,
        source,
        cameras,
        dilation: run.config.dilation,
        opacity_compensation: run.config.opacity_compensation,
    })
}

fn run_model(args: &Args, model: &Path) -> anyhow::Result<()> {
    let run = load_run(model, args.source.as_deref())?;
    let settings = run.settings(args.sh_degree);
    let (surfels, source, mut cams) = (run.surfels, run.source, run.cameras);
    let split_name = match args.split {
        Split::Train => "train",
        Split::Test => "test",
    };
    match args.split {
        Split::Train => cams.test.clear(),
        Split::Test => cams.train.clear(),
    }
    let scene = cams
        .decode()
        .with_context(|| format!("decoding images of {}", source.display()))?;
    let views = match args.split {
        Split::Train => &scene.train,
        Split::Test => &scene.test,
    };
    if views.is_empty() {
        anyhow::bail!(
            "{}: the {split_name} split has no views (train with --eval to hold some out)",
            source.display()
        );
    }
    let output = args
        .output
        .clone()
        .unwrap_or_else(|| model.join(format!("render_{split_name}")));
    for d in ["rgb", "gt"] {
        let p = output.join(d);
        std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
    }
    if args.save_depth {
        create_depth_dirs(&output)?;
    }
    let mut state = RenderState::default();
    let mut scores = Vec::with_capacity(views.len());
    for v in views {
        let cam = &v.camera;
        let out = render(&surfels, cam, &settings, &mut state)
            .with_context(|| format!("rendering {}", cam.name))?;
        let name = stem(&cam.name);
        if args.save_depth {
            write_depth_maps(&output, &name, &out)?;
        }
        let pred = to_8bit(&out.rgb);
        let gt = to_8bit(&v.image.data);
        save_png(
            &output.join("rgb").join(format!("{name}.png")),
            &pred,
            cam.width,
            cam.height,
        )?;
        save_png(
            &output.join("gt").join(format!("{name}.png")),
            &gt,
            cam.width,
            cam.height,
        )?;
        let score = eval::image_metrics::score_pair(
            &name,
            &from_8bit(&pred, cam.width, cam.height),
            &from_8bit(&gt, cam.width, cam.height),
        )?;
        scores.push(score);
    }
    let n = scores.len() as f64;
    let report = serde_json::json!({
        "split": split_name,
        "surfels": run.ply,
        "views": scores.len(),
        "psnr": scores.iter().map(|s| s.psnr).sum::<f64>() / n,
        "ssim": scores.iter().map(|s| s.ssim).sum::<f64>() / n,
        "images": scores,
    });
    let path = output.join("metrics.json");
    std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::json!({
            "psnr": report["psnr"], "ssim": report["ssim"], "views": scores.len(), "metrics": path,
        }))?
    );
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(model) = &args.model {
        return run_model(&args, model);
    }
    let (Some(ply), Some(output), Some(source)) = (&args.ply, &args.output, &args.source) else {
        anyhow::bail!("give --ply, -s and -o, or -m with a train output folder");
    };
    let surfels = splat::ply::read_surfels(ply)
        .with_context(|| format!("reading surfels {}", ply.display()))?;
    let options = LoadOptions {
        resolution: args.resolution,
        eval: args.eval,
        ..LoadOptions::default()
    };
    let cams = scene::load_cameras(source, &options)
        .with_context(|| format!("loading scene {}", source.display()))?;
    let views = match args.split {
        Split::Train => &cams.train,
        Split::Test => &cams.test,
    };
    if views.is_empty() {
        anyhow::bail!(
            "{}: the {:?} split has no cameras",
            source.display(),
            args.split
        );
    }
    let settings = RenderSettings {
        background: args.bg,
        sh_degree: args.sh_degree,
        near: 0.2,
        dilation: args.screen_dilation,
        opacity_compensation: args.opacity_compensation,
    };
    let rgb_dir = output.join("rgb");
    std::fs::create_dir_all(&rgb_dir).with_context(|| format!("creating {}", rgb_dir.display()))?;
    if args.save_depth {
        create_depth_dirs(output)?;
    }
    let mut state = RenderState::default();
    for v in views {
        let cam = &v.camera;
        let out = render(&surfels, cam, &settings, &mut state)
            .with_context(|| format!("rendering {}", cam.name))?;
        let name = stem(&cam.name);
        let pixels: Vec<u8> = out
            .rgb
            .iter()
            .map(|&c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect();
        let png = rgb_dir.join(format!("{name}.png"));
        image::save_buffer(
            &png,
            &pixels,
            cam.width,
            cam.height,
            image::ExtendedColorType::Rgb8,
        )
        .with_context(|| format!("writing {}", png.display()))?;
        if args.save_depth {
            write_depth_maps(output, &name, &out)?;
        }
    }
    eprintln!(
        "rendered {} views of {} surfels into {}",
        views.len(),
        surfels.count(),
        output.display()
    );
    Ok(())
}
