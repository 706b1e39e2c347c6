//! `toposurfel eval`: scores a mesh against ground truth and prints JSON. Protocols: `chamfer`
//! (uniform samples of both meshes: accuracy/completeness/overall, precision/recall/F at
//! `--threshold` from the same samples, and the signed bias against a closed ground truth; see
//! `eval::surface`), `dtu` (the DTU script on a folder in the official DTU evaluation layout) and
//! `f1` (TNT-style precision/recall/F at a threshold).
//!
//! `chamfer --visible-from SCENE` counts for completeness and recall only the ground-truth
//! samples a training camera of SCENE observes (`eval::visibility`), like DTU's observation
//! masks. Only training cameras: the reconstruction was made from them, and a region that only a
//! held-out test view shows is not one it could recover. The JSON gains `observed_fraction` and
//! `visible_from` (both `null` without the flag; every other key is as before).

use anyhow::Context;
use eval::{DtuGroundTruth, DtuOptions, F1Source, Observers, SurfaceOptions, SurfaceReport};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Which score to compute.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Protocol {
    /// Accuracy/completeness/overall from uniform surface samples, plus precision/recall/F at
    /// --threshold and the signed bias when the ground truth is closed (needs --gt).
    Chamfer,
    /// The DTU protocol in millimetres (needs --dtu-dir and --scan).
    Dtu,
    /// Precision/recall/F at --threshold (needs --gt: a mesh or a point cloud).
    F1,
}

/// Which mesh points form the F1 source cloud.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum SourcePoints {
    /// Vertices and face centroids (2DGS).
    VerticesCentroids,
    /// Vertices only (PGSR).
    Vertices,
}

/// Flags of `toposurfel eval`.
#[derive(clap::Args)]
pub struct Args {
    /// The mesh to score (.ply or .obj).
    #[arg(long)]
    pub mesh: PathBuf,
    /// Ground-truth mesh (chamfer) or mesh/point cloud (f1).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Protocol::Chamfer)]
    pub protocol: Protocol,
    /// Distance threshold tau of precision/recall/F, in the meshes' units (f1: required;
    /// chamfer: optional, computed from the Chamfer samples).
    #[arg(long)]
    pub threshold: Option<f64>,
    /// Folder with Points/stl/stlNNN_total.ply and ObsMask/{ObsMaskN_10,PlaneN}.mat (dtu).
    #[arg(long)]
    pub dtu_dir: Option<PathBuf>,
    /// DTU scan number (dtu).
    #[arg(long)]
    pub scan: Option<u32>,
    /// Surface samples per mesh (chamfer).
    #[arg(long, default_value_t = 100_000)]
    pub samples: usize,
    /// Seed of the sampling (chamfer) and thinning shuffle (dtu).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// F1 source points.
    #[arg(long, value_enum, default_value_t = SourcePoints::VerticesCentroids)]
    pub f1_source: SourcePoints,
    /// Scene folder (any layout `train` reads) whose training cameras decide which ground-truth
    /// samples count for completeness and recall (chamfer): those inside a training image, in
    /// front of its camera and not hidden by the ground truth itself. Accuracy, precision and
    /// the signed bias still use every prediction sample.
    #[arg(long, value_name = "SCENE")]
    pub visible_from: Option<PathBuf>,
}

/// The chamfer protocol's JSON: the report's keys and the scene the observers came from.
#[derive(Serialize)]
struct ChamferJson {
    #[serde(flatten)]
    report: SurfaceReport,
    visible_from: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mesh = mesh::io::read_mesh(&args.mesh)?;
    let what = args.mesh.display().to_string();
    eval::sampling::validate_mesh(&mesh, &what)?;
    if args.visible_from.is_some() && !matches!(args.protocol, Protocol::Chamfer) {
        anyhow::bail!("--visible-from applies to --protocol chamfer only");
    }
    let json = match args.protocol {
        Protocol::Chamfer => {
            let gt_path = args
                .gt
                .as_ref()
                .context("--protocol chamfer needs --gt GT.ply")?;
            let gt = mesh::io::read_mesh(gt_path)?;
            eval::sampling::validate_mesh(&gt, &gt_path.display().to_string())?;
            let options = SurfaceOptions {
                samples: args.samples,
                seed: args.seed,
                threshold: args.threshold,
                ..SurfaceOptions::default()
            };
            let report = match &args.visible_from {
                None => eval::surface_report(&mesh, &gt, &options)?,
                Some(scene) => {
                    let observers = training_cameras(scene)?;
                    eval::surface_report_observed(&mesh, &gt, &options, &observers)?
                }
            };
            serde_json::to_value(ChamferJson {
                report,
                visible_from: args.visible_from.clone(),
            })?
        }
        Protocol::Dtu => {
            let dir = args
                .dtu_dir
                .as_ref()
                .context("--protocol dtu needs --dtu-dir DIR")?;
            let scan = args.scan.context("--protocol dtu needs --scan N")?;
            let gt = DtuGroundTruth::load(dir, scan)?;
            let options = DtuOptions {
                seed: args.seed,
                ..DtuOptions::default()
            };
            serde_json::to_value(eval::evaluate_dtu(&mesh, &gt, &options)?)?
        }
        Protocol::F1 => {
            let gt_path = args
                .gt
                .as_ref()
                .context("--protocol f1 needs --gt GT.ply")?;
            let tau = args
                .threshold
                .context("--protocol f1 needs --threshold TAU")?;
            let gt = mesh::io::read_points_ply(gt_path)
                .or_else(|_| mesh::io::read_mesh(gt_path).map(|m| points_of(&m)))?;
            let target: Vec<[f64; 3]> = gt.positions.iter().map(|p| p.map(f64::from)).collect();
            let source = match args.f1_source {
                SourcePoints::VerticesCentroids => F1Source::VerticesAndCentroids,
                SourcePoints::Vertices => F1Source::Vertices,
            };
            serde_json::to_value(eval::f1_mesh(&mesh, &target, tau, source)?)?
        }
    };
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(())
}

/// The training cameras of the scene at `root`.
fn training_cameras(root: &Path) -> anyhow::Result<Observers> {
    let scene = scene::load_cameras(root, &scene::LoadOptions::default())
        .context("--visible-from: cannot read the scene's cameras")?;
    let cameras = scene.train.into_iter().map(|v| v.camera).collect();
    Observers::new(cameras).with_context(|| format!("--visible-from {}", root.display()))
}

/// The vertices of a mesh read from OBJ, as a point cloud.
fn points_of(m: &mesh::Mesh) -> mesh::io::PlyPoints {
    mesh::io::PlyPoints {
        positions: m.positions.clone(),
        ..mesh::io::PlyPoints::default()
    }
}
