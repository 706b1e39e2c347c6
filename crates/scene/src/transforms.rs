//! `transforms*.json` scenes: NeRF-synthetic/Blender (`transforms_{train,test}.json`) and
//! instant-ngp/nerfstudio (`transforms.json`). Both store camera-to-world poses in OpenGL axes.
//!
//! Intrinsics, per frame or else global: `fl_x`, `fl_y`, `cx`, `cy`, `w`, `h`, `k1 k2 k3 p1 p2`.
//! Missing focal lengths come from `camera_angle_x` (`fl_x = w / 2 / tan(angle_x / 2)`), then
//! `fl_y` from `camera_angle_y`, else `fl_y = fl_x`; the principal point defaults to the image
//! centre `(w/2, h/2)`; `w`, `h` default to the image file's size. instant-ngp's `cx, cy` are in
//! the pixel-corner convention, which is ours (see `camera`), so they are used unchanged.
//!
//! Blender scenes always split by file: train = `transforms_train.json`, test =
//! `transforms_test.json` (`transforms_val.json` is not used). instant-ngp scenes are sorted by
//! file name and split like COLMAP (every 8th held out with `eval`). Neither has SfM points: the
//! point cloud is empty. A frame's `file_path` is relative to the JSON file; without an extension
//! (Blender writes `./train/r_0`) `.png`, `.jpg` and `.jpeg` are tried.

use crate::dataset::PointCloud;
use crate::distortion::{Distortion, LensModel};
use crate::error::SceneError;
use crate::images;
use crate::load::{split, view_source, ViewSource};
use crate::options::LoadOptions;
use glam::{DMat3, DMat4, DVec3};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Intrinsic fields that may appear globally or per frame.
#[derive(Clone, Debug, Default, Deserialize)]
struct Intrinsics {
    camera_angle_x: Option<f64>,
    camera_angle_y: Option<f64>,
    fl_x: Option<f64>,
    fl_y: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    w: Option<f64>,
    h: Option<f64>,
    k1: Option<f64>,
    k2: Option<f64>,
    k3: Option<f64>,
    k4: Option<f64>,
    p1: Option<f64>,
    p2: Option<f64>,
    camera_model: Option<String>,
    is_fisheye: Option<bool>,
}

impl Intrinsics {
    /// Frame values over global ones.
    fn or(&self, global: &Intrinsics) -> Intrinsics {
        Intrinsics {
            camera_angle_x: self.camera_angle_x.or(global.camera_angle_x),
            camera_angle_y: self.camera_angle_y.or(global.camera_angle_y),
            fl_x: self.fl_x.or(global.fl_x),
            fl_y: self.fl_y.or(global.fl_y),
            cx: self.cx.or(global.cx),
            cy: self.cy.or(global.cy),
            w: self.w.or(global.w),
            h: self.h.or(global.h),
            k1: self.k1.or(global.k1),
            k2: self.k2.or(global.k2),
            k3: self.k3.or(global.k3),
            k4: self.k4.or(global.k4),
            p1: self.p1.or(global.p1),
            p2: self.p2.or(global.p2),
            camera_model: self.camera_model.clone().or(global.camera_model.clone()),
            is_fisheye: self.is_fisheye.or(global.is_fisheye),
        }
    }
}

#[derive(Debug, Deserialize)]
struct Frame {
    file_path: String,
    transform_matrix: [[f64; 4]; 4],
    #[serde(flatten)]
    intrinsics: Intrinsics,
}

#[derive(Debug, Deserialize)]
struct TransformsFile {
    #[serde(flatten)]
    intrinsics: Intrinsics,
    frames: Vec<Frame>,
}

fn read_json(path: &Path) -> Result<TransformsFile, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|e| SceneError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| SceneError::json(path, &e))
}

/// The image a frame names: relative to the JSON's folder (or the override folder), with an
/// extension guessed when the path has none and the bare path does not exist.
fn frame_image(base: &Path, file_path: &str, override_dir: Option<&Path>) -> PathBuf {
    let rel = Path::new(file_path);
    let path = match (override_dir, rel.file_name()) {
        (Some(dir), Some(name)) => dir.join(name),
        _ => base.join(rel),
    };
    if path.extension().is_none() && !path.is_file() {
        for ext in ["png", "jpg", "jpeg"] {
            let candidate = path.with_extension(ext);
            if candidate.is_file() {
                return candidate;
            }
        }
    }
    path
}

/// The lens of one frame (intrinsics already merged with the global ones).
fn frame_lens(json: &Path, k: &Intrinsics, file_size: (u32, u32)) -> Result<LensModel, SceneError> {
    let unsupported = |model: String| SceneError::UnsupportedCameraModel {
        path: json.to_path_buf(),
        model,
    };
    if k.is_fisheye == Some(true) {
        return Err(unsupported("fisheye (is_fisheye: true)".into()));
    }
    if let Some(m) = &k.camera_model {
        if m != "OPENCV" && m != "PINHOLE" {
            return Err(unsupported(m.clone()));
        }
    }
    if k.k4.is_some_and(|v| v != 0.0) {
        return Err(unsupported("OPENCV with k4 (fisheye coefficients)".into()));
    }
    let size = |v: Option<f64>, file: u32, what: &str| -> Result<u32, SceneError> {
        match v {
            None => Ok(file),
            Some(v) if v >= 1.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0 => Ok(v as u32),
            Some(v) => Err(SceneError::corrupt(
                json,
                format!("{what} = {v} is not a positive integer"),
            )),
        }
    };
    let width = size(k.w, file_size.0, "w")?;
    let height = size(k.h, file_size.1, "h")?;
    let (w, h) = (f64::from(width), f64::from(height));
    let fx = match (k.fl_x, k.camera_angle_x) {
        (Some(f), _) => f,
        (None, Some(a)) => 0.5 * w / (0.5 * a).tan(),
        (None, None) => {
            return Err(SceneError::MissingFile {
                path: json.to_path_buf(),
                what: "focal length (fl_x or camera_angle_x)",
            })
        }
    };
    let fy = match (k.fl_y, k.camera_angle_y) {
        (Some(f), _) => f,
        (None, Some(a)) if k.fl_x.is_none() => 0.5 * h / (0.5 * a).tan(),
        _ => fx,
    };
    let distortion = Distortion {
        k1: k.k1.unwrap_or(0.0),
        k2: k.k2.unwrap_or(0.0),
        k3: k.k3.unwrap_or(0.0),
        p1: k.p1.unwrap_or(0.0),
        p2: k.p2.unwrap_or(0.0),
    };
    if !distortion.is_finite() {
        return Err(SceneError::corrupt(
            json,
            "distortion coefficients are not finite",
        ));
    }
    let model = if distortion.is_identity() {
        "PINHOLE"
    } else {
        "OPENCV"
    };
    Ok(LensModel {
        model: model.to_string(),
        width,
        height,
        fx,
        fy,
        cx: k.cx.unwrap_or(0.5 * w),
        cy: k.cy.unwrap_or(0.5 * h),
        distortion,
    })
}

/// Views of one transforms file, in file order.
fn load_frames(
    json: &Path,
    options: &LoadOptions,
    override_dir: Option<&Path>,
) -> Result<Vec<ViewSource>, SceneError> {
    let file = read_json(json)?;
    let base = json.parent().unwrap_or(Path::new("."));
    let mut views = Vec::with_capacity(file.frames.len());
    for frame in &file.frames {
        let image = frame_image(base, &frame.file_path, override_dir);
        let name = image
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or(frame.file_path.as_str())
            .to_string();
        // Blender names omit the extension; keep the name as the frame writes it.
        let name = if Path::new(&frame.file_path).extension().is_none() {
            Path::new(&name)
                .file_stem()
                .and_then(|n| n.to_str())
                .unwrap_or(&name)
                .to_string()
        } else {
            name
        };
        let header = images::header(&image, json, &frame.file_path)?;
        let k = frame.intrinsics.or(&file.intrinsics);
        let lens = frame_lens(json, &k, (header.width, header.height))?;
        // Rows in the file; glam wants columns.
        let m = DMat4::from_cols_array_2d(&frame.transform_matrix).transpose();
        if !m.is_finite() {
            return Err(SceneError::corrupt(
                json,
                format!(
                    "frame '{}': transform_matrix is not finite",
                    frame.file_path
                ),
            ));
        }
        let (rotation, translation) = camera_from_world(json, &name, &lens, m)?;
        views.push(view_source(
            json,
            &name,
            lens,
            rotation,
            translation,
            image,
            None,
            header,
            override_dir.is_some(),
            options,
        )?);
    }
    Ok(views)
}

/// World-to-camera pose of an OpenGL camera-to-world matrix (through the shared converter).
fn camera_from_world(
    json: &Path,
    name: &str,
    lens: &LensModel,
    world_from_camera_gl: DMat4,
) -> Result<(DMat3, DVec3), SceneError> {
    let cam = crate::camera::Camera::from_blender_camera_to_world(
        name,
        lens.width,
        lens.height,
        lens.fx,
        lens.fy,
        lens.cx,
        lens.cy,
        world_from_camera_gl,
    )
    .map_err(|source| SceneError::Camera {
        path: json.to_path_buf(),
        source,
    })?;
    Ok((cam.rotation, cam.translation))
}

type Loaded = (Vec<ViewSource>, Vec<ViewSource>, PointCloud);

/// A NeRF-synthetic/Blender scene.
pub fn load_blender(root: &Path, options: &LoadOptions) -> Result<Loaded, SceneError> {
    let train_json = root.join("transforms_train.json");
    if !train_json.is_file() {
        return Err(SceneError::MissingFile {
            path: train_json,
            what: "Blender training cameras",
        });
    }
    let train = load_frames(&train_json, options, None)?;
    let test_json = root.join("transforms_test.json");
    let test = if test_json.is_file() {
        load_frames(&test_json, options, None)?
    } else {
        Vec::new()
    };
    Ok((train, test, PointCloud::default()))
}

/// An instant-ngp / nerfstudio scene.
pub fn load_ngp(root: &Path, options: &LoadOptions) -> Result<Loaded, SceneError> {
    let json = root.join("transforms.json");
    if !json.is_file() {
        return Err(SceneError::MissingFile {
            path: json,
            what: "instant-ngp cameras",
        });
    }
    let override_dir = options.images.as_ref().map(|d| root.join(d));
    if let Some(d) = &override_dir {
        if !d.is_dir() {
            return Err(SceneError::MissingFile {
                path: d.clone(),
                what: "image folder",
            });
        }
    }
    let views = load_frames(&json, options, override_dir.as_deref())?;
    let (train, test) = split(views, options.eval);
    Ok((train, test, PointCloud::default()))
}
