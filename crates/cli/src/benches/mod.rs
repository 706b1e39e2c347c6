//! The registry of named benchmarks for `toposurfel bench`, one module per area. Each module's
//! `register` appends its benchmarks with fixed sizes and seeds.

use eval::bench::Benchmark;

/// Every benchmark, in a stable order.
pub fn all() -> Vec<Benchmark> {
    let list = Vec::new();
    list
}
