//! Symmetric Chamfer distance between two meshes from uniform surface samples: accuracy (mean
//! distance from the prediction's samples to the ground truth's), completeness (the reverse) and
//! their mean. Samples come from a fixed seed, so a result is reproducible.

use crate::error::EvalError;
use crate::nn::{mean_below, nearest_distances};
use crate::sampling::{sample_surface_uniform, validate_mesh};
use mesh::Mesh;
use serde::Serialize;

/// Accuracy, completeness and their mean, in the meshes' units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DistanceReport {
    /// Mean distance from the prediction to the ground truth.
    pub accuracy: f64,
    /// Mean distance from the ground truth to the prediction.
    pub completeness: f64,
    /// `(accuracy + completeness) / 2`.
    pub overall: f64,
}

/// How the Chamfer protocol samples the surfaces.
#[derive(Clone, Copy, Debug)]
pub struct ChamferOptions {
    /// Samples per mesh.
    pub samples: usize,
    pub seed: u64,
}

impl Default for ChamferOptions {
    fn default() -> Self {
        Self {
            samples: 100_000,
            seed: 0,
        }
    }
}

/// XORed into the seed for the ground truth's samples, so the two meshes never share a stream.
pub const GT_SAMPLE_STREAM: u64 = 0x005E_ED0F_6700;

/// Chamfer distance between two point sets (both non-empty).
pub fn chamfer_points(pred: &[[f64; 3]], gt: &[[f64; 3]]) -> DistanceReport {
    distance_report(&nearest_distances(gt, pred), &nearest_distances(pred, gt))
}

/// The Chamfer means of the nearest distances prediction -> GT and GT -> prediction.
pub fn distance_report(pred_to_gt: &[f64], gt_to_pred: &[f64]) -> DistanceReport {
    let accuracy = mean_below(pred_to_gt, f64::INFINITY).unwrap_or(0.0);
    let completeness = mean_below(gt_to_pred, f64::INFINITY).unwrap_or(0.0);
    DistanceReport {
        accuracy,
        completeness,
        overall: 0.5 * (accuracy + completeness),
    }
}

/// Chamfer distance between the surfaces of `pred` and `gt`, `options.samples` uniform samples
/// on each (the ground truth's from a different stream of the same seed).
pub fn chamfer(
    pred: &Mesh,
    gt: &Mesh,
    options: &ChamferOptions,
) -> Result<DistanceReport, EvalError> {
    validate_mesh(pred, "predicted mesh")?;
    validate_mesh(gt, "ground-truth mesh")?;
    if options.samples == 0 {
        return Err(EvalError::BadInput {
            what: "chamfer".to_string(),
            reason: "the number of samples must be positive".to_string(),
        });
    }
    let p = sample_surface_uniform(pred, options.samples, options.seed);
    let g = sample_surface_uniform(gt, options.samples, options.seed ^ GT_SAMPLE_STREAM);
    Ok(chamfer_points(&p, &g))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(radius: f32, level: u32) -> Mesh {
        let mut m = crate::synth::shapes::icosphere(level);
        for p in &mut m.positions {
            *p = p.map(|c| c * radius);
        }
        m
    }

    #[test]
    fn concentric_spheres_are_their_radius_gap_apart() {
        let a = sphere(1.0, 5);
        let b = sphere(1.2, 5);
        let r = chamfer(
            &a,
            &b,
            &ChamferOptions {
                samples: 20_000,
                seed: 1,
            },
        )
        .expect("valid");
        // Distances between concentric spheres are 0.2 up to the tessellation error (~1e-3).
        assert!((r.accuracy - 0.2).abs() < 0.005, "{r:?}");
        assert!((r.completeness - 0.2).abs() < 0.005, "{r:?}");
        let same = chamfer(
            &a,
            &a,
            &ChamferOptions {
                samples: 20_000,
                seed: 1,
            },
        )
        .expect("valid");
        // Independent samples of one surface: the mean nearest-neighbour distance of a Poisson
        // process of density n / area is 1 / (2 sqrt(density)).
        let expected = 0.5 * (4.0 * std::f64::consts::PI / 20_000.0).sqrt();
        assert!(
            (same.overall / expected - 1.0).abs() < 0.05,
            "{same:?} vs {expected}"
        );
    }

    #[test]
    fn rejects_meshes_without_faces() {
        let mut empty = sphere(1.0, 1);
        empty.triangles.clear();
        let e = chamfer(&empty, &sphere(1.0, 1), &ChamferOptions::default()).expect_err("no faces");
        assert!(e
            .to_string()
            .contains("predicted mesh: the mesh has no faces"));
    }
}
