//! `gpu::surfel_terms` (density accumulators, scale loss, image error) against
//! `train::step::accumulate_density_stats`, `train::losses::scale` and `train::psnr`, on lavapipe
//! or the local GPU (moved from `gpu`'s unit tests: the references are `train`'s).

use gpu::backward::GRAD_STRIDE;
use gpu::buffers::storage_zeroed;
use gpu::buffers::{read_back, storage_from};
use gpu::error::GpuError;
use gpu::surfel_terms::*;
use gpu::testing::test_context;
use scene::rng::SplitMix64;
use splat::{RenderOutput, SurfelGrads};
use train::losses::scale::{min_axis, scale_loss};
use train::step::accumulate_density_stats;
use train::Model;

/// Radii with about a fifth zero (culled), the rest in 1..=40.
fn random_radii(rng: &mut SplitMix64, n: usize) -> Vec<u32> {
    (0..n)
        .map(|_| {
            if rng.next_u32().is_multiple_of(5) {
                0
            } else {
                1 + rng.next_u32() % 40
            }
        })
        .collect()
}

/// Packed records with every slot random in `[-scale, scale]`.
fn random_packed(rng: &mut SplitMix64, n: usize, scale: f32) -> Vec<f32> {
    (0..GRAD_STRIDE * n)
        .map(|_| rng.range_f32(-scale, scale))
        .collect()
}

/// The CPU's view of the packed records: only the fields `accumulate_density_stats` reads.
fn surfel_grads(packed: &[f32]) -> SurfelGrads {
    let n = packed.len() / GRAD_STRIDE;
    let mut g = SurfelGrads::zeros(n);
    for (i, r) in packed.chunks_exact(GRAD_STRIDE).enumerate() {
        g.mean2d[i] = [r[11], r[12]];
        g.mean2d_abs[i] = [r[13], r[14]];
    }
    g
}

fn rel_err(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    assert!(a.iter().all(|x| x.is_finite()), "non-finite GPU values");
    a.iter().zip(b).fold(0.0f64, |m, (&x, &y)| {
        let (x, y) = (f64::from(x), f64::from(y));
        m.max((x - y).abs() / y.abs().max(1e-30))
    })
}

#[test]
fn density_stats_match_train() {
    let Some(ctx) = test_context() else { return };
    let n = 3001;
    let mut rng = SplitMix64::new(11);
    // Nonzero starting accumulators, as after a few views.
    let start = DensityStatsHost {
        grad_accum: (0..n).map(|_| rng.range_f32(0.0, 0.01)).collect(),
        abs_grad_accum: (0..n).map(|_| rng.range_f32(0.0, 0.02)).collect(),
        denom: (0..n).map(|_| rng.next_u32() % 7).collect(),
        max_radii: (0..n).map(|_| (rng.next_u32() % 30) as f32).collect(),
    };
    let mut model = Model {
        grad_accum: start.grad_accum.clone(),
        abs_grad_accum: start.abs_grad_accum.clone(),
        denom: start.denom.clone(),
        max_radii: start.max_radii.clone(),
        ..Model::default()
    };
    let stats = GpuDensityStats::upload(&ctx, &start).expect("upload");
    // Two views, accumulated in one encoder each.
    for _ in 0..2 {
        let radii = random_radii(&mut rng, n);
        let packed = random_packed(&mut rng, n, 1e-3);
        let out = RenderOutput {
            radii: radii.clone(),
            ..RenderOutput::default()
        };
        accumulate_density_stats(&mut model, &out, &surfel_grads(&packed));
        let radii_buf = storage_from(&ctx, "radii", &radii).expect("upload");
        let grads_buf = storage_from(&ctx, "grads", &packed).expect("upload");
        stats
            .accumulate(&ctx, &radii_buf, &grads_buf)
            .expect("accumulate");
    }
    let got = stats.download(&ctx).expect("download");
    let e_grad = rel_err(&got.grad_accum, &model.grad_accum);
    let e_abs = rel_err(&got.abs_grad_accum, &model.abs_grad_accum);
    let bits_equal = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .filter(|(x, y)| x.to_bits() != y.to_bits())
            .count()
    };
    eprintln!(
        "density stats, {n} surfels, 2 views: grad_accum max rel err {e_grad:.2e} ({} of {n} \
         differ in bits), abs_grad_accum {e_abs:.2e} ({} differ)",
        bits_equal(&got.grad_accum, &model.grad_accum),
        bits_equal(&got.abs_grad_accum, &model.abs_grad_accum),
    );
    assert!(e_grad < 1e-6, "grad_accum {e_grad:.3e}");
    assert!(e_abs < 1e-6, "abs_grad_accum {e_abs:.3e}");
    assert_eq!(got.denom, model.denom);
    assert_eq!(got.max_radii, model.max_radii);
}

/// Log-scales in `[-5, 1]`, a few surfels with tied smallest components.
fn random_log_scales(rng: &mut SplitMix64, n: usize) -> Vec<[f32; 3]> {
    (0..n)
        .map(|i| {
            let mut s = [0; 3].map(|_| rng.range_f32(-5.0, 1.0));
            if i % 97 == 0 {
                s[2] = s[0].min(s[1]);
            }
            s
        })
        .collect()
}

#[test]
fn scale_loss_matches_train() {
    let Some(ctx) = test_context() else { return };
    let n = 4099;
    let weight = 0.5f32;
    let mut rng = SplitMix64::new(21);
    let log_scales = random_log_scales(&mut rng, n);
    let radii = random_radii(&mut rng, n);
    // A nonzero packed buffer the gradient is added into (a render backward's output), at
    // about the size of the added gradients so the comparison sees the addition.
    let packed = random_packed(&mut rng, n, 1e-3);
    let visible: Vec<bool> = radii.iter().map(|&r| r > 0).collect();
    let count = visible.iter().filter(|v| **v).count();

    let grad_of = |p: &[f32]| -> Vec<[f32; 3]> {
        p.chunks_exact(GRAD_STRIDE)
            .map(|r| [r[7], r[8], r[9]])
            .collect()
    };
    let mut cpu32 = grad_of(&packed);
    let v32 = scale_loss(&log_scales, &visible, weight, &mut cpu32);
    let s64: Vec<[f64; 3]> = log_scales.iter().map(|s| s.map(f64::from)).collect();
    let mut g64 = vec![[0.0f64; 3]; n];
    let v64 = scale_loss(&s64, &visible, f64::from(weight), &mut g64);

    let ls = storage_from(&ctx, "log scales", &log_scales).expect("upload");
    let rb = storage_from(&ctx, "radii", &radii).expect("upload");
    let gb = storage_from(&ctx, "grads", &packed).expect("upload");
    let loss = GpuScaleLoss::new(&ctx, n).expect("alloc");
    loss.run(&ctx, &ls, &rb, &gb, weight).expect("run");
    let value = loss.read(&ctx).expect("read");
    assert_eq!(loss.read_visible(&ctx).expect("read"), count);
    let after: Vec<f32> = read_back(&ctx, "grads", &gb, GRAD_STRIDE * n).expect("read");

    // Untouched slots bit for bit: everything but the smallest log-scale of visible surfels.
    for i in 0..n {
        let touched = visible[i].then(|| 7 + min_axis(&log_scales[i]));
        for j in 0..GRAD_STRIDE {
            if Some(j) != touched {
                let at = i * GRAD_STRIDE + j;
                assert_eq!(
                    after[at].to_bits(),
                    packed[at].to_bits(),
                    "surfel {i} slot {j}"
                );
            }
        }
    }
    let e_v32 = (f64::from(value) - f64::from(v32)).abs() / f64::from(v32).abs();
    let e_v64 = (f64::from(value) - v64).abs() / v64.abs();
    // Slots against the CPU's f32 result (same start, same addition): per value (which
    // cancellation between the start and the addition can inflate, so only reported) and
    // relative to the largest gradient.
    let gpu = grad_of(&after);
    let e_g32_each = rel_err(gpu.as_flattened(), cpu32.as_flattened());
    let top32 = cpu32
        .as_flattened()
        .iter()
        .fold(0.0f64, |m, v| m.max(f64::from(*v).abs()));
    let e_g32 = gpu
        .as_flattened()
        .iter()
        .zip(cpu32.as_flattened())
        .fold(0.0f64, |m, (&a, &b)| {
            m.max((f64::from(a) - f64::from(b)).abs())
        })
        / top32;
    // And the GPU's added amount against the f64 gradient, relative to the largest one.
    let top = g64
        .as_flattened()
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let start = grad_of(&packed);
    let e_g64 = gpu
        .as_flattened()
        .iter()
        .zip(start.as_flattened())
        .zip(g64.as_flattened())
        .fold(0.0f64, |m, ((&a, &s), &g)| {
            m.max((f64::from(a) - f64::from(s) - g).abs())
        })
        / top;
    eprintln!(
        "scale loss, {n} surfels ({count} visible), weight {weight}: value {value:.6e} vs \
         f32 {e_v32:.2e}, vs f64 {e_v64:.2e}; log-scale grads vs f32 (max abs err / max |grad|) \
         {e_g32:.2e}, per value {e_g32_each:.2e}; added amount vs f64 (max abs err / max \
         |grad|) {e_g64:.2e}"
    );
    assert!(e_v32 < 1e-5, "value vs f32 {e_v32:.3e}");
    assert!(e_v64 < 1e-5, "value vs f64 {e_v64:.3e}");
    assert!(e_g32 < 1e-5, "grads vs f32 {e_g32:.3e}");
    assert!(e_g64 < 1e-5, "grads vs f64 {e_g64:.3e}");

    // Deterministic: a second run adds the same amounts again and gives the same bits.
    loss.run(&ctx, &ls, &rb, &gb, weight).expect("run");
    assert_eq!(loss.read(&ctx).expect("read").to_bits(), value.to_bits());
}

#[test]
fn scale_loss_without_visible_surfels_or_weight_is_zero() {
    let Some(ctx) = test_context() else { return };
    let n = 700;
    let mut rng = SplitMix64::new(3);
    let log_scales = random_log_scales(&mut rng, n);
    let packed = random_packed(&mut rng, n, 1.0);
    let ls = storage_from(&ctx, "log scales", &log_scales).expect("upload");
    let gb = storage_from(&ctx, "grads", &packed).expect("upload");
    let loss = GpuScaleLoss::new(&ctx, n).expect("alloc");
    let unchanged = |what: &str| {
        let after: Vec<f32> = read_back(&ctx, "grads", &gb, GRAD_STRIDE * n).expect("read");
        assert!(
            after
                .iter()
                .zip(&packed)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{what}: grads changed"
        );
    };
    // Some visible first, so the zero below is written, not left over.
    let visible_radii = random_radii(&mut rng, n);
    let rb = storage_from(&ctx, "radii", &visible_radii).expect("upload");
    let scratch = storage_from(&ctx, "grads", &packed).expect("upload");
    loss.run(&ctx, &ls, &rb, &scratch, 1.0).expect("run");
    assert!(loss.read(&ctx).expect("read") > 0.0);

    let zero = storage_zeroed::<u32>(&ctx, "radii", n).expect("alloc");
    loss.run(&ctx, &ls, &zero, &gb, 1.0).expect("run");
    assert_eq!(loss.read(&ctx).expect("read"), 0.0);
    assert_eq!(loss.read_visible(&ctx).expect("read"), 0);
    unchanged("no visible surfel");
    let mut sink = vec![[0.0f32; 3]; n];
    assert_eq!(
        scale_loss(&log_scales, &vec![false; n], 1.0, &mut sink),
        0.0
    );

    // Visible surfels but weight 0: nothing recorded but the cleared value.
    loss.run(&ctx, &ls, &rb, &scratch, 1.0).expect("run");
    loss.run(&ctx, &ls, &rb, &gb, 0.0).expect("run");
    assert_eq!(loss.read(&ctx).expect("read"), 0.0);
    unchanged("zero weight");

    // Zero surfels: a valid, empty loss.
    let none = GpuScaleLoss::new(&ctx, 0).expect("alloc");
    none.run(&ctx, &ls, &zero, &gb, 1.0).expect("run");
    assert_eq!(none.read(&ctx).expect("read"), 0.0);

    // Short inputs are errors.
    let short = storage_zeroed::<f32>(&ctx, "short", 3 * n - 1).expect("alloc");
    let length = |r: Result<(), GpuError>| matches!(r, Err(GpuError::LengthMismatch { .. }));
    assert!(length(loss.run(&ctx, &short, &zero, &gb, 1.0)));
    assert!(length(loss.run(&ctx, &ls, &ls, &short, 1.0)));
    let short_radii = storage_zeroed::<u32>(&ctx, "short radii", n - 1).expect("alloc");
    assert!(length(loss.run(&ctx, &ls, &short_radii, &gb, 1.0)));
    unchanged("refused runs");
}

#[test]
fn image_error_psnr_matches_train() {
    let Some(ctx) = test_context() else { return };
    let (w, h) = (37usize, 23usize);
    let n = w * h;
    let len = 3 * n;
    let mut rng = SplitMix64::new(8);
    // The render as the compositor leaves it: RGB first, then the other planes (9 n values
    // as GpuImages::pixels), which must not enter the error.
    let pixels: Vec<f32> = (0..10 * n).map(|_| rng.range_f32(0.0, 1.0)).collect();
    let gt: Vec<f32> = pixels[..len]
        .iter()
        .map(|&v| (v + rng.range_f32(-0.1, 0.1)).clamp(0.0, 1.0))
        .collect();
    let want = train::psnr(&pixels[..len], &gt);
    let pb = storage_from(&ctx, "render", &pixels).expect("upload");
    let gb = storage_from(&ctx, "gt", &gt).expect("upload");
    let err = GpuImageError::new(&ctx, len).expect("alloc");
    err.run(&ctx, &pb, &gb).expect("run");
    let sum = err.read(&ctx).expect("read");
    let got = err.read_psnr(&ctx).expect("read");
    let sse: f64 = pixels[..len]
        .iter()
        .zip(&gt)
        .map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2))
        .sum();
    let e_sum = (f64::from(sum) - sse).abs() / sse;
    eprintln!(
        "image error {w}x{h}x3: sum rel err {e_sum:.2e}, psnr {got:.6} dB vs {want:.6} dB \
         (diff {:.2e} dB)",
        (got - want).abs()
    );
    assert!((got - want).abs() < 1e-4, "{got} vs {want}");
    assert_eq!(got, psnr_of(sum, len));

    // Identical images: +inf, as the CPU.
    err.run(&ctx, &gb, &gb).expect("run");
    assert!(err.read_psnr(&ctx).expect("read").is_infinite());
    assert!(train::psnr(&gt, &gt).is_infinite());
    assert!(psnr_of(1.0, 0).is_nan());

    // Sizes.
    assert!(matches!(
        GpuImageError::new(&ctx, 0),
        Err(GpuError::Invalid { .. })
    ));
    let short = storage_zeroed::<f32>(&ctx, "short", len - 1).expect("alloc");
    let length = |r: Result<(), GpuError>| matches!(r, Err(GpuError::LengthMismatch { .. }));
    assert!(length(err.run(&ctx, &short, &gb)));
    assert!(length(err.run(&ctx, &pb, &short)));
}
