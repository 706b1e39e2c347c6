//! Tanks-and-Temples style precision, recall and F-score at a distance threshold tau, as the TNT
//! toolbox's `EvaluateHisto` computes them (identity alignment, no crop volume): both clouds are
//! voxel-downsampled to tau/2 (Open3D `voxel_down_sample`: the mean of the points in each voxel,
//! the grid anchored half a voxel below the cloud's minimum bound), then precision is the share of
//! source points within tau of the target and recall the share of target points within tau of the
//! source; F = 2 P R / (P + R).
//!
//! The source cloud of a mesh is its vertices plus its face centroids (2DGS `eval_tnt/run.py`) or
//! its vertices only (PGSR).

use crate::error::EvalError;
use crate::nn::nearest_distances;
use crate::sampling::{validate_mesh, validate_positions, vertices_f64};
use mesh::Mesh;
use rayon::prelude::*;
use serde::Serialize;

/// Which points of a mesh form the source cloud.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum F1Source {
    /// Vertices and face centroids (2DGS).
    VerticesAndCentroids,
    /// Vertices only (PGSR).
    Vertices,
}

/// Precision, recall and F at one threshold.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct F1Report {
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    pub threshold: f64,
    /// Points after downsampling.
    pub source_points: usize,
    pub target_points: usize,
}

/// Open3D `voxel_down_sample`: voxel index `floor((p - (min - voxel/2)) / voxel)`, one output
/// point per occupied voxel at the mean of its points, in voxel-index order.
pub fn voxel_down_sample(points: &[[f64; 3]], voxel: f64) -> Vec<[f64; 3]> {
    let Some(first) = points.first() else {
        return Vec::new();
    };
    let min = points
        .iter()
        .fold(*first, |m, p| std::array::from_fn(|k| m[k].min(p[k])));
    let origin = min.map(|m| m - 0.5 * voxel);
    let keys: Vec<[i64; 3]> = points
        .par_iter()
        .map(|p| std::array::from_fn(|k| ((p[k] - origin[k]) / voxel).floor() as i64))
        .collect();
    let mut order: Vec<u32> = (0..points.len() as u32).collect();
    order.par_sort_by_key(|&i| keys[i as usize]);
    let mut out = Vec::new();
    let mut start = 0;
    while start < order.len() {
        let key = keys[order[start] as usize];
        let mut sum = [0.0; 3];
        let mut end = start;
        while end < order.len() && keys[order[end] as usize] == key {
            let p = points[order[end] as usize];
            sum = std::array::from_fn(|k| sum[k] + p[k]);
            end += 1;
        }
        let n = (end - start) as f64;
        out.push(sum.map(|s| s / n));
        start = end;
    }
    out
}

/// The source cloud of `mesh` for [`F1Source`].
pub fn mesh_source_points(mesh: &Mesh, source: F1Source) -> Vec<[f64; 3]> {
    let mut points = vertices_f64(mesh);
    if source == F1Source::VerticesAndCentroids {
        points.extend(mesh.triangles.iter().map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize].map(f64::from));
            std::array::from_fn(|k| (a[k] + b[k] + c[k]) / 3.0)
        }));
    }
    points
}

/// Precision/recall/F of `source` against `target` at `tau` (both downsampled to tau/2).
pub fn f1_points(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    tau: f64,
) -> Result<F1Report, EvalError> {
    if !(tau > 0.0 && tau.is_finite()) {
        return Err(EvalError::BadInput {
            what: "F1".to_string(),
            reason: format!("the threshold must be positive, got {tau}"),
        });
    }
    validate_positions(source, "source points")?;
    validate_positions(target, "ground-truth points")?;
    let s = voxel_down_sample(source, 0.5 * tau);
    let t = voxel_down_sample(target, 0.5 * tau);
    let share = |d: Vec<f64>| d.iter().filter(|&&d| d < tau).count() as f64 / d.len() as f64;
    let precision = share(nearest_distances(&t, &s));
    let recall = share(nearest_distances(&s, &t));
    let f1 = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    Ok(F1Report {
        precision,
        recall,
        f1,
        threshold: tau,
        source_points: s.len(),
        target_points: t.len(),
    })
}

/// F1 of a mesh against a ground-truth point cloud.
pub fn f1_mesh(
    mesh: &Mesh,
    target: &[[f64; 3]],
    tau: f64,
    source: F1Source,
) -> Result<F1Report, EvalError> {
    validate_mesh(mesh, "predicted mesh")?;
    f1_points(&mesh_source_points(mesh, source), target, tau)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_down_sample_averages_per_voxel_anchored_below_the_minimum() {
        // Voxel 1, min 0: the grid starts at -0.5, so 0.0 and 0.4 share a voxel, 0.6 does not.
        let pts = [
            [0.0, 0.0, 0.0],
            [0.4, 0.0, 0.0],
            [0.6, 0.0, 0.0],
            [1.4, 0.2, 0.0],
        ];
        let out = voxel_down_sample(&pts, 1.0);
        assert_eq!(out.len(), 2);
        assert!((out[0][0] - 0.2).abs() < 1e-12);
        assert!((out[1][0] - 1.0).abs() < 1e-12 && (out[1][1] - 0.1).abs() < 1e-12);
    }

    #[test]
    fn shifted_grids_score_as_their_offset_says() {
        let grid = |off: f64| -> Vec<[f64; 3]> {
            (0..400)
                .map(|i| [f64::from(i % 20) + off, f64::from(i / 20), 0.0])
                .collect()
        };
        let r = f1_points(&grid(0.0), &grid(0.0), 0.5).expect("valid");
        assert!(r.precision == 1.0 && r.recall == 1.0 && (r.f1 - 1.0).abs() < 1e-12);
        let r = f1_points(&grid(0.3), &grid(0.0), 0.25).expect("valid");
        assert_eq!((r.precision, r.recall, r.f1), (0.0, 0.0, 0.0));
        assert!(f1_points(&grid(0.0), &[], 0.5).is_err());
        assert!(f1_points(&grid(0.0), &grid(0.0), -1.0).is_err());
    }

    #[test]
    fn reproduces_the_tnt_toolbox_on_the_bunny_fixture() {
        let Some(dir) = scene::test_data::data_path(
            "reproduces_the_tnt_toolbox_on_the_bunny_fixture",
            "eval_fixture_bunny_mm",
        ) else {
            return;
        };
        let text = std::fs::read_to_string(dir.join("reference_tnt_prf.json")).expect("json");
        let reference: serde_json::Value = serde_json::from_str(&text).expect("json");
        let gt =
            mesh::io::read_points_ply(&dir.join("gt/Points/stl/stl001_total.ply")).expect("stl");
        let target: Vec<[f64; 3]> = gt.positions.iter().map(|p| p.map(f64::from)).collect();
        for file in ["bunny_decimated_mm", "bunny_decimated_noise0.5mm_mm"] {
            let mesh = mesh::io::read_mesh(&dir.join(format!("data/{file}.ply"))).expect("mesh");
            for (label, source) in [
                ("verts+face_centroids(2DGS)", F1Source::VerticesAndCentroids),
                ("verts_only(PGSR)", F1Source::Vertices),
            ] {
                for tau in [0.5, 1.0] {
                    let key = format!("{file} | {label} | tau={tau:.1}");
                    let want = &reference[&key];
                    let r = f1_mesh(&mesh, &target, tau, source).expect("valid");
                    for (name, got) in [
                        ("precision", r.precision),
                        ("recall", r.recall),
                        ("fscore", r.f1),
                    ] {
                        let w = want[name].as_f64().expect("reference number");
                        assert!((got - w).abs() < 0.01, "{key} {name}: {got} vs {w}");
                    }
                }
            }
        }
    }
}
