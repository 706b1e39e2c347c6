//! `toposurfel render`: renders a 3DGS-convention surfel PLY into every camera of a scene split
//! and writes `DIR/rgb/NAME.png` (colour clamped to [0, 1], 8-bit sRGB values as stored), and with
//! `--save-depth` also `DIR/depth/NAME.npy` (float32 plane depth, H x W, 0 where empty) and
//! `DIR/alpha/NAME.npy` (float32 accumulated opacity). Only camera files and image headers are
//! read (`scene::load_cameras`), never the pixels.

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
    #[arg(long)]
    pub ply: PathBuf,
    /// Scene folder (COLMAP, DTU, Blender or instant-ngp layout; detected).
    #[arg(short = 's', long = "source")]
    pub source: PathBuf,
    /// Split to render.
    #[arg(long, value_enum, default_value = "test")]
    pub split: Split,
    /// Output folder.
    #[arg(short = 'o', long)]
    pub output: PathBuf,
    /// Background colour `r,g,b` in [0, 1].
    #[arg(long, value_parser = parse_rgb, default_value = "1,1,1")]
    pub bg: [f32; 3],
    /// Also write float32 `.npy` plane depth and alpha maps.
    #[arg(long)]
    pub save_depth: bool,
    /// Downscale: 1, 2, 4, 8, -1 (width at most 1600) or a target width.
    #[arg(short = 'r', long, default_value_t = 1, allow_hyphen_values = true)]
    pub resolution: i32,
    /// Hold out every 8th image as the test split (COLMAP, DTU, instant-ngp).
    #[arg(long)]
    pub eval: bool,
    /// Active SH degree (0..=3).
    #[arg(long, default_value_t = 3)]
    pub sh_degree: usize,
}

fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>().map_err(|e| format!("'{p}': {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [r, g, b] if v.iter().all(|c| c.is_finite()) => Ok([*r, *g, *b]),
        _ => Err(format!("expected three numbers r,g,b, got '{s}'")),
    }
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

pub fn run(args: Args) -> anyhow::Result<()> {
    let surfels = splat::ply::read_surfels(&args.ply)
        .with_context(|| format!("reading surfels {}", args.ply.display()))?;
    let options = LoadOptions {
        resolution: args.resolution,
        eval: args.eval,
        ..LoadOptions::default()
    };
    let cams = scene::load_cameras(&args.source, &options)
        .with_context(|| format!("loading scene {}", args.source.display()))?;
    let views = match args.split {
        Split::Train => &cams.train,
        Split::Test => &cams.test,
    };
    if views.is_empty() {
        anyhow::bail!(
            "{}: the {:?} split has no cameras",
            args.source.display(),
            args.split
        );
    }
    let settings = RenderSettings {
        background: args.bg,
        sh_degree: args.sh_degree,
        near: 0.2,
    };
    let rgb_dir = args.output.join("rgb");
    std::fs::create_dir_all(&rgb_dir).with_context(|| format!("creating {}", rgb_dir.display()))?;
    if args.save_depth {
        for d in ["depth", "alpha"] {
            let p = args.output.join(d);
            std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
        }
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
            write_npy(
                &args.output.join("depth").join(format!("{name}.npy")),
                out.height,
                out.width,
                &out.depth,
            )?;
            write_npy(
                &args.output.join("alpha").join(format!("{name}.npy")),
                out.height,
                out.width,
                &out.alpha,
            )?;
        }
    }
    eprintln!(
        "rendered {} views of {} surfels into {}",
        views.len(),
        surfels.count(),
        args.output.display()
    );
    Ok(())
}
