//! COLMAP and DTU scenes: a COLMAP model turned into views and an SfM point cloud.
//!
//! Images are `root/<images>/<COLMAP name>` (`images` unless overridden), sorted by name before
//! the split. DTU as preprocessed for 2DGS/PGSR is the same layout plus `mask/` (or `masks/`);
//! a view's mask is the file with the same name, else the same stem, else the same number
//! (2DGS names images `000000.png` but masks `000.png`); a view without a match has no mask.

use crate::colmap::{find_model_dir, read_model};
use crate::dataset::PointCloud;
use crate::error::SceneError;
use crate::images;
use crate::load::{split, view_source, ViewSource};
use crate::options::LoadOptions;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The mask folder of a DTU scene, if any.
pub fn mask_dir(root: &Path) -> Option<PathBuf> {
    ["mask", "masks"]
        .into_iter()
        .map(|d| root.join(d))
        .find(|d| d.is_dir())
}

/// Mask files indexed by name, stem and number.
struct MaskIndex {
    by_name: HashMap<String, PathBuf>,
    by_stem: HashMap<String, PathBuf>,
    by_number: HashMap<u64, PathBuf>,
}

impl MaskIndex {
    fn new(dir: &Path) -> Result<Self, SceneError> {
        let mut index = Self {
            by_name: HashMap::new(),
            by_stem: HashMap::new(),
            by_number: HashMap::new(),
        };
        let entries = std::fs::read_dir(dir).map_err(|e| SceneError::io(dir, e))?;
        let mut paths: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.is_file())
            .collect();
        paths.sort();
        for p in paths {
            let (Some(name), Some(stem)) = (file_name(&p), file_stem(&p)) else {
                continue;
            };
            if let Ok(n) = stem.parse::<u64>() {
                index.by_number.entry(n).or_insert_with(|| p.clone());
            }
            index.by_stem.entry(stem).or_insert_with(|| p.clone());
            index.by_name.insert(name, p);
        }
        Ok(index)
    }

    fn find(&self, image_name: &str) -> Option<PathBuf> {
        let p = Path::new(image_name);
        let name = file_name(p)?;
        let stem = file_stem(p)?;
        self.by_name
            .get(&name)
            .or_else(|| self.by_stem.get(&stem))
            .or_else(|| {
                stem.parse::<u64>()
                    .ok()
                    .and_then(|n| self.by_number.get(&n))
            })
            .cloned()
    }
}

fn file_name(p: &Path) -> Option<String> {
    p.file_name().and_then(|s| s.to_str()).map(str::to_string)
}

fn file_stem(p: &Path) -> Option<String> {
    p.file_stem().and_then(|s| s.to_str()).map(str::to_string)
}

/// Loads the views (split) and points of a COLMAP or DTU scene.
pub fn load(
    root: &Path,
    options: &LoadOptions,
    dtu: bool,
) -> Result<(Vec<ViewSource>, Vec<ViewSource>, PointCloud), SceneError> {
    let dir = find_model_dir(root).ok_or_else(|| SceneError::MissingFile {
        path: root.join("sparse"),
        what: "COLMAP model (sparse/0/cameras.bin or sparse/cameras.txt)",
    })?;
    let binary = dir.join("cameras.bin").is_file();
    let ext = if binary { "bin" } else { "txt" };
    let cameras_file = dir.join(format!("cameras.{ext}"));
    let images_file = dir.join(format!("images.{ext}"));
    let model = read_model(&dir)?;

    let images_dir = root.join(options.images.as_deref().unwrap_or("images"));
    if !images_dir.is_dir() {
        return Err(SceneError::MissingFile {
            path: images_dir,
            what: "image folder",
        });
    }
    let masks = match (dtu, mask_dir(root)) {
        (true, Some(d)) => Some(MaskIndex::new(&d)?),
        _ => None,
    };
    let mut lenses = HashMap::new();
    for c in &model.cameras {
        if lenses.insert(c.id, c.lens(&cameras_file)?).is_some() {
            return Err(SceneError::corrupt(
                &cameras_file,
                format!("camera id {} appears twice", c.id),
            ));
        }
    }
    let mut views = Vec::with_capacity(model.images.len());
    for im in &model.images {
        let lens = lenses.get(&im.camera_id).cloned().ok_or_else(|| {
            SceneError::corrupt(
                &images_file,
                format!(
                    "image '{}' uses camera {}, which {} does not define",
                    im.name,
                    im.camera_id,
                    cameras_file.display()
                ),
            )
        })?;
        let (rotation, translation) = im.pose().ok_or_else(|| {
            SceneError::corrupt(
                &images_file,
                format!("image '{}' has a zero or non-finite quaternion", im.name),
            )
        })?;
        let path = images_dir.join(&im.name);
        let header = images::header(&path, &images_file, &im.name)?;
        let mask = masks.as_ref().and_then(|m| m.find(&im.name));
        views.push(view_source(
            &images_file,
            &im.name,
            lens,
            rotation,
            translation,
            path,
            mask,
            header,
            options.images.is_some(),
            options,
        )?);
    }
    let (train, test) = split(views, options.eval);
    if let Some(p) = model
        .points
        .iter()
        .find(|p| !p.xyz.iter().all(|&v| (v as f32).is_finite()))
    {
        return Err(SceneError::corrupt(
            dir.join(format!("points3D.{ext}")),
            format!("point {} has a non-finite position {:?}", p.id, p.xyz),
        ));
    }
    let points = PointCloud {
        positions: model
            .points
            .iter()
            .map(|p| p.xyz.map(|v| v as f32))
            .collect(),
        colors: model
            .points
            .iter()
            .map(|p| p.rgb.map(|c| f32::from(c) / 255.0))
            .collect(),
    };
    Ok((train, test, points))
}
