//! `toposurfel info`: loads a scene's cameras (image headers only, no pixels) and prints what was
//! found: format, split sizes, resolutions, input camera models, SfM points, extent, bounds. A
//! table by default, JSON with `--json`.

use scene::summary::{Bounds, Counted};
use scene::{LoadOptions, SceneFormat, SceneSummary};
use std::io::Write;
use std::path::PathBuf;

/// Flags of `toposurfel info`.
#[derive(clap::Args)]
pub struct Args {
    /// Scene folder (COLMAP, DTU, Blender or instant-ngp layout; detected).
    #[arg(short = 's', long = "source")]
    pub source: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Downscale: 1, 2, 4, 8, -1 (width at most 1600) or a larger width cap.
    #[arg(short = 'r', long, default_value_t = 1, allow_hyphen_values = true)]
    pub resolution: i32,
    /// Image folder relative to the scene (default `images`).
    #[arg(long)]
    pub images: Option<String>,
    /// Hold out every 8th image as the test split (COLMAP, DTU, instant-ngp).
    #[arg(long)]
    pub eval: bool,
    /// Force the reader: colmap, blender, instant-ngp or dtu.
    #[arg(long, value_parser = parse_format)]
    pub format: Option<SceneFormat>,
}

fn parse_format(s: &str) -> Result<SceneFormat, String> {
    match s {
        "colmap" => Ok(SceneFormat::Colmap),
        "blender" => Ok(SceneFormat::Blender),
        "instant-ngp" | "ngp" => Ok(SceneFormat::InstantNgp),
        "dtu" => Ok(SceneFormat::Dtu),
        _ => Err(format!(
            "unknown format '{s}' (colmap, blender, instant-ngp, dtu)"
        )),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let options = LoadOptions {
        resolution: args.resolution,
        images: args.images,
        eval: args.eval,
        format: args.format,
        ..LoadOptions::default()
    };
    // The error names the folder or file and the reason already.
    let cameras = scene::load_cameras(&args.source, &options)?;
    let summary = SceneSummary::new(&cameras);
    let text = if args.json {
        serde_json::to_string_pretty(&summary)? + "\n"
    } else {
        table(&summary)
    };
    // A closed pipe (`| head`) is not an error worth reporting.
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

fn list<T>(items: &[Counted<T>], show: impl Fn(&T) -> String) -> String {
    items
        .iter()
        .map(|c| format!("{} ({} views)", show(&c.value), c.views))
        .collect::<Vec<_>>()
        .join(", ")
}

fn bounds(b: &Option<Bounds>) -> String {
    match b {
        Some(b) => format!(
            "[{:.3}, {:.3}, {:.3}] .. [{:.3}, {:.3}, {:.3}]",
            b.min[0], b.min[1], b.min[2], b.max[0], b.max[1], b.max[2]
        ),
        None => "none".to_string(),
    }
}

fn table(s: &SceneSummary) -> String {
    let format = match s.format {
        SceneFormat::Colmap => "COLMAP",
        SceneFormat::Blender => "Blender (NeRF-synthetic)",
        SceneFormat::InstantNgp => "instant-ngp",
        SceneFormat::Dtu => "DTU (COLMAP + masks)",
    };
    let size = |r: &[u32; 2]| format!("{}x{}", r[0], r[1]);
    let rows = [
        ("scene", s.path.clone()),
        ("format", format.to_string()),
        ("train images", s.train_images.to_string()),
        ("test images", s.test_images.to_string()),
        ("resolution", list(&s.resolutions, size)),
        ("image files", list(&s.file_resolutions, size)),
        ("camera models", list(&s.camera_models, |m| m.clone())),
        (
            "focal (fx)",
            if s.focal_range_px[0] == s.focal_range_px[1] {
                format!("{:.2} px", s.focal_range_px[0])
            } else {
                format!(
                    "{:.2} .. {:.2} px",
                    s.focal_range_px[0], s.focal_range_px[1]
                )
            },
        ),
        ("masks", format!("{} views", s.views_with_masks)),
        ("SfM points", s.sfm_points.to_string()),
        ("extent", format!("{:.4}", s.extent)),
        (
            "centre",
            format!(
                "[{:.3}, {:.3}, {:.3}]",
                s.centre[0], s.centre[1], s.centre[2]
            ),
        ),
        ("points bounds", bounds(&s.points_bounds)),
        ("camera bounds", bounds(&s.camera_bounds)),
    ];
    rows.iter().map(|(k, v)| format!("{k:<14} {v}\n")).collect()
}
