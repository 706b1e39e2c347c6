//! Entry points: [`load_cameras`] (everything but pixels: cameras, points, bounds; reads only
//! image headers) and [`load_scene`] (the same, then every image decoded in parallel).
//!
//! Layout detection, in this order (3DGS checks COLMAP before Blender the same way):
//! 1. a COLMAP model in `sparse/0` or `sparse/` -> DTU when a `mask/` (or `masks/`) folder sits
//!    beside it, else COLMAP;
//! 2. `transforms_train.json` -> Blender (NeRF-synthetic);
//! 3. `transforms.json` -> instant-ngp / nerfstudio.
//!
//! `LoadOptions::format` overrides the detection (the fox capture has both a COLMAP model and a
//! `transforms.json`).

use crate::camera::Camera;
use crate::dataset::{camera_extent, PointCloud, Scene, SceneFormat};
use crate::distortion::LensModel;
use crate::error::SceneError;
use crate::options::LoadOptions;
use crate::{colmap_scene, decode, transforms};
use glam::{DMat3, DVec3};
use std::path::{Path, PathBuf};

/// One view before decoding: where its pixels are and how they map to its camera.
#[derive(Clone, Debug)]
pub struct ViewSource {
    /// The camera the loaded view has (ideal pinhole, at the target resolution).
    pub camera: Camera,
    /// The input lens at the image file's resolution (distortion and original model name).
    pub lens: LensModel,
    pub image: PathBuf,
    pub mask: Option<PathBuf>,
    /// The image file has an alpha channel (which becomes the mask when there is no mask file).
    pub alpha: bool,
}

/// A scene without pixels: what [`load_cameras`] returns and [`SceneCameras::decode`] completes.
#[derive(Clone, Debug)]
pub struct SceneCameras {
    pub format: SceneFormat,
    pub root: PathBuf,
    pub train: Vec<ViewSource>,
    pub test: Vec<ViewSource>,
    pub points: PointCloud,
    /// As in [`Scene::extent`]: from the training cameras.
    pub extent: f64,
    pub centre: DVec3,
    pub background: [f32; 3],
}

/// Which reader a folder needs (see the module docs for the rule).
pub fn detect_format(root: &Path) -> Result<SceneFormat, SceneError> {
    if !root.is_dir() {
        return Err(SceneError::MissingFolder {
            path: root.to_path_buf(),
        });
    }
    if crate::colmap::find_model_dir(root).is_some() {
        if crate::colmap_scene::mask_dir(root).is_some() {
            return Ok(SceneFormat::Dtu);
        }
        return Ok(SceneFormat::Colmap);
    }
    if root.join("transforms_train.json").is_file() {
        return Ok(SceneFormat::Blender);
    }
    if root.join("transforms.json").is_file() {
        return Ok(SceneFormat::InstantNgp);
    }
    Err(SceneError::UnknownLayout {
        path: root.to_path_buf(),
    })
}

/// Loads cameras, points and bounds; images are only opened to read their sizes (and to check
/// that they exist).
pub fn load_cameras(root: &Path, options: &LoadOptions) -> Result<SceneCameras, SceneError> {
    let _span = tracing::info_span!("load_cameras", root = %root.display()).entered();
    options.validate()?;
    if !root.is_dir() {
        return Err(SceneError::MissingFolder {
            path: root.to_path_buf(),
        });
    }
    let format = match options.format {
        Some(f) => f,
        None => detect_format(root)?,
    };
    let (train, test, points) = match format {
        SceneFormat::Colmap | SceneFormat::Dtu => {
            colmap_scene::load(root, options, format == SceneFormat::Dtu)?
        }
        SceneFormat::Blender => transforms::load_blender(root, options)?,
        SceneFormat::InstantNgp => transforms::load_ngp(root, options)?,
    };
    if train.is_empty() {
        return Err(SceneError::NoImages {
            path: root.to_path_buf(),
        });
    }
    let cams: Vec<&Camera> = train.iter().map(|v| &v.camera).collect();
    let (centre, extent) = camera_extent(&cams);
    Ok(SceneCameras {
        format,
        root: root.to_path_buf(),
        train,
        test,
        points,
        extent,
        centre,
        background: options.background,
    })
}

/// Loads a scene with all its images decoded (in parallel), undistorted and downscaled.
pub fn load_scene(root: &Path, options: &LoadOptions) -> Result<Scene, SceneError> {
    load_cameras(root, options)?.decode()
}

impl SceneCameras {
    /// Decodes every view's image (and mask) in parallel.
    pub fn decode(self) -> Result<Scene, SceneError> {
        let _span =
            tracing::info_span!("decode_images", views = self.train.len() + self.test.len())
                .entered();
        let bg = self.background;
        let train = decode::decode_views(&self.train, bg)?;
        let test = decode::decode_views(&self.test, bg)?;
        Ok(Scene {
            format: self.format,
            train,
            test,
            points: self.points,
            extent: self.extent,
            centre: self.centre,
        })
    }

    /// Every view, training first.
    pub fn views(&self) -> impl Iterator<Item = &ViewSource> {
        self.train.iter().chain(&self.test)
    }
}

/// Builds a view from an input lens and pose. `header` gives the image file's size: it must equal the lens size, or, when `allow_rescaled` (an image folder override such
/// as `images_4`), be a uniform scaling of it, in which case the lens is scaled to the file.
#[allow(clippy::too_many_arguments)]
pub(crate) fn view_source(
    listed_in: &Path,
    name: &str,
    lens: LensModel,
    rotation: DMat3,
    translation: DVec3,
    image: PathBuf,
    mask: Option<PathBuf>,
    header: crate::images::Header,
    allow_rescaled: bool,
    options: &LoadOptions,
) -> Result<ViewSource, SceneError> {
    let (fw, fh) = (header.width, header.height);
    let lens = if (fw, fh) == (lens.width, lens.height) {
        lens
    } else {
        let sx = f64::from(fw) / f64::from(lens.width);
        let sy = f64::from(fh) / f64::from(lens.height);
        let uniform = (sx - sy).abs() * f64::from(lens.width.max(lens.height)) <= 1.0;
        if !(allow_rescaled && uniform) {
            return Err(SceneError::InconsistentSize {
                path: image,
                what: format!("{} for '{name}'", listed_in.display()),
                expected_width: lens.width,
                expected_height: lens.height,
                found_width: fw,
                found_height: fh,
            });
        }
        LensModel {
            width: fw,
            height: fh,
            fx: lens.fx * sx,
            fy: lens.fy * sy,
            cx: lens.cx * sx,
            cy: lens.cy * sy,
            ..lens
        }
    };
    let camera = Camera::new(
        name,
        fw,
        fh,
        lens.fx,
        lens.fy,
        lens.cx,
        lens.cy,
        rotation,
        translation,
    )
    .map_err(|source| SceneError::Camera {
        path: listed_in.to_path_buf(),
        source,
    })?;
    // The renderer works in f32: a pose must survive the conversion.
    let centre = camera.centre();
    let intrinsics = [camera.fx, camera.fy, camera.cx, camera.cy];
    if !(centre.as_vec3().is_finite()
        && camera.translation.as_vec3().is_finite()
        && intrinsics.iter().all(|&v| (v as f32).is_finite()))
    {
        return Err(SceneError::corrupt(
            listed_in,
            format!("'{name}': camera position {centre} or intrinsics {intrinsics:?} out of range"),
        ));
    }
    let (tw, th) = options.target_size(fw, fh);
    Ok(ViewSource {
        camera: camera.resized(tw, th),
        lens,
        image,
        mask,
        alpha: header.has_alpha,
    })
}

/// Splits views sorted by name into (train, test): with `eval`, every 8th (index 0, 8, ...) is
/// held out, as 3DGS's `llffhold = 8`.
pub(crate) fn split(mut views: Vec<ViewSource>, eval: bool) -> (Vec<ViewSource>, Vec<ViewSource>) {
    views.sort_by(|a, b| a.camera.name.cmp(&b.camera.name));
    if !eval {
        return (views, Vec::new());
    }
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for (i, v) in views.into_iter().enumerate() {
        if i % 8 == 0 {
            test.push(v);
        } else {
            train.push(v);
        }
    }
    (train, test)
}
