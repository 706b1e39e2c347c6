//! The texel fetch and the loss: the hand-written backward against central finite differences in
//! f64, and the fetch against a plain reference sampler (ray-plane intersection, explicit UV map,
//! bilinear lookup).

use glam::DVec3;
use scene::rng::SplitMix64;
use texture::fetch::{render, render_backward, view_fetch, ViewFetch};
use texture::optimise::view_loss_and_gradient;
use texture::Atlas;

/// A random fetch over a `size x size` texture: about 70% of a `w x h` image covered.
fn random_fetch(rng: &mut SplitMix64, w: usize, h: usize, size: u32) -> ViewFetch {
    let mut fetch = ViewFetch {
        width: w,
        height: h,
        size,
        ..ViewFetch::default()
    };
    for p in 0..w * h {
        if rng.next_f64() < 0.7 {
            let x0 = rng.below(size as usize - 1) as u32;
            let y0 = rng.below(size as usize - 1) as u32;
            fetch.pixel.push(p as u32);
            fetch.texel.push(y0 * size + x0);
            fetch.frac.push([rng.next_f32(), rng.next_f32()]);
            fetch.cosine.push(1.0);
            fetch.edge.push(false);
        }
    }
    fetch
}

#[test]
fn fetch_backward_is_the_adjoint_of_the_forward() {
    let mut rng = SplitMix64::new(3);
    let (w, h, size) = (9, 7, 8u32);
    let fetch = random_fetch(&mut rng, w, h, size);
    let n_tex = 3 * (size * size) as usize;
    let tex: Vec<f64> = (0..n_tex).map(|_| rng.next_f64()).collect();
    let g_img: Vec<f64> = (0..3 * w * h).map(|_| rng.next_f64() - 0.5).collect();
    let bg = [0.3, 0.6, 0.9];
    let loss = |t: &[f64]| {
        let mut out = vec![f64::NAN; 3 * w * h];
        render(&fetch, t, bg, &mut out);
        out.iter().zip(&g_img).map(|(a, b)| a * b).sum::<f64>()
    };
    let mut grad = vec![0.0; n_tex];
    render_backward(&fetch, &g_img, &mut grad);
    let eps = 1e-6;
    for i in 0..n_tex {
        let mut plus = tex.clone();
        plus[i] += eps;
        let mut minus = tex.clone();
        minus[i] -= eps;
        let fd = (loss(&plus) - loss(&minus)) / (2.0 * eps);
        assert!(
            (fd - grad[i]).abs() <= 1e-7 * (1.0 + fd.abs()),
            "texel {i}: fd {fd} vs {}",
            grad[i]
        );
    }
}

#[test]
fn loss_gradient_matches_finite_differences_f64() {
    let mut rng = SplitMix64::new(11);
    let (w, h, size) = (14, 12, 8u32);
    let fetch = random_fetch(&mut rng, w, h, size);
    let n_tex = 3 * (size * size) as usize;
    let tex: Vec<f64> = (0..n_tex).map(|_| rng.range(0.2, 0.8)).collect();
    let bg = [1.0; 3];
    // Targets well away from the rendering, so L1's kink is never crossed by the step.
    let mut rendered = vec![0.0; 3 * w * h];
    render(&fetch, &tex, bg, &mut rendered);
    let target: Vec<f64> = rendered
        .iter()
        .map(|&r| {
            let d = rng.range(0.05, 0.3);
            if rng.next_f64() < 0.5 {
                r + d
            } else {
                r - d
            }
        })
        .collect();
    let lambda = 0.2;
    let eval = |t: &[f64], grad: &mut [f64]| {
        let mut r = vec![0.0; 3 * w * h];
        let mut gi = vec![0.0; 3 * w * h];
        view_loss_and_gradient(&fetch, t, &target, bg, lambda, &mut r, &mut gi, grad)
    };
    let mut grad = vec![0.0; n_tex];
    eval(&tex, &mut grad);
    let mut scratch = vec![0.0; n_tex];
    let eps = 1e-6;
    let mut worst = 0.0f64;
    let scale = grad.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    for i in 0..n_tex {
        let mut plus = tex.clone();
        plus[i] += eps;
        let mut minus = tex.clone();
        minus[i] -= eps;
        let fd = (eval(&plus, &mut scratch) - eval(&minus, &mut scratch)) / (2.0 * eps);
        worst = worst.max((fd - grad[i]).abs() / scale);
    }
    assert!(scale > 0.0);
    assert!(worst < 1e-4, "relative error {worst:e}");
    // Edge pixels carry no gradient: with every pixel on an edge, nothing reaches the texels.
    let mut all_edges = fetch.clone();
    all_edges.edge.fill(true);
    let mut grad = vec![0.0; n_tex];
    let (mut r, mut gi) = (vec![0.0; 3 * w * h], vec![0.0; 3 * w * h]);
    view_loss_and_gradient(
        &all_edges, &tex, &target, bg, lambda, &mut r, &mut gi, &mut grad,
    );
    assert!(grad.iter().all(|&g| g == 0.0));
}

/// A square `[-1, 1]^2` in the z = 0 plane (two triangles) with the affine UV map
/// `uv = ((x + 1) / 2, (1 - y) / 2) * size`.
fn square(size: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>, Atlas) {
    let positions = vec![
        [-1.0, -1.0, 0.0],
        [1.0, -1.0, 0.0],
        [1.0, 1.0, 0.0],
        [-1.0, 1.0, 0.0],
    ];
    let triangles = vec![[0, 1, 2], [0, 2, 3]];
    let s = size as f32;
    let uv = positions
        .iter()
        .map(|p: &[f32; 3]| [(p[0] + 1.0) / 2.0 * s, (1.0 - p[1]) / 2.0 * s])
        .collect();
    let atlas = Atlas {
        size,
        uv,
        position_from_uv: vec![0, 1, 2, 3],
        face_uv: triangles.clone(),
        charts: 1,
    };
    (positions, triangles, atlas)
}

/// Reference: bilinear, clamp-to-edge, texel centres at half-integers.
fn sample(tex: &[f32], size: usize, u: f64, v: f64) -> [f64; 3] {
    let clamp = |x: f64| x.clamp(0.0, (size - 1) as f64);
    let (x, y) = (clamp(u - 0.5), clamp(v - 0.5));
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(size - 1), (y0 + 1).min(size - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |i: usize, j: usize, c: usize| f64::from(tex[3 * (j * size + i) + c]);
    std::array::from_fn(|c| {
        (1.0 - fy) * ((1.0 - fx) * at(x0, y0, c) + fx * at(x1, y0, c))
            + fy * ((1.0 - fx) * at(x0, y1, c) + fx * at(x1, y1, c))
    })
}

#[test]
fn fetch_matches_a_reference_ray_caster_on_a_tilted_square() {
    let size = 16u32;
    let (positions, triangles, atlas) = square(size);
    let mut rng = SplitMix64::new(5);
    let tex: Vec<f32> = (0..3 * size * size).map(|_| rng.next_f32()).collect();
    let camera = eval::synth::look_at_origin("tilted".into(), DVec3::new(1.2, -0.7, 2.6), 48, 50.0)
        .expect("camera");
    let fetch = view_fetch(&positions, &triangles, &atlas, &camera, 1e-3).expect("fetch");
    let mut out = vec![f32::NAN; 3 * 48 * 48];
    render(&fetch, &tex, [0.0; 3], &mut out);
    let centre = camera.centre();
    let r_t = camera.rotation.transpose();
    let mut covered = 0;
    let mut disagree = 0;
    for j in 0..48u32 {
        for i in 0..48u32 {
            let d = r_t * camera.ray_camera(f64::from(i) + 0.5, f64::from(j) + 0.5);
            let t = -centre.z / d.z;
            let p = centre + d * t;
            let inside = p.x.abs() < 1.0 && p.y.abs() < 1.0;
            let n = (j * 48 + i) as usize;
            let hit = fetch.pixel.binary_search(&(n as u32)).is_ok();
            if inside != hit {
                disagree += 1;
                continue;
            }
            if !inside {
                assert_eq!(&out[3 * n..3 * n + 3], &[0.0; 3]);
                continue;
            }
            covered += 1;
            let s = f64::from(size);
            let want = sample(
                &tex,
                size as usize,
                (p.x + 1.0) / 2.0 * s,
                (1.0 - p.y) / 2.0 * s,
            );
            for c in 0..3 {
                let got = f64::from(out[3 * n + c]);
                assert!(
                    (got - want[c]).abs() < 2e-4,
                    "pixel ({i}, {j}): {got} vs {want:?}"
                );
            }
        }
    }
    assert!(covered > 400, "{covered}");
    // Only pixels whose centre lies on the square's border may disagree on coverage.
    assert!(disagree <= 2, "{disagree}");
}

#[test]
fn adam_recovers_a_texture_from_a_flat_start() {
    use texture::optimise::{optimise, OptimiseOptions, TrainView};
    let mut rng = SplitMix64::new(21);
    let (w, h, size) = (24, 24, 16u32);
    let n_tex = 3 * (size * size) as usize;
    let truth: Vec<f32> = (0..n_tex).map(|_| rng.range_f32(0.1, 0.9)).collect();
    let fetches: Vec<ViewFetch> = (0..6).map(|_| random_fetch(&mut rng, w, h, size)).collect();
    let images: Vec<Vec<f32>> = fetches
        .iter()
        .map(|f| {
            let mut out = vec![0.0; 3 * w * h];
            render(f, &truth, [1.0; 3], &mut out);
            out
        })
        .collect();
    let names: Vec<String> = (0..6).map(|i| format!("v{i}")).collect();
    let views: Vec<TrainView<'_>> = fetches
        .iter()
        .zip(&images)
        .zip(&names)
        .map(|((f, im), n)| TrainView {
            name: n,
            fetch: f,
            image: im,
        })
        .collect();
    let mut tex = texture::Texture::filled(size, [0.5; 3]);
    let set = vec![true; (size * size) as usize];
    let options = OptimiseOptions {
        iterations: 1200,
        lr: 0.02,
        lambda_ssim: 0.2,
        ..OptimiseOptions::default()
    };
    let report = optimise(&mut tex, &set, &views, &options, &mut |_, _| {}).expect("optimise");
    assert!(
        report.last_epoch_loss < 0.1 * report.first_epoch_loss,
        "{report:?}"
    );
    // Determinism: the same run again gives the same texels.
    let mut again = texture::Texture::filled(size, [0.5; 3]);
    optimise(&mut again, &set, &views, &options, &mut |_, _| {}).expect("optimise");
    assert_eq!(again, tex);
}
