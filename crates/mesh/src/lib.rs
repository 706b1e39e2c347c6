//! The geometry floor of toposurfel: the triangle mesh and its file formats, marching cubes (plain
//! and differentiable), sparse TSDF fusion, the differentiable Poisson solve (DPSR), the
//! differentiable mesh rasteriser, the mesh losses by which it supervises a render, spatial
//! queries and mesh cleanup. Training calls into this crate; it never imports training.

pub mod cleanup;
pub mod dpsr;
pub mod grid_hash;
pub mod holes;
pub mod io;
pub mod isosurface;
pub mod mesh;
pub mod points;
pub mod raster;
pub mod spatial;
pub mod supervision;
pub mod support;
pub mod tsdf;

pub use mesh::Mesh;
