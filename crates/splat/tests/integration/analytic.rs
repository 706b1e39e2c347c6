//! Cases with known answers: a single isotropic Gaussian (peak, exact falloff, symmetry, and the
//! pixel convention shared with `scene::Camera`), a plane of surfels (exact depth and normal), an
//! empty view (background), two layers (plane depth blends them, median depth picks the one where
//! the transmittance crosses 0.5), reuse of a state, thread-count determinism, and typed errors.

use crate::common;

use glam::{DMat3, DVec3};
use scene::rng::SplitMix64;
use scene::Camera;
use splat::{
    depth_normal, render, render_backward, render_backward_into, CameraF, RenderError, RenderGrads,
    RenderSettings, RenderState, SurfelGrads, Surfels, SH_COEFFS,
};

fn axis_camera(w: u32, h: u32, f: f64) -> Camera {
    Camera::new(
        "axis",
        w,
        h,
        f,
        f,
        f64::from(w) / 2.0,
        f64::from(h) / 2.0,
        DMat3::IDENTITY,
        DVec3::ZERO,
    )
    .expect("camera")
}

/// SH with only a DC term giving colour `rgb`.
fn dc(rgb: [f32; 3]) -> [[f32; 3]; SH_COEFFS] {
    let mut sh = [[0.0; 3]; SH_COEFFS];
    sh[0] = rgb.map(|c| (c - 0.5) / splat::surfels::SH_C0);
    sh
}

#[test]
fn isotropic_gaussian_has_the_exact_peak_falloff_and_symmetry() {
    let cam = axis_camera(33, 31, 50.0);
    let (o, s, z) = (0.8f32, 0.1f32, 5.0f32);
    // Continuous (16.5, 15.5) is the centre of pixel (16, 15): the splat peaks exactly there.
    let target = cam.unproject(16.5, 15.5, f64::from(z));
    let mut surfels = Surfels::default();
    let col = [0.9, 0.2, 0.4];
    surfels.push(
        target.as_vec3().to_array(),
        [1.0, 0.0, 0.0, 0.0],
        [s.ln(); 3],
        splat::surfels::inverse_sigmoid(o),
        &dc(col),
    );
    let settings = RenderSettings {
        background: [0.0, 1.0, 0.0],
        sh_degree: 0,
        near: 0.2,
        // Not 3DGS's 0.3, so the falloff below shows the setting is the one applied.
        dilation: 0.45,
        opacity_compensation: false,
    };
    let out = render(&surfels, &cam, &settings, &mut RenderState::default()).expect("render");
    let a = |x: usize, y: usize| out.alpha[y * 33 + x];
    assert!((a(16, 15) - o).abs() < 1e-6, "peak {}", a(16, 15));
    for c in 0..3 {
        let expect = col[c] * o + (1.0 - o) * settings.background[c];
        assert!((out.rgb[(15 * 33 + 16) * 3 + c] - expect).abs() < 1e-5);
    }
    // On the axis the 2D covariance is (f s / z)^2 + dilation in both directions.
    let var = (50.0 * s / z).powi(2) + settings.dilation;
    for (dx, dy) in [(1i32, 0i32), (0, 2), (2, 1), (3, 3)] {
        let g = o * (-0.5 * ((dx * dx + dy * dy) as f32) / var).exp();
        // Below 1/255 a splat is skipped.
        let expect = if g < 1.0 / 255.0 { 0.0 } else { g };
        let v = a((16 + dx) as usize, (15 + dy) as usize);
        assert!(
            (v - expect).abs() < 1e-3 * expect.max(1e-3),
            "({dx},{dy}): {v} vs {expect}"
        );
        for (sx, sy) in [(-1, 1), (1, -1), (-1, -1)] {
            let m = a((16 + sx * dx) as usize, (15 + sy * dy) as usize);
            assert!(
                (m - v).abs() < 1e-4 * v.max(1e-3),
                "mirror ({sx}{dx},{sy}{dy}): {m} vs {v}"
            );
        }
    }
    assert_eq!(out.radii[0], (3.0 * var.sqrt()).ceil() as u32);
}

#[test]
fn a_plane_of_surfels_gives_its_depth_and_normal_exactly() {
    let cam = axis_camera(48, 40, 40.0);
    // Plane n . x = -d with n facing the camera (origin).
    let n = DVec3::new(0.25, -0.2, -1.0).normalize();
    let d = 3.0;
    let t1 = n.cross(DVec3::X).normalize();
    let t2 = n.cross(t1);
    let q = glam::DQuat::from_mat3(&DMat3::from_cols(t1, t2, n));
    let mut surfels = Surfels::default();
    for i in -22..=22 {
        for j in -22..=22 {
            let p = -n * d + t1 * (0.15 * f64::from(i)) + t2 * (0.15 * f64::from(j));
            surfels.push(
                p.as_vec3().to_array(),
                [q.w as f32, q.x as f32, q.y as f32, q.z as f32],
                [-2.3, -2.3, -9.0],
                4.0,
                &dc([0.5; 3]),
            );
        }
    }
    let settings = RenderSettings::default();
    let out = render(&surfels, &cam, &settings, &mut RenderState::default()).expect("render");
    let camf = CameraF::<f32>::new(&cam);
    let dn = depth_normal(&out.depth, &camf).expect("depth normal");
    let mut checked = 0;
    for y in 1..39 {
        for x in 1..47 {
            let p = y * 48 + x;
            let alpha = out.alpha[p];
            assert!(
                alpha > 0.5,
                "plane covers the view: alpha {alpha} at ({x},{y})"
            );
            let r = cam.ray_camera(x as f64 + 0.5, y as f64 + 0.5);
            let z = d / -n.dot(r);
            assert!(
                (f64::from(out.depth[p]) - z).abs() < 1e-5 * z,
                "depth {} vs {z}",
                out.depth[p]
            );
            for c in 0..3 {
                let blended = f64::from(out.normal[3 * p + c] / alpha);
                assert!(
                    (blended - n[c]).abs() < 1e-5,
                    "normal {c}: {blended} vs {}",
                    n[c]
                );
                assert!(
                    (f64::from(dn[3 * p + c]) - n[c]).abs() < 1e-3,
                    "depth normal {c}"
                );
            }
            assert!((f64::from(out.distance[p] / alpha) - d).abs() < 1e-5 * d);
            checked += 1;
        }
    }
    assert_eq!(checked, 38 * 46);
    assert!(dn[..3].iter().all(|&v| v == 0.0), "border pixels get 0");
}

/// A fronto-parallel layer of flat surfels at depth `z` with opacity `o` (each surfel's falloff
/// overlaps its neighbours', so the layer's own alpha exceeds `o` between centres).
fn layer(surfels: &mut Surfels, z: f64, o: f32) {
    for i in -12..=12 {
        for j in -12..=12 {
            let p = [
                0.12 * f64::from(i) * z / 3.0,
                0.12 * f64::from(j) * z / 3.0,
                z,
            ];
            surfels.push(
                p.map(|v| v as f32),
                [1.0, 0.0, 0.0, 0.0],
                [(0.02 * z as f32).ln(), (0.02 * z as f32).ln(), -9.0],
                splat::surfels::inverse_sigmoid(o),
                &dc([0.5; 3]),
            );
        }
    }
}

#[test]
fn median_depth_is_the_layer_where_transmittance_crosses_one_half() {
    let cam = axis_camera(40, 40, 40.0);
    let settings = RenderSettings::default();
    let (front, back) = (2.0, 3.0);
    for (o_front, want) in [(0.7f32, front), (0.2, back)] {
        let mut surfels = Surfels::default();
        layer(&mut surfels, front, o_front);
        layer(&mut surfels, back, 0.99);
        let mut state = RenderState::default();
        let out = render(&surfels, &cam, &settings, &mut state).expect("render");
        let median = state.median_depth();
        let mut checked = 0;
        for y in 14..26 {
            for x in 14..26 {
                let p = y * 40 + x;
                let (m, d) = (f64::from(median[p]), f64::from(out.depth[p]));
                assert!((m - want).abs() < 1e-5, "median {m} vs {want} at ({x},{y})");
                // The plane depth is the layers' blend: strictly between them.
                assert!(d > front + 1e-3 && d < back - 1e-3, "plane depth {d}");
                checked += 1;
            }
        }
        assert_eq!(checked, 144);
    }
    // Where the transmittance stays above 0.5 there is no median depth.
    let mut faint = Surfels::default();
    layer(&mut faint, front, 0.05);
    let mut state = RenderState::default();
    let out = render(&faint, &cam, &settings, &mut state).expect("render");
    assert!(out.alpha[20 * 40 + 20] < 0.5);
    assert_eq!(state.median_depth()[20 * 40 + 20], 0.0);
}

fn random_surfels(seed: u64, n: usize) -> Surfels {
    let mut rng = SplitMix64::new(seed);
    let mut s = Surfels::default();
    for _ in 0..n {
        let mut sh = [[0.0f32; 3]; SH_COEFFS];
        for c in sh.iter_mut() {
            *c = [0, 1, 2].map(|_| rng.range(-0.3, 0.3) as f32);
        }
        s.push(
            [0, 1, 2].map(|_| rng.range(-1.0, 1.0) as f32),
            [0, 1, 2, 3].map(|_| rng.range(-1.0, 1.0) as f32),
            [
                rng.range(-3.5, -2.0) as f32,
                rng.range(-3.5, -2.0) as f32,
                -6.0,
            ],
            rng.range(-2.0, 3.0) as f32,
            &sh,
        );
    }
    s
}

#[test]
fn an_empty_view_is_the_background_and_culled_surfels_have_radius_zero() {
    let cam = axis_camera(20, 18, 20.0);
    let settings = RenderSettings {
        background: [0.1, 0.2, 0.3],
        ..RenderSettings::default()
    };
    let mut surfels = Surfels::default();
    // Behind the camera and before the near plane: both culled.
    surfels.push(
        [0.0, 0.0, -2.0],
        [1.0, 0.0, 0.0, 0.0],
        [-1.0; 3],
        3.0,
        &dc([1.0; 3]),
    );
    surfels.push(
        [0.0, 0.0, 0.1],
        [1.0, 0.0, 0.0, 0.0],
        [-1.0; 3],
        3.0,
        &dc([1.0; 3]),
    );
    for s in [Surfels::default(), surfels] {
        let out = render(&s, &cam, &settings, &mut RenderState::default()).expect("render");
        assert!(out.rgb.chunks(3).all(|c| c == settings.background));
        assert!(out
            .alpha
            .iter()
            .chain(&out.depth)
            .chain(&out.normal)
            .all(|&v| v == 0.0));
        assert!(out.radii.iter().all(|&r| r == 0) && out.visibility().iter().all(|v| !v));
    }
}

#[test]
fn reused_state_thread_count_and_errors() {
    let cam = common::look_at(DVec3::new(0.0, -4.0, 1.0), DVec3::ZERO, 70, 50, 60.0);
    let settings = RenderSettings::default();
    let a = random_surfels(1, 300);
    let b = random_surfels(2, 120);
    let run = |threads: usize, s: &Surfels, state: &mut RenderState, g: &mut SurfelGrads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let out = render(s, &cam, &settings, state).expect("render");
            let d_rgb: Vec<f32> = (0..out.rgb.len())
                .map(|i| ((i % 7) as f32 - 3.0) * 0.1)
                .collect();
            let d_depth: Vec<f32> = (0..out.depth.len())
                .map(|i| ((i % 5) as f32 - 2.0) * 0.01)
                .collect();
            let grads = RenderGrads {
                d_rgb: &d_rgb,
                d_depth: &d_depth,
                ..RenderGrads::default()
            };
            render_backward_into(s, &cam, &settings, state, &grads, g).expect("backward");
            (out, g.clone())
        })
    };
    // The state's buffers and the gradient buffers are reused from a larger render.
    let (mut state, mut kept) = (RenderState::default(), SurfelGrads::default());
    let _ = run(2, &a, &mut state, &mut kept);
    let reused = run(2, &b, &mut state, &mut kept);
    let fresh1 = run(
        1,
        &b,
        &mut RenderState::default(),
        &mut SurfelGrads::default(),
    );
    assert!(reused.0.alpha.iter().any(|&v| v > 0.5));
    assert_eq!(
        reused.0, fresh1.0,
        "a reused state and 1 vs 2 threads give identical images"
    );
    assert_eq!(reused.1, fresh1.1, "and identical gradients");
    assert!(reused.1.means.iter().flatten().all(|v| v.is_finite()));
    assert!(reused.0.observe.iter().any(|&c| c > 0));

    // Typed errors, no panics.
    let mut broken = b.clone();
    broken.sh.pop();
    assert!(matches!(
        render(&broken, &cam, &settings, &mut state),
        Err(RenderError::InconsistentSurfels { .. })
    ));
    let bad = RenderSettings {
        sh_degree: 4,
        ..settings
    };
    assert_eq!(
        render(&b, &cam, &bad, &mut state),
        Err(RenderError::BadShDegree(4))
    );
    render(&b, &cam, &settings, &mut state).expect("render");
    let short = vec![0.0f32; 5];
    let grads = RenderGrads {
        d_alpha: &short,
        ..RenderGrads::default()
    };
    assert!(matches!(
        render_backward(&b, &cam, &settings, &mut state, &grads),
        Err(RenderError::GradientSize {
            name: "d_alpha",
            ..
        })
    ));
    assert_eq!(
        render_backward(&a, &cam, &settings, &mut state, &RenderGrads::default()),
        Err(RenderError::StateMismatch)
    );
}
