//! The benchmark harness: named benchmarks at fixed sizes and seeds, timed over repeats, reported
//! as JSON (median and spread). Timings are never asserted anywhere; they are recorded in
//! BENCHMARKS.md with the machine and date.

use serde::Serialize;
use std::time::Instant;

/// One named benchmark: `setup` builds the inputs once (untimed) and returns the closure to time.
pub struct Benchmark {
    pub name: &'static str,
    /// Human-readable size, e.g. "400x400, 200k surfels".
    pub size: &'static str,
    pub repeats: usize,
    pub setup: Box<dyn Fn() -> Box<dyn FnMut()>>,
}

/// Timing of one benchmark, in milliseconds.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    pub name: String,
    pub size: String,
    pub threads: usize,
    /// The instruction set of the lane kernels (`splat::simd::Level::name`).
    pub simd: String,
    pub repeats: usize,
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
}

/// Runs `bench` once untimed (warm-up), then `repeats` timed runs (`bench.repeats` unless
/// overridden).
pub fn run(bench: &Benchmark, repeats: Option<usize>) -> BenchResult {
    let mut f = (bench.setup)();
    f();
    let repeats = repeats.unwrap_or(bench.repeats).max(1);
    let mut times: Vec<f64> = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    BenchResult {
        name: bench.name.to_string(),
        size: bench.size.to_string(),
        threads: rayon::current_num_threads(),
        simd: splat::simd::level().name().to_string(),
        repeats,
        median_ms: times[times.len() / 2],
        min_ms: times[0],
        max_ms: times[times.len() - 1],
    }
}
