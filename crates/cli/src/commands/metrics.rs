//! `toposurfel metrics`: PSNR and SSIM (3DGS variant) between predicted and ground-truth images,
//! two files or two folders matched by file name; prints JSON with per-image scores and means.

use std::path::PathBuf;

/// Flags of `toposurfel metrics`.
#[derive(clap::Args)]
pub struct Args {
    /// Predicted image, or folder of images.
    #[arg(long)]
    pub pred: PathBuf,
    /// Ground-truth image, or folder with images of the same names.
    #[arg(long)]
    pub gt: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let report = eval::image_metrics::compare_paths(&args.pred, &args.gt)?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
