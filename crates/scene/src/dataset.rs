//! In-memory scene: the posed images, sparse points and bounds that training consumes.
//!
//! Everything here is already in the project's conventions (see `camera`): images are undistorted
//! to the camera's ideal pinhole, colours are the file's (sRGB) values scaled to [0, 1].

use crate::camera::Camera;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// An RGB image, row-major, interleaved (`data[(y * width + x) * 3 + c]`), values in [0, 1].
#[derive(Clone, Debug, PartialEq)]
pub struct ImageRgb {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl ImageRgb {
    /// A constant image.
    pub fn filled(width: u32, height: u32, rgb: [f32; 3]) -> Self {
        let n = width as usize * height as usize;
        let mut data = Vec::with_capacity(n * 3);
        for _ in 0..n {
            data.extend_from_slice(&rgb);
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// Pixel (x, y) as RGB.
    pub fn pixel(&self, x: u32, y: u32) -> [f32; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// A single-channel image (masks, depth), row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageGray {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

/// One posed training or test image.
#[derive(Clone, Debug)]
pub struct View {
    pub camera: Camera,
    pub image: ImageRgb,
    /// Object mask in [0, 1] (Blender alpha, DTU `mask/`), same size as the image, if known.
    pub mask: Option<ImageGray>,
}

/// Sparse SfM points with colours in [0, 1].
#[derive(Clone, Debug, Default)]
pub struct PointCloud {
    pub positions: Vec<[f32; 3]>,
    pub colors: Vec<[f32; 3]>,
}

/// Which reader produced a scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SceneFormat {
    Colmap,
    Blender,
    InstantNgp,
    Dtu,
}

/// A loaded scene, ready for training.
#[derive(Clone, Debug)]
pub struct Scene {
    pub format: SceneFormat,
    pub train: Vec<View>,
    pub test: Vec<View>,
    pub points: PointCloud,
    /// `E`: radius of the training camera centres' bounding sphere x 1.1 (3DGS `cameras_extent`).
    pub extent: f64,
    /// Centre of that bounding sphere (3DGS `translate` is its negation).
    pub centre: DVec3,
}

/// `E` and the centre as 3DGS computes them: the centres' mean, the largest distance to it,
/// times 1.1. Returns (centre, extent); a single camera gets the extent 1.1 x 1 to stay usable.
pub fn camera_extent(cameras: &[&Camera]) -> (DVec3, f64) {
    if cameras.is_empty() {
        return (DVec3::ZERO, 1.1);
    }
    let centres: Vec<DVec3> = cameras.iter().map(|c| c.centre()).collect();
    let mean = centres.iter().copied().sum::<DVec3>() / centres.len() as f64;
    let radius = centres
        .iter()
        .map(|c| (*c - mean).length())
        .fold(0.0, f64::max);
    let radius = if radius > 0.0 { radius } else { 1.0 };
    (mean, radius * 1.1)
}
