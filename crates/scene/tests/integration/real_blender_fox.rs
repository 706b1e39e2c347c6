//! NeRF-synthetic lego (Blender layout) and the instant-ngp fox (transforms.json and a COLMAP
//! model of the same images): counts, focal lengths, masks, and the agreement of the two fox
//! readers up to the similarity transform between their worlds.

use scene::test_data::data_path;
use scene::{load_cameras, load_scene, LoadOptions, SceneFormat};
use std::collections::HashMap;

#[test]
fn lego_cameras() {
    let Some(root) = data_path("lego_cameras", "nerf_synthetic_lego_400") else {
        return;
    };
    let cams = load_cameras(&root, &LoadOptions::default()).expect("loads");
    assert_eq!(cams.format, SceneFormat::Blender);
    assert_eq!((cams.train.len(), cams.test.len()), (100, 200));
    assert!(cams.points.positions.is_empty());
    for v in cams.views() {
        let c = &v.camera;
        assert_eq!((c.width, c.height), (400, 400));
        assert!(
            (c.fx - 555.56).abs() < 0.01 && (c.fy - c.fx).abs() < 1e-9,
            "{}",
            c.fx
        );
        assert_eq!((c.cx, c.cy), (200.0, 200.0));
        // Every lego camera looks at the object near the origin, about 4 units away.
        assert!((c.centre().length() - 4.03).abs() < 0.1);
        let to_origin = -c.centre().normalize();
        assert!(c.forward().dot(to_origin) > 0.99);
    }
    assert_eq!(cams.train[0].camera.name, "r_0");
}

#[test]
fn lego_decodes_at_r8_with_alpha_mask_over_the_background() {
    let Some(root) = data_path("lego_decodes_at_r8", "nerf_synthetic_lego_400") else {
        return;
    };
    let opts = LoadOptions {
        resolution: 8,
        background: [0.0, 0.0, 0.0],
        ..LoadOptions::default()
    };
    let scene = load_scene(&root, &opts).expect("loads");
    assert_eq!((scene.train.len(), scene.test.len()), (100, 200));
    let v = &scene.train[0];
    assert_eq!((v.image.width, v.image.height), (50, 50));
    assert!((v.camera.fx - 555.56 / 8.0).abs() < 0.01);
    let mask = v.mask.as_ref().expect("alpha kept as the mask");
    assert_eq!((mask.width, mask.height), (50, 50));
    // The corners are empty background: alpha 0, and black because the background is black.
    assert!(mask.data[0] < 0.01);
    assert!(v.image.data[..3].iter().all(|&c| c < 0.01));
    // The object covers part of the image, and the mask is in [0, 1].
    let covered = mask.data.iter().filter(|&&a| a > 0.5).count();
    assert!(covered > 100 && covered < 2000, "{covered}");
    assert!(mask.data.iter().all(|a| (0.0..=1.0).contains(a)));
}

/// Rotation angle (degrees) of `R_a R_b^T`, the relative rotation of two cameras.
fn relative_angle(a: &scene::Camera, b: &scene::Camera) -> f64 {
    let r = a.rotation * b.rotation.transpose();
    let cos = ((r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0);
    cos.acos().to_degrees()
}

#[test]
fn fox_transforms_and_colmap_agree() {
    let Some(root) = data_path("fox_transforms_and_colmap_agree", "instant_ngp_fox") else {
        return;
    };
    let load = |format| {
        let opts = LoadOptions {
            format: Some(format),
            ..LoadOptions::default()
        };
        load_cameras(&root, &opts).expect("loads")
    };
    let ngp = load(SceneFormat::InstantNgp);
    let colmap = load(SceneFormat::Colmap);
    assert_eq!((ngp.train.len(), colmap.train.len()), (67, 67));
    assert_eq!(ngp.train[0].lens.model, "OPENCV");
    assert_eq!(colmap.train[0].lens.model, "OPENCV");
    let by_name: HashMap<&str, &scene::ViewSource> = colmap
        .train
        .iter()
        .map(|v| (v.camera.name.as_str(), v))
        .collect();
    let pairs: Vec<_> = ngp
        .train
        .iter()
        .map(|v| (v, by_name[v.camera.name.as_str()]))
        .collect();
    let (a, b) = (&pairs[0].0.camera, &pairs[0].1.camera);
    assert_eq!((a.width, a.height), (b.width, b.height));
    assert!((a.fx / b.fx - 1.0).abs() < 0.01 && (a.fy / b.fy - 1.0).abs() < 0.01);
    // Relative rotations do not depend on the world frame; distance ratios only by one scale.
    let mut worst_angle = 0.0f64;
    let mut ratios = Vec::new();
    for (i, p) in pairs.iter().enumerate() {
        for q in pairs.iter().skip(i + 1).step_by(5) {
            let da = relative_angle(&p.0.camera, &q.0.camera);
            let db = relative_angle(&p.1.camera, &q.1.camera);
            worst_angle = worst_angle.max((da - db).abs());
            let la = (p.0.camera.centre() - q.0.camera.centre()).length();
            let lb = (p.1.camera.centre() - q.1.camera.centre()).length();
            if lb > 1e-3 {
                ratios.push(la / lb);
            }
        }
    }
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    let spread = ratios
        .iter()
        .map(|r| (r / median - 1.0).abs())
        .fold(0.0, f64::max);
    eprintln!("worst relative-rotation difference {worst_angle:.3} deg, scale {median:.4}, spread {spread:.4}");
    assert!(worst_angle < 0.5, "{worst_angle}");
    assert!(spread < 0.05, "{spread}");
}
