//! COLMAP sparse models (`cameras`, `images`, `points3D`, binary `.bin` or text `.txt`), read
//! verbatim into [`ColmapModel`] so tests can reach the 2D observations, then turned into
//! project cameras by the `load` module.
//!
//! The model is found in `sparse/0` or else `sparse/`; within a folder the binary files win
//! over the text files when both exist (COLMAP writes binary by default).

pub mod binary;
pub mod text;

use crate::distortion::{Distortion, LensModel};
use crate::error::SceneError;
use glam::{DMat3, DQuat, DVec3};
use std::path::{Path, PathBuf};

/// One COLMAP camera (intrinsics), parameters in COLMAP's order for its model.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapCamera {
    pub id: u32,
    pub model: String,
    pub width: u32,
    pub height: u32,
    pub params: Vec<f64>,
}

/// One 2D keypoint of an image and the 3D point it observes, if any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Continuous pixel coordinates in the distorted image (corner convention).
    pub xy: [f64; 2],
    pub point3d_id: Option<u64>,
}

/// One registered image: pose (world to camera) and observations.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapImage {
    pub id: u32,
    /// Quaternion `(w, x, y, z)` of `camera_from_world`.
    pub qvec: [f64; 4],
    pub tvec: [f64; 3],
    pub camera_id: u32,
    pub name: String,
    pub observations: Vec<Observation>,
}

/// One triangulated point with its colour, mean reprojection error and track.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapPoint {
    pub id: u64,
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
    pub error: f64,
    /// `(image id, index of the observation in that image)`.
    pub track: Vec<(u32, u32)>,
}

/// A whole sparse model, in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ColmapModel {
    pub cameras: Vec<ColmapCamera>,
    pub images: Vec<ColmapImage>,
    pub points: Vec<ColmapPoint>,
}

/// COLMAP's camera model ids with their names and parameter counts (`colmap/sensor/models.h`).
pub const MODELS: [(&str, usize); 12] = [
    ("SIMPLE_PINHOLE", 3),
    ("PINHOLE", 4),
    ("SIMPLE_RADIAL", 4),
    ("RADIAL", 5),
    ("OPENCV", 8),
    ("OPENCV_FISHEYE", 8),
    ("FULL_OPENCV", 12),
    ("FOV", 5),
    ("SIMPLE_RADIAL_FISHEYE", 4),
    ("RADIAL_FISHEYE", 5),
    ("THIN_PRISM_FISHEYE", 12),
    ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
];

/// Parameter count of a model name, if COLMAP knows it.
pub fn param_count(model: &str) -> Option<usize> {
    MODELS.iter().find(|(m, _)| *m == model).map(|(_, n)| *n)
}

/// The folder holding the model: `root/sparse/0` or `root/sparse`, whichever has a cameras file.
pub fn find_model_dir(root: &Path) -> Option<PathBuf> {
    [root.join("sparse").join("0"), root.join("sparse")]
        .into_iter()
        .find(|d| d.join("cameras.bin").is_file() || d.join("cameras.txt").is_file())
}

/// Reads the model in `dir` (binary when `cameras.bin` exists, else text).
pub fn read_model(dir: &Path) -> Result<ColmapModel, SceneError> {
    if dir.join("cameras.bin").is_file() {
        Ok(ColmapModel {
            cameras: binary::read_cameras(&dir.join("cameras.bin"))?,
            images: binary::read_images(&dir.join("images.bin"))?,
            points: binary::read_points3d(&dir.join("points3D.bin"))?,
        })
    } else {
        Ok(ColmapModel {
            cameras: text::read_cameras(&dir.join("cameras.txt"))?,
            images: text::read_images(&dir.join("images.txt"))?,
            points: text::read_points3d(&dir.join("points3D.txt"))?,
        })
    }
}

impl ColmapCamera {
    /// The lens this camera describes; `path` names the cameras file for errors. Models other
    /// than the five supported ones are an error naming the model.
    pub fn lens(&self, path: &Path) -> Result<LensModel, SceneError> {
        let p = &self.params;
        let wrong_count = || {
            SceneError::corrupt(
                path,
                format!(
                    "camera {} ({}) has {} parameters",
                    self.id,
                    self.model,
                    p.len()
                ),
            )
        };
        let get = |i: usize| p.get(i).copied().ok_or_else(wrong_count);
        let none = Distortion::default();
        let (fx, fy, cx, cy, distortion) = match self.model.as_str() {
            "SIMPLE_PINHOLE" => (get(0)?, get(0)?, get(1)?, get(2)?, none),
            "PINHOLE" => (get(0)?, get(1)?, get(2)?, get(3)?, none),
            "SIMPLE_RADIAL" => {
                let k1 = get(3)?;
                (
                    get(0)?,
                    get(0)?,
                    get(1)?,
                    get(2)?,
                    Distortion { k1, ..none },
                )
            }
            "RADIAL" => {
                let (k1, k2) = (get(3)?, get(4)?);
                (
                    get(0)?,
                    get(0)?,
                    get(1)?,
                    get(2)?,
                    Distortion { k1, k2, ..none },
                )
            }
            "OPENCV" => {
                let d = Distortion {
                    k1: get(4)?,
                    k2: get(5)?,
                    p1: get(6)?,
                    p2: get(7)?,
                    k3: 0.0,
                };
                (get(0)?, get(1)?, get(2)?, get(3)?, d)
            }
            other => {
                return Err(SceneError::UnsupportedCameraModel {
                    path: path.to_path_buf(),
                    model: other.to_string(),
                })
            }
        };
        if param_count(&self.model) != Some(p.len()) {
            return Err(wrong_count());
        }
        if !distortion.is_finite() {
            return Err(SceneError::corrupt(
                path,
                format!("camera {}: distortion parameters are not finite", self.id),
            ));
        }
        Ok(LensModel {
            model: self.model.clone(),
            width: self.width,
            height: self.height,
            fx,
            fy,
            cx,
            cy,
            distortion,
        })
    }
}

impl ColmapImage {
    /// `camera_from_world` rotation and translation; the quaternion is normalised. `None` when
    /// the quaternion is zero or not finite.
    pub fn pose(&self) -> Option<(DMat3, DVec3)> {
        let [w, x, y, z] = self.qvec;
        let q = DQuat::from_xyzw(x, y, z, w);
        let n = q.length();
        if !(n.is_finite() && n > 1e-12) {
            return None;
        }
        let t = DVec3::from_array(self.tvec);
        Some((DMat3::from_quat(q / n), t))
    }
}
