//! Sparse TSDF fusion with Open3D `ScalableTSDFVolume` semantics (ALGORITHM.md section 8), used to
//! turn rendered depth into the initial and final meshes.
//!
//! Voxels of length `v` are grouped in hashed blocks of 8^3; voxel `(i, j, k)` (global integer
//! index) has its centre at `((i, j, k) + 0.5) v`, as in Open3D. A frame first allocates every
//! block within `sdf_trunc` of a back-projected depth pixel (Open3D's "touched" units) and then
//! updates only those blocks, in parallel. Each voxel centre is projected into the depth map and
//! takes the pixel it falls in (pixel (i, j) covers continuous `[i, i+1) x [j, j+1)`, see
//! `scene::camera`); depth 0, non-finite, beyond `depth_trunc` or masked out is skipped. The
//! projective distance is Open3D's `sdf = (depth - z) * |ray| / z` with `|ray| / z` the
//! depth-to-distance factor at the pixel centre; voxels with `sdf <= -sdf_trunc` are skipped,
//! otherwise `tsdf = min(1, sdf / sdf_trunc)` and tsdf and colour are running averages with
//! weight 1 per observation.
//!
//! Extraction runs marching cubes ([`crate::isosurface::marching_cubes_masked`]) per block on
//! the block plus a one-node apron from its +x/+y/+z neighbours (so every cell belongs to
//! exactly one block), skipping cells with an unobserved (weight 0) corner, and welds vertices
//! on shared grid edges across blocks. The surface is the zero level set; faces point outward
//! (from negative, behind the surface, to positive, in front). Vertex colours are interpolated
//! along the crossing edge.

mod extract;
mod integrate;

pub use integrate::{
    block_base, distance_multipliers, touched_block_keys, usable_depth, voxel_steps,
};

use crate::grid_hash::GridMap;

/// Voxels per block edge.
pub const BLOCK: usize = 8;
/// Voxels per block.
pub const BLOCK_VOXELS: usize = BLOCK * BLOCK * BLOCK;

/// Fusion settings (Open3D names).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TsdfParams {
    /// Voxel edge length `v`.
    pub voxel_length: f32,
    /// Truncation distance (Open3D `sdf_trunc`); 4 v by default.
    pub sdf_trunc: f32,
    /// Depths beyond this are ignored (Open3D `depth_trunc`); infinite by default.
    pub depth_trunc: f32,
}

impl TsdfParams {
    /// Voxel `v`, truncation 4 v, no depth truncation.
    pub fn new(voxel_length: f32) -> Self {
        Self {
            voxel_length,
            sdf_trunc: 4.0 * voxel_length,
            depth_trunc: f32::INFINITY,
        }
    }
}

/// Why a volume cannot be built or a frame cannot be integrated.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TsdfError {
    #[error("TSDF parameters: {0}")]
    BadParams(String),
    #[error(
        "camera '{camera}': {what} has {got} entries, expected {expected} for {width}x{height}"
    )]
    FrameSize {
        camera: String,
        what: &'static str,
        got: usize,
        expected: usize,
        width: u32,
        height: u32,
    },
}

/// One depth frame: camera-space z per pixel (row-major, 0 = no depth), optional interleaved
/// RGB in [0, 1] (3 floats per pixel, as `scene::ImageRgb::data`) and optional mask (false =
/// ignore the pixel).
#[derive(Clone, Copy, Debug)]
pub struct DepthFrame<'a> {
    pub camera: &'a scene::Camera,
    pub depth: &'a [f32],
    pub color: Option<&'a [f32]>,
    pub mask: Option<&'a [bool]>,
}

/// One 8^3 block, voxel `(i, j, k)` at `(i * 8 + j) * 8 + k` (x slowest, as the isosurface grids).
#[derive(Clone, Debug)]
pub(crate) struct Block {
    pub tsdf: Vec<f32>,
    pub weight: Vec<f32>,
    pub color: Vec<[f32; 3]>,
}

impl Block {
    fn new() -> Self {
        Self {
            tsdf: vec![0.0; BLOCK_VOXELS],
            weight: vec![0.0; BLOCK_VOXELS],
            color: vec![[0.0; 3]; BLOCK_VOXELS],
        }
    }
}

/// A sparse TSDF volume (see the module docs).
#[derive(Clone, Debug)]
pub struct TsdfVolume {
    params: TsdfParams,
    /// Block index from block coordinates.
    block_from_key: GridMap<[i32; 3], usize>,
    keys: Vec<[i32; 3]>,
    blocks: Vec<Block>,
}

impl TsdfVolume {
    /// An empty volume; the voxel length and truncation must be finite and positive, the depth
    /// truncation positive.
    pub fn new(params: TsdfParams) -> Result<Self, TsdfError> {
        let TsdfParams {
            voxel_length: v,
            sdf_trunc: t,
            depth_trunc: d,
        } = params;
        if !(v.is_finite() && v > 0.0 && t.is_finite() && t > 0.0 && d > 0.0) {
            return Err(TsdfError::BadParams(format!(
                "voxel_length ({v}) and sdf_trunc ({t}) must be finite and positive, depth_trunc ({d}) positive"
            )));
        }
        Ok(Self {
            params,
            block_from_key: GridMap::default(),
            keys: Vec::new(),
            blocks: Vec::new(),
        })
    }

    /// The settings.
    pub fn params(&self) -> TsdfParams {
        self.params
    }

    /// Number of allocated blocks.
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Block keys (block coordinates, voxel index / 8), in allocation order.
    pub fn block_keys(&self) -> &[[i32; 3]] {
        &self.keys
    }

    /// A volume from its blocks: `keys[b]` is block `b`, whose voxel `n` (layout of the block
    /// docs) is at `b * BLOCK_VOXELS + n` in `tsdf`, `weight` and `color`. This is how a volume
    /// fused elsewhere (`gpu::tsdf`) comes back for [`TsdfVolume::extract_mesh`].
    pub fn from_blocks(
        params: TsdfParams,
        keys: Vec<[i32; 3]>,
        tsdf: &[f32],
        weight: &[f32],
        color: &[[f32; 3]],
    ) -> Result<Self, TsdfError> {
        let mut volume = Self::new(params)?;
        let voxels = keys.len() * BLOCK_VOXELS;
        if tsdf.len() != voxels || weight.len() != voxels || color.len() != voxels {
            return Err(TsdfError::BadParams(format!(
                "{} blocks need {voxels} voxels, got tsdf {}, weight {}, colour {}",
                keys.len(),
                tsdf.len(),
                weight.len(),
                color.len()
            )));
        }
        for (b, key) in keys.iter().enumerate() {
            if volume.block_from_key.insert(*key, b).is_some() {
                return Err(TsdfError::BadParams(format!("block {key:?} given twice")));
            }
            let r = b * BLOCK_VOXELS..(b + 1) * BLOCK_VOXELS;
            volume.blocks.push(Block {
                tsdf: tsdf[r.clone()].to_vec(),
                weight: weight[r.clone()].to_vec(),
                color: color[r].to_vec(),
            });
        }
        volume.keys = keys;
        Ok(volume)
    }

    /// Number of voxels observed at least once.
    pub fn observed_voxels(&self) -> usize {
        self.blocks
            .iter()
            .map(|b| b.weight.iter().filter(|&&w| w > 0.0).count())
            .sum()
    }

    /// `(tsdf, weight, colour)` of the voxel with global index `voxel`, if its block exists.
    pub fn voxel(&self, voxel: [i32; 3]) -> Option<(f32, f32, [f32; 3])> {
        let b = BLOCK as i32;
        let key = voxel.map(|x| x.div_euclid(b));
        let [i, j, k] = voxel.map(|x| x.rem_euclid(b) as usize);
        let block = &self.blocks[*self.block_from_key.get(&key)?];
        let n = (i * BLOCK + j) * BLOCK + k;
        Some((block.tsdf[n], block.weight[n], block.color[n]))
    }
}

#[cfg(test)]
mod tests;
