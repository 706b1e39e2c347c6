//! The DTU Chamfer protocol of the DTUeval-python script as 2DGS and PGSR run it
//! (`scripts/eval_dtu/eval.py --mode mesh`; ALGORITHM.md section 9), in millimetres:
//!
//! 1. sample the mesh: every vertex plus the per-triangle grid at `downsample_density` (0.2 mm);
//! 2. thin to that density: random order, keep a point and drop its neighbours within 0.2 mm
//!    (the script shuffles without a seed, so its results spread by ~3e-5; ours are seeded);
//! 3. keep the points inside the observation box `BB - patch <= p < BB + 2 patch` (the bounds
//!    rounded to f32, as the script casts `BB`), then those whose voxel
//!    `round_half_even((p - BB_min) / Res)` of `ObsMask` is set;
//! 4. accuracy: mean distance from the masked points to the STL cloud, over distances < max_dist;
//! 5. completeness: mean distance from the STL points above the plane (`P . [x, 1] > 0`) to the
//!    points of step 3 *before* the mask (the script uses the box only), over distances < max_dist;
//! 6. overall = the mean of the two.
//!
//! Ground truth layout (official DTU "SampleSet"): `Points/stl/stl{NNN}_total.ply`,
//! `ObsMask/ObsMask{N}_10.mat` (`ObsMask`, `BB`, `Res`), `ObsMask/Plane{N}.mat` (`P`).

use crate::error::EvalError;
use crate::mat::MatFile;
use crate::nn::{mean_below, nearest_distances};
use crate::sampling::{sample_dtu_grid, thin_by_radius, validate_mesh, validate_positions};
use mesh::Mesh;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Parameters of the DTU script (its defaults).
#[derive(Clone, Copy, Debug)]
pub struct DtuOptions {
    /// Sampling and thinning distance, mm (`--downsample_density`).
    pub downsample_density: f64,
    /// Margin around `BB`, mm (`--patch_size`): the box is `[BB_min - p, BB_max + 2 p)`.
    pub patch_size: f64,
    /// Distances at or above this are left out of the means, mm (`--max_dist`).
    pub max_dist: f64,
    /// Seed of the thinning shuffle.
    pub seed: u64,
    /// Refuse meshes whose sampling would exceed this many points (wrong units).
    pub max_points: usize,
}

impl Default for DtuOptions {
    fn default() -> Self {
        Self {
            downsample_density: 0.2,
            patch_size: 60.0,
            max_dist: 20.0,
            seed: 0,
            max_points: 200_000_000,
        }
    }
}

/// The ground truth of one DTU scan.
#[derive(Clone, Debug)]
pub struct DtuGroundTruth {
    /// The STL reference points, mm.
    pub stl: Vec<[f64; 3]>,
    /// Observation mask, column-major over `mask_dims` (MATLAB order), nonzero = observed.
    pub obs_mask: Vec<u8>,
    pub mask_dims: [usize; 3],
    /// Box (min, max) of the mask, mm.
    pub bb: [[f64; 3]; 2],
    /// Voxel size of the mask, mm.
    pub res: f64,
    /// Ground plane `P`: a point x is above it when `P . [x, 1] > 0`.
    pub plane: [f64; 4],
}

/// DTU scores with the point counts behind them.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct DtuReport {
    /// Mean distance from the masked prediction samples to the STL points, mm.
    pub accuracy: f64,
    /// Mean distance from the STL points above the plane to the prediction samples, mm.
    pub completeness: f64,
    pub overall: f64,
    pub points_sampled: usize,
    pub points_thinned: usize,
    pub points_in_box: usize,
    pub points_observed: usize,
    pub gt_points_above_plane: usize,
}

/// Paths of the three ground-truth files of scan `scan` under `dir`.
pub fn dtu_paths(dir: &Path, scan: u32) -> [PathBuf; 3] {
    [
        dir.join(format!("Points/stl/stl{scan:03}_total.ply")),
        dir.join(format!("ObsMask/ObsMask{scan}_10.mat")),
        dir.join(format!("ObsMask/Plane{scan}.mat")),
    ]
}

impl DtuGroundTruth {
    /// Loads scan `scan` from a folder in the official DTU evaluation layout.
    pub fn load(dir: &Path, scan: u32) -> Result<Self, EvalError> {
        let [stl_path, mask_path, plane_path] = dtu_paths(dir, scan);
        for p in [&stl_path, &mask_path, &plane_path] {
            if !p.is_file() {
                return Err(EvalError::File {
                    path: p.clone(),
                    reason: format!(
                        "missing: the DTU ground truth of scan {scan} needs \
                         Points/stl/stl{scan:03}_total.ply, ObsMask/ObsMask{scan}_10.mat and \
                         ObsMask/Plane{scan}.mat under {}",
                        dir.display()
                    ),
                });
            }
        }
        let ply = scene::ply::read_ply(&stl_path)?;
        let [x, y, z] = ["x", "y", "z"].map(|c| ply.column_f64("vertex", c));
        let (x, y, z) = (x?, y?, z?);
        let stl: Vec<[f64; 3]> = (0..x.len()).map(|i| [x[i], y[i], z[i]]).collect();
        validate_positions(&stl, &stl_path.display().to_string())?;

        let obs = MatFile::read(&mask_path)?;
        let (dims, obs_mask) = obs.u8_array("ObsMask")?;
        let mask_dims: [usize; 3] = match dims.as_slice() {
            [a, b, c] => [*a, *b, *c],
            [a, b] => [*a, *b, 1],
            _ => {
                return Err(EvalError::File {
                    path: mask_path,
                    reason: format!("ObsMask must be a 3D array, found dims {dims:?}"),
                })
            }
        };
        let bb = obs.f64_values("BB", 6)?;
        let res = obs.f64_values("Res", 1)?[0];
        if res.is_nan() || res <= 0.0 {
            return Err(EvalError::File {
                path: mask_path,
                reason: format!("Res must be positive, found {res}"),
            });
        }
        let p = MatFile::read(&plane_path)?.f64_values("P", 4)?;
        Ok(Self {
            stl,
            obs_mask,
            mask_dims,
            // BB is 2x3 column-major: rows are (min, max).
            bb: [[bb[0], bb[2], bb[4]], [bb[1], bb[3], bb[5]]],
            res,
            plane: [p[0], p[1], p[2], p[3]],
        })
    }

    /// Whether the mask voxel of `p` (a point inside the box) is observed.
    fn observed(&self, p: &[f64; 3]) -> bool {
        let bb_min = self.bb[0].map(|v| f64::from(v as f32));
        let mut index = 0usize;
        for axis in (0..3).rev() {
            let g = ((p[axis] - bb_min[axis]) / self.res).round_ties_even();
            if !(g >= 0.0 && g < self.mask_dims[axis] as f64) {
                return false;
            }
            index = index * self.mask_dims[axis] + g as usize;
        }
        self.obs_mask[index] != 0
    }
}

/// The DTU protocol on a mesh in millimetres.
pub fn evaluate_dtu(
    mesh: &Mesh,
    gt: &DtuGroundTruth,
    options: &DtuOptions,
) -> Result<DtuReport, EvalError> {
    validate_mesh(mesh, "predicted mesh")?;
    let points = sample_dtu_grid(mesh, options.downsample_density, options.max_points)?;
    evaluate_dtu_points(&points, gt, options)
}

/// The DTU protocol from step 2 on, for an already sampled point set (the script's `pcd` mode).
pub fn evaluate_dtu_points(
    points: &[[f64; 3]],
    gt: &DtuGroundTruth,
    options: &DtuOptions,
) -> Result<DtuReport, EvalError> {
    validate_positions(points, "predicted points")?;
    let thinned = thin_by_radius(points, options.downsample_density, options.seed);
    let patch = options.patch_size as f32;
    let lo = gt.bb[0].map(|v| f64::from(v as f32 - patch));
    let hi = gt.bb[1].map(|v| f64::from(v as f32 + 2.0 * patch));
    let in_box: Vec<[f64; 3]> = thinned
        .iter()
        .filter(|p| (0..3).all(|k| p[k] >= lo[k] && p[k] < hi[k]))
        .copied()
        .collect();
    let observed: Vec<[f64; 3]> = in_box.iter().filter(|p| gt.observed(p)).copied().collect();
    let nothing = |what: &str| EvalError::BadInput {
        what: "DTU evaluation".to_string(),
        reason: format!("{what}; is the mesh in the scan's frame and in millimetres?"),
    };
    if observed.is_empty() {
        return Err(nothing("no sampled point lies in the observed region"));
    }
    let above: Vec<[f64; 3]> = gt
        .stl
        .iter()
        .filter(|x| {
            let p = gt.plane;
            p[0] * x[0] + p[1] * x[1] + p[2] * x[2] + p[3] > 0.0
        })
        .copied()
        .collect();
    let accuracy = mean_below(&nearest_distances(&gt.stl, &observed), options.max_dist)
        .ok_or_else(|| nothing("no sampled point lies within max_dist of the ground truth"))?;
    let completeness = if above.is_empty() {
        return Err(nothing("no ground-truth point lies above the plane"));
    } else {
        mean_below(&nearest_distances(&in_box, &above), options.max_dist)
            .ok_or_else(|| nothing("no ground-truth point lies within max_dist of the samples"))?
    };
    Ok(DtuReport {
        accuracy,
        completeness,
        overall: 0.5 * (accuracy + completeness),
        points_sampled: points.len(),
        points_thinned: thinned.len(),
        points_in_box: in_box.len(),
        points_observed: observed.len(),
        gt_points_above_plane: above.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(test: &str) -> Option<PathBuf> {
        scene::test_data::data_path(test, "eval_fixture_bunny_mm")
    }

    #[test]
    fn reproduces_the_reference_script_on_the_bunny_fixture() {
        let Some(dir) = fixture("reproduces_the_reference_script_on_the_bunny_fixture") else {
            return;
        };
        let gt = DtuGroundTruth::load(&dir.join("gt"), 1).expect("fixture gt");
        assert_eq!(gt.stl.len(), 148_401);
        // (file, accuracy, completeness, overall) from reference_dtu_chamfer.json.
        let cases = [
            ("bunny_decimated_mm.ply", 0.32279, 0.19766, 0.26024),
            (
                "bunny_decimated_noise0.5mm_mm.ply",
                0.44564,
                0.34253,
                0.39409,
            ),
        ];
        for (file, acc, comp, overall) in cases {
            let mesh = mesh::io::read_mesh(&dir.join("data").join(file)).expect("fixture mesh");
            let r = evaluate_dtu(&mesh, &gt, &DtuOptions::default()).expect("evaluates");
            eprintln!("{file}: {r:?}");
            assert!((r.accuracy - acc).abs() < 0.003, "{file}: {r:?}");
            assert!((r.completeness - comp).abs() < 0.003, "{file}: {r:?}");
            assert!((r.overall - overall).abs() < 0.003, "{file}: {r:?}");
        }
    }

    #[test]
    fn missing_ground_truth_files_are_named() {
        let dir = tempfile::tempdir().expect("tempdir");
        let e = DtuGroundTruth::load(dir.path(), 24).expect_err("empty dir");
        let msg = e.to_string();
        assert!(
            msg.contains("stl024_total.ply") && msg.contains("missing"),
            "{msg}"
        );
    }
}
