//! `gpu::losses::GpuRgbLoss` (L1 + SSIM, with and without exposure) against
//! `train::losses::rgb_loss` and `rgb_loss_exposed`, on lavapipe or the local GPU (moved from
//! `gpu`'s unit tests: the references are `train`'s).

use gpu::context::GpuContext;
use gpu::losses::*;
use gpu::testing::{noisy_image_pair, test_context};

const LAMBDA: f32 = 0.2;

/// `(max |a - b| / max |b|)` over the gradient.
fn grad_error(a: &[f32], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((f64::from(*x) - y).abs()));
    err / scale
}

fn rel(a: f32, b: f64) -> f64 {
    (f64::from(a) - b).abs() / b.abs().max(1e-12)
}

/// Runs the GPU and both CPU precisions on one image pair, prints and checks the errors.
fn compare(ctx: &GpuContext, w: usize, h: usize, c: usize, seed: u64, exposure: [f32; 2]) {
    let (render, gt) = noisy_image_pair(w, h, c, seed);
    let n = render.len();
    let (gpu, ggrad) =
        rgb_loss_host(ctx, &render, &gt, w, h, c, LAMBDA, exposure).expect("gpu loss");

    // The CPU in f32 (what training runs) and in f64 (the exact value).
    use train::losses::ssim::SsimScratch;
    let (mut g32, mut s32, mut k32) = (vec![0.0f32; n], SsimScratch::default(), vec![0.0f32; n]);
    let r64: Vec<f64> = render.iter().map(|&v| f64::from(v)).collect();
    let t64: Vec<f64> = gt.iter().map(|&v| f64::from(v)).collect();
    let (mut g64, mut s64, mut k64) = (vec![0.0f64; n], SsimScratch::default(), vec![0.0f64; n]);
    let (c32, d32, c64, d64) = if exposure == [0.0, 0.0] {
        let c32 = train::losses::rgb_loss(&render, &gt, w, h, c, LAMBDA, &mut g32, &mut s32);
        let c64 =
            train::losses::rgb_loss(&r64, &t64, w, h, c, f64::from(LAMBDA), &mut g64, &mut s64);
        (c32, [0.0f32; 2], c64, [0.0f64; 2])
    } else {
        use train::losses::photometric::rgb_loss_exposed;
        let (c32, d32) = rgb_loss_exposed(
            &render, &gt, w, h, c, LAMBDA, exposure, &mut g32, &mut s32, &mut k32,
        );
        let e64 = exposure.map(f64::from);
        let (c64, d64) = rgb_loss_exposed(
            &r64,
            &t64,
            w,
            h,
            c,
            f64::from(LAMBDA),
            e64,
            &mut g64,
            &mut s64,
            &mut k64,
        );
        (c32, d32, c64, d64)
    };
    let g32_64: Vec<f64> = g32.iter().map(|&v| f64::from(v)).collect();
    let errs = [
        rel(gpu.total, f64::from(c32.total)),
        rel(gpu.total, c64.total),
        rel(gpu.l1, c64.l1),
        rel(gpu.ssim, c64.ssim),
        grad_error(&ggrad, &g32_64),
        grad_error(&ggrad, &g64),
    ];
    eprintln!(
        "{w}x{h}x{c} exposure {exposure:?}: total {} (cpu f32 {}, f64 {}); relative error \
         of total vs f32 {:.2e}, vs f64 {:.2e}; l1 {:.2e}, ssim {:.2e} vs f64; gradient max \
         abs error / max |grad| vs f32 {:.2e}, vs f64 {:.2e}",
        gpu.total, c32.total, c64.total, errs[0], errs[1], errs[2], errs[3], errs[4], errs[5]
    );
    assert!(errs[0] < 1e-5 && errs[1] < 1e-5, "total {errs:?}");
    assert!(errs[2] < 1e-5 && errs[3] < 1e-5, "parts {errs:?}");
    assert!(errs[4] < 1e-4 && errs[5] < 1e-4, "gradient {errs:?}");
    if exposure != [0.0, 0.0] {
        for k in 0..2 {
            let e32 = rel(gpu.d_exposure[k], f64::from(d32[k]));
            let e64 = rel(gpu.d_exposure[k], d64[k]);
            eprintln!(
                "  d exposure[{k}]: gpu {} cpu f32 {} f64 {}; relative error vs f32 {e32:.2e}, \
                 vs f64 {e64:.2e}",
                gpu.d_exposure[k], d32[k], d64[k]
            );
            assert!(e32 < 1e-4 && e64 < 1e-4, "exposure {k}");
        }
    }
}

#[test]
fn losses_rgb_loss_matches_the_cpu() {
    let Some(ctx) = test_context() else { return };
    compare(&ctx, 96, 80, 3, 1, [0.0, 0.0]);
    compare(&ctx, 61, 47, 3, 2, [0.0, 0.0]);
    // Smaller than the window in one direction, and one channel.
    compare(&ctx, 7, 30, 1, 3, [0.0, 0.0]);
}

#[test]
fn losses_exposed_rgb_loss_matches_the_cpu() {
    let Some(ctx) = test_context() else { return };
    compare(&ctx, 96, 80, 3, 4, [0.15, -0.04]);
    compare(&ctx, 61, 47, 3, 5, [-0.2, 0.03]);
}
