//! `toposurfel poisson`: oriented points (PLY with `nx ny nz`, optional weight `w`) -> DPSR
//! field -> marching-cubes mesh, written back in the input coordinates.

use anyhow::Context;
use mesh::dpsr::{poisson_mesh, PoissonOptions};
use std::path::PathBuf;

/// Flags of `toposurfel poisson`.
#[derive(clap::Args)]
pub struct Args {
    /// Input points: PLY with x y z nx ny nz and an optional weight property `w`.
    #[arg(long)]
    pub points: PathBuf,
    /// Output mesh (PLY or OBJ, by extension).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Grid resolution R (the field has R^3 nodes; memory about 16 R^3 bytes).
    #[arg(long, default_value_t = 256)]
    pub res: usize,
    /// Gaussian filter sigma of the spectral solve (0 = none).
    #[arg(long, default_value_t = 0.0)]
    pub sigma: f64,
    /// Use the points as they are (they must lie in [0, 1]^3) instead of normalising them into
    /// the unit cube (bounding box + 10% padding).
    #[arg(long)]
    pub no_normalize: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let pts = mesh::io::read_points_ply(&args.points)
        .with_context(|| format!("reading {}", args.points.display()))?;
    let normals = pts
        .normals
        .as_ref()
        .with_context(|| format!("{}: points need normals (nx ny nz)", args.points.display()))?;
    let options = PoissonOptions {
        res: args.res,
        sigma: args.sigma,
        normalize: !args.no_normalize,
    };
    let mesh = poisson_mesh(&pts.positions, normals, pts.extra("w"), &options)
        .with_context(|| format!("reconstructing from {}", args.points.display()))?;
    if mesh.triangles.is_empty() {
        eprintln!("warning: the field has no sign change; writing an empty mesh");
    }
    mesh::io::write_mesh(&args.output, &mesh)
        .with_context(|| format!("writing {}", args.output.display()))?;
    eprintln!(
        "{} points -> {} vertices, {} faces -> {}",
        pts.positions.len(),
        mesh.vertex_count(),
        mesh.face_count(),
        args.output.display()
    );
    Ok(())
}
