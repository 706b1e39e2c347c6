//! `render -m RUN --save-depth` writes, next to the colour renders, one float32 `.npy` plane
//! depth and alpha map per view, of the image size, with depth behind the near plane wherever
//! the surfels cover the pixel.

use std::path::Path;
use std::process::Command;

fn run(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_toposurfel"))
        .args(args)
        .output()
        .expect("the binary runs");
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The shape and the values of a little-endian float32 `.npy` file.
fn read_npy(path: &Path) -> ((usize, usize), Vec<f32>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..6], b"\x93NUMPY", "{}", path.display());
    let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + len]).expect("ascii header");
    assert!(header.contains("'descr': '<f4'"), "{header}");
    let shape = header.split("'shape': (").nth(1).expect("shape");
    let dims: Vec<usize> = shape
        .split(')')
        .next()
        .expect("shape")
        .split(',')
        .filter_map(|d| d.trim().parse().ok())
        .collect();
    let values = bytes[10 + len..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    ((dims[0], dims[1]), values)
}

#[test]
fn render_of_a_run_saves_depth_and_alpha_maps() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = dir.path().join("scene");
    let run_dir = dir.path().join("run");
    let renders = dir.path().join("renders");
    let [s, r, o] = [&scene, &run_dir, &renders].map(|p| p.to_string_lossy().into_owned());
    run(&[
        "synth",
        "--shape",
        "sphere",
        "-o",
        &s,
        "--views",
        "6",
        "--test-views",
        "2",
        "--res",
        "32",
    ]);
    run(&[
        "train",
        "-s",
        &s,
        "-o",
        &r,
        "--iterations",
        "30",
        "--no-mesh-loop",
        "--no-mesh",
        "--no-report",
        "--white-background",
    ]);
    run(&["render", "-m", &r, "-o", &o, "--save-depth"]);
    let names: Vec<String> = std::fs::read_dir(renders.join("rgb"))
        .expect("rgb folder")
        .map(|e| {
            e.expect("entry")
                .path()
                .file_stem()
                .expect("stem")
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    for name in names {
        let (shape, depth) = read_npy(&renders.join("depth").join(format!("{name}.npy")));
        let (alpha_shape, alpha) = read_npy(&renders.join("alpha").join(format!("{name}.npy")));
        assert_eq!(shape, (32, 32));
        assert_eq!(alpha_shape, (32, 32));
        assert_eq!(depth.len(), 32 * 32);
        let covered: Vec<usize> = (0..alpha.len()).filter(|&i| alpha[i] > 0.5).collect();
        assert!(
            covered.len() > 50,
            "{name}: {} covered pixels",
            covered.len()
        );
        assert!(
            covered
                .iter()
                .all(|&i| depth[i].is_finite() && depth[i] > 0.2),
            "{name}: a covered pixel has no depth"
        );
    }
}
