//! The wgpu backend of toposurfel: training state kept on the GPU, kernels as WGSL compute
//! shaders, each a plain function over device buffers that matches its CPU twin in `train` or
//! `splat` on the same inputs within a stated tolerance (see each module's tests). On machines
//! without a GPU the same shaders run on Mesa's lavapipe.
//!
//! Ported so far:
//! - [`GpuContext`]: adapter, device and queue (adapter limits), kernel cache; buffer upload and
//!   read-back ([`buffers`]); compute pipelines with explicit layouts ([`pipeline`]).
//! - [`adam::adam_step`]: `train::adam::adam_step`, with per-value learning-rate groups.
//! - [`sort::sort_pairs`]: stable LSD radix sort of (u32 or u64 key, u32 value) pairs, the
//!   (tile, depth) sort of `splat`'s tile binning; [`scan::Scan`]: exclusive prefix sum.
//! - [`sh::sh_colors`]: the SH colour of `splat`'s projection (view direction, degree 0-3,
//!   +0.5 and clamp).
//! - The renderer's forward pass, [`render()`]: [`project::project`] (`splat::project::project_all`:
//!   2D mean, conic, opacity, colour, normal, plane distance, depth, radius, pixel box, culling),
//!   [`bins::bin_splats`] (`splat::tiles::bin_and_sort`, identical lists given identical
//!   splats), [`composite::composite`] (`splat`'s tile compositing, background and plane depth,
//!   with `RenderOutput`'s layout and `observe` counts). State stays on the device in a
//!   [`GpuFrame`]; measured differences from `splat::render` are in each module's tests.
//!
//! Not yet ported: the renderer's backward (compositing and projection), depth-normal, losses,
//! densification. The trainer does not call this crate yet.

pub mod adam;
pub mod bins;
pub mod buffers;
pub mod composite;
pub mod context;
pub mod error;
pub mod pipeline;
pub mod project;
pub mod render;
pub mod scan;
pub mod sh;
pub mod sort;
#[cfg(test)]
mod test_scenes;

pub use context::{testing, GpuContext};
pub use error::GpuError;
pub use render::{render, GpuFrame};
