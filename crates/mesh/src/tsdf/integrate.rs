//! Frame integration: block allocation along the depth rays, then the per-voxel projective
//! update over the touched blocks in parallel (semantics in the module docs of `tsdf`).

use super::{Block, DepthFrame, TsdfError, TsdfParams, TsdfVolume, BLOCK};
use glam::{DVec3, Mat3, Vec3};
use rayon::prelude::*;

/// A pixel's depth if it is usable: positive, finite, within `depth_trunc`, not masked out.
/// Public so the GPU integration (`gpu::tsdf`) applies exactly this rule.
pub fn usable_depth(frame: &DepthFrame, pixel: usize, depth_trunc: f32) -> Option<f32> {
    let d = *frame.depth.get(pixel)?;
    let masked_out = frame
        .mask
        .is_some_and(|m| !m.get(pixel).copied().unwrap_or(false));
    (d > 0.0 && d.is_finite() && d <= depth_trunc && !masked_out).then_some(d)
}

impl TsdfVolume {
    /// Checks the frame's buffer sizes against its camera; returns its pixel count.
    pub fn check_frame(frame: &DepthFrame) -> Result<usize, TsdfError> {
        let cam = frame.camera;
        let pixels = cam.width as usize * cam.height as usize;
        let err = |what, got, expected| TsdfError::FrameSize {
            camera: cam.name.clone(),
            what,
            got,
            expected,
            width: cam.width,
            height: cam.height,
        };
        if frame.depth.len() != pixels {
            return Err(err("depth", frame.depth.len(), pixels));
        }
        if let Some(c) = frame.color.filter(|c| c.len() != 3 * pixels) {
            return Err(err("colour (3 floats per pixel)", c.len(), 3 * pixels));
        }
        if let Some(m) = frame.mask.filter(|m| m.len() != pixels) {
            return Err(err("mask", m.len(), pixels));
        }
        Ok(pixels)
    }

    /// Integrates one frame (see the module docs).
    pub fn integrate(&mut self, frame: &DepthFrame) -> Result<(), TsdfError> {
        let _span = tracing::trace_span!("tsdf_integrate").entered();
        Self::check_frame(frame)?;
        let keys = touched_block_keys(&self.params, frame);
        let mut touched = vec![false; self.blocks.len()];
        for key in keys {
            let n = self.blocks.len();
            let index = *self.block_from_key.entry(key).or_insert(n);
            if index == n {
                self.keys.push(key);
                self.blocks.push(Block::new());
                touched.push(true);
            } else {
                touched[index] = true;
            }
        }
        let kernel = FrameKernel::new(frame, self);
        let keys = &self.keys;
        self.blocks
            .par_iter_mut()
            .zip(keys.par_iter())
            .zip(touched.par_iter())
            .filter(|(_, &t)| t)
            .for_each(|((block, key), _)| {
                scene::simd::run(UpdateBlock {
                    kernel: &kernel,
                    block,
                    key: *key,
                });
            });
        Ok(())
    }
}

/// Block keys within `sdf_trunc` of every usable back-projected pixel of `frame`, sorted and
/// unique (Open3D's touched units). Public so the GPU integration (`gpu::tsdf`) allocates
/// exactly the blocks the CPU does.
pub fn touched_block_keys(params: &TsdfParams, frame: &DepthFrame) -> Vec<[i32; 3]> {
    let cam = frame.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let block_len = f64::from(params.voxel_length) * BLOCK as f64;
    let trunc = f64::from(params.sdf_trunc);
    let depth_trunc = params.depth_trunc;
    #[allow(clippy::cast_possible_truncation)]
    let key = |x: f64| (x / block_len).floor() as i32;
    let mut keys: Vec<[i32; 3]> = (0..h)
        .into_par_iter()
        .flat_map_iter(|j| {
            let mut row = Vec::new();
            let mut last = None;
            for i in 0..w {
                let Some(d) = usable_depth(frame, j * w + i, depth_trunc) else {
                    continue;
                };
                let [u, v] = scene::Camera::pixel_centre(i as u32, j as u32);
                let p = cam.unproject(u, v, f64::from(d));
                let lo = (p - DVec3::splat(trunc)).to_array().map(key);
                let hi = (p + DVec3::splat(trunc)).to_array().map(key);
                // Neighbouring pixels mostly touch the same box of blocks: pushing it again
                // would only feed the sort duplicates.
                if last == Some((lo, hi)) {
                    continue;
                }
                last = Some((lo, hi));
                for a in lo[0]..=hi[0] {
                    for b in lo[1]..=hi[1] {
                        for c in lo[2]..=hi[2] {
                            row.push([a, b, c]);
                        }
                    }
                }
            }
            row.sort_unstable();
            row.dedup();
            row
        })
        .collect();
    keys.par_sort_unstable();
    keys.dedup();
    keys
}

/// `|ray| / z` at each pixel centre of `cam`, row-major (Open3D's depth-to-camera-distance
/// multiplier), computed in f64 and rounded once. Public so `gpu::tsdf` uses the same values.
#[allow(clippy::cast_possible_truncation)]
pub fn distance_multipliers(cam: &scene::Camera) -> Vec<f32> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut multiplier = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            let [u, v] = scene::Camera::pixel_centre(i as u32, j as u32);
            multiplier.push(cam.ray_camera(u, v).length() as f32);
        }
    }
    multiplier
}

/// Camera-space centre of voxel (0, 0, 0) of block `key`, computed in f64 and rounded once;
/// with [`voxel_steps`], voxel `(i, j, k)` of the block is at `base + step[0] i + step[1] j +
/// step[2] k` in f32, summed in that order. Public so `gpu::tsdf` starts from the same values.
#[allow(clippy::cast_possible_truncation)]
pub fn block_base(cam: &scene::Camera, voxel_length: f32, key: [i32; 3]) -> [f32; 3] {
    let v = f64::from(voxel_length);
    let origin = DVec3::from_array(key.map(|k| (f64::from(k) * BLOCK as f64 + 0.5) * v));
    (cam.rotation * origin + cam.translation)
        .as_vec3()
        .to_array()
}

/// Camera-space steps (f32) along the volume's x, y and z voxel axes (see [`block_base`]).
pub fn voxel_steps(cam: &scene::Camera, voxel_length: f32) -> [[f32; 3]; 3] {
    let rotation: Mat3 = cam.rotation.as_mat3();
    [0, 1, 2].map(|a| (rotation.col(a) * voxel_length).to_array())
}

/// Per-frame constants of the voxel update.
struct FrameKernel<'a> {
    frame: &'a DepthFrame<'a>,
    /// Camera-space voxel steps (see [`voxel_steps`]).
    step: [Vec3; 3],
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: usize,
    height: usize,
    voxel: f32,
    trunc: f32,
    /// Per pixel, the usable depth (NaN where [`usable_depth`] rejects it) and `|ray| / z` at
    /// the pixel centre (Open3D's depth-to-camera-distance multiplier), side by side so a
    /// voxel reads one pair; one extra NaN pair at index `width * height` stands for "no
    /// pixel", so the voxel update is the same branch-free arithmetic for every voxel.
    samples: Vec<[f32; 2]>,
}

impl<'a> FrameKernel<'a> {
    #[allow(clippy::cast_possible_truncation)]
    fn new(frame: &'a DepthFrame<'a>, volume: &TsdfVolume) -> Self {
        let cam = frame.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let depth_trunc = volume.params.depth_trunc;
        let samples = distance_multipliers(cam)
            .into_iter()
            .enumerate()
            .map(|(p, m)| [usable_depth(frame, p, depth_trunc).unwrap_or(f32::NAN), m])
            .chain([[f32::NAN; 2]])
            .collect();
        Self {
            frame,
            step: voxel_steps(cam, volume.params.voxel_length).map(Vec3::from_array),
            fx: cam.fx as f32,
            fy: cam.fy as f32,
            cx: cam.cx as f32,
            cy: cam.cy as f32,
            width: w,
            height: h,
            voxel: volume.params.voxel_length,
            trunc: volume.params.sdf_trunc,
            samples,
        }
    }

    /// The sample index (pixel, or `width * height` when behind the camera or off the image)
    /// each voxel of a block row projects to, and its camera-space depth. The projection of the
    /// whole row is one branch-free loop so that it vectorises (two divisions per voxel
    /// dominate otherwise); each lane does the scalar formula's operations in its order.
    #[inline(always)]
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    fn project_row(&self, row: Vec3) -> ([usize; BLOCK], [f32; BLOCK]) {
        let s = self.step[2];
        let (w, h) = (self.width as f32, self.height as f32);
        let none = self.width * self.height;
        let (mut z, mut pixels) = ([0f32; BLOCK], [none; BLOCK]);
        for k in 0..BLOCK {
            #[allow(clippy::cast_precision_loss)]
            let kf = k as f32;
            let (x, y) = (row.x + s.x * kf, row.y + s.y * kf);
            z[k] = row.z + s.z * kf;
            let u = self.fx * x / z[k] + self.cx;
            let v = self.fy * y / z[k] + self.cy;
            let inside = z[k] > 0.0 && u >= 0.0 && v >= 0.0 && u < w && v < h;
            let (col, line) = (u as usize, v as usize);
            let inside = inside && col < self.width && line < self.height;
            pixels[k] = if inside {
                line * self.width + col
            } else {
                none
            };
        }
        (pixels, z)
    }

    /// Updates every voxel of the block with key `key`: a voxel whose pixel has a usable
    /// depth and whose signed distance is above `-trunc` takes the running weighted average.
    /// The row's update is written with selects over the lanes (no branch per voxel); a
    /// rejected voxel's NaN distance fails the comparison.
    #[inline(always)]
    fn update_block(&self, block: &mut Block, key: [i32; 3]) {
        // Camera-space centre of voxel (0, 0, 0) of the block, in f64 then f32 offsets.
        let base = Vec3::from_array(block_base(self.frame.camera, self.voxel, key));
        let step = self.step;
        let inv_trunc = 1.0 / self.trunc;
        for i in 0..BLOCK {
            for j in 0..BLOCK {
                #[allow(clippy::cast_precision_loss)]
                let row: Vec3 = base + step[0] * i as f32 + step[1] * j as f32;
                let (pixels, z) = self.project_row(row);
                let samples: [[f32; 2]; BLOCK] = pixels.map(|p| self.samples[p]);
                let n0 = (i * BLOCK + j) * BLOCK;
                let tsdf = &mut block.tsdf[n0..n0 + BLOCK];
                let weight = &mut block.weight[n0..n0 + BLOCK];
                let (mut update, mut old_weight, mut inv) =
                    ([false; BLOCK], [0.0; BLOCK], [0.0; BLOCK]);
                for k in 0..BLOCK {
                    let [d, multiplier] = samples[k];
                    let sdf = (d - z[k]) * multiplier;
                    update[k] = sdf > -self.trunc;
                    let t = (sdf * inv_trunc).min(1.0);
                    let w = weight[k];
                    old_weight[k] = w;
                    inv[k] = 1.0 / (w + 1.0);
                    let blended = (tsdf[k] * w + t) * inv[k];
                    tsdf[k] = if update[k] { blended } else { tsdf[k] };
                    weight[k] = if update[k] { w + 1.0 } else { w };
                }
                if let Some(c) = self.frame.color {
                    for k in (0..BLOCK).filter(|&k| update[k]) {
                        let (p, w) = (pixels[k], old_weight[k]);
                        let old = &mut block.color[n0 + k];
                        *old = [0, 1, 2].map(|a| (old[a] * w + c[3 * p + a]) * inv[k]);
                    }
                }
            }
        }
    }
}

/// [`FrameKernel::update_block`] built for the process's instruction set (`scene::simd`): the
/// row loops are plain Rust that vectorise over a block row's 8 voxels; every level gives the
/// same bits (no sums are reordered).
struct UpdateBlock<'k, 'a> {
    kernel: &'k FrameKernel<'a>,
    block: &'k mut Block,
    key: [i32; 3],
}

impl pulp::WithSimd for UpdateBlock<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        self.kernel.update_block(self.block, self.key);
    }
}
