//! `gpu::mask_loss::GpuMaskLoss` against its CPU twin `splat::mask_loss::mask_loss`, on lavapipe
//! or the local GPU.

use gpu::backward::upstream_len;
use gpu::buffers::{read_back, storage_from};
use gpu::composite::ALPHA_PLANE;
use gpu::mask_loss::GpuMaskLoss;
use gpu::testing::test_context;
use scene::rng::SplitMix64;
use splat::mask_loss::{mask_loss, ALPHA_CLAMP};

#[test]
fn mask_loss_matches_the_cpu_and_adds_into_the_alpha_plane_only() {
    let Some(ctx) = test_context() else { return };
    // Two workgroups and a partial third, so the partials and the finish both run.
    let (w, h) = (29usize, 21usize);
    let n = w * h;
    let mut rng = SplitMix64::new(3);
    // The render's planes: random everywhere, the alpha plane in (0, 1) with pixels inside both
    // clamped ranges; the mask soft on a few pixels, 0 or 1 elsewhere.
    let mut planes: Vec<f32> = (0..10 * n).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    for p in 0..n {
        planes[ALPHA_PLANE * n + p] = match p % 17 {
            0 => 0.2 * ALPHA_CLAMP as f32,
            1 => 1.0 - 0.2 * ALPHA_CLAMP as f32,
            _ => rng.range_f32(0.01, 0.99),
        };
    }
    let mask: Vec<f32> = (0..n)
        .map(|p| {
            if p % 7 == 0 {
                rng.range_f32(0.0, 1.0)
            } else {
                (rng.next_u32() % 2) as f32
            }
        })
        .collect();
    let alpha = &planes[ALPHA_PLANE * n..(ALPHA_PLANE + 1) * n];
    let weight = 0.3f32;
    let mut g32 = Vec::new();
    let v32 = mask_loss(alpha, &mask, weight, &mut g32);
    let a64: Vec<f64> = alpha.iter().map(|&x| f64::from(x)).collect();
    let m64: Vec<f64> = mask.iter().map(|&x| f64::from(x)).collect();
    let mut g64 = Vec::new();
    let v64 = mask_loss(&a64, &m64, f64::from(weight), &mut g64);

    // A non-zero upstream: the loss must add into the alpha plane and leave the rest alone.
    let up0: Vec<f32> = (0..upstream_len(n))
        .map(|_| rng.range_f32(-0.01, 0.01))
        .collect();
    let up = storage_from(&ctx, "upstream", &up0).expect("upload");
    let planes_buf = storage_from(&ctx, "planes", &planes).expect("upload");
    let mask_buf = storage_from(&ctx, "mask", &mask).expect("upload");
    let loss = GpuMaskLoss::new(&ctx, n).expect("alloc");
    loss.run(&ctx, &planes_buf, &mask_buf, weight, &up)
        .expect("run");
    let value = loss.read(&ctx).expect("read");
    let up1: Vec<f32> = read_back(&ctx, "upstream", &up, upstream_len(n)).expect("read");

    let alpha_plane = ALPHA_PLANE * n..(ALPHA_PLANE + 1) * n;
    assert!(
        (0..upstream_len(n))
            .filter(|i| !alpha_plane.contains(i))
            .all(|i| up1[i].to_bits() == up0[i].to_bits()),
        "planes other than alpha changed"
    );
    let top = g64.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    let grad_err = (0..n)
        .map(|p| {
            let want = f64::from(up0[ALPHA_PLANE * n + p]) + g64[p];
            (f64::from(up1[ALPHA_PLANE * n + p]) - want).abs()
        })
        .fold(0.0f64, f64::max)
        / top;
    let clamped_untouched = (0..n)
        .filter(|p| p % 17 < 2)
        .all(|p| up1[ALPHA_PLANE * n + p].to_bits() == up0[ALPHA_PLANE * n + p].to_bits());
    let value_err = (f64::from(value) - v64).abs() / v64.abs();
    let value_err32 = (value - v32).abs() / v32.abs();
    eprintln!(
        "mask loss {w}x{h}: value {value} (f64 {v64}, rel {value_err:.2e}; f32 CPU rel \
         {value_err32:.2e}); gradient max abs err / max |grad| {grad_err:.2e}"
    );
    assert!(clamped_untouched, "the clamp must pass no gradient");
    assert!(value_err < 1e-5, "value {value} against {v64}");
    assert!(grad_err < 1e-5, "gradient error {grad_err:.2e}");
    assert_eq!(g32.len(), n);
}

#[test]
fn mask_loss_refuses_short_buffers() {
    let Some(ctx) = test_context() else { return };
    let n = 64;
    let loss = GpuMaskLoss::new(&ctx, n).expect("alloc");
    let planes = storage_from(&ctx, "planes", &vec![0.5f32; 10 * n]).expect("upload");
    let short = storage_from(&ctx, "mask", &vec![1.0f32; n - 1]).expect("upload");
    let up = storage_from(&ctx, "upstream", &vec![0.0f32; upstream_len(n)]).expect("upload");
    assert!(loss.run(&ctx, &planes, &short, 1.0, &up).is_err());
    assert!(GpuMaskLoss::new(&ctx, 0).is_err());
}
