//! The renderer against the independent float64 reference (shared/data/reference_fixtures/render):
//! 600 splats of SH degree 3, four 80x64 views, white background; depth with the rays through the
//! pixel centres (`view*_depth_consistent_rays.npy`).

use crate::common;

use scene::test_data::data_path;
use splat::{render, RenderSettings, RenderState};

#[test]
fn matches_the_reference_fixture() {
    let Some(dir) = data_path("matches_the_reference_fixture", "reference_fixtures/render") else {
        return;
    };
    let surfels = splat::ply::read_surfels(&dir.join("splats.ply")).expect("fixture ply");
    assert_eq!(surfels.count(), 600);
    let settings = RenderSettings {
        background: [1.0; 3],
        sh_degree: 3,
        near: 0.2,
        dilation: 0.3,
        opacity_compensation: false,
    };
    let mut state = RenderState::default();
    for (k, cam) in common::fixture_cameras(&dir).iter().enumerate() {
        let out = render(&surfels, cam, &settings, &mut state).expect("render");
        let n_pix = out.width * out.height;
        for (name, ours, file) in [
            ("rgb", &out.rgb, "rgb"),
            ("alpha", &out.alpha, "alpha"),
            ("normal", &out.normal, "normal"),
            ("distance", &out.distance, "distance"),
            ("depth", &out.depth, "depth_consistent_rays"),
        ] {
            let (shape, reference) = common::read_npy_f32(&dir.join(format!("view{k}_{file}.npy")));
            assert_eq!(shape[0] * shape[1], n_pix, "{name} shape {shape:?}");
            assert_eq!(reference.len(), ours.len(), "{name}");
            let channels = ours.len() / n_pix;
            // Per pixel, the largest channel error; a threshold decision (1/255, 0.99, T cut-off)
            // flipped by f32 rounding can change a few pixels, so allow 0.2% of the pixels (the f32 render agrees to ~5e-5 everywhere today).
            let mut bad = 0;
            let mut worst = 0.0f32;
            for p in 0..n_pix {
                let e = (0..channels)
                    .map(|c| (ours[p * channels + c] - reference[p * channels + c]).abs())
                    .fold(0.0f32, f32::max);
                // Depth is D / (N . r): relative error.
                let scale = if name == "depth" {
                    reference[p * channels].abs().max(1.0)
                } else {
                    1.0
                };
                let e = e / scale;
                worst = worst.max(e);
                if e > 1e-4 {
                    bad += 1;
                }
            }
            eprintln!("view {k} {name}: {bad} of {n_pix} pixels off by > 1e-4 (worst {worst:.2e})");
            assert!(
                bad * 500 <= n_pix,
                "view {k} {name}: {bad} pixels differ (worst {worst})"
            );
        }
    }
}
