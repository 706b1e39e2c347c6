//! `gpu::orientation::GpuOrientation` against
//! `train::stage2::orientation::Orientation::accumulate`, on lavapipe or the local GPU (moved from
//! `gpu`'s unit tests: the references are `train`'s).

use glam::DVec3;
use gpu::buffers::storage_from;
use gpu::orientation::*;
use gpu::testing::test_context;
use scene::rng::SplitMix64;
use train::stage2::orientation::Orientation;

fn random_means(rng: &mut SplitMix64, n: usize) -> Vec<[f32; 3]> {
    (0..n)
        .map(|_| [0; 3].map(|_| rng.range_f32(-3.0, 3.0)))
        .collect()
}

fn random_radii(rng: &mut SplitMix64, n: usize) -> Vec<u32> {
    (0..n)
        .map(|_| {
            if rng.next_u32().is_multiple_of(3) {
                0
            } else {
                rng.next_u32() % 40 + 1
            }
        })
        .collect()
}

#[test]
fn accumulation_matches_train() {
    let Some(ctx) = test_context() else { return };
    let n = 5003;
    let mut rng = SplitMix64::new(0x0A);
    let mut means = random_means(&mut rng, n);
    // Edge cases of normalize_or_zero: a mean at a camera centre (zero direction) and
    // non-finite means (zero direction), both visible.
    let centres: Vec<[f64; 3]> = (0..5)
        .map(|_| [0; 3].map(|_| f64::from(rng.range_f32(-8.0, 8.0))))
        .collect();
    means[7] = centres[0].map(|c| c as f32);
    means[8] = [f32::NAN, 0.0, 1.0];
    means[9] = [f32::INFINITY, 0.0, 1.0];
    let signs: Vec<f32> = (0..n)
        .map(|_| {
            if rng.next_u32().is_multiple_of(2) {
                1.0
            } else {
                -1.0
            }
        })
        .collect();
    // A nonzero start, as after some iterations and a decay, with a few -0.
    let mut start: Vec<[f32; 3]> = (0..n)
        .map(|_| [0; 3].map(|_| rng.range_f32(-2.0, 2.0)))
        .collect();
    start[7] = [-0.0; 3];
    start[10] = [-0.0; 3];
    let mut cpu = Orientation {
        signs: signs.clone(),
        view_acc: start.clone(),
    };
    let gpu = GpuOrientation::upload(&ctx, &signs, &start).expect("upload");
    let mb = storage_from(&ctx, "means", &means).expect("upload");
    // Views accumulated one per submit, then two in one encoder.
    let mut encoder = ctx.encoder("two views");
    let mut keep = Vec::new();
    for (v, &c) in centres.iter().enumerate() {
        let mut radii = random_radii(&mut rng, n);
        radii[8..=10].fill(3);
        // Surfel 7 sits at the first centre and is seen only from there.
        radii[7] = if v == 0 { 3 } else { 0 };
        cpu.accumulate(&means, &radii, DVec3::from(c));
        let rb = storage_from(&ctx, "radii", &radii).expect("upload");
        if v < 3 {
            gpu.accumulate(&ctx, &mb, &rb, c).expect("accumulate");
        } else {
            gpu.encode_accumulate(&ctx, &mut encoder, &mb, &rb, c)
                .expect("encode");
            keep.push(rb);
        }
    }
    ctx.submit_and_wait("two views", encoder).expect("submit");
    let got = gpu.download_view_acc(&ctx).expect("download");
    let (mut err, mut bits) = (0f64, 0usize);
    for (a, b) in got.as_flattened().iter().zip(cpu.view_acc.as_flattened()) {
        if a.to_bits() != b.to_bits() {
            bits += 1;
        }
        if a.is_nan() || b.is_nan() {
            assert!(a.is_nan() && b.is_nan(), "NaN mismatch: {a} vs {b}");
            continue;
        }
        err = err.max((f64::from(*a) - f64::from(*b)).abs() / f64::from(b.abs()).max(1.0));
    }
    eprintln!(
        "orientation, {n} surfels, {} views: max err / max(1, |acc|) {err:.2e}, {bits} of {} \
         values differ in bits",
        centres.len(),
        3 * n
    );
    assert!(err <= 1e-6, "{err:.3e}");
    // The zero direction was added: -0 became +0, as on the CPU.
    assert_eq!(got[7].map(f32::to_bits), [0; 3]);
    assert_eq!(cpu.view_acc[7].map(f32::to_bits), [0; 3]);
    assert_eq!(gpu.download_signs(&ctx).expect("signs"), signs);
}
