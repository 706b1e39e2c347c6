//! `toposurfel extract`: fuse a trained model's rendered plane depth into a TSDF mesh
//! (`OUT/mesh/final.ply` unless `--output` says otherwise), with the run's scene and settings
//! from its checkpoint. The mesh settings are the run's own (so `extract -m OUT` remakes its final
//! mesh), overridden by the mesh flags given here.

use anyhow::Context;
use std::path::PathBuf;

/// Flags of `toposurfel extract`.
#[derive(clap::Args)]
pub struct Args {
    /// Output folder of a `train` run (holds checkpoint.bin).
    #[arg(short = 'm', long)]
    model: PathBuf,
    /// Scene folder the run was trained on (default: the folder the run recorded).
    #[arg(short = 's', long)]
    source: Option<PathBuf>,
    /// Mesh file to write (default MODEL/mesh/final.ply).
    #[arg(short = 'o', long)]
    output: Option<PathBuf>,
    #[command(flatten)]
    mesh: train::MeshConfig,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config = train::warmup::checkpoint_config(&args.model)?;
    let (_, state) = train::checkpoint::load(&args.model.join("checkpoint.bin"))?;
    let source = super::run_source::resolve(&args.model, args.source.as_deref())?;
    let scene = super::train::load(&source, &config)?;
    let mesh_config = train::MeshConfig::resolve(
        &config.mesh,
        &args.mesh,
        &super::train::explicit_flags_of("extract"),
    );
    let trainer = train::Trainer::from_state(&scene, config, state);
    let mesh = train::extract::tsdf_mesh(
        &trainer.model().surfels,
        &scene,
        &trainer.render_settings(),
        &mesh_config,
    )?;
    let path = args
        .output
        .unwrap_or_else(|| args.model.join("mesh").join("final.ply"));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    mesh::io::write_mesh_ply(&path, &mesh)
        .with_context(|| format!("writing {}", path.display()))?;
    println!(
        "{}",
        serde_json::json!({"mesh": path, "vertices": mesh.vertex_count(), "faces": mesh.face_count()})
    );
    Ok(())
}
