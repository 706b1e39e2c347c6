//! Every kind of bad input is an error naming the file and the problem, never a panic.

use crate::common::{model, write_colmap_scene, write_png};
use scene::{load_cameras, load_scene, LoadOptions, SceneError, SceneFormat};
use std::path::Path;

fn load(root: &Path) -> Result<scene::SceneCameras, SceneError> {
    load_cameras(root, &LoadOptions::default())
}

fn scene_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(dir.path(), &model());
    dir
}

fn bin(root: &Path, name: &str) -> std::path::PathBuf {
    root.join("sparse").join("0").join(name)
}

#[test]
fn the_valid_scene_loads() {
    let dir = scene_dir();
    let s = load_scene(dir.path(), &LoadOptions::default()).expect("valid");
    assert_eq!((s.train.len(), s.points.positions.len()), (2, 2));
    assert_eq!(s.points.colors[1], [0.0, 1.0, 0.2]);
}

#[test]
fn missing_folder() {
    let e = load(Path::new("/nonexistent/scene")).expect_err("missing");
    assert!(matches!(e, SceneError::MissingFolder { .. }));
    assert!(e.to_string().contains("/nonexistent/scene"), "{e}");
}

#[test]
fn unknown_layout_and_missing_image_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    assert!(matches!(
        load(dir.path()),
        Err(SceneError::UnknownLayout { .. })
    ));
    let dir = scene_dir();
    std::fs::remove_dir_all(dir.path().join("images")).expect("rm");
    let e = load(dir.path()).expect_err("no images");
    assert!(e.to_string().contains("image folder"), "{e}");
}

#[test]
fn truncated_binaries_name_the_file_and_the_offset() {
    for name in ["cameras.bin", "images.bin", "points3D.bin"] {
        let dir = scene_dir();
        let path = bin(dir.path(), name);
        let bytes = std::fs::read(&path).expect("read");
        for cut in [3, bytes.len() / 2, bytes.len() - 1] {
            std::fs::write(&path, &bytes[..cut]).expect("write");
            let e = load(dir.path()).expect_err("truncated");
            assert!(
                matches!(e, SceneError::Truncated { len, .. } if len == cut),
                "{name} {cut}: {e}"
            );
            let msg = e.to_string();
            assert!(msg.contains(name) && msg.contains("truncated"), "{msg}");
        }
    }
}

#[test]
fn corrupt_counts_and_values() {
    // A count far beyond the file.
    let dir = scene_dir();
    let path = bin(dir.path(), "points3D.bin");
    let mut bytes = std::fs::read(&path).expect("read");
    bytes[..8].copy_from_slice(&(1u64 << 60).to_le_bytes());
    std::fs::write(&path, &bytes).expect("write");
    let e = load(dir.path()).expect_err("corrupt count");
    assert!(e.to_string().contains(&(1u64 << 60).to_string()), "{e}");
    // A count smaller than the records present leaves trailing bytes.
    bytes[..8].copy_from_slice(&1u64.to_le_bytes());
    std::fs::write(&path, &bytes).expect("write");
    let e = load(dir.path()).expect_err("trailing bytes");
    assert!(
        matches!(e, SceneError::Corrupt { .. }) && e.to_string().contains("unexpected bytes"),
        "{e}"
    );

    // A zero quaternion, an image using an undefined camera, a NaN point.
    let mut m = model();
    m.images[1].qvec = [0.0; 4];
    let dir = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(dir.path(), &m);
    let e = load(dir.path()).expect_err("zero quaternion");
    assert!(
        e.to_string().contains("images.bin") && e.to_string().contains("quaternion"),
        "{e}"
    );
    let mut m = model();
    m.images[0].camera_id = 9;
    let dir = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(dir.path(), &m);
    let e = load(dir.path()).expect_err("unknown camera");
    assert!(e.to_string().contains("camera 9"), "{e}");
    let mut m = model();
    m.points[0].xyz[1] = f64::NAN;
    let dir = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(dir.path(), &m);
    let e = load(dir.path()).expect_err("nan point");
    assert!(
        e.to_string().contains("points3D.bin") && e.to_string().contains("point 1"),
        "{e}"
    );
}

#[test]
fn zero_focal_is_rejected() {
    let mut m = model();
    m.cameras[0].params[0] = 0.0;
    let dir = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(dir.path(), &m);
    let e = load(dir.path()).expect_err("zero focal");
    assert!(matches!(e, SceneError::Camera { .. }), "{e}");
    assert!(
        e.to_string().contains("images.bin") && e.to_string().contains("focal"),
        "{e}"
    );
}

#[test]
fn image_listed_but_missing() {
    let dir = scene_dir();
    std::fs::remove_file(dir.path().join("images").join("000001.png")).expect("rm");
    let e = load(dir.path()).expect_err("missing image");
    assert!(matches!(e, SceneError::MissingImage { .. }));
    assert!(
        e.to_string().contains("000001.png") && e.to_string().contains("images.bin"),
        "{e}"
    );
}

#[test]
fn inconsistent_image_sizes() {
    let dir = scene_dir();
    write_png(&dir.path().join("images").join("000001.png"), 20, 12, None);
    let e = load(dir.path()).expect_err("wrong size");
    assert!(
        matches!(
            e,
            SceneError::InconsistentSize {
                found_width: 20,
                expected_width: 16,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("000001.png"), "{e}");
    // A DTU mask of the wrong size fails when decoding.
    let dir = scene_dir();
    write_png(&dir.path().join("mask").join("000.png"), 8, 6, None);
    let cams = load(dir.path()).expect("cameras load");
    assert_eq!(cams.format, SceneFormat::Dtu);
    let e = cams.decode().expect_err("mask size");
    assert!(
        e.to_string().contains("000.png") && e.to_string().contains("8x6"),
        "{e}"
    );
}

#[test]
fn unknown_camera_models_are_named() {
    let mut m = model();
    m.cameras[0].model = "OPENCV_FISHEYE".into();
    m.cameras[0].params = vec![10.0, 10.0, 8.0, 6.0, 0.0, 0.0, 0.0, 0.0];
    let dir = tempfile::tempdir().expect("tempdir");
    write_colmap_scene(dir.path(), &m);
    let e = load(dir.path()).expect_err("fisheye");
    assert!(matches!(e, SceneError::UnsupportedCameraModel { .. }));
    assert!(
        e.to_string().contains("OPENCV_FISHEYE") && e.to_string().contains("cameras.bin"),
        "{e}"
    );
    // An id COLMAP does not define.
    let path = bin(dir.path(), "cameras.bin");
    let mut bytes = std::fs::read(&path).expect("read");
    bytes[12..16].copy_from_slice(&99u32.to_le_bytes());
    std::fs::write(&path, &bytes).expect("write");
    let e = load(dir.path()).expect_err("unknown id");
    assert!(e.to_string().contains("unknown id 99"), "{e}");
    // A text model with a made-up name.
    let dir = scene_dir();
    let sparse = dir.path().join("sparse").join("0");
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        std::fs::remove_file(sparse.join(f)).expect("rm");
    }
    std::fs::write(sparse.join("cameras.txt"), "1 FANCY_LENS 16 12 1 2 3\n").expect("write");
    std::fs::write(
        sparse.join("images.txt"),
        "1 1 0 0 0 0 0 3 1 000000.png\n\n",
    )
    .expect("write");
    std::fs::write(sparse.join("points3D.txt"), "").expect("write");
    let e = load(dir.path()).expect_err("unknown name");
    assert!(
        e.to_string().contains("FANCY_LENS") && e.to_string().contains("cameras.txt"),
        "{e}"
    );
}

fn transforms_scene(json: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("tempdir");
    write_png(&dir.path().join("images").join("a.png"), 16, 12, None);
    std::fs::write(dir.path().join("transforms.json"), json).expect("write");
    dir
}

const IDENTITY: &str = "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]";

#[test]
fn malformed_json_reports_line_and_column() {
    let dir = transforms_scene("{\n  \"camera_angle_x\": 0.7,\n  \"frames\": [,]\n}");
    let e = load(dir.path()).expect_err("bad json");
    assert!(matches!(e, SceneError::Json { line: 3, .. }), "{e}");
    assert!(
        e.to_string().contains("transforms.json") && e.to_string().contains("line 3"),
        "{e}"
    );
    // Well-formed JSON of the wrong shape is reported the same way.
    let dir = transforms_scene("{\"frames\": [{\"file_path\": 3}]}");
    let e = load(dir.path()).expect_err("wrong shape");
    assert!(matches!(e, SceneError::Json { .. }), "{e}");
}

#[test]
fn zero_focal_in_transforms() {
    let json = format!(
        "{{\"fl_x\": 0, \"frames\": [{{\"file_path\": \"images/a.png\", \"transform_matrix\": {IDENTITY}}}]}}"
    );
    let e = load(transforms_scene(&json).path()).expect_err("zero focal");
    assert!(
        matches!(e, SceneError::Camera { .. }) && e.to_string().contains("transforms.json"),
        "{e}"
    );
    let json = format!(
        "{{\"frames\": [{{\"file_path\": \"images/a.png\", \"transform_matrix\": {IDENTITY}}}]}}"
    );
    let e = load(transforms_scene(&json).path()).expect_err("no focal");
    assert!(e.to_string().contains("fl_x or camera_angle_x"), "{e}");
    let json = format!(
        "{{\"fl_x\": 10, \"camera_model\": \"EQUIRECTANGULAR\", \"frames\": [{{\"file_path\": \"images/a.png\", \"transform_matrix\": {IDENTITY}}}]}}"
    );
    let e = load(transforms_scene(&json).path()).expect_err("model");
    assert!(e.to_string().contains("EQUIRECTANGULAR"), "{e}");
}

#[test]
fn bad_options() {
    let dir = scene_dir();
    let opts = LoadOptions {
        resolution: 0,
        ..LoadOptions::default()
    };
    assert!(matches!(
        load_cameras(dir.path(), &opts),
        Err(SceneError::Option(_))
    ));
}

#[test]
fn unreadable_images_name_the_file() {
    // A truncated PNG, a text file with a .png name, and an unreadable (permission-less) file
    // all fail when the images are decoded, naming the file.
    type Damage<'a> = (&'a str, &'a dyn Fn(&Path));
    let cases: [Damage; 2] = [
        ("truncated", &|p: &Path| {
            let bytes = std::fs::read(p).expect("png");
            std::fs::write(p, &bytes[..bytes.len() / 2]).expect("write");
        }),
        ("not an image", &|p: &Path| {
            std::fs::write(p, b"this is not a PNG").expect("write");
        }),
    ];
    for (what, damage) in cases {
        let dir = scene_dir();
        let img = dir.path().join("images").join("000001.png");
        damage(&img);
        let e = match load(dir.path()) {
            Err(e) => e,
            Ok(cams) => cams.decode().expect_err(what),
        };
        assert!(e.to_string().contains("000001.png"), "{what}: {e}");
    }
    // No read permission (root ignores permissions, so only checked when it bites).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let dir = scene_dir();
        let img = dir.path().join("images").join("000001.png");
        std::fs::set_permissions(&img, std::fs::Permissions::from_mode(0o000)).expect("chmod");
        if std::fs::read(&img).is_err() {
            let e = match load(dir.path()) {
                Err(e) => e,
                Ok(cams) => cams.decode().expect_err("unreadable"),
            };
            assert!(e.to_string().contains("000001.png"), "unreadable: {e}");
        }
    }
}
