//! The differentiable surfel renderer of toposurfel (PGSR's planar-Gaussian rasteriser with 3DGS
//! EWA splatting): surfel parameters, spherical harmonics, projection, 16x16 tile binning and depth
//! sort, compositing of colour, alpha, normal, plane distance and unbiased plane depth, with an
//! explicit forward and backward over structure-of-arrays buffers.
//!
//! Entry points: [`render`] / [`render_backward`] (f32, on [`Surfels`]) and their generic twins
//! [`render_params`] / [`render_backward_params`] (any [`Real`], on [`SurfelParams`]), plus
//! [`depth_normal`] / [`depth_normal_backward`].

pub mod camera_f;
mod composite;
pub mod depth_normal;
pub mod params;
pub mod plane_depth;
pub mod ply;
mod project;
pub mod render;
pub mod sh;
pub mod surfels;
mod tiles;

pub use camera_f::CameraF;
pub use depth_normal::{depth_normal, depth_normal_backward};
pub use params::{SurfelBuffers, SurfelParams};
pub use render::{
    render, render_backward, render_backward_params, render_params, RenderError, RenderGrads,
    RenderOutput, RenderSettings, RenderState, SurfelGrads, TILE,
};
pub use surfels::{Surfels, SH_COEFFS};

/// The float types the kernels run in: f32 for speed, f64 for finite-difference tests.
pub trait Real: num_traits::Float + Default + Send + Sync + std::fmt::Debug + 'static {}
impl Real for f32 {}
impl Real for f64 {}
