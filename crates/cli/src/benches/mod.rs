//! The registry of named benchmarks for `toposurfel bench`, one module per area. Each module's
//! `register` appends its benchmarks with fixed sizes and seeds.

use eval::bench::Benchmark;

mod evaluation;
mod gpu;
mod gpu_proxy;
mod proxy;
mod raster;
mod scene;
mod splat;
mod stage2;
mod train;
mod tsdf;

/// Every benchmark, in a stable order.
pub fn all() -> Vec<Benchmark> {
    let mut list = Vec::new();
    splat::register(&mut list);
    gpu::register(&mut list);
    scene::register(&mut list);
    proxy::register(&mut list);
    gpu_proxy::register(&mut list);
    raster::register(&mut list);
    tsdf::register(&mut list);
    evaluation::register(&mut list);
    train::register(&mut list);
    stage2::register(&mut list);
    list
}
