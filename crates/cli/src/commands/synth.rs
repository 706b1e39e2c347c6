//! `toposurfel synth`: renders a scene with known geometry from a mesh file or a built-in shape
//! (Blender layout + COLMAP model + ground-truth mesh + test depth maps; see `eval::synth`).

use anyhow::Context;
use eval::synth::{shapes, synthesize, SynthOptions};
use std::path::PathBuf;

/// Flags of `toposurfel synth`.
#[derive(clap::Args)]
pub struct Args {
    /// Ground-truth mesh (.obj or .ply; an OBJ's UV texture is used when present).
    #[arg(long, conflicts_with = "shape", required_unless_present = "shape")]
    pub mesh: Option<PathBuf>,
    /// Built-in shape instead of a file: torus-knot, bumpy-sphere or sphere.
    #[arg(long)]
    pub shape: Option<String>,
    /// Output scene folder.
    #[arg(short = 'o', long)]
    pub output: PathBuf,
    /// Training views.
    #[arg(long, default_value_t = 100)]
    pub views: usize,
    /// Test views (with depth maps).
    #[arg(long, default_value_t = 20)]
    pub test_views: usize,
    /// Image width and height, pixels.
    #[arg(long, default_value_t = 256)]
    pub res: u32,
    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = 40.0)]
    pub fov: f64,
    /// Camera distance from the centre (the mesh is scaled into the unit sphere); default: the
    /// object fills about 80% of the view.
    #[arg(long)]
    pub radius: Option<f64>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sub-pixel rays per axis for colour and coverage (1 = no antialiasing).
    #[arg(long, default_value_t = 2)]
    pub antialias: u32,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mesh = match (&args.mesh, &args.shape) {
        (Some(path), _) => mesh::io::read_mesh(path)?,
        (None, Some(name)) => shapes::builtin_shape(name).with_context(|| {
            format!(
                "unknown shape '{name}' (known: {})",
                shapes::SHAPE_NAMES.join(", ")
            )
        })?,
        (None, None) => anyhow::bail!("give --mesh FILE or --shape NAME"),
    };
    let options = SynthOptions {
        train_views: args.views,
        test_views: args.test_views,
        resolution: args.res,
        fov_deg: args.fov,
        radius: args.radius,
        seed: args.seed,
        antialias: args.antialias,
        ..SynthOptions::default()
    };
    let summary = synthesize(&mesh, &options, &args.output)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
