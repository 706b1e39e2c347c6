//! The report's tables of numbers: the run summary from `metrics.json` (what `train` wrote at
//! the end), the geometry scores against a ground truth, and the mean step time of each phase
//! per stage from the log.

use super::geometry::GeometryScores;
use super::log::TrainLog;
use serde_json::Value;

/// Label and value rows.
pub type Rows = Vec<(String, String)>;

fn seconds(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.1} s")
    } else {
        format!("{s:.0} s ({:.0} min {:.0} s)", (s / 60.0).floor(), s % 60.0)
    }
}

/// The run summary. `metrics` is `metrics.json` (absent while a run has not finished);
/// `peak_memory` (MiB) where it was recorded.
pub fn summary(metrics: Option<&Value>, log: &TrainLog, peak_memory: Option<f64>) -> Rows {
    let mut rows: Rows = Vec::new();
    let mut add = |k: &str, v: String| rows.push((k.to_string(), v));
    let num = |key: &str| metrics.and_then(|m| m[key].as_f64());
    let stage2 = |key: &str| metrics.and_then(|m| m["stage2"][key].as_f64());
    if let Some(m) = metrics {
        if let Some(b) = m["backend"].as_str() {
            add("backend", b.to_string());
        }
        if let Some(f) = m["finished"].as_bool() {
            add("finished", if f { "yes" } else { "no" }.into());
        }
    }
    match num("iterations") {
        Some(n) => add("iterations (both stages)", format!("{n:.0}")),
        None => add("iterations logged", format!("{:.0}", log.last_iteration)),
    }
    if let Some(s) = num("surfels") {
        add("surfels", format!("{s:.0}"));
    }
    if let Some(p) = num("train_psnr") {
        add("train PSNR", format!("{p:.2} dB"));
    }
    match (num("test_psnr"), num("test_ssim")) {
        (Some(p), Some(s)) => {
            add("test PSNR", format!("{p:.2} dB"));
            add("test SSIM", format!("{s:.4}"));
        }
        _ if metrics.is_some() => add("test PSNR / SSIM", "not evaluated (no test split)".into()),
        _ => {}
    }
    if let Some(s) = num("train_seconds") {
        add("training time", seconds(s));
    }
    if let Some(s) = stage2("seconds") {
        add("of which stage 2", seconds(s));
    }
    if let Some(s) = stage2("transition_seconds") {
        add("stage transition", seconds(s));
    }
    if let Some(f) = stage2("proxy_faces") {
        add("proxy mesh faces (end of stage 2)", format!("{f:.0}"));
    }
    if let (Some(v), Some(f)) = (num("mesh_vertices"), num("mesh_faces")) {
        add("final mesh", format!("{v:.0} vertices, {f:.0} faces"));
    }
    add(
        "peak memory",
        peak_memory.map_or_else(|| "not recorded".into(), |m| format!("{m:.0} MiB")),
    );
    rows
}

/// The geometry scores as rows.
pub fn geometry(scores: &GeometryScores) -> Rows {
    let r = &scores.report;
    let mut rows: Rows = vec![
        (
            "Chamfer (overall)".into(),
            format!("{:.5}", r.chamfer.overall),
        ),
        (
            "accuracy (mesh to GT)".into(),
            format!("{:.5}", r.chamfer.accuracy),
        ),
        (
            "completeness (observed GT to mesh)".into(),
            format!("{:.5}", r.chamfer.completeness),
        ),
    ];
    if let Some(f) = &r.f1 {
        rows.push((
            format!("precision / recall / F at tau = {}", f.tau),
            format!("{:.3} / {:.3} / {:.3}", f.precision, f.recall, f.fscore),
        ));
    }
    if let Some(b) = &r.signed_bias {
        rows.push((
            "signed bias (median, negative = inside)".into(),
            format!("{:.5}", b.median),
        ));
        rows.push((
            "share of the mesh inside the GT".into(),
            format!("{:.3}", b.inside_fraction),
        ));
    }
    if let Some(o) = r.observed_fraction {
        rows.push((
            "GT observed by the training cameras".into(),
            format!("{o:.3}"),
        ));
    }
    rows.push(("samples per mesh".into(), r.samples.to_string()));
    rows
}

/// Phase, warm-up mean and stage-2 mean step time (seconds), for every timed phase.
pub fn timings(log: &TrainLog) -> Vec<[String; 3]> {
    let cell = |v: Option<f64>| v.map_or_else(|| "–".into(), |s| format!("{s:.4}"));
    log.series_with_prefix("seconds.")
        .chain(log.series_with_prefix("proxy_seconds."))
        .map(|s| {
            [
                s.name
                    .replace("proxy_seconds.", "proxy ")
                    .replace("seconds.", ""),
                cell(log.stage_mean(&s.name, false)),
                cell(log.stage_mean(&s.name, true)),
            ]
        })
        .collect()
}
