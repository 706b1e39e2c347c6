//! Evaluation for toposurfel: image metrics (PSNR, SSIM), mesh metrics (Chamfer, the DTU protocol,
//! TNT-style F1), the scene synthesiser that renders meshes with known geometry, and the benchmark
//! harness.

pub mod bench;
