//! `gpu::depth_normal` (edge weight, single-view loss, the image losses of a device render) against
//! `train::losses::{edge_weight, depth_normal_loss}` and `train::step::image_losses`, on lavapipe
//! or the local GPU (moved from `gpu`'s unit tests: the references are `train`'s).

use gpu::backward::upstream_len;
use gpu::buffers::storage_from;
use gpu::buffers::{read_back, storage_zeroed};
use gpu::depth_normal::*;
use gpu::step::GpuImage;
use gpu::test_scenes::{camera, random_surfels};
use gpu::testing::test_context;
use gpu::testing::{rel_err, to64};
use scene::rng::SplitMix64;
use splat::plane_depth::DEPTH_GRADIENT_MIN_ALPHA;
use splat::CameraF;
use splat::{RenderOutput, RenderSettings, RenderState};
use train::step::{image_losses, OutputGrads};
use train::TrainConfig;

const SCALE: f32 = 0.25;

fn rel(a: f32, b: f64) -> f64 {
    (f64::from(a) - b).abs() / b.abs().max(1e-30)
}

/// Random maps of one view: depth in [1, 3] with 10% zeros, normals in [-1, 1]^3, alpha in
/// [0, 1] (some below the depth-gradient threshold), an RGB ground truth in [0, 1].
struct Maps {
    depth: Vec<f32>,
    normal: Vec<f32>,
    alpha: Vec<f32>,
    gt: Vec<f32>,
}

fn random_maps(w: usize, h: usize, seed: u64) -> Maps {
    let n = w * h;
    let mut rng = SplitMix64::new(seed);
    let depth = (0..n)
        .map(|_| {
            if rng.next_u32() % 10 < 1 {
                0.0
            } else {
                rng.range_f32(1.0, 3.0)
            }
        })
        .collect();
    let normal = (0..3 * n).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let alpha = (0..n).map(|_| rng.range_f32(0.0, 1.0)).collect();
    let gt = (0..3 * n).map(|_| rng.range_f32(0.0, 1.0)).collect();
    Maps {
        depth,
        normal,
        alpha,
        gt,
    }
}

fn cameras(w: u32, h: u32) -> (CameraF<f32>, CameraF<f64>) {
    let c = camera(w, h);
    (CameraF::new(&c), CameraF::new(&c))
}

fn cpu_edge_weight<T: splat::Real>(gt: &[T], w: usize, h: usize, c: usize) -> Vec<T> {
    let mut out = vec![T::default(); w * h];
    train::losses::edge_weight(gt, w, h, c, &mut out);
    out
}

#[test]
fn edge_weight_matches_train() {
    let Some(ctx) = test_context() else { return };
    let mut cases: Vec<(usize, usize, usize, Vec<f32>)> = Vec::new();
    let m = random_maps(48, 40, 4);
    cases.push((48, 40, 3, m.gt));
    // One channel, more than one workgroup of rows; a constant image (weight 1 inside);
    // too small for an interior (all zero).
    let mut rng = SplitMix64::new(5);
    cases.push((
        61,
        37,
        1,
        (0..61 * 37).map(|_| rng.range_f32(0.0, 1.0)).collect(),
    ));
    cases.push((9, 7, 3, vec![0.4; 9 * 7 * 3]));
    cases.push((2, 5, 3, vec![0.3; 2 * 5 * 3]));
    for (w, h, c, gt) in cases {
        let buffer = storage_from(&ctx, "gt", &gt).expect("upload");
        let gpu = GpuEdgeWeight::from_buffer(&ctx, &buffer, w, h, c)
            .expect("gpu")
            .read(&ctx)
            .expect("read");
        let c32 = cpu_edge_weight(&gt, w, h, c);
        let c64 = cpu_edge_weight(&to64(&gt), w, h, c);
        let abs = |a: &[f32], b: &[f64]| {
            a.iter()
                .zip(b)
                .fold(0.0f64, |m, (x, y)| m.max((f64::from(*x) - y).abs()))
        };
        let (e32, e64) = (abs(&gpu, &to64(&c32)), abs(&gpu, &c64));
        eprintln!("edge weight {w}x{h}x{c}: max abs error vs f32 {e32:.2e}, vs f64 {e64:.2e}");
        assert!(e32 < 1e-5 && e64 < 1e-5, "{w}x{h}x{c}: {e32} {e64}");
    }
    // Through the RGB image type.
    let m = random_maps(10, 8, 6);
    let img = GpuImage::upload(&ctx, &m.gt, 10, 8).expect("upload");
    let gpu = GpuEdgeWeight::new(&ctx, &img).expect("gpu").read(&ctx);
    let cpu = cpu_edge_weight(&m.gt, 10, 8, 3);
    assert!(rel_err(&gpu.expect("read"), &to64(&cpu)) < 1e-5);
}

/// The single-view part of `train::step::image_losses` in f64: `(L_sv, scale dL/d normal,
/// scale dL/d depth)`.
fn single_view_f64(
    m: &Maps,
    cam: &CameraF<f64>,
    weight: &[f64],
    scale: f64,
) -> (f64, Vec<f64>, Vec<f64>) {
    let n = m.depth.len();
    let depth = to64(&m.depth);
    let alpha = to64(&m.alpha);
    let raw = splat::depth_normal(&depth, cam).expect("cpu");
    let dn: Vec<f64> = raw
        .iter()
        .enumerate()
        .map(|(i, v)| v * alpha[i / 3])
        .collect();
    let (mut gn, mut gd) = (vec![0.0; 3 * n], vec![0.0; 3 * n]);
    let l =
        train::losses::depth_normal_loss(&to64(&m.normal), &dn, weight, scale, &mut gn, &mut gd);
    for (i, g) in gd.iter_mut().enumerate() {
        *g *= alpha[i / 3];
    }
    let mut d_depth = splat::depth_normal_backward(&depth, cam, &gd).expect("cpu");
    for (g, a) in d_depth.iter_mut().zip(&alpha) {
        if *a < f64::from(DEPTH_GRADIENT_MIN_ALPHA) {
            *g = 0.0;
        }
    }
    (l, gn, d_depth)
}

fn config(single_view_weight: f32) -> TrainConfig {
    TrainConfig {
        single_view_weight: f64::from(single_view_weight),
        ..TrainConfig::default()
    }
}

#[test]
fn depth_normal_loss_matches_the_trainer() {
    let Some(ctx) = test_context() else { return };
    let (w, h) = (48usize, 40usize);
    let n = w * h;
    let (cam, cam64) = cameras(w as u32, h as u32);
    let m = random_maps(w, h, 7);
    let mut rng = SplitMix64::new(8);
    let rgb: Vec<f32> = (0..3 * n).map(|_| rng.range_f32(0.0, 1.0)).collect();

    // The render's planes; the upstream buffer starts random so the test sees the loss add
    // into the normal and depth planes and leave the others alone.
    let mut planes = vec![f32::NAN; 10 * n];
    planes[..3 * n].copy_from_slice(&rgb);
    planes[3 * n..4 * n].copy_from_slice(&m.alpha);
    planes[4 * n..7 * n].copy_from_slice(&m.normal);
    planes[8 * n..9 * n].copy_from_slice(&m.depth);
    let initial: Vec<f32> = (0..upstream_len(n))
        .map(|_| rng.range_f32(-1e-3, 1e-3))
        .collect();
    let maps_buf = storage_from(&ctx, "maps", &planes).expect("upload");
    let upstream = storage_from(&ctx, "upstream", &initial).expect("upload");
    let gt = GpuImage::upload(&ctx, &m.gt, w, h).expect("upload");
    let weight = GpuEdgeWeight::new(&ctx, &gt).expect("edge weight");
    let loss = GpuDepthNormalLoss::new(&ctx, w, h).expect("scratch");
    let maps = RenderMaps::render_layout(&maps_buf, n);
    loss.run(&ctx, &maps, &weight, &cam, SCALE, &upstream)
        .expect("gpu loss");
    let value = loss.read(&ctx).expect("read");
    let after: Vec<f32> = read_back(&ctx, "upstream", &upstream, initial.len()).expect("read");
    let added = |at: usize, len: usize| -> Vec<f32> {
        (at..at + len).map(|i| after[i] - initial[i]).collect()
    };
    let (g_normal, g_depth) = (added(4 * n, 3 * n), added(8 * n, n));
    for (i, (a, b)) in after.iter().zip(&initial).enumerate() {
        let in_normal = (4 * n..7 * n).contains(&i);
        let in_depth = (8 * n..9 * n).contains(&i);
        assert!(in_normal || in_depth || a == b, "plane value {i} changed");
    }

    // The trainer itself, in f32.
    let out = RenderOutput {
        width: w,
        height: h,
        rgb,
        alpha: m.alpha.clone(),
        normal: m.normal.clone(),
        distance: vec![0.0; n],
        depth: m.depth.clone(),
        radii: Vec::new(),
        observe: Vec::new(),
    };
    let cpu_weight = cpu_edge_weight(&m.gt, w, h, 3);
    let mut grads = OutputGrads::default();
    let values = image_losses(
        &out,
        &m.gt,
        &cam,
        &cpu_weight,
        config(SCALE).lambda_dssim as f32,
        SCALE,
        None,
        &mut grads,
    )
    .expect("cpu");
    let weight64 = cpu_edge_weight(&to64(&m.gt), w, h, 3);
    let (l64, gn64, gd64) = single_view_f64(&m, &cam64, &weight64, f64::from(SCALE));
    let errs = [
        rel(value, values.single_view),
        rel(value, l64),
        rel_err(&g_normal, &to64(&grads.d_normal)),
        rel_err(&g_normal, &gn64),
        rel_err(&g_depth, &to64(&grads.d_depth)),
        rel_err(&g_depth, &gd64),
    ];
    eprintln!(
        "depth normal loss {w}x{h}: {value} (cpu f32 {}, f64 {l64}); relative error vs f32 \
         {:.2e}, vs f64 {:.2e}; d normal max error / max |grad| vs f32 {:.2e}, vs f64 \
         {:.2e}; d depth vs f32 {:.2e}, vs f64 {:.2e}",
        values.single_view, errs[0], errs[1], errs[2], errs[3], errs[4], errs[5]
    );
    assert!(errs.iter().all(|e| *e < 1e-5), "{errs:?}");

    // Deterministic: a second run from the same start adds the same bits.
    let upstream2 = storage_from(&ctx, "upstream", &initial).expect("upload");
    loss.run(&ctx, &maps, &weight, &cam, SCALE, &upstream2)
        .expect("gpu loss");
    let again: Vec<f32> = read_back(&ctx, "upstream", &upstream2, initial.len()).expect("read");
    assert_eq!(loss.read(&ctx).expect("read").to_bits(), value.to_bits());
    assert!(after
        .iter()
        .zip(&again)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn depth_normal_loss_with_zero_upstream_matches_closely() {
    // As the previous test from a zero upstream (the usual case), another size, and the
    // scaled value of the result.
    let Some(ctx) = test_context() else { return };
    let (w, h) = (40usize, 33usize);
    let n = w * h;
    let (cam, cam64) = cameras(w as u32, h as u32);
    let m = random_maps(w, h, 9);
    let mut planes = vec![0.0f32; 9 * n];
    planes[3 * n..4 * n].copy_from_slice(&m.alpha);
    planes[4 * n..7 * n].copy_from_slice(&m.normal);
    planes[8 * n..9 * n].copy_from_slice(&m.depth);
    let maps_buf = storage_from(&ctx, "maps", &planes).expect("upload");
    let upstream = storage_zeroed::<f32>(&ctx, "upstream", upstream_len(n)).expect("alloc");
    let gt = GpuImage::upload(&ctx, &m.gt, w, h).expect("upload");
    let weight = GpuEdgeWeight::new(&ctx, &gt).expect("edge weight");
    let loss = GpuDepthNormalLoss::new(&ctx, w, h).expect("scratch");
    let maps = RenderMaps::render_layout(&maps_buf, n);
    loss.run(&ctx, &maps, &weight, &cam, SCALE, &upstream)
        .expect("gpu loss");
    let value = loss.read(&ctx).expect("read");
    let after: Vec<f32> = read_back(&ctx, "upstream", &upstream, upstream_len(n)).expect("read");
    let weight64 = cpu_edge_weight(&to64(&m.gt), w, h, 3);
    let (l64, gn64, gd64) = single_view_f64(&m, &cam64, &weight64, f64::from(SCALE));
    let errs = [
        rel(value, l64),
        rel_err(&after[4 * n..7 * n], &gn64),
        rel_err(&after[8 * n..9 * n], &gd64),
    ];
    eprintln!(
        "depth normal loss {w}x{h} from zero upstream vs f64: value {:.2e}, d normal \
         {:.2e}, d depth {:.2e}",
        errs[0], errs[1], errs[2]
    );
    assert!(errs.iter().all(|e| *e < 1e-5), "{errs:?}");
    let scaled: Vec<f32> = read_back(&ctx, "result", &loss.result, RESULT_LEN).expect("read");
    assert!((scaled[1] - SCALE * value).abs() <= f32::EPSILON * scaled[1].abs());
}

fn render_settings() -> RenderSettings {
    RenderSettings {
        background: [0.1, 0.2, 0.3],
        sh_degree: 3,
        near: 0.2,
        dilation: 0.3,
        opacity_compensation: false,
    }
}

/// Values (among those `keep` accepts) off by more than `tol * max |cpu|`, and the worst
/// such difference over all of them.
fn outliers(a: &[f32], b: &[f32], tol: f32, keep: impl Fn(usize) -> bool) -> (usize, f32) {
    let top = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let (mut count, mut worst) = (0, 0.0f32);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let d = (x - y).abs() / top;
        if keep(i) {
            worst = worst.max(d);
            count += usize::from(d > tol);
        }
    }
    (count, worst)
}

/// `alpha depth_normal - normal` of a render: where the L1 has its kink.
fn l1_argument(out: &RenderOutput, cam: &CameraF<f32>) -> Vec<f32> {
    let raw = splat::depth_normal(&out.depth, cam).expect("cpu");
    raw.iter()
        .enumerate()
        .map(|(i, v)| v * out.alpha[i / 3] - out.normal[i])
        .collect()
}

#[test]
fn image_losses_of_a_gpu_render_match_the_cpu_trainer() {
    let Some(ctx) = test_context() else { return };
    let (w, h) = (64usize, 48usize);
    let n = w * h;
    let scene = camera(w as u32, h as u32);
    let cam = CameraF::<f32>::new(&scene);
    let surfels = random_surfels(31, 1500);
    // A ground truth with real edges: a render of another scene.
    let mut state = RenderState::default();
    let gt_out = splat::render(
        &random_surfels(32, 1500),
        &scene,
        &render_settings(),
        &mut state,
    )
    .expect("gt render");
    let cpu_out =
        splat::render(&surfels, &scene, &render_settings(), &mut state).expect("cpu render");
    let (lambda, sv_weight) = (0.2f32, 0.3f32);
    let config = TrainConfig {
        lambda_dssim: f64::from(lambda),
        ..config(sv_weight)
    };

    let gs = gpu::project::GpuSurfels::upload(&ctx, &surfels.params()).expect("surfels");
    let frame = gpu::render(&ctx, &gs, &cam, &render_settings()).expect("gpu render");
    let gt = GpuImage::upload(&ctx, &gt_out.rgb, w, h).expect("upload");
    let weight = GpuEdgeWeight::new(&ctx, &gt).expect("edge weight");
    let losses = GpuImageLosses::new(&ctx, w, h).expect("scratch");
    // Poisoned: encode must rewrite every plane.
    ctx.queue.write_buffer(
        &losses.upstream,
        0,
        bytemuck::cast_slice(&vec![f32::NAN; upstream_len(n)]),
    );
    let mut encoder = ctx.encoder("image losses");
    let has_depth = losses
        .encode(
            &ctx,
            &mut encoder,
            &frame,
            &gt,
            &weight,
            lambda,
            [0.0; 2],
            sv_weight,
        )
        .expect("encode");
    ctx.submit_and_wait("image losses", encoder)
        .expect("submit");
    assert!(has_depth);
    let up: Vec<f32> =
        read_back(&ctx, "upstream", &losses.upstream, upstream_len(n)).expect("read");
    assert!(up.iter().all(|v| v.is_finite()));
    assert!(up[3 * n..4 * n]
        .iter()
        .chain(&up[7 * n..8 * n])
        .all(|v| *v == 0.0));
    let rgb_value = losses.rgb.read(&ctx).expect("read");
    let sv_value = losses.single_view.read(&ctx).expect("read");

    // Where a single surfel covers a pixel, the depth normal equals the rendered normal up to
    // rounding (the plane depth is that surfel's plane), so the L1's subgradient sign there
    // is decided by rounding: two renders that differ by 1e-6 flip some of those signs. Such
    // values (|alpha depth_normal - normal| < 1e-5 in either render, not 0 in both, as in
    // the background), and the depth gradients that gather them from a 4-neighbour, are
    // left out across renders.
    let gpu_out = frame.read_output(&ctx).expect("read");
    let (dg, dc) = (l1_argument(&gpu_out, &cam), l1_argument(&cpu_out, &cam));
    let kink: Vec<bool> = dg
        .iter()
        .zip(&dc)
        .map(|(a, b)| (a.abs() < 1e-5 || b.abs() < 1e-5) && !(*a == 0.0 && *b == 0.0))
        .collect();
    let kink_px = |x: usize, y: usize| kink[3 * (y * w + x)..3 * (y * w + x) + 3].contains(&true);
    let near_kink = |p: usize| {
        let (x, y) = (p % w, p / w);
        (y > 0 && kink_px(x, y - 1))
            || (y + 1 < h && kink_px(x, y + 1))
            || (x > 0 && kink_px(x - 1, y))
            || (x + 1 < w && kink_px(x + 1, y))
    };
    let left_out = (
        kink.iter().filter(|k| **k).count(),
        (0..n).filter(|p| near_kink(*p)).count(),
    );

    let cpu_weight = cpu_edge_weight(&gt_out.rgb, w, h, 3);
    // The CPU trainer on the GPU's render (same inputs: the losses alone), then on its own
    // render (the renders' differences as well).
    for (same_inputs, out, tol) in [(true, &gpu_out, 1e-5f32), (false, &cpu_out, 1e-4)] {
        let mut grads = OutputGrads::default();
        let values = image_losses(
            out,
            &gt_out.rgb,
            &cam,
            &cpu_weight,
            config.lambda_dssim as f32,
            config.single_view_weight as f32,
            None,
            &mut grads,
        )
        .expect("cpu losses");
        let errs = [
            rel(rgb_value.l1, values.l1),
            rel(rgb_value.ssim, values.ssim),
            rel(sv_value, values.single_view),
        ];
        let all = |_: usize| true;
        let grad_errs = [
            ("d rgb", outliers(&up[..3 * n], &grads.d_rgb, tol, all)),
            (
                "d normal",
                outliers(&up[4 * n..7 * n], &grads.d_normal, tol, |i| {
                    same_inputs || !kink[i]
                }),
            ),
            (
                "d depth",
                outliers(&up[8 * n..9 * n], &grads.d_depth, tol, |p| {
                    same_inputs || !near_kink(p)
                }),
            ),
        ];
        let what = if same_inputs { "gpu" } else { "cpu" };
        eprintln!(
            "image losses on the {what} render ({w}x{h}): l1 {} vs {}, ssim {} vs {}, single \
             view {sv_value} vs {}; relative errors (l1, ssim, single view) {errs:?}; \
             gradients (values off by > {tol:.0e} of max |cpu|, worst / max) {grad_errs:?}{}",
            rgb_value.l1,
            values.l1,
            rgb_value.ssim,
            values.ssim,
            values.single_view,
            if same_inputs {
                String::new()
            } else {
                format!(
                    " ({} normal values at the kink, {} depth pixels beside one, left out)",
                    left_out.0, left_out.1
                )
            }
        );
        assert!(
            errs.iter().all(|e| *e < f64::from(tol)),
            "{what} render: {errs:?}"
        );
        for (name, (count, _)) in grad_errs {
            assert_eq!(count, 0, "{what} render, {name}: {count} values differ");
        }
    }
}
