//! `toposurfel synth`: renders a scene with known geometry from a mesh file or built-in shapes
//! (Blender layout + COLMAP model + ground-truth mesh + test depth maps; see `eval::synth`).

use eval::synth::{shapes, synthesize_objects, Rig, RigParams, SynthOptions, RIG_NAMES};
use std::path::PathBuf;

/// Flags of `toposurfel synth`.
#[derive(clap::Args)]
pub struct Args {
    /// Ground-truth mesh (.obj or .ply; an OBJ's UV texture is used when present).
    #[arg(long, conflicts_with = "shape", required_unless_present = "shape")]
    pub mesh: Option<PathBuf>,
    /// Built-in shape instead of a file: torus-knot, bumpy-sphere, sphere, rings, chair or
    /// lattice; a comma-separated list (torus-knot,chair) lays several side by side.
    #[arg(long)]
    pub shape: Option<String>,
    /// Output scene folder.
    #[arg(short = 'o', long)]
    pub output: PathBuf,
    /// Camera rig: sphere (all around), hemisphere (upper half, NeRF-synthetic-like) or dtu
    /// (a frontal 60-degree cap, DTU-like). Default: sphere, hemisphere with --scene.
    #[arg(long, value_parser = RIG_NAMES)]
    pub rig: Option<String>,
    /// Scene mode: the objects stand on a textured ground slab inside a textured background
    /// sphere (opaque images; gt_background.ply apart from gt_mesh.ply).
    #[arg(long)]
    pub scene: bool,
    /// Training views (default: 100, dtu 49).
    #[arg(long)]
    pub views: Option<usize>,
    /// Test views (with depth maps).
    #[arg(long, default_value_t = 20)]
    pub test_views: usize,
    /// Image width and height, pixels.
    #[arg(long, default_value_t = 256)]
    pub res: u32,
    /// Horizontal field of view, degrees (default: 40, dtu 50).
    #[arg(long)]
    pub fov: Option<f64>,
    /// Camera distance from the centre (the mesh is scaled into the unit sphere); default: sphere
    /// rig: the object fills about 80% of the view; hemisphere 4; dtu 2.75.
    #[arg(long)]
    pub radius: Option<f64>,
    /// Hemisphere rig: lowest camera elevation above the horizon, degrees (default 10).
    #[arg(long)]
    pub min_elevation: Option<f64>,
    /// Dtu rig: elevation of the cap's centre above the horizon, degrees (default 30).
    #[arg(long)]
    pub cap_elevation: Option<f64>,
    /// Dtu rig: angular radius of the cap, degrees (default 30).
    #[arg(long)]
    pub cap_half_angle: Option<f64>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sub-pixel rays per axis for colour and coverage (1 = no antialiasing).
    #[arg(long, default_value_t = 2)]
    pub antialias: u32,
}

/// The options of `args`: the rig's defaults, then whatever the user gave.
fn options(args: &Args) -> anyhow::Result<SynthOptions> {
    let default_rig = if args.scene { "hemisphere" } else { "sphere" };
    let rig = Rig::from_name(
        args.rig.as_deref().unwrap_or(default_rig),
        RigParams {
            min_elevation_deg: args.min_elevation,
            cap_elevation_deg: args.cap_elevation,
            cap_half_angle_deg: args.cap_half_angle,
        },
    )?;
    let defaults = SynthOptions::for_rig(rig);
    Ok(SynthOptions {
        scene_mode: args.scene,
        train_views: args.views.unwrap_or(defaults.train_views),
        test_views: args.test_views,
        resolution: args.res,
        fov_deg: args.fov.unwrap_or(defaults.fov_deg),
        radius: args.radius,
        seed: args.seed,
        antialias: args.antialias,
        ..defaults
    })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let options = options(&args)?;
    let objects = match (&args.mesh, &args.shape) {
        (Some(path), _) => vec![mesh::io::read_mesh(path)?],
        (None, Some(list)) => shapes::builtin_shapes(list)?,
        (None, None) => anyhow::bail!("give --mesh FILE or --shape NAME"),
    };
    let summary = synthesize_objects(&objects, &options, &args.output)?;
    if summary.train_views_without_neighbours > 0 {
        eprintln!(
            "note: {} of {} training views have no neighbour under PGSR's rule (centres within \
             1.5, directions within 30 deg); multi-view losses skip them (more --views helps)",
            summary.train_views_without_neighbours, summary.train_views
        );
    }
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
