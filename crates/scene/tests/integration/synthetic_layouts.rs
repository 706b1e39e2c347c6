//! Small synthetic scenes of every layout: text and binary COLMAP agree, DTU masks are matched by
//! number, an image-folder override with smaller images scales the intrinsics, instant-ngp
//! per-frame intrinsics and the `camera_angle_x` fallback, and distorted images are undistorted.

use crate::common::{model, write_colmap_scene, write_png, H, W};
use scene::{load_cameras, load_scene, LoadOptions, SceneFormat};

#[test]
fn text_and_binary_models_load_the_same_cameras() {
    let bin = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(bin.path(), &model());
    let txt = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(txt.path(), &model());
    let sparse = txt.path().join("sparse").join("0");
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        std::fs::remove_file(sparse.join(f)).expect("rm");
    }
    // Text model in `sparse/` directly.
    std::fs::remove_dir(&sparse).expect("rmdir");
    let sparse = txt.path().join("sparse");
    std::fs::write(
        sparse.join("cameras.txt"),
        "# c\n1 PINHOLE 16 12 10 10 8 6\n",
    )
    .expect("w");
    std::fs::write(
        sparse.join("images.txt"),
        "1 1 0 0 0 0 0 3 1 000000.png\n8 6 1\n2 1 0 0 0 0.2 0 3 1 000001.png\n8.6667 6 1\n",
    )
    .expect("w");
    std::fs::write(
        sparse.join("points3D.txt"),
        "1 0 0 0 255 0 0 0.1 1 0 2 0\n2 0.1 0.2 0.3 0 255 51 0.2\n",
    )
    .expect("w");
    let a = load_cameras(bin.path(), &LoadOptions::default()).expect("binary");
    let b = load_cameras(txt.path(), &LoadOptions::default()).expect("text");
    for (x, y) in a.train.iter().zip(&b.train) {
        assert_eq!(x.camera, y.camera);
    }
    assert_eq!(a.points.positions, b.points.positions);
    assert_eq!(a.points.colors, b.points.colors);
    // The point at the origin projects to the principal point of the first camera.
    let uv = a.train[0]
        .camera
        .project(glam::DVec3::ZERO)
        .expect("in front");
    assert_eq!(uv, [8.0, 6.0]);
}

#[test]
fn dtu_masks_are_matched_by_number_and_resampled() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(dir.path(), &model());
    // 2DGS names images 000000.png and masks 000.png; only the first image has one.
    write_png(&dir.path().join("mask").join("000.png"), W, H, None);
    let opts = LoadOptions {
        resolution: 2,
        ..LoadOptions::default()
    };
    let s = load_scene(dir.path(), &opts).expect("loads");
    assert_eq!(s.format, SceneFormat::Dtu);
    let m = s.train[0].mask.as_ref().expect("mask");
    assert_eq!((m.width, m.height), (8, 6));
    assert!(s.train[1].mask.is_none());
    // Image at half size is the 2x2 block mean: red channel x*10/255 -> (2i*10 + 5)/255.
    let red = s.train[0].image.pixel(3, 0)[0];
    assert!((red - 65.0 / 255.0).abs() < 1e-5, "{red}");
}

#[test]
fn image_folder_override_with_smaller_images_scales_the_camera() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(dir.path(), &model());
    for name in ["000000.png", "000001.png"] {
        write_png(&dir.path().join("images_2").join(name), W / 2, H / 2, None);
    }
    let opts = LoadOptions {
        images: Some("images_2".into()),
        ..LoadOptions::default()
    };
    let s = load_scene(dir.path(), &opts).expect("loads");
    let c = &s.train[0].camera;
    assert_eq!((c.width, c.height, c.fx, c.cx, c.cy), (8, 6, 5.0, 4.0, 3.0));
    // Without the override the same mismatch is an error (tested in bad_input).
}

#[test]
fn ngp_per_frame_intrinsics_and_angle_fallback() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_png(&dir.path().join("images").join("b.png"), W, H, Some(128));
    write_png(&dir.path().join("images").join("a.png"), W, H, None);
    let m = "[[1,0,0,0],[0,1,0,0],[0,0,1,2],[0,0,0,1]]";
    let json = format!(
        r#"{{"camera_angle_x": 1.0, "frames": [
            {{"file_path": "images/b.png", "transform_matrix": {m}, "fl_x": 20, "fl_y": 21, "cx": 7.5}},
            {{"file_path": "images/a", "transform_matrix": {m}}}]}}"#
    );
    std::fs::write(dir.path().join("transforms.json"), json).expect("write");
    let opts = LoadOptions {
        background: [0.0, 0.0, 1.0],
        ..LoadOptions::default()
    };
    let s = load_scene(dir.path(), &opts).expect("loads");
    assert_eq!(s.format, SceneFormat::InstantNgp);
    // Sorted by name: "a" (no extension in the file: name without it), then "b.png".
    let (a, b) = (&s.train[0], &s.train[1]);
    assert_eq!(
        (a.camera.name.as_str(), b.camera.name.as_str()),
        ("a", "b.png")
    );
    let f = 8.0 / (0.5f64).tan();
    assert!((a.camera.fx - f).abs() < 1e-9 && (a.camera.fy - f).abs() < 1e-9);
    assert_eq!((a.camera.cx, a.camera.cy), (8.0, 6.0));
    assert_eq!(
        (b.camera.fx, b.camera.fy, b.camera.cx, b.camera.cy),
        (20.0, 21.0, 7.5, 6.0)
    );
    // OpenGL pose at z = +2 looking down -z: the world origin is in front, on the axis.
    let uv = b.camera.project(glam::DVec3::ZERO).expect("in front");
    assert_eq!(uv, [7.5, 6.0]);
    // RGBA composited over the blue background with alpha 128/255.
    let alpha = 128.0 / 255.0;
    let px = b.image.pixel(0, 0);
    assert!(
        (px[2] - (77.0 / 255.0 * alpha + (1.0 - alpha))).abs() < 1e-5,
        "{px:?}"
    );
    assert!(b
        .mask
        .as_ref()
        .is_some_and(|m| (m.data[0] - alpha).abs() < 1e-6));
    assert!(a.mask.is_none());
}

#[test]
fn distorted_images_are_resampled_to_the_ideal_pinhole() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut m = model();
    m.cameras[0].model = "RADIAL".into();
    m.cameras[0].params = vec![10.0, 8.0, 6.0, 0.1, 0.0];
    write_colmap_scene(dir.path(), &m);
    let s = load_scene(dir.path(), &LoadOptions::default()).expect("loads");
    let lens = load_cameras(dir.path(), &LoadOptions::default())
        .expect("loads")
        .train[0]
        .lens
        .clone();
    assert_eq!(lens.model, "RADIAL");
    // Red encodes the source column (x * 10 / 255 at pixel centre x + 0.5): the undistorted
    // image at (i, j) holds the source value at the distorted position.
    let img = &s.train[0].image;
    for &(i, j) in &[(2u32, 3u32), (12, 9), (8, 6)] {
        let [ud, _] = lens.distort_pixel(f64::from(i) + 0.5, f64::from(j) + 0.5);
        let expected = ((ud - 0.5).clamp(0.0, 15.0) * 10.0 / 255.0) as f32;
        assert!((img.pixel(i, j)[0] - expected).abs() < 2e-3, "{i} {j}");
    }
}
