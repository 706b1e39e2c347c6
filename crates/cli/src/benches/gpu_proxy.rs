//! The proxy-mesh benchmarks of `benches::proxy` on the wgpu backend, side by side with them
//! (`toposurfel bench proxy_fwd_r128`): the same 500k bumpy-sphere points, DPSR forward (upload of
//! the points, fixed-point scatter, FFTs, spectral solve) and marching cubes on the device, the
//! mesh left there; the backward runs the DPSR adjoint from a fixed field gradient (the CPU's
//! vertex-to-field backward of the first forward, uploaded once), because the marching-cubes
//! vertex backward is not on the device yet. Each run waits for the device. The 512^3 size is
//! the H100 benchmark; it needs several GiB of device memory.

use super::proxy::{points, with_peak};
use eval::bench::Benchmark;
use gpu::buffers::storage_from;
use gpu::dpsr::GpuDpsr;
use gpu::isosurface::marching_cubes_device;
use gpu::{GpuContext, GpuError};
use mesh::dpsr::DpsrSolver;
use mesh::isosurface::{marching_cubes_padded, vertex_positions_backward};

/// The CPU's field gradient for the benchmark's loss (every vertex pulled along x).
fn field_gradient(p: &[[f32; 3]], n: &[[f32; 3]], r: usize) -> Result<Vec<f32>, String> {
    let mut solver = DpsrSolver::<f32>::new(r, 0.0).map_err(|e| e.to_string())?;
    let phi = solver.forward(p, n).map_err(|e| e.to_string())?;
    let iso = marching_cubes_padded(phi, [r; 3], 0.0, 0.5).map_err(|e| e.to_string())?;
    let gv = vec![[1.0f32, 0.0, 0.0]; iso.vertex_count()];
    let mut gphi = vec![0.0f32; r * r * r];
    vertex_positions_backward(&iso.crossings, phi, 0.0, 0.5, &gv, &mut gphi);
    Ok(gphi)
}

fn closure(name: &'static str, r: usize, backward: bool) -> Result<Box<dyn FnMut()>, String> {
    let ctx = GpuContext::new().map_err(|e| e.to_string())?;
    eprintln!("{name} on {}", ctx.describe());
    let (p, n) = points();
    let gphi = if backward {
        let g = field_gradient(&p, &n, r)?;
        Some(storage_from(&ctx, "field gradient", &g).map_err(|e| e.to_string())?)
    } else {
        None
    };
    let mut dpsr = GpuDpsr::new(&ctx, r, 0.0).map_err(|e| e.to_string())?;
    Ok(with_peak(name, move || {
        let run = |dpsr: &mut GpuDpsr| -> Result<(), GpuError> {
            dpsr.forward(&ctx, &p, &n)?;
            let mesh = marching_cubes_device(&ctx, dpsr.field_buffer(), [r; 3], 0.0, Some(0.5))?;
            std::hint::black_box(mesh.vertex_count);
            if let Some(g) = &gphi {
                dpsr.backward_device(&ctx, g)?;
            }
            Ok(())
        };
        if let Err(e) = run(&mut dpsr) {
            eprintln!("{name}: {e}");
        }
    }))
}

fn bench(name: &'static str, size: &'static str, r: usize, backward: bool) -> Benchmark {
    Benchmark {
        name,
        size,
        repeats: if r >= 512 { 3 } else { 5 },
        setup: Box::new(move || match closure(name, r, backward) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("{name}: skipped ({e}); the time is of an empty run");
                Box::new(|| {})
            }
        }),
    }
}

/// Appends the device proxy benchmarks.
pub fn register(list: &mut Vec<Benchmark>) {
    for (r, fwd, fwdbwd) in [
        (128, "gpu_proxy_fwd_r128", "gpu_proxy_fwdbwd_r128"),
        (256, "gpu_proxy_fwd_r256", "gpu_proxy_fwdbwd_r256"),
        (512, "gpu_proxy_fwd_r512", "gpu_proxy_fwdbwd_r512"),
    ] {
        let size = match r {
            128 => "R=128, 500k points",
            256 => "R=256, 500k points",
            _ => "R=512, 500k points",
        };
        list.push(bench(fwd, size, r, false));
        list.push(bench(fwdbwd, size, r, true));
    }
}
