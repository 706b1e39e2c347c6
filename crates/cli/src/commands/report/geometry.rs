//! Scores of the final mesh against a synthetic scene's ground truth (`SCENE/gt_mesh.ply`, written
//! by `toposurfel synth`): the chamfer protocol of `toposurfel eval` with completeness and recall
//! over what the scene's training cameras observe (as the quality benchmarks score runs), and
//! each vertex's signed distance to the ground truth for the error colouring.

use anyhow::Context;
use eval::{Observers, SignedSurface, SurfaceOptions, SurfaceReport};
use mesh::Mesh;
use std::path::Path;

/// Share of the vertices whose |signed distance| the colour scale reaches: robust to floaters.
const SCALE_QUANTILE: f64 = 0.95;

/// What the report shows of the mesh against the ground truth.
pub struct GeometryScores {
    pub report: SurfaceReport,
    /// Per vertex of the final mesh, negative inside; `None` when the ground truth has no inside.
    pub vertex_distance: Option<Vec<f64>>,
    /// |distance| where the colouring saturates.
    pub scale: f64,
    /// Why there is no error colouring, when there is none.
    pub note: Option<String>,
}

/// Scores `pred` against the ground truth at `gt_path` with F1 threshold `tau`; `observers` are
/// the scene's training cameras.
pub fn score(
    pred: &Mesh,
    gt_path: &Path,
    observers: Vec<scene::Camera>,
    tau: f64,
) -> anyhow::Result<GeometryScores> {
    let gt = mesh::io::read_mesh(gt_path)
        .with_context(|| format!("reading the ground truth {}", gt_path.display()))?;
    eval::sampling::validate_mesh(&gt, &gt_path.display().to_string())?;
    eval::sampling::validate_mesh(pred, "the final mesh")?;
    let options = SurfaceOptions {
        threshold: Some(tau),
        ..SurfaceOptions::default()
    };
    let observers = Observers::new(observers).context("the scene's training cameras")?;
    let report = eval::surface_report_observed(pred, &gt, &options, &observers)?;
    let (vertex_distance, note) = match SignedSurface::new(&gt) {
        Ok(signed) => {
            let vertices = eval::sampling::vertices_f64(pred);
            (Some(signed.signed_distances(&vertices)), None)
        }
        Err(why) => (None, Some(format!("no error colouring: {why}"))),
    };
    let scale = vertex_distance
        .as_deref()
        .map_or(tau, |d| quantile_abs(d, SCALE_QUANTILE).max(1e-9));
    Ok(GeometryScores {
        report,
        vertex_distance,
        scale,
        note,
    })
}

/// The `q` quantile of `|values|` (nearest rank); 0 for no values.
fn quantile_abs(values: &[f64], q: f64) -> f64 {
    let mut abs: Vec<f64> = values.iter().map(|v| v.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let k = ((abs.len() as f64 * q).ceil() as usize).clamp(1, abs.len().max(1)) - 1;
    abs.get(k).copied().unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_colour_scale_is_the_nearest_rank_quantile_of_absolute_distances() {
        let d: Vec<f64> = (1..=20)
            .map(|k| if k % 2 == 0 { k as f64 } else { -(k as f64) })
            .collect();
        assert_eq!(quantile_abs(&d, 0.95), 19.0);
        assert_eq!(quantile_abs(&d, 1.0), 20.0);
        assert_eq!(quantile_abs(&[], 0.95), 0.0);
    }
}
