//! What the two implementations of PGSR's multi-view losses share (the CPU terms in
//! `train::losses::multiview`, their WGSL twins in `gpu::multiview`): the two-view geometry in
//! the renderer's pixel-index coordinates ([`Pinhole`], [`ViewPair`]), the per-pixel state of the
//! geometric term that the NCC term samples from ([`GeoPixel`], [`sample_pixels`] with the
//! trainer's generator), the grey images the NCC term compares ([`grey_size`], [`grey_image`]),
//! the terms' settings ([`MultiViewSettings`]) and the constants of both terms. See
//! `train::losses::multiview` for the terms themselves and their conventions.

use crate::Real;
use num_traits::Float;
use rayon::prelude::*;
use scene::rng::Xoshiro256PlusPlus;

/// Points of the geometric term need neighbour-camera z above this.
pub const MIN_NEIGHBOUR_Z: f64 = 0.1;
/// Samples with an NCC at or above this are dropped (PGSR `lncc` mask).
pub const NCC_KEEP_BELOW: f64 = 0.9;
/// Half the patch edge: 7x7 patches.
pub const PATCH_RADIUS: i32 = 3;
/// Patch edge and pixels.
pub const PATCH_EDGE: usize = 2 * PATCH_RADIUS as usize + 1;
pub const PATCH_POINTS: usize = PATCH_EDGE * PATCH_EDGE;
/// Added to the NCC's variance product, so flat patches do not divide by zero.
pub const NCC_EPS: f64 = 1e-8;
/// Reprojections and warps with a camera z at or below this are rejected.
pub const MIN_Z: f64 = 1e-6;

/// The multi-view losses' weights and sampling for one step, as the trainer plans them and either
/// executor evaluates them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MultiViewSettings {
    /// Weight of the geometric term (0: off).
    pub geo_weight: f32,
    /// Weight of the NCC term (0: off, no samples drawn).
    pub ncc_weight: f32,
    /// Forward-backward reprojection errors above this (pixels) are masked out.
    pub max_error: f32,
    /// NCC patches sampled per step.
    pub max_samples: usize,
    /// Scale of the grey images the NCC term compares ([`grey_size`]).
    pub ncc_scale: f64,
}

/// ITU-R 601 luma weights, as PIL's `convert('L')` that PGSR uses.
const LUMA: [f64; 3] = [0.299, 0.587, 0.114];

/// Why a multi-view loss cannot be evaluated.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MultiViewError {
    #[error("multi-view loss: {name} has {got} values, expected {expected}")]
    BufferSize {
        name: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("multi-view loss: sample pixel {pixel} is outside the {width}x{height} render")]
    SampleOutOfRange {
        pixel: usize,
        width: usize,
        height: usize,
    },
}

/// `Ok` when a buffer `name` has the `expected` length (the multi-view terms' size check).
pub fn check_len(name: &'static str, got: usize, expected: usize) -> Result<(), MultiViewError> {
    if got == expected {
        Ok(())
    } else {
        Err(MultiViewError::BufferSize {
            name,
            got,
            expected,
        })
    }
}

fn c<T: Float>(v: f64) -> T {
    T::from(v).unwrap_or_else(T::nan)
}

/// Pinhole intrinsics and image size in pixel-index coordinates (pixel centres at integers).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole<T> {
    pub width: usize,
    pub height: usize,
    pub fx: T,
    pub fy: T,
    /// Principal point in pixel-index coordinates (`cx - 0.5`, `cy - 0.5`).
    pub px: T,
    pub py: T,
}

impl<T: Float> Pinhole<T> {
    /// The intrinsics of a scene camera.
    pub fn of(camera: &scene::Camera) -> Self {
        Self {
            width: camera.width as usize,
            height: camera.height as usize,
            fx: c(camera.fx),
            fy: c(camera.fy),
            px: c(camera.cx - 0.5),
            py: c(camera.cy - 0.5),
        }
    }

    /// The same camera for an image resized to `width` x `height` (continuous corner coordinates
    /// scale by the size ratio, as `scene::Camera::resized`).
    pub fn resized(&self, width: usize, height: usize) -> Self {
        let sx = c::<T>(width as f64) / c(self.width.max(1) as f64);
        let sy = c::<T>(height as f64) / c(self.height.max(1) as f64);
        let half = c::<T>(0.5);
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            px: (self.px + half) * sx - half,
            py: (self.py + half) * sy - half,
        }
    }

    /// `K^-1 (u, v, 1)`: the z = 1 ray through pixel-index coordinates (u, v).
    pub fn ray(&self, u: T, v: T) -> [T; 3] {
        [(u - self.px) / self.fx, (v - self.py) / self.fy, T::one()]
    }

    /// Pixel-index coordinates of a camera-space point (caller checks `p[2] > 0`).
    pub fn project(&self, p: [T; 3]) -> [T; 2] {
        [
            self.fx * p[0] / p[2] + self.px,
            self.fy * p[1] / p[2] + self.py,
        ]
    }

    /// Derivative of [`Pinhole::project`] at `p` along `dp`.
    pub fn project_dir(&self, p: [T; 3], dp: [T; 3]) -> [T; 2] {
        let iz2 = T::one() / (p[2] * p[2]);
        [
            self.fx * (dp[0] * p[2] - p[0] * dp[2]) * iz2,
            self.fy * (dp[1] * p[2] - p[1] * dp[2]) * iz2,
        ]
    }
}

/// A reference view, one neighbour view and the relative pose between them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewPair<T> {
    pub reference: Pinhole<T>,
    pub neighbour: Pinhole<T>,
    /// `neighbour_from_reference` rotation, row-major: `X_n = rotation X_r + translation`.
    pub rotation: [[T; 3]; 3],
    pub translation: [T; 3],
}

impl<T: Float> ViewPair<T> {
    /// The pair of two scene cameras (relative pose computed in f64).
    pub fn new(reference: &scene::Camera, neighbour: &scene::Camera) -> Self {
        let r = neighbour.rotation * reference.rotation.transpose();
        let t = neighbour.translation - r * reference.translation;
        Self {
            reference: Pinhole::of(reference),
            neighbour: Pinhole::of(neighbour),
            rotation: [0, 1, 2].map(|i| {
                let row = r.row(i);
                [c(row.x), c(row.y), c(row.z)]
            }),
            translation: [c(t.x), c(t.y), c(t.z)],
        }
    }

    /// The same pair for images of other sizes (the grey images of the NCC term).
    pub fn resized(&self, reference: (usize, usize), neighbour: (usize, usize)) -> Self {
        Self {
            reference: self.reference.resized(reference.0, reference.1),
            neighbour: self.neighbour.resized(neighbour.0, neighbour.1),
            ..*self
        }
    }

    pub fn rotate(&self, v: [T; 3]) -> [T; 3] {
        let r = &self.rotation;
        [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
    }

    pub fn rotate_back(&self, v: [T; 3]) -> [T; 3] {
        let r = &self.rotation;
        [0, 1, 2].map(|j| r[0][j] * v[0] + r[1][j] * v[1] + r[2][j] * v[2])
    }
}

/// Per reference pixel state of the geometric term (reused by the NCC term for its mask and
/// weights). Buffers of it are scratch space: the geometric term (`train::losses::multiview::
/// geometric_loss`) overwrites every entry.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GeoPixel<T> {
    /// Passed the mask: in bounds, neighbour z > 0.1, error below the threshold.
    pub valid: bool,
    /// Forward-backward reprojection error `e` in pixels (0 where not valid).
    pub error: T,
    /// `exp(-e)`, the detached weight (0 where not valid).
    pub weight: T,
    /// `de / d z_ref`.
    pub d_reference: T,
    /// `de / d z_n` (the sampled neighbour depth).
    pub d_sample: T,
    /// Index of the top-left bilinear tap in the neighbour's depth map.
    pub tap: usize,
    /// Fractional position between the taps.
    pub frac: [T; 2],
}

/// One reference pixel of the NCC term and its detached weight.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PixelSample<T> {
    /// Row-major pixel index in the reference render.
    pub pixel: u32,
    /// The geometric weight `exp(-e)` of the pixel.
    pub weight: T,
}

/// Draws up to `max` of the valid pixels of `pixels` without replacement (partial Fisher-Yates
/// with `rng`), in increasing pixel order, into `out`.
pub fn sample_pixels<T: Real>(
    pixels: &[GeoPixel<T>],
    max: usize,
    rng: &mut Xoshiro256PlusPlus,
    out: &mut Vec<PixelSample<T>>,
) {
    out.clear();
    out.extend(
        pixels
            .iter()
            .enumerate()
            .filter(|(_, p)| p.valid)
            .map(|(i, p)| PixelSample {
                pixel: u32::try_from(i).unwrap_or(u32::MAX),
                weight: p.weight,
            }),
    );
    let n = out.len();
    if n > max {
        for i in 0..max {
            let j = i + rng.below(n - i);
            out.swap(i, j);
        }
        out.truncate(max);
        out.sort_unstable_by_key(|s| s.pixel);
    }
}

/// Size of the grey image of a `width` x `height` view at `ncc_scale` (PGSR's convention: the
/// grey image is the training image's size divided by `ncc_scale`, so 0.5 doubles it).
pub fn grey_size(width: usize, height: usize, ncc_scale: f64) -> (usize, usize) {
    let size = |n: usize| {
        let s = (n as f64 / ncc_scale).round();
        if s.is_finite() && s >= 1.0 {
            s as usize
        } else {
            1
        }
    };
    (size(width), size(height))
}

/// The luma of an HWC RGB image (PIL `convert('L')` weights), resampled bilinearly to `out`'s
/// `out_width` x `out_height` with the corner convention (identity for equal sizes). Images
/// sampled at a larger size add no detail: the training image is the only source here.
pub fn grey_image<T: Float + Send + Sync>(
    rgb: &[T],
    width: usize,
    height: usize,
    out_width: usize,
    out_height: usize,
    out: &mut Vec<T>,
) -> Result<(), MultiViewError> {
    check_len("rgb image", rgb.len(), 3 * width * height)?;
    out.resize(out_width * out_height, T::zero());
    if width == 0 || height == 0 {
        return Ok(());
    }
    let luma = |x: usize, y: usize| {
        let p = 3 * (y * width + x);
        c::<T>(LUMA[0]) * rgb[p] + c::<T>(LUMA[1]) * rgb[p + 1] + c::<T>(LUMA[2]) * rgb[p + 2]
    };
    let sx = width as f64 / out_width.max(1) as f64;
    let sy = height as f64 / out_height.max(1) as f64;
    // Source position of an output index along one axis: its two taps and the blend.
    let source = |i: usize, s: f64, n: usize| {
        let f = ((i as f64 + 0.5) * s - 0.5).clamp(0.0, (n - 1) as f64);
        let i0 = (f.floor() as usize).min(n - 1);
        (i0, (i0 + 1).min(n - 1), c::<T>(f - i0 as f64))
    };
    out.par_chunks_mut(out_width.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let (y0, y1, fy) = source(y, sy, height);
            for (x, g) in row.iter_mut().enumerate() {
                let (x0, x1, fx) = source(x, sx, width);
                let top = luma(x0, y0) + fx * (luma(x1, y0) - luma(x0, y0));
                let bottom = luma(x0, y1) + fx * (luma(x1, y1) - luma(x0, y1));
                *g = top + fy * (bottom - top);
            }
        });
    Ok(())
}
