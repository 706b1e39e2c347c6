//! Proxy-mesh benchmarks (issue 5): DPSR scatter + spectral solve + marching cubes, forward and
//! forward+backward, at R = 128, 256, 512 with 500k oriented points on a bumpy sphere; the FFTs
//! alone at the same sizes (the floor of the solve); marching cubes alone at 256^3. Each prints
//! the process's peak memory (VmHWM) after its warm-up run: run one benchmark per process
//! (`toposurfel bench proxy_fwdbwd_r512`) to read that benchmark's own peak.

use eval::bench::Benchmark;
use mesh::dpsr::DpsrSolver;
use mesh::isosurface::{marching_cubes_padded, vertex_positions_backward};

const POINTS: usize = 500_000;

/// Deterministic points on a bumpy sphere in the unit cube with outward normals.
pub(crate) fn points() -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut next = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut p, mut n) = (Vec::with_capacity(POINTS), Vec::with_capacity(POINTS));
    for _ in 0..POINTS {
        let z = 2.0 * next() - 1.0;
        let a = std::f64::consts::TAU * next();
        let s = (1.0 - z * z).sqrt();
        let d = [s * a.cos(), s * a.sin(), z];
        let r = 0.3 * (1.0 + 0.1 * (5.0 * a).sin() * (4.0 * z).cos());
        p.push(d.map(|x| (0.5 + r * x) as f32));
        n.push(d.map(|x| x as f32));
    }
    (p, n)
}

fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Wraps a benchmark body so that it reports the peak memory once, after the warm-up.
pub(crate) fn with_peak(name: &'static str, mut body: impl FnMut() + 'static) -> Box<dyn FnMut()> {
    let mut first = true;
    Box::new(move || {
        body();
        if first {
            first = false;
            if let Some(m) = peak_memory_mib() {
                eprintln!("{name}: peak memory (VmHWM) {m:.0} MiB");
            }
        }
    })
}

fn proxy(
    name: &'static str,
    size: &'static str,
    r: usize,
    backward: bool,
    repeats: usize,
) -> Benchmark {
    Benchmark {
        name,
        size,
        repeats,
        setup: Box::new(move || {
            let (p, n) = points();
            let solver = DpsrSolver::<f32>::new(r, 0.0);
            let mut solver = match solver {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("{name}: {e}");
                    return Box::new(|| {});
                }
            };
            let mut gphi = vec![0.0f32; r * r * r];
            with_peak(name, move || {
                let phi = match solver.forward(&p, &n) {
                    Ok(phi) => phi,
                    Err(e) => return eprintln!("{name}: {e}"),
                };
                let iso = match marching_cubes_padded(phi, [r; 3], 0.0, 0.5) {
                    Ok(m) => m,
                    Err(e) => return eprintln!("{name}: {e}"),
                };
                if backward {
                    // A loss pulling every vertex outward along x: unit vertex gradients.
                    let gv = vec![[1.0f32, 0.0, 0.0]; iso.vertex_count()];
                    gphi.fill(0.0);
                    vertex_positions_backward(&iso.crossings, phi, 0.0, 0.5, &gv, &mut gphi);
                    if let Err(e) = solver.backward(&p, &n, &gphi) {
                        eprintln!("{name}: {e}");
                    }
                }
            })
        }),
    }
}

fn ffts(name: &'static str, size: &'static str, r: usize, repeats: usize) -> Benchmark {
    Benchmark {
        name,
        size,
        repeats,
        setup: Box::new(move || match DpsrSolver::<f32>::new(r, 0.0) {
            Ok(mut s) => with_peak(name, move || {
                if let Err(e) = s.transforms_only() {
                    eprintln!("{name}: {e}");
                }
            }),
            Err(e) => {
                eprintln!("{name}: {e}");
                Box::new(|| {})
            }
        }),
    }
}

pub fn register(list: &mut Vec<Benchmark>) {
    list.push(proxy("proxy_fwd_r128", "R=128, 500k points", 128, false, 5));
    list.push(proxy(
        "proxy_fwdbwd_r128",
        "R=128, 500k points",
        128,
        true,
        5,
    ));
    list.push(ffts("proxy_fft_r128", "R=128: 3 rfft3 + 1 irfft3", 128, 5));
    list.push(proxy("proxy_fwd_r256", "R=256, 500k points", 256, false, 3));
    list.push(proxy(
        "proxy_fwdbwd_r256",
        "R=256, 500k points",
        256,
        true,
        3,
    ));
    list.push(ffts("proxy_fft_r256", "R=256: 3 rfft3 + 1 irfft3", 256, 3));
    list.push(proxy("proxy_fwd_r512", "R=512, 500k points", 512, false, 1));
    list.push(proxy(
        "proxy_fwdbwd_r512",
        "R=512, 500k points",
        512,
        true,
        1,
    ));
    list.push(ffts("proxy_fft_r512", "R=512: 3 rfft3 + 1 irfft3", 512, 1));
    list.push(Benchmark {
        name: "proxy_mc_r256",
        size: "256^3 padded, bumpy sphere",
        repeats: 5,
        setup: Box::new(|| {
            let r = 256usize;
            let mut v = Vec::with_capacity(r * r * r);
            for i in 0..r {
                for j in 0..r {
                    for k in 0..r {
                        let p = [i, j, k].map(|c| c as f32 / r as f32 - 0.5);
                        let d = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                        v.push(d - 0.3 - 0.02 * (20.0 * p[0]).sin() * (17.0 * p[1]).cos());
                    }
                }
            }
            with_peak("proxy_mc_r256", move || {
                if let Err(e) = marching_cubes_padded(&v, [r; 3], 0.0, 0.5) {
                    eprintln!("proxy_mc_r256: {e}");
                }
            })
        }),
    });
}
