//! Mesh-based novel-view synthesis: a fixed triangle mesh gets a UV atlas and a colour texture
//! fitted to posed training images, so the result opens as a textured OBJ in any viewer.
//!
//! The pipeline, one module per step:
//! - [`atlas`]: UV unwrapping (`uvunwrap`: charts, LSCM/ARAP, shape packing with a gutter) into
//!   a square power-of-two texture;
//! - [`fetch`]: the per-view sampling matrix: the mesh rasteriser gives each pixel its visible
//!   face, perspective-correct barycentrics give its UV, and a bilinear texel fetch gives its
//!   colour. Forward (render) and backward (texel gradient scatter) are plain functions over flat
//!   buffers, generic over the float type so the finite-difference test runs in f64;
//! - [`bake`]: the initial texture, a visibility-weighted average of the training images projected
//!   onto the texels, and [`fill`]: push-pull filling of the texels no view constrains (gutters
//!   between charts included, so bilinear sampling at a chart border never reads unset texels);
//! - [`optimise`]: L1 (+ D-SSIM) against the training images, Adam on the texels only;
//! - [`obj`]: `mesh.obj` + `mesh.mtl` + `texture.png`.
//!
//! CPU only (rayon). Results are deterministic for a fixed thread count: every scatter runs in a
//! fixed order.

pub mod atlas;
pub mod bake;
pub mod fetch;
pub mod fill;
pub mod obj;
pub mod optimise;

pub use atlas::{unwrap, Atlas, AtlasOptions};
pub use fetch::{view_fetch, Texture, ViewFetch};
pub use optimise::{optimise, OptimiseOptions, OptimiseReport};

/// Largest texture side accepted (the PNG writer handles it; memory is checked apart).
pub const MAX_SIZE: u32 = 16384;
/// Smallest texture side accepted.
pub const MIN_SIZE: u32 = 16;

/// Why a mesh cannot be textured.
#[derive(Debug, thiserror::Error)]
pub enum TextureError {
    #[error("the mesh has no faces")]
    NoFaces,
    #[error("face {face} refers to vertex {vertex} of {count}")]
    BadIndex {
        face: usize,
        vertex: u32,
        count: usize,
    },
    #[error("texture size {0} must be a power of two between {MIN_SIZE} and {MAX_SIZE}")]
    BadSize(u32),
    #[error("the atlas generator produced no charts (every face is degenerate?)")]
    EmptyAtlas,
    #[error("UV unwrapping failed: {reason}")]
    Unwrap { reason: String },
    #[error("no training view sees the mesh (is it in the scene's coordinates?)")]
    NotSeen,
    #[error("view '{view}': image is {got_w}x{got_h}, camera is {want_w}x{want_h}")]
    ImageSize {
        view: String,
        got_w: u32,
        got_h: u32,
        want_w: u32,
        want_h: u32,
    },
    #[error("non-finite loss {loss} at iteration {iteration} (view '{view}')")]
    NonFinite {
        iteration: usize,
        view: String,
        loss: f64,
    },
    #[error(transparent)]
    Raster(#[from] mesh::raster::RasterError),
    #[error("{}: {reason}", path.display())]
    Write {
        path: std::path::PathBuf,
        reason: String,
    },
}

/// Checks a texture side: a power of two in `[MIN_SIZE, MAX_SIZE]`.
pub fn check_size(size: u32) -> Result<(), TextureError> {
    if size.is_power_of_two() && (MIN_SIZE..=MAX_SIZE).contains(&size) {
        Ok(())
    } else {
        Err(TextureError::BadSize(size))
    }
}

/// Bytes the texture stages hold at once for a `size x size` texture and `pixels` training
/// pixels in all (an upper bound: every pixel is assumed to see the mesh): the texture, its
/// gradient, Adam's two moments, the bake accumulators and the fill pyramid (about 9 floats per
/// texel and channel), plus 24 bytes of fetch per pixel (footprint, fractions, cosine, edge flag).
pub fn memory_estimate(size: u32, pixels: u64) -> u64 {
    let texels = u64::from(size) * u64::from(size);
    texels * 3 * 4 * 9 + pixels * 24
}
