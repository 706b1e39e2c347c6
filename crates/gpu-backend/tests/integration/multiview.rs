//! The multi-view kernels (`gpu::multiview`) against the CPU trainer's multi-view step
//! (`train::step::multi_view_losses`, `train::losses::multiview::geometric_loss`) and its
//! `add_parameter_grads`, on renders of the synthetic sphere (moved from `gpu`'s unit tests:
//! the references are `train`'s).

use glam::{DMat3, DVec3};
use gpu::backward::{upstream_len, GRAD_OFFSETS, GRAD_STRIDE};
use gpu::buffers::{read_back, storage_from, storage_zeroed};
use gpu::multiview::*;
use gpu::project::GpuSurfels;
use gpu::testing::test_context;
use gpu::GpuError;
use gpu::{GpuContext, GpuFrame, GpuSurfelGrads};
use scene::rng::SplitMix64;
use scene::rng::Xoshiro256PlusPlus;
use scene::Camera;
use splat::multiview::{grey_image, grey_size, sample_pixels, MultiViewSettings, ViewPair};
use splat::plane_depth::DEPTH_GRADIENT_MIN_ALPHA;
use splat::{CameraF, RenderOutput, RenderSettings, RenderState, SurfelGrads, Surfels};
use train::losses::multiview::geometric_loss;
use train::step::{multi_view_losses, LossValues, MultiViewGrads, MultiViewInputs, OutputGrads};
use train::TrainConfig;

/// A `width x height` camera at `centre` looking at `target` (OpenCV axes), focal 1.1 w,
/// principal point a little off centre.
fn look_at(name: &str, centre: DVec3, target: DVec3, width: u32, height: u32) -> Camera {
    let z = (target - centre).normalize();
    let x = z.cross(DVec3::Y).normalize();
    let y = z.cross(x);
    let rotation = DMat3::from_cols(x, y, z).transpose();
    let (w, h) = (f64::from(width), f64::from(height));
    Camera::new(
        name,
        width,
        height,
        1.1 * w,
        1.1 * w,
        w / 2.0 + 0.7,
        h / 2.0 - 0.4,
        rotation,
        -(rotation * centre),
    )
    .expect("test camera")
}

fn render_settings() -> RenderSettings {
    RenderSettings {
        background: [1.0; 3],
        sh_degree: 0,
        near: 0.2,
        dilation: 0.3,
        opacity_compensation: false,
    }
}

/// The synthetic sphere with its surfels moved off the surface (radially, up to 2%) and
/// tilted, so both terms see real errors.
fn model_surfels(seed: u64) -> Surfels {
    let mut s = train::synthetic::sphere_surfels(3000);
    let mut rng = SplitMix64::new(seed);
    for m in &mut s.means {
        let k = 1.0 + rng.range_f32(-0.02, 0.02);
        *m = m.map(|v| v * k);
    }
    for r in &mut s.rotations {
        for c in r.iter_mut() {
            *c += rng.range_f32(-0.1, 0.1);
        }
    }
    s
}

/// One view: the GPU render of the model, read back, and the grey image of the truth's CPU
/// render (the "training image") on both sides.
struct View {
    camera: Camera,
    frame: GpuFrame,
    out: RenderOutput,
    grey: Vec<f32>,
    gpu_grey: GpuGreyImage,
}

fn view(ctx: &GpuContext, surfels: &GpuSurfels, camera: Camera, ncc_scale: f64) -> View {
    let truth = train::synthetic::sphere_surfels(3000);
    let image = splat::render(
        &truth,
        &camera,
        &render_settings(),
        &mut RenderState::default(),
    )
    .expect("truth render");
    let (w, h) = (camera.width as usize, camera.height as usize);
    let (gw, gh) = grey_size(w, h, ncc_scale);
    let mut grey = Vec::new();
    grey_image(&image.rgb, w, h, gw, gh, &mut grey).expect("grey");
    let gpu_grey = GpuGreyImage::from_rgb(ctx, &image.rgb, w, h, ncc_scale).expect("grey");
    let frame =
        gpu::render(ctx, surfels, &CameraF::new(&camera), &render_settings()).expect("gpu render");
    let out = frame.read_output(ctx).expect("read");
    View {
        camera,
        frame,
        out,
        grey,
        gpu_grey,
    }
}

fn frames<'a>(r: &'a View, nb: &'a View) -> MultiViewFrames<'a> {
    MultiViewFrames {
        reference: &r.frame,
        neighbour: &nb.frame,
        reference_camera: &r.camera,
        neighbour_camera: &nb.camera,
        reference_grey: &r.gpu_grey,
        neighbour_grey: &nb.gpu_grey,
    }
}

fn config(geo: f64, ncc: f64, max_error: f64, samples: usize, ncc_scale: f64) -> TrainConfig {
    TrainConfig {
        multi_view_geo_weight: geo,
        multi_view_ncc_weight: ncc,
        multi_view_max_error: max_error,
        multi_view_samples: samples,
        ncc_scale,
        ..TrainConfig::default()
    }
}

/// Forward-backward errors below this (pixels) are at the kink of |x' - x|.
const KINK: f32 = 1e-3;

fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

/// `max |a - b| / max |b|` over the indices `keep` accepts (the maximum of |b| over all).
fn rel_err_where(a: &[f32], b: &[f64], keep: impl Fn(usize) -> bool) -> f64 {
    assert_eq!(a.len(), b.len());
    assert!(a.iter().all(|x| x.is_finite()), "non-finite GPU values");
    let top = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = (0..a.len())
        .filter(|&i| keep(i))
        .fold(0.0f64, |m, i| m.max((f64::from(a[i]) - b[i]).abs()));
    err / top.max(1e-30)
}

/// The geometric term of the trainer in f64 on the renders of `r` and `nb`: mask count,
/// gated reference and neighbour depth gradients.
fn geometric_f64(r: &View, nb: &View, s: &MultiViewSettings) -> (usize, Vec<f64>, Vec<f64>) {
    let pair = ViewPair::<f64>::new(&r.camera, &nb.camera);
    let mut depth = vec![0.0; r.out.depth.len()];
    let mut neighbour = vec![0.0; nb.out.depth.len()];
    let geo = geometric_loss(
        &pair,
        &to64(&r.out.depth),
        &to64(&nb.out.depth),
        f64::from(s.max_error),
        f64::from(s.geo_weight),
        &mut depth,
        &mut neighbour,
        &mut Vec::new(),
    )
    .expect("f64 geometric");
    let gate = |g: &mut [f64], alpha: &[f32]| {
        for (v, a) in g.iter_mut().zip(alpha) {
            if *a < DEPTH_GRADIENT_MIN_ALPHA {
                *v = 0.0;
            }
        }
    };
    gate(&mut depth, &r.out.alpha);
    gate(&mut neighbour, &nb.out.alpha);
    (geo.count, depth, neighbour)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-30)
}

fn minus(a: &[f32], b: &[f32]) -> Vec<f32> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

/// The CPU trainer's multi-view step on the GPU's renders: (values, reference upstream
/// planes after it, neighbour depth gradient, the generator afterwards).
fn cpu_step(
    r: &View,
    nb: &View,
    config: &TrainConfig,
    initial: &[f32],
    seed: u64,
) -> (LossValues, Vec<f32>, Vec<f32>, Xoshiro256PlusPlus) {
    let n = r.out.width * r.out.height;
    // The single-view loss's gradients before this one (private fields: no literal).
    let mut grads = OutputGrads::default();
    grads.d_normal = initial[4 * n..7 * n].to_vec();
    grads.d_distance = initial[7 * n..8 * n].to_vec();
    grads.d_depth = initial[8 * n..9 * n].to_vec();
    let mut mv = MultiViewGrads::default();
    let mut values = LossValues::default();
    let mut rng = Xoshiro256PlusPlus::new(seed);
    let inputs = MultiViewInputs {
        reference: &r.camera,
        neighbour: &nb.camera,
        neighbour_out: &nb.out,
        reference_grey: &r.grey,
        neighbour_grey: &nb.grey,
    };
    multi_view_losses(
        &r.out,
        &inputs,
        &config.multi_view_settings(),
        &mut rng,
        &mut grads,
        &mut mv,
        &mut values,
    )
    .expect("cpu multi-view losses");
    let mut planes = initial.to_vec();
    planes[4 * n..7 * n].copy_from_slice(&grads.d_normal);
    planes[7 * n..8 * n].copy_from_slice(&grads.d_distance);
    planes[8 * n..9 * n].copy_from_slice(&grads.d_depth);
    (values, planes, mv.d_depth, rng)
}

#[test]
fn multi_view_losses_match_the_trainer() {
    let Some(ctx) = test_context() else { return };
    let surfels = model_surfels(41);
    let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("surfels");
    let origin = DVec3::ZERO;
    // (reference size, neighbour size, neighbour centre, config, seed): neighbours of
    // another size, grey images at the render size with fewer samples than mask pixels
    // (the generator draws), then at twice the size with all of them.
    let cases = [
        (
            (96u32, 80u32),
            (88u32, 72u32),
            DVec3::new(0.75, 0.35, 3.3),
            config(0.4, 0.6, 1.0, 700, 1.0),
            5u64,
        ),
        (
            (80, 80),
            (80, 80),
            DVec3::new(0.55, 0.05, 3.45),
            config(0.03, 0.15, 0.5, 102_400, 0.5),
            6,
        ),
    ];
    for (ref_size, nb_size, nb_centre, config, seed) in cases {
        let settings = config.multi_view_settings();
        let ref_cam = look_at(
            "reference",
            DVec3::new(0.3, 0.2, 3.4),
            origin,
            ref_size.0,
            ref_size.1,
        );
        let nb_cam = look_at("neighbour", nb_centre, origin, nb_size.0, nb_size.1);
        let r = view(&ctx, &gs, ref_cam, config.ncc_scale);
        let nb = view(&ctx, &gs, nb_cam, config.ncc_scale);
        let (n, nn) = (r.out.width * r.out.height, nb.out.width * nb.out.height);

        // The CPU's mask and samples, for the intermediate checks.
        let pair = ViewPair::<f32>::new(&r.camera, &nb.camera);
        let mut pixels = Vec::new();
        let geo = geometric_loss(
            &pair,
            &r.out.depth,
            &nb.out.depth,
            settings.max_error,
            settings.geo_weight,
            &mut vec![0.0; n],
            &mut vec![0.0; nn],
            &mut pixels,
        )
        .expect("cpu geometric");
        let mut cpu_samples = Vec::new();
        sample_pixels(
            &pixels,
            settings.max_samples,
            &mut Xoshiro256PlusPlus::new(seed),
            &mut cpu_samples,
        );

        let mut init_rng = SplitMix64::new(seed + 10);
        let initial: Vec<f32> = (0..upstream_len(n))
            .map(|_| init_rng.range_f32(-1e-4, 1e-4))
            .collect();
        let (values, cpu_planes, cpu_nb_depth, mut cpu_rng) =
            cpu_step(&r, &nb, &config, &initial, seed);

        let mut loss = GpuMultiViewLoss::new(
            &ctx,
            (r.out.width, r.out.height),
            (nb.out.width, nb.out.height),
        )
        .expect("scratch");
        // Poisoned: the geometric pass must rewrite all of it.
        ctx.queue.write_buffer(
            &loss.neighbour_upstream,
            0,
            bytemuck::cast_slice(&vec![f32::NAN; upstream_len(nn)]),
        );
        let upstream = storage_from(&ctx, "upstream", &initial).expect("upload");
        let mut rng = Xoshiro256PlusPlus::new(seed);
        let got = loss
            .run(&ctx, &frames(&r, &nb), &settings, &mut rng, &upstream)
            .expect("gpu multi-view losses");
        let after: Vec<f32> =
            read_back(&ctx, "upstream", &upstream, upstream_len(n)).expect("read");
        let nb_up: Vec<f32> = read_back(
            &ctx,
            "nb upstream",
            &loss.neighbour_upstream,
            upstream_len(nn),
        )
        .expect("read");

        let mask = loss.read_mask(&ctx).expect("mask");
        let flips = mask
            .iter()
            .zip(&pixels)
            .filter(|(g, c)| **g != c.valid)
            .count();
        let chosen: Vec<u32> = cpu_samples.iter().map(|s| s.pixel).collect();
        let next = (rng.next_u64(), cpu_rng.next_u64());
        // |x' - x| has a kink at 0: where e is within a few hundred roundings of a
        // reprojected coordinate (ulp(64 px) = 4e-6 px), its direction (ex, ey) / e, and
        // with it the depth gradient, is set by rounding on either side. Those reference
        // pixels and the neighbour pixels their taps feed are compared separately.
        let recs: Vec<u32> = read_back(&ctx, "geo", &loss.geo, GEO_RECORD_WORDS * n).expect("read");
        let kink: Vec<bool> = pixels.iter().map(|p| p.valid && p.error < KINK).collect();
        let mut near_kink = vec![false; nn];
        let nw = nb.out.width;
        for p in (0..n).filter(|&p| kink[p]) {
            let tap = recs[GEO_RECORD_WORDS * p + 1] as usize;
            for q in [tap, tap + 1, tap + nw, tap + nw + 1] {
                near_kink[q] = true;
            }
        }
        let plane =
            |v: &[f32], at: usize, len: usize| minus(&v[at..at + len], &initial[at..at + len]);
        let (g_depth, c_depth) = (plane(&after, 8 * n, n), to64(&plane(&cpu_planes, 8 * n, n)));
        let (g_normal, c_normal) = (
            plane(&after, 4 * n, 3 * n),
            to64(&plane(&cpu_planes, 4 * n, 3 * n)),
        );
        let (g_dist, c_dist) = (plane(&after, 7 * n, n), to64(&plane(&cpu_planes, 7 * n, n)));
        let g_nb = &nb_up[8 * nn..9 * nn];
        let c_nb = to64(&cpu_nb_depth);
        let all = |_: usize| true;
        let smooth = |p: usize| !kink[p];
        let nb_smooth = |q: usize| !near_kink[q];
        let errs = [
            ("geometric", rel(got.geometric, values.geometric), 1e-5),
            ("ncc", rel(got.ncc, values.ncc), 1e-5),
            ("d depth", rel_err_where(&g_depth, &c_depth, smooth), 5e-5),
            ("d depth, all", rel_err_where(&g_depth, &c_depth, all), 1e-2),
            ("d normal", rel_err_where(&g_normal, &c_normal, all), 3e-5),
            ("d distance", rel_err_where(&g_dist, &c_dist, all), 3e-5),
            (
                "neighbour d depth",
                rel_err_where(g_nb, &c_nb, nb_smooth),
                5e-5,
            ),
            (
                "neighbour d depth, all",
                rel_err_where(g_nb, &c_nb, all),
                1e-2,
            ),
        ];
        // The geometric term in f64 on the same inputs: both f32 sides are about as far
        // from it.
        let (count64, depth64, nb64) = geometric_f64(&r, &nb, &settings);
        let cpu_depth = plane(&cpu_planes, 8 * n, n);
        let vs64 = [
            ("gpu d depth", rel_err_where(&g_depth, &depth64, smooth)),
            ("cpu d depth", rel_err_where(&cpu_depth, &depth64, smooth)),
            ("gpu neighbour", rel_err_where(g_nb, &nb64, nb_smooth)),
            (
                "cpu neighbour",
                rel_err_where(&cpu_nb_depth, &nb64, nb_smooth),
            ),
        ];
        eprintln!(
            "multi-view {}x{} / {}x{} (ncc_scale {}): mask {} px (cpu {}, f64 {count64}, \
             {flips} differ, {} at the kink e < {KINK} px), {} samples, {} kept; geometric \
             {} (cpu {}), ncc {} (cpu {}); relative errors vs the cpu (values; gradients: \
             max error / max |cpu|, tolerance) {errs:?}; vs f64 (smooth pixels) {vs64:?}",
            ref_size.0,
            ref_size.1,
            nb_size.0,
            nb_size.1,
            config.ncc_scale,
            got.mask_pixels,
            geo.count,
            kink.iter().filter(|k| **k).count(),
            loss.samples().len(),
            got.ncc_kept,
            got.geometric,
            values.geometric,
            got.ncc,
            values.ncc,
        );
        assert!(geo.count > 100, "{} mask pixels", geo.count);
        assert_eq!(flips, 0);
        assert_eq!(got.mask_pixels, geo.count);
        assert_eq!(loss.samples(), &chosen[..]);
        assert!(got.ncc_kept > 50, "{got:?}");
        assert_eq!(next.0, next.1, "the generators diverged");
        for (name, e, tol) in errs {
            assert!(e < tol, "{name}: {e:.2e}");
        }
        for (name, e) in vs64 {
            assert!(e < 5e-5, "{name} vs f64: {e:.2e}");
        }
        // The planes without gradients are untouched; the neighbour's are zero.
        assert!(after[..4 * n]
            .iter()
            .zip(&initial)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(nb_up[..8 * nn].iter().all(|v| *v == 0.0));

        // Deterministic: the same start gives the same bits.
        let upstream2 = storage_from(&ctx, "upstream", &initial).expect("upload");
        let again = loss
            .run(
                &ctx,
                &frames(&r, &nb),
                &settings,
                &mut Xoshiro256PlusPlus::new(seed),
                &upstream2,
            )
            .expect("gpu");
        let after2: Vec<f32> =
            read_back(&ctx, "upstream", &upstream2, upstream_len(n)).expect("read");
        let nb_up2: Vec<f32> = read_back(
            &ctx,
            "nb upstream",
            &loss.neighbour_upstream,
            upstream_len(nn),
        )
        .expect("read");
        assert_eq!(again, got);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert!(bits(&after2) == bits(&after) && bits(&nb_up2) == bits(&nb_up));
    }
}

#[test]
fn views_without_overlap_give_zero_losses_and_leave_the_upstream_alone() {
    let Some(ctx) = test_context() else { return };
    let gs = GpuSurfels::upload(&ctx, &model_surfels(42).params()).expect("surfels");
    let centre = DVec3::new(0.3, 0.2, 3.4);
    let r = view(
        &ctx,
        &gs,
        look_at("reference", centre, DVec3::ZERO, 64, 48),
        1.0,
    );
    // The neighbour looks away from the sphere: every reference point is behind it.
    let nb = view(
        &ctx,
        &gs,
        look_at("neighbour", centre, 2.0 * centre, 64, 48),
        1.0,
    );
    let n = 64 * 48;
    let config = config(0.5, 0.5, 1.0, 10, 1.0);
    let settings = config.multi_view_settings();
    let mut init_rng = SplitMix64::new(3);
    let initial: Vec<f32> = (0..upstream_len(n))
        .map(|_| init_rng.range_f32(-1.0, 1.0))
        .collect();
    let (values, _, cpu_nb, mut cpu_rng) = cpu_step(&r, &nb, &config, &initial, 9);
    let mut loss = GpuMultiViewLoss::new(&ctx, (64, 48), (64, 48)).expect("scratch");
    ctx.queue.write_buffer(
        &loss.neighbour_upstream,
        0,
        bytemuck::cast_slice(&vec![f32::NAN; upstream_len(n)]),
    );
    let upstream = storage_from(&ctx, "upstream", &initial).expect("upload");
    let mut rng = Xoshiro256PlusPlus::new(9);
    let got = loss
        .run(&ctx, &frames(&r, &nb), &settings, &mut rng, &upstream)
        .expect("gpu");
    let after: Vec<f32> = read_back(&ctx, "upstream", &upstream, upstream_len(n)).expect("read");
    let nb_up: Vec<f32> =
        read_back(&ctx, "nb", &loss.neighbour_upstream, upstream_len(n)).expect("read");
    eprintln!("no overlap: gpu {got:?}, cpu {values:?}");
    assert_eq!(got, MultiViewValues::default());
    assert_eq!((values.geometric, values.ncc), (0.0, 0.0));
    assert!(loss.samples().is_empty());
    assert!(after
        .iter()
        .zip(&initial)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    assert!(nb_up.iter().all(|v| *v == 0.0));
    assert!(cpu_nb.iter().all(|v| *v == 0.0));
    assert_eq!(rng.next_u64(), Xoshiro256PlusPlus::new(9).next_u64());
    assert_eq!(cpu_rng.next_u64(), Xoshiro256PlusPlus::new(9).next_u64());
}

/// Random packed records of `count` surfels (every slot, padding included).
fn packed(ctx: &GpuContext, count: usize, seed: u64) -> (Vec<f32>, GpuSurfelGrads) {
    let mut rng = SplitMix64::new(seed);
    let raw: Vec<f32> = (0..count * GRAD_STRIDE)
        .map(|_| rng.range_f32(-1.0, 1.0))
        .collect();
    let grads = storage_from(ctx, "packed grads", &raw).expect("upload");
    (raw, GpuSurfelGrads { grads, count })
}

fn grad_bits(g: &SurfelGrads<f32>) -> Vec<u32> {
    g.means
        .as_flattened()
        .iter()
        .chain(g.rotations.as_flattened())
        .chain(g.log_scales.as_flattened())
        .chain(&g.opacity_logits)
        .chain(g.sh.as_flattened())
        .chain(g.mean2d.as_flattened())
        .chain(g.mean2d_abs.as_flattened())
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn parameter_grads_add_as_the_trainer() {
    let Some(ctx) = test_context() else { return };
    let count = 777;
    let (dst_raw, dst) = packed(&ctx, count, 1);
    let (_, src) = packed(&ctx, count, 2);
    let mut cpu = dst.read(&ctx).expect("read");
    train::step::add_parameter_grads(&mut cpu, &src.read(&ctx).expect("read"));
    add_parameter_grads(&ctx, &dst, &src).expect("gpu add");
    let gpu = dst.read(&ctx).expect("read");
    assert_eq!(grad_bits(&gpu), grad_bits(&cpu));
    // The screen-space slots and the padding keep the destination's bits.
    let raw: Vec<f32> = read_back(&ctx, "packed", &dst.grads, count * GRAD_STRIDE).expect("read");
    for i in 0..count {
        for slot in GRAD_OFFSETS[3] + 1..GRAD_OFFSETS[4] {
            let k = i * GRAD_STRIDE + slot;
            assert_eq!(
                raw[k].to_bits(),
                dst_raw[k].to_bits(),
                "surfel {i} slot {slot}"
            );
        }
    }
    let (_, other) = packed(&ctx, count + 1, 3);
    assert!(matches!(
        add_parameter_grads(&ctx, &dst, &other),
        Err(GpuError::Invalid { .. })
    ));
    assert!(matches!(
        add_parameter_grads(&ctx, &dst, &dst),
        Err(GpuError::Invalid { .. })
    ));
    let empty = GpuSurfelGrads {
        grads: storage_zeroed::<f32>(&ctx, "empty", 1).expect("alloc"),
        count: 0,
    };
    let empty2 = GpuSurfelGrads {
        grads: storage_zeroed::<f32>(&ctx, "empty", 1).expect("alloc"),
        count: 0,
    };
    add_parameter_grads(&ctx, &empty, &empty2).expect("nothing to add");
}

#[test]
fn bad_inputs_are_errors_and_leave_the_generator_alone() {
    let Some(ctx) = test_context() else { return };
    assert!(GpuMultiViewLoss::new(&ctx, (0, 5), (5, 5)).is_err());
    assert!(GpuGreyImage::upload(&ctx, &[0.5; 5], 2, 3).is_err());
    let gs = GpuSurfels::upload(&ctx, &model_surfels(43).params()).expect("surfels");
    let (w, h) = (40u32, 32u32);
    let r = view(
        &ctx,
        &gs,
        look_at("reference", DVec3::new(0.3, 0.2, 3.4), DVec3::ZERO, w, h),
        1.0,
    );
    let nb = view(
        &ctx,
        &gs,
        look_at("neighbour", DVec3::new(0.6, 0.3, 3.3), DVec3::ZERO, w, h),
        1.0,
    );
    let n = (w * h) as usize;
    let settings = config(0.5, 0.5, 1.0, 10, 1.0).multi_view_settings();
    let upstream = storage_zeroed::<f32>(&ctx, "upstream", upstream_len(n)).expect("alloc");
    let mut rng = Xoshiro256PlusPlus::new(1);
    let mut loss =
        GpuMultiViewLoss::new(&ctx, (w as usize, h as usize), (w as usize, 31)).expect("scratch");
    let e = loss.run(&ctx, &frames(&r, &nb), &settings, &mut rng, &upstream);
    assert!(matches!(e, Err(GpuError::Invalid { .. })), "{e:?}");
    let mut loss = GpuMultiViewLoss::new(&ctx, (w as usize, h as usize), (w as usize, h as usize))
        .expect("scratch");
    let short = storage_zeroed::<f32>(&ctx, "short", upstream_len(n) - 1).expect("alloc");
    let e = loss.run(&ctx, &frames(&r, &nb), &settings, &mut rng, &short);
    assert!(matches!(e, Err(GpuError::LengthMismatch { .. })), "{e:?}");
    let e = loss.run(
        &ctx,
        &frames(&r, &nb),
        &settings,
        &mut rng,
        &r.frame.images.pixels,
    );
    assert!(matches!(e, Err(GpuError::Invalid { .. })), "{e:?}");
    // Grey images of another scale than the settings'.
    let half = MultiViewSettings {
        ncc_scale: 0.5,
        ..settings
    };
    let e = loss.run(&ctx, &frames(&r, &nb), &half, &mut rng, &upstream);
    assert!(matches!(e, Err(GpuError::Invalid { .. })), "{e:?}");
    assert_eq!(rng, Xoshiro256PlusPlus::new(1));
    // Without the NCC term the grey images are not used, as on the CPU.
    let off = MultiViewSettings {
        ncc_weight: 0.0,
        ..half
    };
    let v = loss
        .run(&ctx, &frames(&r, &nb), &off, &mut rng, &upstream)
        .expect("geometric only");
    assert!(v.mask_pixels > 0 && v.ncc == 0.0, "{v:?}");
    assert_eq!(rng, Xoshiro256PlusPlus::new(1));
}
