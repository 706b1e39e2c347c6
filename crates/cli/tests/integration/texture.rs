//! `toposurfel texture`: the textured OBJ a user opens (read back here, and by trimesh when
//! Python has it), the quality on spot against the synthesiser's own reproduction limit, and the
//! bad-input contract (exit 1, one `error:` line naming the file or value, never a panic).

use crate::common::run;
use std::path::{Path, PathBuf};
use std::process::Command;

fn ok(args: &[&str]) -> String {
    let (code, stdout, stderr) = run(args);
    assert_eq!(code, 0, "{args:?}: {stderr}");
    stdout
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// A small synthetic sphere scene (no shared data needed).
fn sphere_scene(dir: &Path) -> PathBuf {
    let scene = dir.join("scene");
    ok(&[
        "synth",
        "--shape",
        "sphere",
        "-o",
        &s(&scene),
        "--views",
        "8",
        "--test-views",
        "2",
        "--res",
        "40",
    ]);
    scene
}

fn metrics(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("metrics.json")).expect("metrics.json");
    serde_json::from_str(&text).expect("metrics.json is JSON")
}

#[test]
fn textured_obj_reads_back_with_its_texture() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = sphere_scene(dir.path());
    let out = dir.path().join("tex");
    let gt = scene.join("gt_mesh.ply");
    ok(&[
        "texture",
        "--mesh",
        &s(&gt),
        "-s",
        &s(&scene),
        "-o",
        &s(&out),
        "--size",
        "64",
        "--iterations",
        "30",
    ]);
    let source = mesh::io::read_mesh(&gt).expect("gt mesh");
    let obj = mesh::io::read_mesh_obj(&out.join("mesh.obj")).expect("OBJ reads back");
    assert_eq!(obj.triangles, source.triangles);
    assert_eq!(obj.positions, source.positions);
    let uvs = obj.corner_uvs.as_ref().expect("the OBJ has UVs");
    assert_eq!(uvs.len(), source.triangles.len());
    assert!(uvs
        .iter()
        .flatten()
        .flatten()
        .all(|&c| (0.0..=1.0).contains(&c)));
    // Not all corners at one place: real charts, non-degenerate UV triangles.
    let area: f32 = uvs
        .iter()
        .map(|[a, b, c]| {
            ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs() / 2.0
        })
        .sum();
    assert!(area > 0.2 && area <= 1.0, "UV area {area}");
    let texture = obj.texture.expect("the MTL names the texture");
    assert_eq!(
        std::fs::canonicalize(&texture).expect("texture exists"),
        std::fs::canonicalize(out.join("texture.png")).expect("texture.png")
    );
    let png = image::open(&texture).expect("PNG decodes");
    assert_eq!((png.width(), png.height()), (64, 64));
    let mtl = std::fs::read_to_string(out.join("mesh.mtl")).expect("mtl");
    assert!(mtl.contains("map_Kd texture.png"), "{mtl}");
    // The test renders and their scores.
    let m = metrics(&out);
    assert_eq!(m["views"], 2);
    assert!(m["psnr"].as_f64().is_some_and(|p| p > 15.0), "{m}");
    for name in ["r_0.png", "r_1.png"] {
        assert!(out.join("test").join(name).is_file(), "{name}");
    }
    assert!(out.join("log.jsonl").is_file());
    trimesh_loads(&out.join("mesh.obj"), source.triangles.len());
}

/// Loads the OBJ with Python's trimesh when it is importable; skips, saying why, otherwise.
fn trimesh_loads(obj: &Path, faces: usize) {
    let script = "import sys, trimesh\n\
        m = trimesh.load(sys.argv[1], process=False, force='mesh')\n\
        img = m.visual.material.image\n\
        print(len(m.faces), m.visual.uv.shape[0], img.size[0], img.size[1])\n";
    let probe = Command::new("python3")
        .args(["-c", "import trimesh"])
        .output();
    match probe {
        Ok(p) if p.status.success() => {}
        Ok(p) => {
            eprintln!(
                "skipping the trimesh check: python3 cannot import trimesh ({})",
                String::from_utf8_lossy(&p.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            );
            return;
        }
        Err(e) => {
            eprintln!("skipping the trimesh check: no python3 ({e})");
            return;
        }
    }
    let out = Command::new("python3")
        .args(["-c", script, &s(obj)])
        .output()
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "trimesh failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fields: Vec<usize> = stdout
        .split_whitespace()
        .filter_map(|f| f.parse().ok())
        .collect();
    assert_eq!(fields.len(), 4, "{stdout}");
    assert_eq!(fields[0], faces, "{stdout}");
    assert!(fields[1] > 0, "{stdout}");
    assert_eq!((fields[2], fields[3]), (64, 64), "{stdout}");
}

/// 8-bit RGB of every test view of `scene` (composited over white by the loader).
fn test_images(scene: &Path) -> Vec<eval::image_metrics::RgbImage> {
    let loaded = scene::load_scene(scene, &scene::LoadOptions::default()).expect("scene loads");
    loaded
        .test
        .iter()
        .map(|v| eval::image_metrics::RgbImage {
            width: v.image.width as usize,
            height: v.image.height as usize,
            data: v
                .image
                .data
                .iter()
                .map(|&c| f64::from((c.clamp(0.0, 1.0) * 255.0).round()) / 255.0)
                .collect(),
        })
        .collect()
}

/// Textures spot's ground-truth mesh against an 80 px synthetic scene (20 train, 4 test views)
/// and compares the test PSNR with the synthesiser's reproduction limit: a renderer that samples
/// each pixel at its centre only (as the mesh rasteriser does) and gets the exact shaded colour
/// there, i.e. the same scene synthesised with `--antialias 1`, scored against the
/// `--antialias 2` test images. No pixel-centre renderer can be expected to beat it by much
/// (what remains is the silhouette and edge antialiasing).
///
/// Measured (2-core dev machine under load, release): limit 29.32 dB; textured GT mesh (256^2
/// texture, 300 iterations) 29.90 dB, i.e. 0.6 dB above it (the texture averages the antialiased
/// training colours, which the centre-only reference does not); the bake alone gives 29.90 dB.
/// The texture command takes about 2 s, the whole test about 5 s.
#[test]
fn spot_texture_is_within_a_db_of_the_reproduction_limit() {
    let Some(spot) = scene::test_data::data_path(
        "spot_texture_is_within_a_db_of_the_reproduction_limit",
        "meshes/spot.obj",
    ) else {
        return;
    };
    if !spot.is_file() {
        eprintln!("skipping: {} not found", spot.display());
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let synth = |name: &str, aa: &str| {
        let scene = dir.path().join(name);
        ok(&[
            "synth",
            "--mesh",
            &s(&spot),
            "-o",
            &s(&scene),
            "--views",
            "20",
            "--test-views",
            "4",
            "--res",
            "80",
            "--antialias",
            aa,
        ]);
        scene
    };
    let scene = synth("spot", "2");
    let exact = synth("spot_aa1", "1");
    let reference = test_images(&scene);
    let centre_only = test_images(&exact);
    assert_eq!(reference.len(), 4);
    let limit = reference
        .iter()
        .zip(&centre_only)
        .map(|(r, c)| eval::image_metrics::psnr(&c.data, &r.data))
        .sum::<f64>()
        / reference.len() as f64;
    let out = dir.path().join("tex");
    ok(&[
        "texture",
        "--mesh",
        &s(&scene.join("gt_mesh.ply")),
        "-s",
        &s(&scene),
        "-o",
        &s(&out),
        "--size",
        "256",
        "--iterations",
        "300",
    ]);
    let m = metrics(&out);
    let psnr = m["psnr"].as_f64().expect("psnr");
    eprintln!("spot: textured GT mesh {psnr:.2} dB, reproduction limit {limit:.2} dB");
    assert!(
        psnr > limit - 1.0,
        "textured {psnr:.2} dB vs limit {limit:.2} dB"
    );
    // The optimisation improves on the initial projection.
    let opt = &m["optimisation"];
    let (first, last) = (
        opt["first_epoch_loss"].as_f64().expect("loss"),
        opt["last_epoch_loss"].as_f64().expect("loss"),
    );
    assert!(last < first, "loss {first} -> {last}");
}

fn assert_error(args: &[&str], needle: &str) {
    let (code, _, stderr) = run(args);
    assert_eq!(code, 1, "{args:?}: {stderr}");
    // Progress notes may come first; the error is the last line, and the only one.
    let last = stderr.trim_end().lines().last().unwrap_or("");
    assert!(last.starts_with("error: "), "{args:?}: {stderr}");
    assert_eq!(stderr.matches("error: ").count(), 1, "{args:?}: {stderr}");
    assert!(
        last.contains(needle),
        "{args:?}: '{needle}' not in {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
}

#[test]
fn texture_bad_input_is_reported_with_the_file_or_value() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = sphere_scene(dir.path());
    let gt = s(&scene.join("gt_mesh.ply"));
    let sc = s(&scene);
    let out = s(&dir.path().join("out"));
    // A mesh without faces.
    let empty = dir.path().join("no_faces.ply");
    let points = mesh::Mesh {
        positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        ..mesh::Mesh::default()
    };
    mesh::io::write_mesh_ply(&empty, &points).expect("write");
    assert_error(
        &[
            "texture",
            "--mesh",
            &s(&empty),
            "-s",
            &sc,
            "-o",
            &out,
            "--size",
            "64",
        ],
        "no_faces.ply: the mesh has no faces",
    );
    // A mesh no camera sees: far outside every view.
    let far = dir.path().join("far_away.ply");
    let cube = mesh::Mesh::cuboid([500.0, 500.0, 500.0], [501.0, 501.0, 501.0]);
    mesh::io::write_mesh_ply(&far, &cube).expect("write");
    assert_error(
        &[
            "texture",
            "--mesh",
            &s(&far),
            "-s",
            &sc,
            "-o",
            &out,
            "--size",
            "64",
        ],
        "far_away.ply: no training view",
    );
    // Sizes: not a power of two, beyond the limit, more than the memory allowed.
    assert_error(
        &[
            "texture", "--mesh", &gt, "-s", &sc, "-o", &out, "--size", "1000",
        ],
        "--size 1000: texture size 1000 must be a power of two",
    );
    assert_error(
        &[
            "texture", "--mesh", &gt, "-s", &sc, "-o", &out, "--size", "65536",
        ],
        "--size 65536",
    );
    assert_error(
        &[
            "texture",
            "--mesh",
            &gt,
            "-s",
            &sc,
            "-o",
            &out,
            "--size",
            "8192",
            "--max-memory",
            "1",
        ],
        "--size 8192: texturing",
    );
    // A missing mesh and a folder that is not a run.
    assert_error(
        &[
            "texture",
            "--mesh",
            &s(&dir.path().join("missing.ply")),
            "-s",
            &sc,
            "-o",
            &out,
        ],
        "missing.ply",
    );
    assert_error(
        &["texture", "-m", &s(&dir.path().join("not_a_run"))],
        "not_a_run",
    );
    // Nothing was written for the refused jobs.
    assert!(!dir.path().join("out").join("mesh.obj").exists());
}

/// `-m OUT` finds the run's mesh, scene and settings and writes into OUT/texture; the texture
/// does not depend on the thread count.
#[test]
fn a_run_folder_is_textured_in_place_deterministically() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = sphere_scene(dir.path());
    let run = dir.path().join("run");
    std::fs::create_dir_all(run.join("mesh")).expect("mkdir");
    std::fs::copy(
        scene.join("gt_mesh.ply"),
        run.join("mesh").join("final.ply"),
    )
    .expect("copy");
    std::fs::write(
        run.join("config.json"),
        r#"{"resolution": 1, "white_background": true, "eval": false}"#,
    )
    .expect("config");
    std::fs::write(
        run.join("source.json"),
        serde_json::json!({ "source": scene }).to_string(),
    )
    .expect("source");
    let args = |threads: &str| {
        ok(&[
            "--threads",
            threads,
            "texture",
            "-m",
            &s(&run),
            "--size",
            "64",
            "--iterations",
            "40",
        ]);
        std::fs::read(run.join("texture").join("texture.png")).expect("texture.png")
    };
    let one = args("1");
    assert!(run.join("texture").join("mesh.obj").is_file());
    assert_eq!(metrics(&run.join("texture"))["views"], 2);
    assert!(
        one == args("2"),
        "the texture differs between 1 and 2 threads"
    );
}
