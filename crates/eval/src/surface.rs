//! The chamfer protocol's full report: what a quality table needs from one prediction and one
//! ground-truth mesh, computed from one set of uniform surface samples per mesh.
//!
//! - Chamfer accuracy / completeness / overall, identical to [`crate::chamfer`] (same samples);
//! - precision / recall / F-score at a threshold tau from those same samples and nearest
//!   distances (no voxel downsampling, unlike the TNT protocol in [`crate::f1`]);
//! - the signed bias: where the prediction sits relative to a closed ground truth (negative:
//!   inside), from the exact signed distance of every prediction sample to the ground-truth
//!   surface ([`crate::signed`]). An unsigned Chamfer cannot tell a shrunken reconstruction
//!   from an inflated one; this does.
//!
//! [`surface_report_observed`] restricts the ground-truth samples of completeness and recall to
//! those a set of cameras observes ([`crate::visibility`]), as DTU's observation masks do: a
//! reconstruction is not asked for what no view showed. Accuracy, precision and the signed bias
//! still use every prediction sample against every ground-truth sample, so a floater in an
//! unobserved region still costs accuracy.

use crate::chamfer::DistanceReport;
use crate::error::EvalError;
use crate::nn::nearest_distances;
use crate::sampling::{sample_surface_uniform, validate_mesh};
use crate::signed::{SignedSurface, Unsignable};
use crate::visibility::Observers;
use mesh::Mesh;
use serde::Serialize;

/// How [`surface_report`] samples and what it adds to the Chamfer distance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SurfaceOptions {
    /// Uniform samples per mesh.
    pub samples: usize,
    pub seed: u64,
    /// Distance threshold tau of precision / recall / F; `None` skips them.
    pub threshold: Option<f64>,
    /// The signed bias's band: samples with `|d| <= band_factor * median |d|` (at least 1, so
    /// the band holds at least half of the samples).
    pub band_factor: f64,
}

impl Default for SurfaceOptions {
    fn default() -> Self {
        Self {
            samples: 100_000,
            seed: 0,
            threshold: None,
            band_factor: 5.0,
        }
    }
}

/// Everything [`surface_report`] measures. Serialises with the Chamfer keys at the top level.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SurfaceReport {
    /// `accuracy`, `completeness`, `overall`, as [`crate::chamfer`] reports them (completeness
    /// over the observed ground-truth samples only, from [`surface_report_observed`]).
    #[serde(flatten)]
    pub chamfer: DistanceReport,
    /// Uniform samples taken on each mesh.
    pub samples: usize,
    /// Precision / recall / F at tau; `None` when no threshold was asked for.
    pub f1: Option<SampleF1>,
    /// `None` when the ground truth has no inside (see `signed_bias_note`).
    pub signed_bias: Option<SignedBias>,
    /// Why `signed_bias` is missing, or that the ground truth's orientation was flipped.
    pub signed_bias_note: Option<String>,
    /// Share of the ground-truth samples the observers see, the ones completeness and recall
    /// use ([`surface_report_observed`]); `None` when every sample counts ([`surface_report`]).
    pub observed_fraction: Option<f64>,
}

/// Precision, recall and F-score at `tau` from the Chamfer samples. Distances are sample to
/// sample, so they exceed the surface distance by about the sample spacing
/// `sqrt(area / samples)`: keep that well below tau (the default 100k samples on a unit-sized
/// object: about 0.005), or precision and recall read low.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SampleF1 {
    pub tau: f64,
    /// Share of prediction samples closer than tau to a ground-truth sample.
    pub precision: f64,
    /// Share of ground-truth samples (the observed ones, from [`surface_report_observed`])
    /// closer than tau to a prediction sample.
    pub recall: f64,
    /// `2 P R / (P + R)`, 0 when both are 0.
    pub fscore: f64,
}

/// Signed distances `d` of the prediction's samples to the ground-truth surface (negative:
/// inside the ground truth), summarised.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SignedBias {
    /// Median of `d`: the headline number (negative: the prediction sits inside).
    pub median: f64,
    pub mean: f64,
    /// Mean of `|d|` (the accuracy against the exact surface rather than its samples).
    pub mean_abs: f64,
    pub median_abs: f64,
    /// Share of samples with `d < 0`.
    pub inside_fraction: f64,
    /// Median of `d` over the samples with `|d| <= band`: robust to floaters.
    pub band_median: f64,
    /// `band_factor * median_abs`.
    pub band: f64,
    /// Share of the samples within the band.
    pub band_fraction: f64,
    /// The ground truth was inward-oriented; its normals were flipped so negative still means
    /// inside.
    pub gt_flipped: bool,
}

/// Chamfer distance, F at `options.threshold` and signed bias of `pred` against `gt`.
pub fn surface_report(
    pred: &Mesh,
    gt: &Mesh,
    options: &SurfaceOptions,
) -> Result<SurfaceReport, EvalError> {
    report(pred, gt, options, None)
}

/// As [`surface_report`], with completeness and recall over the ground-truth samples that
/// `observers` see (see [`crate::visibility`]); the same samples and seeds, so accuracy,
/// precision and the signed bias equal [`surface_report`]'s. Fails with
/// [`EvalError::NoPoints`] when no camera sees any ground-truth sample (a scene in another
/// frame, most likely).
pub fn surface_report_observed(
    pred: &Mesh,
    gt: &Mesh,
    options: &SurfaceOptions,
    observers: &Observers,
) -> Result<SurfaceReport, EvalError> {
    report(pred, gt, options, Some(observers))
}

fn report(
    pred: &Mesh,
    gt: &Mesh,
    options: &SurfaceOptions,
    observers: Option<&Observers>,
) -> Result<SurfaceReport, EvalError> {
    let _span = tracing::trace_span!("surface_report").entered();
    validate_mesh(pred, "predicted mesh")?;
    validate_mesh(gt, "ground-truth mesh")?;
    validate_options(options)?;
    let p = sample_surface_uniform(pred, options.samples, options.seed);
    let g = sample_surface_uniform(
        gt,
        options.samples,
        options.seed ^ crate::chamfer::GT_SAMPLE_STREAM,
    );
    let pred_to_gt = nearest_distances(&g, &p);
    let (gt_to_pred, observed_fraction) = match observers {
        None => (nearest_distances(&p, &g), None),
        Some(observers) => {
            let seen = observers.observed(gt, &g)?;
            let observed: Vec<[f64; 3]> = g
                .iter()
                .zip(&seen)
                .filter_map(|(&x, &s)| s.then_some(x))
                .collect();
            if observed.is_empty() {
                return Err(EvalError::NoPoints {
                    what: format!(
                        "ground-truth samples observed by the {} camera(s)",
                        observers.cameras().len()
                    ),
                });
            }
            let fraction = observed.len() as f64 / g.len() as f64;
            (nearest_distances(&p, &observed), Some(fraction))
        }
    };
    let (signed_bias, signed_bias_note) = match SignedSurface::new(gt) {
        Ok(surface) => {
            let d =
                tracing::trace_span!("signed_distances").in_scope(|| surface.signed_distances(&p));
            let note = surface.flipped().then(|| {
                "the ground truth is inward-oriented (negative signed volume): its normals were \
                 flipped, so negative still means inside"
                    .to_string()
            });
            (
                Some(SignedBias::new(d, options.band_factor, surface.flipped())),
                note,
            )
        }
        Err(Unsignable::Invalid(e)) => return Err(e),
        Err(why) => (None, Some(why.to_string())),
    };
    Ok(SurfaceReport {
        chamfer: crate::chamfer::distance_report(&pred_to_gt, &gt_to_pred),
        samples: options.samples,
        f1: options
            .threshold
            .map(|tau| SampleF1::new(&pred_to_gt, &gt_to_pred, tau)),
        signed_bias,
        signed_bias_note,
        observed_fraction,
    })
}

fn validate_options(options: &SurfaceOptions) -> Result<(), EvalError> {
    let bad = |reason: String| {
        Err(EvalError::BadInput {
            what: "chamfer".to_string(),
            reason,
        })
    };
    if options.samples == 0 {
        return bad("the number of samples must be positive".to_string());
    }
    if let Some(tau) = options.threshold {
        if !(tau > 0.0 && tau.is_finite()) {
            return bad(format!("the threshold must be positive, got {tau}"));
        }
    }
    if !(options.band_factor >= 1.0 && options.band_factor.is_finite()) {
        return bad(format!(
            "the band factor must be at least 1, got {}",
            options.band_factor
        ));
    }
    Ok(())
}

impl SampleF1 {
    /// From the nearest distances both ways; "within tau" is `d < tau`, as in [`crate::f1`].
    fn new(pred_to_gt: &[f64], gt_to_pred: &[f64], tau: f64) -> Self {
        let share = |d: &[f64]| d.iter().filter(|&&d| d < tau).count() as f64 / d.len() as f64;
        let (precision, recall) = (share(pred_to_gt), share(gt_to_pred));
        let fscore = if precision + recall > 0.0 {
            2.0 * precision * recall / (precision + recall)
        } else {
            0.0
        };
        Self {
            tau,
            precision,
            recall,
            fscore,
        }
    }
}

impl SignedBias {
    /// Summarises non-empty signed distances `d`.
    fn new(mut d: Vec<f64>, band_factor: f64, gt_flipped: bool) -> Self {
        let n = d.len() as f64;
        let mean = d.iter().sum::<f64>() / n;
        let mean_abs = d.iter().map(|x| x.abs()).sum::<f64>() / n;
        let inside_fraction = d.iter().filter(|&&x| x < 0.0).count() as f64 / n;
        let mut abs: Vec<f64> = d.iter().map(|x| x.abs()).collect();
        let median_abs = median(&mut abs);
        let band = band_factor * median_abs;
        // `<=`, so that a band of width 0 (a prediction exactly on the ground truth) is not empty.
        let mut within: Vec<f64> = d.iter().copied().filter(|x| x.abs() <= band).collect();
        let band_fraction = within.len() as f64 / n;
        let band_median = median(&mut within);
        Self {
            median: median(&mut d),
            mean,
            mean_abs,
            median_abs,
            inside_fraction,
            band_median,
            band,
            band_fraction,
            gt_flipped,
        }
    }
}

/// Median (the mean of the two middle values for an even count; NaN for none). Reorders.
fn median(values: &mut [f64]) -> f64 {
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    let (lower, upper, _) = values.select_nth_unstable_by(n / 2, f64::total_cmp);
    let upper = *upper;
    if n % 2 == 1 {
        return upper;
    }
    let below = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    0.5 * (below + upper)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signed::tests::{cube, inverted};
    use crate::synth::shapes::icosphere;
    use crate::visibility::tests::looking_at_origin;
    use crate::visibility::Observers;
    use crate::ChamferOptions;

    fn scaled(m: &Mesh, s: f32, offset: [f32; 3]) -> Mesh {
        let mut m = m.clone();
        for p in &mut m.positions {
            *p = std::array::from_fn(|k| p[k] * s + offset[k]);
        }
        m
    }

    fn options(samples: usize, threshold: Option<f64>) -> SurfaceOptions {
        SurfaceOptions {
            samples,
            seed: 3,
            threshold,
            ..SurfaceOptions::default()
        }
    }

    #[test]
    fn median_handles_odd_even_and_empty() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&mut []).is_nan());
    }

    #[test]
    fn spheres_scaled_by_0_99_and_1_01_sit_a_hundredth_inside_and_outside() {
        let gt = icosphere(4);
        // Every GT face plane lies at a distance h in [h_min, 1] from the centre. Scaling the same
        // polyhedron by s moves each point s x (x on the GT) to a signed distance between
        // (s - 1) h_min and (s - 1) from the GT (convexity: for s < 1 the nearest plane is at
        // least (1 - s) h_min away and face f's own plane is (1 - s) h_f away; for s > 1 the
        // distance is at least (s - 1) h_f and at most |s x - x| <= s - 1). So every summary
        // lies in that interval, up to f32 vertex rounding (1e-6 is generous).
        let h_min = gt
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] =
                    t.map(|i| glam::DVec3::from_array(gt.positions[i as usize].map(f64::from)));
                (b - a).cross(c - a).normalize().dot(a)
            })
            .fold(1.0, f64::min);
        assert!(h_min > 0.99 && h_min < 1.0, "{h_min}");
        for (s, inside) in [(0.99f32, 1.0), (1.01, 0.0)] {
            let pred = scaled(&gt, s, [0.0; 3]);
            let r = surface_report(&pred, &gt, &options(20_000, None)).expect("valid");
            assert!(r.f1.is_none() && r.signed_bias_note.is_none(), "{r:?}");
            let b = r.signed_bias.expect("the sphere is closed");
            let gap = f64::from(s) - 1.0;
            let (lo, hi) = if gap < 0.0 {
                (gap, gap * h_min)
            } else {
                (gap * h_min, gap)
            };
            for x in [b.median, b.mean, b.band_median] {
                assert!(
                    x > lo - 1e-6 && x < hi + 1e-6,
                    "{s}: {x} not in [{lo}, {hi}]"
                );
            }
            assert!((b.mean_abs - gap.abs()).abs() < 1e-4, "{b:?}");
            assert_eq!(b.inside_fraction, inside, "{b:?}");
            assert_eq!(b.band_fraction, 1.0, "{b:?}");
            assert!(!b.gt_flipped);
        }
    }

    #[test]
    fn a_cube_against_itself_has_no_bias_and_full_f1_and_the_chamfer_keys_of_chamfer() {
        let c = cube();
        // Independent samples of one surface: a Poisson process of density n / area, so a
        // sample has no other within tau with probability exp(-pi n tau^2 / area) = e^-26 here.
        let r = surface_report(&c, &c, &options(20_000, Some(0.05))).expect("valid");
        let f1 = r.f1.expect("threshold given");
        assert_eq!((f1.precision, f1.recall, f1.fscore), (1.0, 1.0, 1.0));
        let b = r.signed_bias.expect("closed");
        assert!(b.median.abs() < 1e-9 && b.mean_abs < 1e-9, "{b:?}");
        let reference = crate::chamfer(
            &c,
            &c,
            &ChamferOptions {
                samples: 20_000,
                seed: 3,
            },
        )
        .expect("valid");
        assert_eq!(r.chamfer, reference);
        let json = serde_json::to_value(&r).expect("serialises");
        for key in [
            "accuracy",
            "completeness",
            "overall",
            "samples",
            "f1",
            "signed_bias",
        ] {
            assert!(json.get(key).is_some(), "{key} missing from {json}");
        }
        assert!(json["signed_bias_note"].is_null());
        assert!(json["observed_fraction"].is_null(), "{json}");
    }

    #[test]
    fn an_inward_ground_truth_is_flipped_and_says_so() {
        let gt = inverted(&cube());
        let pred = scaled(&cube(), 0.9, [0.05; 3]);
        let r = surface_report(&pred, &gt, &options(5_000, None)).expect("valid");
        let b = r.signed_bias.expect("closed");
        // The shrunken cube's faces are 0.05 inside the unit cube's.
        assert!(b.gt_flipped && (b.median + 0.05).abs() < 1e-6, "{b:?}");
        assert_eq!(b.inside_fraction, 1.0);
        assert!(r
            .signed_bias_note
            .expect("note")
            .contains("inward-oriented"));
    }

    #[test]
    fn a_plane_shifted_by_d_scores_f1_as_nearest_neighbour_statistics_predict() {
        let square = crate::sampling::tests::unit_square();
        let d = 0.01;
        let n = 20_000;
        let pred = scaled(&square, 1.0, [0.0, 0.0, d as f32]);
        let at = |tau: f64| {
            let r = surface_report(&pred, &square, &options(n, Some(tau))).expect("valid");
            // The ground truth is open: no inside, and a note that says why.
            assert!(r.signed_bias.is_none());
            assert!(r
                .signed_bias_note
                .as_deref()
                .unwrap_or("")
                .contains("not closed"));
            r.f1.expect("threshold given")
        };
        // Every sample of one plane is at least d from every sample of the other.
        let below = at(0.99 * d);
        assert_eq!(
            (below.precision, below.recall, below.fscore),
            (0.0, 0.0, 0.0)
        );
        // A sample's nearest neighbour on the other plane is sqrt(d^2 + r^2) away, r the
        // in-plane nearest-neighbour distance of a Poisson process of density n:
        // P(r > x) = exp(-pi n x^2). So P(within tau) = 1 - exp(-pi n (tau^2 - d^2)):
        // 1/2 at tau^2 = d^2 + ln 2 / (pi n), and 1 - e^-19 at tau = 2d (edge effects of the
        // unit square, a strip of width ~r, shift the first by well under the 0.02 allowed).
        let tau_half = (d * d + std::f64::consts::LN_2 / (std::f64::consts::PI * n as f64)).sqrt();
        let half = at(tau_half);
        for x in [half.precision, half.recall, half.fscore] {
            assert!((x - 0.5).abs() < 0.02, "{half:?}");
        }
        let above = at(2.0 * d);
        assert!(above.precision > 0.999 && above.recall > 0.999, "{above:?}");
    }

    #[test]
    fn bad_options_and_meshes_are_errors_not_panics() {
        let c = cube();
        for o in [
            options(0, None),
            options(100, Some(-1.0)),
            options(100, Some(f64::NAN)),
            SurfaceOptions {
                band_factor: 0.5,
                ..options(100, None)
            },
        ] {
            assert!(matches!(
                surface_report(&c, &c, &o),
                Err(EvalError::BadInput { .. })
            ));
        }
        let mut empty = cube();
        empty.triangles.clear();
        let e = surface_report(&c, &empty, &options(100, None)).expect_err("no faces");
        assert!(e
            .to_string()
            .contains("ground-truth mesh: the mesh has no faces"));
    }

    /// One camera on +z at distance `d` looking at the origin with a 60 degree field of view:
    /// the unit sphere subtends a half-angle of asin(1 / d) (19.5 degrees at d = 3), well inside.
    fn one_camera_at(d: f64) -> Observers {
        Observers::new(vec![looking_at_origin([0.0, 0.0, d], 60.0, 64)]).expect("one camera")
    }

    /// Share of the area of `mesh` on faces whose outward normal side holds `eye`.
    fn front_facing_area_fraction(mesh: &Mesh, eye: glam::DVec3) -> f64 {
        let (mut front, mut all) = (0.0, 0.0);
        for t in &mesh.triangles {
            let [a, b, c] =
                t.map(|i| glam::DVec3::from_array(mesh.positions[i as usize].map(f64::from)));
            let n = (b - a).cross(c - a);
            let area = 0.5 * n.length();
            all += area;
            if n.dot(eye - a) > 0.0 {
                front += area;
            }
        }
        front / all
    }

    #[test]
    fn one_camera_at_distance_3_observes_a_third_of_the_unit_sphere() {
        // The cap a camera at distance d sees on the sphere is cos(theta) > 1/d, an area
        // fraction (1 - 1/d) / 2 = 1/3 at d = 3. The icosphere is convex and wholly in view, so
        // it sees exactly its faces that face the camera: `front` below, within 0.005 of 1/3
        // (faces are about 0.06 across, and straddling ones fall either way; it is 0.3358). The
        // observed samples are a binomial draw of that fraction (n = 40k: sigma = sqrt(2/9 / n)
        // = 0.0024); tolerance 5 sigma, plus 0.001 for samples on back faces that count as seen
        // because the ray enters the sphere within eps = 1e-4 x 2 sqrt(3) of them: only those
        // closer than eps to the silhouette, a strip of area < 2 pi eps, 2e-4 of the sphere.
        let gt = icosphere(4);
        let front = front_facing_area_fraction(&gt, glam::DVec3::new(0.0, 0.0, 3.0));
        assert!((front - 1.0 / 3.0).abs() < 0.005, "{front}");
        let n = 40_000;
        let r = surface_report_observed(&gt, &gt, &options(n, None), &one_camera_at(3.0))
            .expect("valid");
        let observed = r.observed_fraction.expect("cameras given");
        let sigma = (front * (1.0 - front) / n as f64).sqrt();
        assert!(
            (observed - front).abs() < 5.0 * sigma + 0.001,
            "observed {observed}, front-facing {front}"
        );
    }

    #[test]
    fn a_front_hemisphere_is_complete_where_the_camera_looks_and_accuracy_is_unchanged() {
        // The prediction is the z > 0 half of the ground-truth sphere. Seen from +z at distance
        // 3, the observed cap (z > 1/3) lies inside it, so completeness drops from the mean
        // distance of the back half to the rim (about 0.3 over all samples) to the sample
        // spacing, and recall at 0.05 from about a half to 1.
        let gt = icosphere(4);
        let mut pred = gt.clone();
        pred.triangles
            .retain(|t| t.iter().map(|&i| gt.positions[i as usize][2]).sum::<f32>() > 0.0);
        let o = options(20_000, Some(0.05));
        let all = surface_report(&pred, &gt, &o).expect("valid");
        let seen = surface_report_observed(&pred, &gt, &o, &one_camera_at(3.0)).expect("valid");
        assert!(all.observed_fraction.is_none());
        assert!(
            all.chamfer.completeness > 0.2 && seen.chamfer.completeness < 0.02,
            "{all:?}\n{seen:?}"
        );
        let (f_all, f_seen) = (all.f1.expect("tau"), seen.f1.expect("tau"));
        assert!(
            f_all.recall < 0.6 && f_seen.recall > 0.999,
            "{f_all:?} {f_seen:?}"
        );
        // Accuracy, precision and the signed bias use every prediction sample either way.
        assert_eq!(all.chamfer.accuracy, seen.chamfer.accuracy);
        assert_eq!(f_all.precision, f_seen.precision);
        assert_eq!(all.signed_bias, seen.signed_bias);
        let json = serde_json::to_value(&seen).expect("serialises");
        assert!(json["observed_fraction"].as_f64().is_some(), "{json}");
    }

    #[test]
    fn cameras_that_see_none_of_the_ground_truth_are_an_error() {
        let gt = icosphere(2);
        // The camera at -z that looks along +z at the sphere, moved to +z at 3: the sphere is
        // behind it.
        let mut away = looking_at_origin([0.0, 0.0, -3.0], 60.0, 16);
        away.translation = -(away.rotation * glam::DVec3::new(0.0, 0.0, 3.0));
        let observers = Observers::new(vec![away]).expect("one camera");
        let e = surface_report_observed(&gt, &gt, &options(1_000, None), &observers)
            .expect_err("nothing observed");
        assert!(matches!(e, EvalError::NoPoints { .. }), "{e}");
        assert!(e.to_string().contains("observed by the 1 camera"), "{e}");
    }
}
