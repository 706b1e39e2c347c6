//! The wgpu kernels of toposurfel: WGSL compute shaders and their host wrappers, each a plain
//! function over device buffers that matches its CPU twin in `splat`, `mesh` or `train` on the
//! same inputs within a stated tolerance. On machines without a GPU the same shaders run on
//! Mesa's lavapipe.
//!
//! This crate sits below `train` and never imports it: the kernels take `splat`/`mesh`/`scene`
//! types, flat slices and device buffers, and the settings the trainer plans with, which live
//! below both (`splat::adam::{AdamSettings, GroupRates}`, `splat::multiview::MultiViewSettings`,
//! `mesh::supervision::MeshDepthLoss`). Constants and host helpers a kernel shares with its CPU
//! twin are defined once in the lowest crate both can import (`splat::adam`,
//! `splat::multiview`, `splat::ssim_window`, `splat::plane_depth`, `mesh::supervision`,
//! `mesh::dpsr::PAD`, `scene::rng`) and reach the WGSL through a generated header
//! ([`shader_constants`]). What composes the kernels into a training step, the trainer's wgpu
//! executor (`train::Backend` for `train --backend wgpu`), is the `gpu-backend` crate above both,
//! with the conversions from the trainer's types; so are the tests whose reference is a CPU twin
//! in `train` (`crates/gpu-backend/tests`). The tests here compare with `splat`, `mesh` and
//! `scene` references, or check the kernels on their own.
//!
//! The modules, each with its CPU twin:
//! - [`GpuContext`]: adapter, device and queue (adapter limits), kernel cache; buffer upload and
//!   read-back ([`buffers`]); compute pipelines with explicit layouts ([`pipeline`]), compiled
//!   behind a header of the Rust constants they share ([`shader_constants`]); the structs they
//!   share are laid out by WGSL's rules on both sides (`wgsl_types`, with encase).
//! - [`adam::adam_step`]: `splat::adam::adam_step`, with per-value learning-rate groups.
//! - [`sort::sort_pairs`]: stable LSD radix sort (6-bit digits, O(1) ranking per pair) of (u32
//!   or u64 key, u32 value) pairs, the (tile, depth) sort of `splat`'s tile binning;
//!   [`scan::Scan`]: exclusive prefix sum.
//! - [`sh::sh_colors`]: the SH colour of `splat`'s projection (view direction, degree 0-3,
//!   +0.5 and clamp).
//! - The renderer's forward pass, [`render()`]: [`project::project`] (`splat::project::project_all`:
//!   2D mean, conic, opacity, colour, normal, plane distance, depth, radius, pixel box, culling),
//!   [`bins::bin_splats`] (`splat::tiles::bin_and_sort`, identical lists given identical
//!   splats), [`composite::composite`] (`splat`'s tile compositing, background and plane depth,
//!   with `RenderOutput`'s layout and `observe` counts). State stays on the device in a
//!   [`GpuFrame`]; measured differences from `splat::render` are in each module's tests.
//! - [`losses::GpuRgbLoss`]: the photometric loss `train::losses::rgb_loss` (L1 + 3DGS SSIM) and
//!   `rgb_loss_exposed`, value and gradient w.r.t. the render, left on the device.
//! - The renderer's backward pass, [`render_backward()`] (`splat::render_backward`): compositing
//!   backward per tile, back to front from the forward's final transmittance and last
//!   contributor, reduced over the tile's pixels in workgroup memory; a per-surfel sum of the
//!   intersection records in list order (through the binning's per-surfel slots, no second
//!   sort); both in chunks of tiles whose records fit one storage binding; the projection
//!   backward per surfel with the mean2D / AbsGS accumulators ([`backward`]). Deterministic (no
//!   float atomics, bit-identical whatever the chunking); read back as a `splat::SurfelGrads`
//!   with [`GpuSurfelGrads::read`].
//!   [`render_backward_device`] takes the upstream gradients as a device buffer.
//! - Training state on the device, [`model::GpuModel`]: surfel parameters and the Adam moments
//!   of each group with the shared step counter (the state of `train::Model`, which
//!   `gpu_backend::convert` maps onto [`model::ModelMoments`]), uploaded once and downloaded
//!   as `splat::Surfels`; ground truth uploaded once ([`step::GpuImage`]) and Adam per group
//!   with SH DC / rest rates ([`step::encode_adam_groups`], as `train::step`).
//!
//! - TSDF fusion, [`tsdf::GpuTsdfVolume`]: `mesh::tsdf`'s per-voxel integration of a depth
//!   frame on the device (blocks allocated on the host by the CPU's own rule, so both volumes
//!   hold the same blocks), downloaded as a `mesh::tsdf::TsdfVolume` for extraction.
//!
//! - PGSR's single-view geometric loss, [`depth_normal`]: the normal of the back-projected plane
//!   depth and its backward (`splat::depth_normal`), the ground truth's edge weight (min-max
//!   reduced on the device) and `L_sv` with its gradients added into the render backward's
//!   upstream buffer (`train::step::image_losses`); [`depth_normal::GpuImageLosses`] composes it
//!   with the RGB loss.
//!
//! - Marching cubes, [`isosurface`]: `mesh::isosurface` (plain, masked and padded with a virtual
//!   constant layer) as edge and cell counts, prefix sums and emit kernels; the same vertices,
//!   triangles and crossings in the same order, read back or left on the device.
//!
//! - The Poisson solve, [`dpsr::GpuDpsr`] (`mesh::dpsr::DpsrSolver` forward and backward):
//!   trilinear scatter with fixed-point integer atomics (deterministic), a mixed-radix (2, 3, 5)
//!   Stockham FFT per axis, the spectral solve with the CPU's Nyquist convention, shift, scale
//!   and surface prior; the field stays on the device for [`isosurface`]. The backward runs the
//!   same pipeline on the adjoint (conjugate multiplier) and writes per-point gradients.
//!
//! - The mesh rasteriser, [`raster`] (`mesh::raster`): coverage by two integer `atomicMin`
//!   passes (nearest depth, then lowest face id, the CPU's rule), depth, flat normal and face
//!   visibility, and the backward to vertex positions summed in a fixed order (no float
//!   atomics); the mesh can come straight from [`isosurface`] on the device.
//!
//! - The mask loss, [`mask_loss`] (`splat::mask_loss`): the cross-entropy of the render's
//!   alpha against the view's mask, its gradient added into the upstream alpha plane.
//! - The stage-2 mesh losses, [`mesh_loss`] (`mesh::supervision`): depth (both forms)
//!   and normal terms over pixels where both depths are positive, gradients added into the
//!   render backward's upstream planes and written for [`raster`]'s backward.
//!
//! - The per-surfel terms of a step, [`surfel_terms`]: the scale loss, the density
//!   accumulators (mean2D / AbsGS gradient norms, visibility count, largest radius) and the
//!   image error behind the step's PSNR.
//!
//! - Stage 2's oriented points, [`points`] (`mesh::points::sample_points` and its backward after
//!   the proxy chain's sigmoid and unit cube): kept surfels compacted by a prefix sum in the
//!   CPU's order, both sample modes, the backward gathered per surfel into the packed gradients.
//!
//! - The proxy chain's vertex step, [`isosurface_backward`] (`train::stage2::proxy`): world
//!   vertices of a device marching-cubes mesh and the adjoint into the field (one gather per grid
//!   node over its six edges, no float atomics), bit-identical to the CPU on lavapipe; with
//!   [`dpsr::GpuDpsr::forward_device`] the points, Poisson solve, marching cubes and their
//!   backward chain stay on the device. [`orientation`]: the stage-2 view-direction accumulator
//!   (`Orientation::accumulate`) and the normal signs the point sampling reads.
//!
//! - The whole proxy chain on the device, [`proxy::GpuProxyChain`] (`train::stage2::proxy::
//!   ProxyChain`): points, DPSR, marching cubes, world vertices, and the backward from
//!   world-vertex gradients into the packed surfel gradients; same topology and vertices within
//!   3.3e-6 of the CPU chain on the test sphere.
//!
//! - PGSR's multi-view losses, [`multiview`] (`train::step::multi_view_losses`): the geometric
//!   forward-backward reprojection term (neighbour-depth scatter by 64-bit fixed-point integer
//!   atomics: deterministic) and the NCC term on homography-warped grey patches, the samples
//!   drawn on the host from the trainer's generator (`scene::rng::Xoshiro256PlusPlus`, with
//!   `splat::multiview::sample_pixels`: one mask read-back per step), and the neighbour's
//!   parameter gradients added into the reference's.
//!
//! - Stage 2's small terms, [`stage2_terms`]: the mesh losses' surfel-side gradients added where
//!   the render's alpha is at least 0.1, and the rotation freeze.
//!
//! - Stage 2's co-evolution terms and the trainer's executor are composed from these in
//!   `gpu-backend` (`gpu_backend::coevolution::GpuCoEvolution`, `gpu_backend::WgpuBackend`).

pub mod adam;
pub mod backward;
pub mod bins;
pub mod buffers;
pub mod composite;
pub mod context;
pub mod depth_normal;
pub mod dpsr;
pub mod error;
pub mod isosurface;
pub mod isosurface_backward;
pub mod losses;
pub mod mask_loss;
pub mod mesh_loss;
pub mod model;
pub mod multiview;
pub mod orientation;
pub mod pipeline;
pub mod points;
pub mod project;
pub mod proxy;
pub mod raster;
pub mod render;
pub mod scan;
pub mod sh;
pub mod shader_constants;
pub mod sort;
pub mod stage2_terms;
pub mod step;
pub mod surfel_terms;
#[doc(hidden)]
pub mod test_scenes;
pub mod tsdf;
mod wgsl_types;

pub use backward::{render_backward, render_backward_device, GpuSurfelGrads};
pub use context::{testing, GpuContext};
pub use error::GpuError;
pub use model::GpuModel;
pub use render::{render, GpuFrame};
pub use step::GpuImage;
