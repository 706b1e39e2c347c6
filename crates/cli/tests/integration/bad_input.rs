//! The binary's contract for bad input: exit status 1 and a one-line `error: ...` naming the file,
//! never a panic.

use std::process::Command;

fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_toposurfel"))
        .args(args)
        .output()
        .expect("the binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn missing_inputs_exit_1_with_the_path() {
    let dir = tempfile::tempdir().expect("temp dir");
    let missing = dir.path().join("no_such_scene");
    let m = missing.to_string_lossy().into_owned();
    for args in [
        vec!["info", "-s", &m],
        vec!["train", "-s", &m, "-o", &m, "--no-mesh-loop"],
        vec!["eval", "--mesh", &m, "--gt", &m],
        vec!["extract", "-m", &m],
        vec!["render", "-m", &m],
        vec!["synth", "--mesh", &m, "-o", &m],
    ] {
        let (code, stderr) = run(&args);
        assert_eq!(code, 1, "{args:?}: {stderr}");
        assert!(stderr.starts_with("error: "), "{args:?}: {stderr}");
        assert!(
            stderr.contains("no_such_scene"),
            "{args:?} does not name the path: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        // The OS reason once, not once per layer of the error chain.
        assert!(
            stderr.matches("(os error").count() <= 1,
            "{args:?} repeats its cause: {stderr}"
        );
    }
}

#[test]
fn a_corrupt_ply_is_reported_not_panicked() {
    let dir = tempfile::tempdir().expect("temp dir");
    let ply = dir.path().join("broken.ply");
    std::fs::write(&ply, b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nend_header\n\x00\x01")
        .expect("write");
    let out = dir.path().join("mesh.ply");
    let (code, stderr) = run(&[
        "poisson",
        "--points",
        &ply.to_string_lossy(),
        "-o",
        &out.to_string_lossy(),
    ]);
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("broken.ply"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
