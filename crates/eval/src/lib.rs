//! Evaluation for toposurfel: image metrics (PSNR, SSIM), mesh metrics (Chamfer with F at a
//! threshold and the signed bias against a closed ground truth, the DTU protocol, TNT-style F1),
//! the scene synthesiser that renders meshes with known geometry, and the benchmark harness.

pub mod bench;
pub mod chamfer;
pub mod dtu;
pub mod error;
pub mod f1;
pub mod image_metrics;
pub mod mat;
pub mod nn;
pub mod sampling;
pub mod signed;
pub mod surface;
pub mod synth;
pub mod visibility;

pub use chamfer::{chamfer, ChamferOptions, DistanceReport};
pub use dtu::{evaluate_dtu, DtuGroundTruth, DtuOptions, DtuReport};
pub use error::EvalError;
pub use f1::{f1_mesh, F1Report, F1Source};
pub use signed::{SignedSurface, Unsignable};
pub use surface::{
    surface_report, surface_report_observed, SampleF1, SignedBias, SurfaceOptions, SurfaceReport,
};
pub use visibility::{Observers, VisibilityError};
