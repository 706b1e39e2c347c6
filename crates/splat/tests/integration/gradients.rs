//! Finite-difference checks (f64) of the renderer backward for every input (means, quaternions,
//! log-scales, opacity logits, SH) and every output (rgb, alpha, normal, distance, plane depth),
//! and of `depth_normal_backward`, on small random scenes in a smooth regime: 20 surfels of
//! opacity 0.1-0.5 (alpha far from the 0.99 clamp, T far from 1e-4), SH colours far from the
//! clamp at 0, central differences with h = 1e-6 (too small to flip a 1/255 or tile decision).

use crate::common;

use scene::rng::SplitMix64;
use splat::{
    depth_normal, depth_normal_backward, render_backward_params, render_params, CameraF,
    RenderGrads, RenderOutput, RenderSettings, RenderState, SurfelBuffers, SH_COEFFS,
};

fn random_scene(seed: u64, n: usize) -> SurfelBuffers<f64> {
    let mut rng = SplitMix64::new(seed);
    let mut s = SurfelBuffers::default();
    for _ in 0..n {
        s.means.push([0, 1, 2].map(|_| rng.range(-0.6, 0.6)));
        s.rotations.push([0, 1, 2, 3].map(|_| rng.range(-1.0, 1.0)));
        let thin = (rng.next_u64() % 3) as usize;
        s.log_scales.push([0, 1, 2].map(|k| {
            if k == thin {
                rng.range(-4.5, -3.5)
            } else {
                rng.range(-2.6, -1.8)
            }
        }));
        let o: f64 = rng.range(0.1, 0.5);
        s.opacity_logits.push((o / (1.0 - o)).ln());
        for k in 0..SH_COEFFS {
            let amp = if k == 0 { 1.0 } else { 0.15 };
            s.sh.push([0, 1, 2].map(|_| rng.range(-amp, amp)));
        }
    }
    s
}

/// Which output the scalar loss reads.
#[derive(Clone, Copy, Debug)]
enum Out {
    Rgb,
    Alpha,
    Normal,
    Distance,
    Depth,
}

fn weights(seed: u64, n: usize) -> Vec<f64> {
    let mut rng = SplitMix64::new(seed);
    (0..n).map(|_| rng.range(-1.0, 1.0)).collect()
}

fn loss(o: &RenderOutput<f64>, which: Out, w3: &[f64], w1: &[f64]) -> f64 {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    match which {
        Out::Rgb => dot(&o.rgb, w3),
        Out::Alpha => dot(&o.alpha, w1),
        Out::Normal => dot(&o.normal, w3),
        Out::Distance => dot(&o.distance, w1),
        Out::Depth => dot(&o.depth, w1),
    }
}

/// Compares analytic and numeric derivatives of one parameter group: each entry must agree within
/// 1e-4 relative to max(|fd|, 1e-2 x the group's largest |fd|).
fn compare(group: &str, which: Out, analytic: &[f64], numeric: &[f64]) {
    let top = numeric.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(
        top > 1e-6,
        "{group}/{which:?}: gradient is identically ~0, the test checks nothing"
    );
    for (k, (a, f)) in analytic.iter().zip(numeric).enumerate() {
        let scale = f.abs().max(1e-2 * top);
        assert!(
            (a - f).abs() <= 1e-4 * scale,
            "{group}/{which:?} entry {k}: analytic {a:.9e} vs fd {f:.9e}"
        );
    }
}

#[test]
fn render_backward_matches_finite_differences_for_every_input_and_output() {
    check_every_input_and_output(false);
}

#[test]
fn compensated_opacity_backward_matches_finite_differences() {
    check_every_input_and_output(true);
}

fn check_every_input_and_output(opacity_compensation: bool) {
    let cam = common::look_at(
        glam::DVec3::new(2.2, -2.0, 1.4),
        glam::DVec3::ZERO,
        32,
        32,
        38.0,
    );
    let camf = CameraF::<f64>::new(&cam);
    let settings = RenderSettings {
        background: [0.3, 0.6, 0.9],
        sh_degree: 3,
        near: 0.2,
        // Not the default: forward and backward must apply the same one.
        dilation: 0.25,
        opacity_compensation,
    };
    let scene = random_scene(7, 20);
    let n_pix = 32 * 32;
    let w3 = weights(11, 3 * n_pix);
    let w1 = weights(12, n_pix);
    let mut state = RenderState::<f64>::default();
    let base = render_params(scene.params(), &camf, &settings, &mut state).expect("render");
    assert!(
        base.alpha.iter().any(|&a| a > 0.3),
        "the scene must cover the view"
    );
    if opacity_compensation {
        let plain = RenderSettings {
            opacity_compensation: false,
            ..settings
        };
        let without = render_params(scene.params(), &camf, &plain, &mut state).expect("render");
        let (a, b): (f64, f64) = (base.alpha.iter().sum(), without.alpha.iter().sum());
        assert!(a < 0.95 * b, "compensation must lower opacity: {a} vs {b}");
    }
    let h = 1e-6;
    for which in [Out::Rgb, Out::Alpha, Out::Normal, Out::Distance, Out::Depth] {
        let mut grads = RenderGrads::default();
        match which {
            Out::Rgb => grads.d_rgb = &w3,
            Out::Alpha => grads.d_alpha = &w1,
            Out::Normal => grads.d_normal = &w3,
            Out::Distance => grads.d_distance = &w1,
            Out::Depth => grads.d_depth = &w1,
        }
        render_params(scene.params(), &camf, &settings, &mut state).expect("render");
        let g = render_backward_params(scene.params(), &camf, &settings, &mut state, &grads)
            .expect("backward");
        let mut scratch = RenderState::<f64>::default();
        let mut fd = |edit: &dyn Fn(&mut SurfelBuffers<f64>, f64)| {
            let mut p = scene.clone();
            edit(&mut p, h);
            let lp = loss(
                &render_params(p.params(), &camf, &settings, &mut scratch).expect("render"),
                which,
                &w3,
                &w1,
            );
            let mut m = scene.clone();
            edit(&mut m, -h);
            let lm = loss(
                &render_params(m.params(), &camf, &settings, &mut scratch).expect("render"),
                which,
                &w3,
                &w1,
            );
            (lp - lm) / (2.0 * h)
        };
        let n = scene.means.len();
        let mut num = Vec::new();
        for i in 0..n {
            for k in 0..3 {
                num.push(fd(&|s, d| s.means[i][k] += d));
            }
        }
        compare("means", which, &g.means.concat(), &num);
        num.clear();
        for i in 0..n {
            for k in 0..4 {
                num.push(fd(&|s, d| s.rotations[i][k] += d));
            }
        }
        compare("rotations", which, &g.rotations.concat(), &num);
        num.clear();
        for i in 0..n {
            for k in 0..3 {
                num.push(fd(&|s, d| s.log_scales[i][k] += d));
            }
        }
        compare("log_scales", which, &g.log_scales.concat(), &num);
        num.clear();
        for i in 0..n {
            num.push(fd(&|s, d| s.opacity_logits[i] += d));
        }
        compare("opacity_logits", which, &g.opacity_logits, &num);
        if matches!(which, Out::Rgb) {
            num.clear();
            for j in 0..n * SH_COEFFS {
                for c in 0..3 {
                    num.push(fd(&|s, d| s.sh[j][c] += d));
                }
            }
            compare("sh", which, &g.sh.concat(), &num);
        } else {
            assert!(
                g.sh.iter().flatten().all(|&v| v == 0.0),
                "only colour reaches SH"
            );
        }
    }
}

/// The 12 x 9 camera of the depth-normal checks.
fn depth_normal_camera() -> CameraF<f64> {
    let cam = common::look_at(
        glam::DVec3::new(0.0, -3.0, 0.5),
        glam::DVec3::ZERO,
        12,
        9,
        10.0,
    );
    CameraF::<f64>::new(&cam)
}

#[test]
fn depth_normal_backward_matches_finite_differences() {
    let camf = depth_normal_camera();
    let mut rng = SplitMix64::new(3);
    let depth: Vec<f64> = (0..12 * 9)
        .map(|p| 2.0 + 0.1 * (p % 12) as f64 + rng.range(-0.05, 0.05))
        .collect();
    let w = weights(5, 3 * 12 * 9);
    let l = |d: &[f64]| {
        depth_normal(d, &camf)
            .expect("dn")
            .iter()
            .zip(&w)
            .map(|(a, b)| a * b)
            .sum::<f64>()
    };
    let g = depth_normal_backward(&depth, &camf, &w).expect("backward");
    let h = 1e-6;
    let num: Vec<f64> = (0..depth.len())
        .map(|p| {
            let mut a = depth.clone();
            a[p] += h;
            let mut b = depth.clone();
            b[p] -= h;
            (l(&a) - l(&b)) / (2.0 * h)
        })
        .collect();
    compare("depth", Out::Depth, &g, &num);
}

#[test]
fn depth_normal_into_reused_buffers_give_the_fresh_result() {
    let camf = depth_normal_camera();
    let mut rng = SplitMix64::new(4);
    let depth: Vec<f64> = (0..12 * 9).map(|_| rng.range(1.5, 2.5)).collect();
    let w = weights(6, 3 * 12 * 9);
    // Buffers left dirty (NaN, a longer length) by an earlier call must not leak into the
    // border pixels, which the kernels do not compute.
    let mut normal = vec![f64::NAN; 400];
    let mut dab = vec![[[f64::NAN; 3]; 2]; 200];
    let mut grad = vec![f64::NAN; 7];
    splat::depth_normal_into(&depth, &camf, &mut normal).expect("dn");
    splat::depth_normal_backward_into(&depth, &camf, &w, &mut dab, &mut grad).expect("backward");
    let fresh = depth_normal(&depth, &camf).expect("dn");
    let fresh_grad = depth_normal_backward(&depth, &camf, &w).expect("backward");
    assert_eq!(normal.len(), fresh.len());
    assert!(normal
        .iter()
        .zip(&fresh)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    assert_eq!(grad.len(), fresh_grad.len());
    assert!(grad
        .iter()
        .zip(&fresh_grad)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
}
