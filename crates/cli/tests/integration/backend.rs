//! `train --backend`: the choice is printed, `wgpu` trains (the multi-view losses too) and says
//! where, and without an adapter it fails with a message, not a panic.

use crate::common::run;

#[test]
fn the_backend_is_chosen_aloud_and_wgpu_trains() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = dir.path().join("scene");
    let s = scene.to_string_lossy().into_owned();
    let synth = [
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
        "24",
    ];
    let (code, _, err) = run(&synth);
    assert_eq!(code, 0, "{err}");
    let train = |out: &str, extra: &[&str]| {
        let o = dir.path().join(out).to_string_lossy().into_owned();
        let mut args = vec![
            "train",
            "-s",
            &s,
            "-o",
            &o,
            "--iterations",
            "20",
            "--no-mesh-loop",
            "--no-mesh",
            "--no-report",
            "--white-background",
        ];
        args.extend_from_slice(extra);
        let args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        run(&refs)
    };

    let (code, _, err) = train("cpu", &["--backend", "cpu"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("backend: cpu"), "{err}");
    let (code, _, err) = train("auto", &[]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("backend: cpu (auto: ") || err.contains("backend: wgpu (auto: "),
        "{err}"
    );

    let adapter = gpu::GpuContext::new().is_ok();
    let (code, out, err) = train("wgpu", &["--backend", "wgpu"]);
    if adapter {
        assert_eq!(code, 0, "{err}");
        let summary: serde_json::Value = serde_json::from_str(&out).expect("summary json");
        let backend = summary["backend"].as_str().expect("backend");
        assert!(backend.starts_with("wgpu on "), "{backend}");
    } else {
        assert_eq!(code, 1, "{err}");
        assert!(
            err.starts_with("error: ") && !err.contains("panicked"),
            "{err}"
        );
    }
    // Neighbour limits wide enough that the multi-view losses really run.
    let wide = [
        "--backend",
        "wgpu",
        "--multi-view-geo-weight",
        "0.2",
        "--multi-view-max-angle",
        "180",
        "--multi-view-max-distance",
        "100",
        "--multi-view-from",
        "0",
    ];
    let (code, _, err) = train("multi_view", &wide);
    assert_eq!(code, if adapter { 0 } else { 1 }, "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn stage_two_from_a_shared_warmup_runs_on_the_chosen_backend() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let (scene, warm, second) = (path("scene"), path("warm"), path("stage2"));
    let synth = [
        "synth",
        "--shape",
        "sphere",
        "-o",
        &scene,
        "--views",
        "6",
        "--test-views",
        "1",
        "--res",
        "24",
    ];
    let (code, _, err) = run(&synth);
    assert_eq!(code, 0, "{err}");
    let common = [
        "--iterations",
        "20",
        "--white-background",
        "--no-mesh",
        "--dpsr-res",
        "16",
        "--stage2-iterations",
        "4",
        "--mesh-loss-from",
        "2",
    ];
    let mut args = vec![
        "train",
        "-s",
        &scene,
        "-o",
        &warm,
        "--backend",
        "cpu",
        "--no-mesh-loop",
        "--no-report",
    ];
    args.extend_from_slice(&common);
    let (code, _, err) = run(&args);
    assert_eq!(code, 0, "{err}");

    let adapter = gpu::GpuContext::new().is_ok();
    let mut args = vec![
        "train",
        "-s",
        &scene,
        "-o",
        &second,
        "--warmup-from",
        &warm,
        "--backend",
        "wgpu",
        "--no-report",
    ];
    args.extend_from_slice(&common);
    let (code, out, err) = run(&args);
    if adapter {
        assert_eq!(code, 0, "{err}");
        let summary: serde_json::Value = serde_json::from_str(&out).expect("summary json");
        let backend = summary["backend"].as_str().expect("backend");
        assert!(backend.starts_with("wgpu on "), "stage 2 ran on {backend}");
        assert!(summary["stage2"]["iterations"].as_u64() == Some(4), "{out}");
    } else {
        assert_eq!(code, 1, "{err}");
        assert!(!err.contains("panicked"), "{err}");
        eprintln!("no wgpu adapter: checked the refusal only");
    }
}
