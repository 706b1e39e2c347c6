//! The beer capture (COLMAP binary, 71 SIMPLE_RADIAL cameras, 4,414 points): counts, split,
//! decoding, and the pixel convention checked by reprojecting COLMAP's own observations.

use scene::colmap::{find_model_dir, read_model};
use scene::test_data::data_path;
use scene::{load_cameras, load_scene, LoadOptions, SceneFormat};
use std::collections::HashMap;

#[test]
fn beer_counts_and_models() {
    let Some(root) = data_path("beer_counts_and_models", "colmap_beer") else {
        return;
    };
    let cams = load_cameras(&root, &LoadOptions::default()).expect("loads");
    assert_eq!(cams.format, SceneFormat::Colmap);
    assert_eq!(cams.train.len(), 71);
    assert!(cams.test.is_empty());
    assert_eq!(cams.points.positions.len(), 4414);
    assert_eq!(cams.points.colors.len(), 4414);
    assert!(cams.views().all(|v| v.lens.model == "SIMPLE_RADIAL"));
    assert!(cams
        .views()
        .all(|v| (v.camera.width, v.camera.height) == (720, 1280)));
    // Sorted by name before the split.
    assert!(cams
        .train
        .windows(2)
        .all(|w| w[0].camera.name < w[1].camera.name));
    assert!(cams.extent > 0.0 && cams.extent.is_finite());
}

#[test]
fn beer_decodes_with_eval_split_at_r8() {
    let Some(root) = data_path("beer_decodes_with_eval_split_at_r8", "colmap_beer") else {
        return;
    };
    let opts = LoadOptions {
        resolution: 8,
        eval: true,
        ..LoadOptions::default()
    };
    let scene = load_scene(&root, &opts).expect("loads");
    // 71 images: indices 0, 8, ..., 64 are held out.
    assert_eq!((scene.train.len(), scene.test.len()), (62, 9));
    assert_eq!(scene.test[0].camera.name, "0000.jpg");
    for v in scene.train.iter().chain(&scene.test) {
        assert_eq!((v.image.width, v.image.height), (90, 160));
        assert_eq!((v.camera.width, v.camera.height), (90, 160));
        assert_eq!(v.image.data.len(), 90 * 160 * 3);
        assert!(v.mask.is_none());
        assert!(v.image.data.iter().all(|c| (0.0..=1.0).contains(c)));
        // Intrinsics divided by 8, principal point at the centre.
        assert!((v.camera.cx - 45.0).abs() < 1e-9 && (v.camera.cy - 80.0).abs() < 1e-9);
    }
    // A real photo is not constant.
    let d = &scene.train[0].image.data;
    let mean = d.iter().sum::<f32>() / d.len() as f32;
    assert!(d.iter().map(|c| (c - mean).abs()).sum::<f32>() / (d.len() as f32) > 0.02);
}

/// Projects every observed 3D point through the loaded (ideal pinhole) cameras and compares with
/// COLMAP's 2D observations undistorted by the same lens. A half-pixel convention error would add
/// about 0.7 px; COLMAP's own mean error is about 0.75 px.
#[test]
fn beer_reprojection_matches_colmap() {
    let Some(root) = data_path("beer_reprojection_matches_colmap", "colmap_beer") else {
        return;
    };
    let cams = load_cameras(&root, &LoadOptions::default()).expect("loads");
    let dir = find_model_dir(&root).expect("model");
    let model = read_model(&dir).expect("model");
    let by_name: HashMap<&str, &scene::ViewSource> = cams
        .train
        .iter()
        .map(|v| (v.camera.name.as_str(), v))
        .collect();
    let points: HashMap<u64, [f64; 3]> = model.points.iter().map(|p| (p.id, p.xyz)).collect();
    // `shift` moves the principal point, to show the test would catch a half-pixel error.
    let mean_error = |shift: f64| {
        let (mut sum, mut n) = (0.0, 0usize);
        for im in &model.images {
            let view = by_name[im.name.as_str()];
            for o in &im.observations {
                let Some(xyz) = o.point3d_id.and_then(|id| points.get(&id)) else {
                    continue;
                };
                let ideal = view
                    .lens
                    .undistort_pixel(o.xy[0], o.xy[1])
                    .expect("invertible");
                let mut camera = view.camera.clone();
                camera.cx += shift;
                camera.cy += shift;
                let uv = camera
                    .project(glam::DVec3::from_array(*xyz))
                    .expect("in front");
                sum += (uv[0] - ideal[0]).hypot(uv[1] - ideal[1]);
                n += 1;
            }
        }
        (sum / n as f64, n)
    };
    let (mean, n) = mean_error(0.0);
    // COLMAP's "mean reprojection error": per-point track errors weighted by track length.
    let observations: usize = model.points.iter().map(|p| p.track.len()).sum();
    let colmap_mean = model
        .points
        .iter()
        .map(|p| p.error * p.track.len() as f64)
        .sum::<f64>()
        / observations as f64;
    assert_eq!(observations, n);
    eprintln!(
        "mean reprojection error {mean:.4} px over {n} observations (COLMAP {colmap_mean:.4})"
    );
    assert!(n > 10_000);
    assert!((mean - colmap_mean).abs() < 0.05, "{mean} vs {colmap_mean}");
    let (shifted, _) = mean_error(0.5);
    assert!(shifted > mean + 0.2, "a half-pixel shift gives {shifted}");
}
