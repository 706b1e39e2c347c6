//! `gpu::adam::adam_step` against its CPU twin `splat::adam::adam_step`, on lavapipe or the
//! local GPU.

use gpu::adam::*;
use gpu::buffers::read_back;
use gpu::testing::test_context;
use scene::rng::SplitMix64;
use splat::adam::{AdamSettings, Moments};

fn max_rel(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let (x, y) = (f64::from(x), f64::from(y));
            (x - y).abs() / y.abs().max(1e-6)
        })
        .fold(0.0, f64::max)
}

#[test]
fn adam_matches_the_cpu_step_on_random_values() {
    let Some(ctx) = test_context() else { return };
    let n = 100_003;
    let mut rng = SplitMix64::new(7);
    let mut p: Vec<f32> = (0..n).map(|_| rng.range_f32(-2.0, 2.0)).collect();
    let settings = AdamSettings::default();
    // SH-like grouping: 3 of every 48 values at one rate, the rest at a twentieth of it.
    let lr = AdamLr {
        head: 2.5e-3,
        tail: 1.25e-4,
        period: 48,
        head_len: 3,
    };
    let grads0: Vec<f32> = (0..n).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let bufs = AdamBuffers::new(&ctx, &p, &grads0).expect("upload");
    let mut moments = Moments::zeros(n);
    let (mut worst_p, mut worst_m, mut worst_v) = (0.0f64, 0.0f64, 0.0f64);
    for step in 1..=5u64 {
        // Fresh gradients every step, some exactly zero (v = 0 exercises eps).
        let g: Vec<f32> = if step == 1 {
            grads0.clone()
        } else {
            (0..n)
                .map(|i| {
                    if i % 97 == 0 {
                        0.0
                    } else {
                        rng.range_f32(-1.0, 1.0)
                    }
                })
                .collect()
        };
        ctx.queue
            .write_buffer(&bufs.grads, 0, bytemuck::cast_slice(&g));
        splat::adam::adam_step(&mut p, &g, &mut moments, step, &settings, |i| {
            if i % 48 < 3 {
                lr.head
            } else {
                lr.tail
            }
        });
        adam_step(&ctx, &bufs, step, &settings, lr).expect("gpu adam");
        let gp: Vec<f32> = read_back(&ctx, "p", &bufs.params, n).expect("read p");
        let gm: Vec<f32> = read_back(&ctx, "m", &bufs.m, n).expect("read m");
        let gv: Vec<f32> = read_back(&ctx, "v", &bufs.v, n).expect("read v");
        worst_p = worst_p.max(max_rel(&gp, &p));
        worst_m = worst_m.max(max_rel(&gm, &moments.m));
        worst_v = worst_v.max(max_rel(&gv, &moments.v));
        // Keep both sides on identical state so errors do not compound across steps.
        ctx.queue
            .write_buffer(&bufs.params, 0, bytemuck::cast_slice(&p));
        ctx.queue
            .write_buffer(&bufs.m, 0, bytemuck::cast_slice(&moments.m));
        ctx.queue
            .write_buffer(&bufs.v, 0, bytemuck::cast_slice(&moments.v));
    }
    eprintln!("adam max relative error: params {worst_p:e}, m {worst_m:e}, v {worst_v:e}");
    assert!(worst_p < 1e-6 && worst_m < 1e-6 && worst_v < 1e-6);
}
