//! `SceneSummary`: what `toposurfel info` reports about a loaded scene (format, split sizes,
//! resolutions, the input camera models, focal lengths, SfM points, extent, bounding boxes),
//! computed from a [`SceneCameras`] so it never needs the pixels.

use crate::dataset::SceneFormat;
use crate::load::SceneCameras;
use serde::Serialize;
use std::collections::BTreeMap;

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Bounds {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Bounds {
    fn of(points: impl IntoIterator<Item = [f64; 3]>) -> Option<Self> {
        points.into_iter().fold(None, |b: Option<Bounds>, p| {
            let mut b = b.unwrap_or(Bounds { min: p, max: p });
            for ((lo, hi), v) in b.min.iter_mut().zip(&mut b.max).zip(p) {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
            Some(b)
        })
    }
}

/// How many views have a given value.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Counted<T> {
    pub value: T,
    pub views: usize,
}

fn counts<T: Ord + Clone>(values: impl Iterator<Item = T>) -> Vec<Counted<T>> {
    let mut m = BTreeMap::new();
    for v in values {
        *m.entry(v).or_insert(0) += 1;
    }
    m.into_iter()
        .map(|(value, views)| Counted { value, views })
        .collect()
}

/// The report of `toposurfel info`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneSummary {
    pub path: String,
    pub format: SceneFormat,
    pub train_images: usize,
    pub test_images: usize,
    /// Loaded (downscaled) `[width, height]`s.
    pub resolutions: Vec<Counted<[u32; 2]>>,
    /// `[width, height]` of the image files.
    pub file_resolutions: Vec<Counted<[u32; 2]>>,
    /// Input camera models as the files name them (`SIMPLE_RADIAL`, `OPENCV`, `PINHOLE`).
    pub camera_models: Vec<Counted<String>>,
    /// Smallest and largest `fx` of the loaded cameras, in pixels.
    pub focal_range_px: [f64; 2],
    /// Views with a mask file or an alpha channel.
    pub views_with_masks: usize,
    pub sfm_points: usize,
    pub extent: f64,
    pub centre: [f64; 3],
    pub points_bounds: Option<Bounds>,
    pub camera_bounds: Option<Bounds>,
}

impl SceneSummary {
    pub fn new(scene: &SceneCameras) -> Self {
        let views: Vec<_> = scene.views().collect();
        let fx = views.iter().map(|v| v.camera.fx);
        let focal_range_px = [
            fx.clone().fold(f64::INFINITY, f64::min),
            fx.fold(f64::NEG_INFINITY, f64::max),
        ];
        Self {
            path: scene.root.display().to_string(),
            format: scene.format,
            train_images: scene.train.len(),
            test_images: scene.test.len(),
            resolutions: counts(views.iter().map(|v| [v.camera.width, v.camera.height])),
            file_resolutions: counts(views.iter().map(|v| [v.lens.width, v.lens.height])),
            camera_models: counts(views.iter().map(|v| v.lens.model.clone())),
            focal_range_px,
            views_with_masks: views.iter().filter(|v| v.mask.is_some() || v.alpha).count(),
            sfm_points: scene.points.positions.len(),
            extent: scene.extent,
            centre: scene.centre.to_array(),
            points_bounds: Bounds::of(scene.points.positions.iter().map(|p| p.map(f64::from))),
            camera_bounds: Bounds::of(views.iter().map(|v| v.camera.centre().to_array())),
        }
    }
}
