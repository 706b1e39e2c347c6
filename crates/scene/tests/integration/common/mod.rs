//! Small synthetic scenes written to a temp folder, shared by the integration tests.

use scene::colmap::binary::write_model;
use scene::colmap::{ColmapCamera, ColmapImage, ColmapModel, ColmapPoint, Observation};
use std::path::Path;

pub const W: u32 = 16;
pub const H: u32 = 12;

/// Writes a `w` x `h` PNG whose pixels encode their coordinates; RGBA when `alpha` is given.
pub fn write_png(path: &Path, w: u32, h: u32, alpha: Option<u8>) {
    std::fs::create_dir_all(path.parent().expect("has a parent")).expect("mkdir");
    match alpha {
        None => image::RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([(x * 10) as u8, (y * 10) as u8, 77])
        })
        .save(path)
        .expect("write png"),
        Some(a) => image::RgbaImage::from_fn(w, h, |x, y| {
            image::Rgba([(x * 10) as u8, (y * 10) as u8, 77, a])
        })
        .save(path)
        .expect("write png"),
    }
}

/// A two-image PINHOLE model looking down +z from z = -3, with two points.
pub fn model() -> ColmapModel {
    let image = |id: u32, name: &str, tx: f64| ColmapImage {
        id,
        qvec: [1.0, 0.0, 0.0, 0.0],
        tvec: [tx, 0.0, 3.0],
        camera_id: 1,
        name: name.into(),
        observations: vec![Observation {
            xy: [8.0 + 10.0 * tx / 3.0, 6.0],
            point3d_id: Some(1),
        }],
    };
    ColmapModel {
        cameras: vec![ColmapCamera {
            id: 1,
            model: "PINHOLE".into(),
            width: W,
            height: H,
            params: vec![10.0, 10.0, 8.0, 6.0],
        }],
        images: vec![image(1, "000000.png", 0.0), image(2, "000001.png", 0.2)],
        points: vec![
            ColmapPoint {
                id: 1,
                xyz: [0.0, 0.0, 0.0],
                rgb: [255, 0, 0],
                error: 0.1,
                track: vec![(1, 0), (2, 0)],
            },
            ColmapPoint {
                id: 2,
                xyz: [0.1, 0.2, 0.3],
                rgb: [0, 255, 51],
                error: 0.2,
                track: vec![],
            },
        ],
    }
}

/// Writes `model` as a binary COLMAP scene under `root` (`sparse/0` + `images/`).
pub fn write_colmap_scene(root: &Path, model: &ColmapModel) {
    let sparse = root.join("sparse").join("0");
    std::fs::create_dir_all(&sparse).expect("mkdir");
    write_model(&sparse, model).expect("write model");
    for im in &model.images {
        write_png(&root.join("images").join(&im.name), W, H, None);
    }
}
