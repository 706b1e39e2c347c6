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
//!   (tile, depth) sort of `splat`'s tile binning.
//! - [`sh::sh_colors`]: the SH colour of `splat`'s projection (view direction, degree 0-3,
//!   +0.5 and clamp).
//!
//! Not yet ported: the rest of the projection (2D mean, conic, radius, pixel box, normal, plane
//! distance: `splat` keeps its per-surfel projection outputs crate-private, so a GPU port has no
//! CPU kernel to be compared with until it exposes them), tile binning, compositing forward and
//! backward, losses, densification. The trainer does not call this crate yet.

pub mod adam;
pub mod buffers;
pub mod context;
pub mod error;
pub mod pipeline;
pub mod sh;
pub mod sort;

pub use context::{testing, GpuContext};
pub use error::GpuError;
