//! The trainer's wgpu executor: [`WgpuBackend`] implements `train::Backend` by composing the
//! `gpu` crate's kernels, so `train --backend wgpu` runs every iteration of both stages on the
//! device. This is the one crate that knows both sides: `gpu` sits below `train` and takes only
//! `splat`/`mesh`/`scene` types, flat buffers and its own small settings structs; this crate sits
//! above both and turns the trainer's types into the kernels' ([`convert`]).
//!
//! - [`backend::WgpuBackend`] (`train::CpuBackend`'s twin): a step plan executed on the device
//!   with the model resident (render, L1 + SSIM with exposure, single-view, multi-view, scale and
//!   mesh losses, backwards, density accumulators, Adam per group); density control, the
//!   orientation refresh and the mesh-guided density run on the host around a download and an
//!   upload, and so do the initial TSDF mesh, the final mesh and the evaluation.
//! - [`coevolution::GpuCoEvolution`] (`train::stage2::coevolution::CoEvolution`): stage 2's
//!   per-iteration terms, orientation statistics, proxy, raster, mesh losses and the mesh-side
//!   backward into the surfels, rotation freeze.
//! - [`convert`]: `train::Model`, its Adam moments and density accumulators, a plan's learning
//!   rates and multi-view settings, the mesh loss's form and values, field for field to and
//!   from the kernels' types.
//!
//! The tests that compare a kernel with its CPU reference in `train` live here too
//! (`tests/integration/`, one module per kernel family), and so does the whole-run comparison
//! of the two backends (`tests/integration/whole_run.rs`).

pub mod backend;
pub mod coevolution;
pub mod convert;

pub use backend::WgpuBackend;
