//! The registry of named benchmarks for `toposurfel bench`, one module per area. Each module's
//! `register` appends its benchmarks with fixed sizes and seeds.

use eval::bench::Benchmark;

mod scene;
mod splat;

/// Every benchmark, in a stable order.
pub fn all() -> Vec<Benchmark> {
    let mut list = Vec::new();
    splat::register(&mut list);
    scene::register(&mut list);
    list
}
