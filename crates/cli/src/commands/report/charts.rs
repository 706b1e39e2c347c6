//! Which log series go on which chart: losses (total and per term, log scale), train PSNR and
//! SSIM with the final test scores as dots, the surfel count, and the step time of each phase.

use super::log::TrainLog;
use super::plots::{svg, Chart, Dot, Line};
use serde_json::Value;

/// Loss terms drawn beside the total, with their legend labels.
const LOSS_TERMS: [(&str, &str); 8] = [
    ("loss", "total"),
    ("l1", "L1"),
    ("scale", "scale"),
    ("single_view", "single-view"),
    ("multi_view_geo", "multi-view geometric"),
    ("multi_view_ncc", "multi-view NCC"),
    ("mesh_depth", "mesh depth"),
    ("mesh_normal", "mesh normal"),
];

/// The report's charts as SVG documents (charts with nothing to draw are left out).
pub fn charts(log: &TrainLog, metrics: Option<&Value>) -> anyhow::Result<Vec<String>> {
    let base = |title, y_label| Chart {
        title,
        y_label,
        lines: Vec::new(),
        dots: Vec::new(),
        log_y: false,
        stage2_start: log.stage2_start,
        x_max: log.last_iteration,
    };
    let line = |name: &str, label: &str| {
        log.series(name).map(|s| Line {
            label: label.to_string(),
            points: &s.points,
        })
    };
    let test_dot = |key: &str| {
        let y = metrics?.get(key)?.as_f64()?;
        Some(Dot {
            label: "test (final)".into(),
            at: (log.last_iteration, y),
        })
    };
    let mut out = Vec::new();
    let mut push = |chart: Chart| -> anyhow::Result<()> {
        if let Some(text) = svg(&chart)? {
            out.push(text);
        }
        Ok(())
    };

    // A term that is zero throughout (switched off, or before its stage) would only add a
    // legend entry with no line on a log axis.
    let losses = LOSS_TERMS
        .iter()
        .filter_map(|(name, label)| line(name, label))
        .filter(|l| l.points.iter().any(|p| p.1 > 0.0))
        .collect();
    push(Chart {
        lines: losses,
        log_y: true,
        ..base("Losses", "loss")
    })?;
    push(Chart {
        lines: line("psnr", "train (logged view)").into_iter().collect(),
        dots: test_dot("test_psnr").into_iter().collect(),
        ..base("PSNR", "dB")
    })?;
    push(Chart {
        lines: line("ssim", "train (logged view)").into_iter().collect(),
        dots: test_dot("test_ssim").into_iter().collect(),
        ..base("SSIM", "SSIM")
    })?;
    push(Chart {
        lines: line("surfels", "surfels").into_iter().collect(),
        ..base("Surfel count", "surfels")
    })?;

    let times: Vec<(String, Vec<(f64, f64)>)> = log
        .series_with_prefix("seconds.")
        .chain(log.series_with_prefix("proxy_seconds."))
        .map(|s| {
            let label = s
                .name
                .replace("proxy_seconds.", "proxy ")
                .replace("seconds.", "")
                .replace('_', " ");
            let ms = s.points.iter().map(|&(x, y)| (x, 1e3 * y)).collect();
            (label, ms)
        })
        .collect();
    push(Chart {
        lines: times
            .iter()
            .map(|(label, points)| Line {
                label: label.clone(),
                points,
            })
            .collect(),
        // Phases differ by orders of magnitude, and densification steps spike.
        log_y: true,
        ..base("Step time by phase", "ms")
    })?;
    Ok(out)
}
