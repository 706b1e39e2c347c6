//! Benchmarks of the surfel renderer (issue 3): forward and forward+backward of one 400x400 view
//! (f = 555.6 px, the lego camera) with 100k, 200k and 500k random surfels of realistic screen
//! size (sigma ~1-3 px, one thin axis), seed 3. The setup prints the intersection and visited
//! splat-pixel counts so throughput can be derived from the median time. `splat_small_fwd_bwd_50k`
//! (200x200 crop of the same camera, 50k surfels, one repeat) is sized for instruction counting
//! under callgrind.

use eval::bench::Benchmark;
use glam::{DMat3, DVec3};
use scene::rng::SplitMix64;
use scene::Camera;
use splat::{
    render, render_backward_into, RenderGrads, RenderSettings, RenderState, Surfels, SH_COEFFS,
};

pub(super) fn camera(size: u32) -> Camera {
    // At (0, -4, 0) looking at the origin, image y along world -z.
    let rotation = DMat3::from_cols(DVec3::X, DVec3::NEG_Z, DVec3::Y).transpose();
    Camera::new(
        "bench",
        size,
        size,
        555.6,
        555.6,
        0.5 * f64::from(size),
        0.5 * f64::from(size),
        rotation,
        -(rotation * DVec3::new(0.0, -4.0, 0.0)),
    )
    .expect("valid benchmark camera")
}

pub(super) fn surfels(n: usize) -> Surfels {
    let mut rng = SplitMix64::new(3);
    let mut s = Surfels::default();
    while s.count() < n {
        let p = [0, 1, 2].map(|_| rng.range_f32(-1.2, 1.2));
        if p.iter().map(|v| v * v).sum::<f32>() > 1.44 {
            continue;
        }
        let mut sh = [[0.0f32; 3]; SH_COEFFS];
        for c in &mut sh {
            *c = [0, 1, 2].map(|_| rng.range_f32(-0.3, 0.3));
        }
        let thin = (rng.range_f32(0.0, 2.999) as usize).min(2);
        let ls = [0, 1, 2].map(|k| {
            if k == thin {
                -7.0
            } else {
                rng.range_f32(-5.0, -4.0)
            }
        });
        s.push(
            p,
            [0, 1, 2, 3].map(|_| rng.range_f32(-1.0, 1.0)),
            ls,
            rng.range_f32(-1.5, 2.5),
            &sh,
        );
    }
    s
}

fn bench(name: &'static str, size: &'static str, n: usize, backward: bool) -> Benchmark {
    sized_bench(name, size, n, backward, 400, 5)
}

fn sized_bench(
    name: &'static str,
    size: &'static str,
    n: usize,
    backward: bool,
    px: u32,
    repeats: usize,
) -> Benchmark {
    Benchmark {
        name,
        size,
        repeats,
        setup: Box::new(move || {
            let s = surfels(n);
            let cam = camera(px);
            let settings = RenderSettings {
                background: [1.0; 3],
                sh_degree: 3,
                ..RenderSettings::default()
            };
            let mut state = RenderState::default();
            let mut grads = splat::SurfelGrads::default();
            if let Ok(out) = render(&s, &cam, &settings, &mut state) {
                let covered = out.alpha.iter().filter(|&&a| a > 0.5).count();
                eprintln!(
                    "{name}: {} intersections, {} visited splat-pixel pairs, {covered} pixels with alpha > 0.5",
                    state.intersections(),
                    state.visited_pairs()
                );
            }
            let npix = (px * px) as usize;
            let d_rgb: Vec<f32> = (0..3 * npix)
                .map(|i| ((i % 13) as f32 - 6.0) * 1e-3)
                .collect();
            let d_normal = d_rgb.clone();
            let d_depth: Vec<f32> = (0..npix).map(|i| ((i % 7) as f32 - 3.0) * 1e-3).collect();
            Box::new(move || {
                if render(&s, &cam, &settings, &mut state).is_err() {
                    return;
                }
                if backward {
                    let g = RenderGrads {
                        d_rgb: &d_rgb,
                        d_normal: &d_normal,
                        d_depth: &d_depth,
                        ..RenderGrads::default()
                    };
                    let r = render_backward_into(&s, &cam, &settings, &mut state, &g, &mut grads);
                    let _ = std::hint::black_box(r);
                }
            })
        }),
    }
}

/// Appends the renderer benchmarks.
pub fn register(list: &mut Vec<Benchmark>) {
    list.push(bench(
        "splat_forward_100k",
        "400x400, 100k surfels",
        100_000,
        false,
    ));
    list.push(bench(
        "splat_fwd_bwd_100k",
        "400x400, 100k surfels",
        100_000,
        true,
    ));
    list.push(bench(
        "splat_forward_200k",
        "400x400, 200k surfels",
        200_000,
        false,
    ));
    list.push(bench(
        "splat_fwd_bwd_200k",
        "400x400, 200k surfels",
        200_000,
        true,
    ));
    list.push(bench(
        "splat_forward_500k",
        "400x400, 500k surfels",
        500_000,
        false,
    ));
    list.push(bench(
        "splat_fwd_bwd_500k",
        "400x400, 500k surfels",
        500_000,
        true,
    ));
    list.push(sized_bench(
        "splat_small_fwd_bwd_50k",
        "200x200, 50k surfels",
        50_000,
        true,
        200,
        1,
    ));
}
