//! Benchmarks of the wgpu renderer (issue 8), side by side with `splat`'s CPU renderer: forward
//! and forward+backward of the 400x400 view with 100k surfels of `splat_forward_100k` /
//! `splat_fwd_bwd_100k` (same camera, surfels, settings and upstream gradients), so the two
//! pairs of numbers compare directly when run together (`toposurfel bench 100k`).
//!
//! The surfels are uploaded once in the setup (training keeps them on the device); each timed run
//! is a full `gpu::render` (projection, binning with its total read-back, sort, compositing) and,
//! for the backward, `gpu::render_backward` including the upload of the upstream gradients; both
//! wait for the device. Images are not read back. Without a wgpu adapter the benchmarks print why
//! and time an empty closure.

use super::splat::{camera, surfels};
use eval::bench::Benchmark;
use gpu::project::GpuSurfels;
use gpu::{GpuContext, GpuError};
use splat::{CameraF, RenderGrads, RenderSettings};

/// The timed closure, or the reason there is none.
fn gpu_closure(n: usize, px: u32, backward: bool) -> Result<Box<dyn FnMut()>, GpuError> {
    let ctx = GpuContext::new()?;
    eprintln!("gpu benchmark on {}", ctx.describe());
    let s = surfels(n);
    let gs = GpuSurfels::upload(&ctx, &s.params())?;
    let cam = CameraF::<f32>::new(&camera(px));
    let settings = RenderSettings {
        background: [1.0; 3],
        sh_degree: 3,
        ..RenderSettings::default()
    };
    let frame = gpu::render(&ctx, &gs, &cam, &settings)?;
    eprintln!("{} intersections", frame.bins.total);
    // The upstream gradients of `benches::splat`.
    let npix = (px * px) as usize;
    let d_rgb: Vec<f32> = (0..3 * npix)
        .map(|i| ((i % 13) as f32 - 6.0) * 1e-3)
        .collect();
    let d_normal = d_rgb.clone();
    let d_depth: Vec<f32> = (0..npix).map(|i| ((i % 7) as f32 - 3.0) * 1e-3).collect();
    Ok(Box::new(move || {
        let frame = match gpu::render(&ctx, &gs, &cam, &settings) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("gpu render failed: {e}");
                return;
            }
        };
        if backward {
            let g = RenderGrads {
                d_rgb: &d_rgb,
                d_normal: &d_normal,
                d_depth: &d_depth,
                ..RenderGrads::default()
            };
            if let Err(e) = std::hint::black_box(gpu::render_backward(&ctx, &gs, &frame, &g)) {
                eprintln!("gpu backward failed: {e}");
            }
        }
    }))
}

fn bench(name: &'static str, size: &'static str, n: usize, backward: bool) -> Benchmark {
    Benchmark {
        name,
        size,
        repeats: 5,
        setup: Box::new(move || match gpu_closure(n, 400, backward) {
            Ok(f) => f,
            Err(GpuError::NoAdapter(e)) => {
                eprintln!("{name}: skipped, no wgpu adapter ({e}); the time is of an empty run");
                Box::new(|| {})
            }
            Err(e) => {
                eprintln!("{name}: skipped, GPU setup failed ({e}); the time is of an empty run");
                Box::new(|| {})
            }
        }),
    }
}

/// Appends the GPU renderer benchmarks.
pub fn register(list: &mut Vec<Benchmark>) {
    list.push(bench(
        "gpu_render_fwd_400_100k",
        "400x400, 100k surfels",
        100_000,
        false,
    ));
    list.push(bench(
        "gpu_render_fwdbwd_400_100k",
        "400x400, 100k surfels",
        100_000,
        true,
    ));
}
