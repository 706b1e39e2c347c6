//! The differentiable surfel renderer of toposurfel (PGSR's planar-Gaussian rasteriser with 3DGS
//! EWA splatting): surfel parameters, spherical harmonics, projection, 16x16 tile binning and depth
//! sort, compositing of colour, alpha, normal, plane distance and unbiased plane depth, with an
//! explicit forward and backward over structure-of-arrays buffers.

pub mod surfels;

pub use surfels::{Surfels, SH_COEFFS};
