//! `eval --mesh M --gt GT` (the chamfer protocol) prints one JSON with the Chamfer keys at the
//! top level, precision/recall/F at `--threshold` and the signed bias against a closed ground
//! truth (or `null` and a note for an open one). Meshes are written as ASCII PLY by hand, so the
//! test does not lean on the writer it would otherwise be checking through. `--visible-from
//! SCENE` restricts completeness and recall to what the scene's training cameras observe.

use crate::common::run;
use std::path::{Path, PathBuf};

/// The cube `[lo, hi]^3` as ASCII PLY, 12 outward triangles; `drop_top` leaves the z = hi face
/// out (an open mesh).
fn write_cube(dir: &Path, name: &str, lo: f32, hi: f32, drop_top: bool) -> PathBuf {
    let corners: Vec<String> = (0..8)
        .map(|i| {
            let c = |a: u32| if i & (1 << a) != 0 { hi } else { lo };
            format!("{} {} {}", c(0), c(1), c(2))
        })
        .collect();
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6], // z = hi
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let faces: Vec<String> = quads
        .iter()
        .enumerate()
        .filter(|(q, _)| !(drop_top && *q == 1))
        .flat_map(|(_, [a, b, c, d])| [format!("3 {a} {b} {c}"), format!("3 {a} {c} {d}")])
        .collect();
    let text = format!(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\n\
         property float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n\
         {}\n{}\n",
        faces.len(),
        corners.join("\n"),
        faces.join("\n")
    );
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write ply");
    path
}

/// The camera centres of a Blender-layout transforms file (the last column of each
/// camera-to-world matrix).
fn camera_centres(json: &Path) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(json).expect("transforms file");
    let file: serde_json::Value = serde_json::from_str(&text).expect("json");
    let frames = file["frames"].as_array().expect("frames");
    frames
        .iter()
        .map(|f| std::array::from_fn(|k| f["transform_matrix"][k][3].as_f64().expect("a number")))
        .collect()
}

fn eval_json(args: &[&str]) -> serde_json::Value {
    let (code, stdout, stderr) = run(args);
    assert_eq!(code, 0, "{args:?}: {stderr}");
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

fn number(json: &serde_json::Value, path: &[&str]) -> f64 {
    let v = path.iter().fold(json, |v, k| &v[*k]);
    v.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number in {json}"))
}

#[test]
fn chamfer_protocol_reports_chamfer_f1_and_signed_bias_in_one_json() {
    let dir = tempfile::tempdir().expect("temp dir");
    let gt = write_cube(dir.path(), "gt.ply", 0.0, 1.0, false);
    // The unit cube grown by 1% about its centre: every face 0.005 outside the ground truth's.
    let pred = write_cube(dir.path(), "pred.ply", -0.005, 1.005, false);
    let (pred, gt) = (pred.to_string_lossy(), gt.to_string_lossy());
    let json = eval_json(&["eval", "--mesh", &pred, "--gt", &gt, "--threshold", "0.02"]);

    // The Chamfer keys, at the top level as before: sample-to-sample distances, a little above
    // the 0.005 surface gap because the nearest sample is not straight across.
    for key in ["accuracy", "completeness", "overall"] {
        let x = number(&json, &[key]);
        assert!(x > 0.005 && x < 0.01, "{key} = {x}");
    }
    assert_eq!(number(&json, &["samples"]), 100_000.0);

    // 100k samples on an area of 6: the nearest sample across is within 0.02 with probability
    // 1 - exp(-pi (100000 / 6) (0.02^2 - 0.005^2)), indistinguishable from 1.
    assert_eq!(number(&json, &["f1", "tau"]), 0.02);
    for key in ["precision", "recall", "fscore"] {
        let x = number(&json, &["f1", key]);
        assert!(x > 0.999 && x <= 1.0, "f1.{key} = {x}");
    }

    // Most samples lie on face interiors, exactly 0.005 outside; those near the rim a bit more.
    let median = number(&json, &["signed_bias", "median"]);
    assert!((median - 0.005).abs() < 1e-6, "median {median}");
    assert_eq!(number(&json, &["signed_bias", "inside_fraction"]), 0.0);
    let band_median = number(&json, &["signed_bias", "band_median"]);
    assert!((band_median - 0.005).abs() < 1e-6, "{band_median}");
    for key in ["mean", "mean_abs", "median_abs", "band", "band_fraction"] {
        number(&json, &["signed_bias", key]);
    }
    assert_eq!(json["signed_bias"]["gt_flipped"], serde_json::json!(false));
    assert!(json["signed_bias_note"].is_null(), "{json}");
    // Without --visible-from every ground-truth sample counts.
    assert!(
        json["observed_fraction"].is_null() && json["visible_from"].is_null(),
        "{json}"
    );

    // Without --threshold there is no F.
    let json = eval_json(&["eval", "--mesh", &pred, "--gt", &gt, "--samples", "2000"]);
    assert!(
        json["f1"].is_null() && json["signed_bias"].is_object(),
        "{json}"
    );
}

#[test]
fn an_open_ground_truth_gives_a_null_bias_with_a_note_and_bad_flags_an_error() {
    let dir = tempfile::tempdir().expect("temp dir");
    let gt = write_cube(dir.path(), "open_gt.ply", 0.0, 1.0, true);
    let pred = write_cube(dir.path(), "pred.ply", 0.0, 1.0, false);
    let (pred, gt) = (pred.to_string_lossy(), gt.to_string_lossy());
    let json = eval_json(&["eval", "--mesh", &pred, "--gt", &gt, "--samples", "2000"]);
    assert!(json["signed_bias"].is_null(), "{json}");
    let note = json["signed_bias_note"].as_str().expect("a note");
    assert!(
        note.contains("not closed") && note.contains("4 boundary"),
        "{note}"
    );
    assert!(number(&json, &["overall"]) > 0.0);

    let (code, _, stderr) = run(&["eval", "--mesh", &pred, "--gt", &gt, "--threshold=-1"]);
    assert_eq!(code, 1, "{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains("threshold"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn visible_from_a_synthesised_scene_counts_only_what_its_training_cameras_see() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = dir.path().join("scene");
    let s = scene.to_string_lossy().into_owned();
    let synth = [
        "synth",
        "--shape",
        "sphere",
        "--views",
        "2",
        "--test-views",
        "1",
        "--res",
        "16",
        "-o",
        &s,
    ];
    let (code, _, stderr) = run(&synth);
    assert_eq!(code, 0, "{stderr}");
    let gt = scene.join("gt_mesh.ply").to_string_lossy().into_owned();
    // The prediction: a cube inside the unit sphere, so every distance is well above zero.
    let pred = write_cube(dir.path(), "pred.ply", -0.5, 0.5, false);
    let pred = pred.to_string_lossy();
    let base = ["eval", "--mesh", &pred, "--gt", &gt, "--samples", "5000"];
    let all = eval_json(&[&base[..], &["--threshold", "0.3"]].concat());
    let seen = eval_json(&[&base[..], &["--threshold", "0.3", "--visible-from", &s]].concat());

    assert_eq!(seen["visible_from"].as_str(), Some(s.as_str()), "{seen}");
    // The sphere shape is the unit sphere, wholly inside each view: a camera at c sees the cap
    // of directions u with u . c > 1 (cos(theta) > 1 / |c|). The share of a fine Fibonacci
    // lattice of directions seen by either camera is the reference (about 0.72: two caps of
    // (1 - 1 / 3.65) / 2 = 0.36 that barely overlap). 5000 samples: sigma = 0.0064; tolerance 5
    // sigma plus 0.01 for the polyhedron's faces against the sphere.
    let centres = camera_centres(&scene.join("transforms_train.json"));
    assert_eq!(centres.len(), 2);
    let n = 100_000;
    let golden = std::f64::consts::PI * (3.0 - 5.0f64.sqrt());
    let seen_directions = (0..n)
        .filter(|&i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f64;
            let u = [r * a.cos(), r * a.sin(), z];
            centres
                .iter()
                .any(|c| u[0] * c[0] + u[1] * c[1] + u[2] * c[2] > 1.0)
        })
        .count();
    let reference = seen_directions as f64 / n as f64;
    let observed = number(&seen, &["observed_fraction"]);
    assert!(
        (observed - reference).abs() < 5.0 * 0.0064 + 0.01 && reference > 0.7,
        "observed {observed}, reference {reference}"
    );
    // The same samples either way: accuracy, precision and the signed bias are unchanged, the
    // completeness side is over a subset.
    for path in [
        &["accuracy"][..],
        &["f1", "precision"],
        &["signed_bias", "median"],
        &["samples"],
    ] {
        assert_eq!(number(&all, path), number(&seen, path), "{path:?}");
    }
    assert_ne!(
        number(&all, &["completeness"]),
        number(&seen, &["completeness"])
    );
    for key in ["overall", "completeness"] {
        number(&seen, &[key]);
    }

    // A folder that is not there, and a flag for a protocol that does not take it.
    let missing = dir.path().join("no_such_scene");
    let m = missing.to_string_lossy().into_owned();
    let (code, _, stderr) = run(&[&base[..], &["--visible-from", &m]].concat());
    assert_eq!(code, 1, "{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains(&m) && stderr.contains("--visible-from"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let (code, _, stderr) = run(&[
        "eval",
        "--mesh",
        &pred,
        "--gt",
        &gt,
        "--protocol",
        "f1",
        "--threshold",
        "0.1",
        "--visible-from",
        &s,
    ]);
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("--protocol chamfer only"), "{stderr}");
}
