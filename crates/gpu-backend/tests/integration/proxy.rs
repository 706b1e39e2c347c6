//! `gpu::proxy::GpuProxyChain` against `train::stage2::proxy::ProxyChain` on the synthetic sphere,
//! on lavapipe or the local GPU (moved from `gpu`'s unit tests: the references are `train`'s).

use gpu::buffers::{read_back, storage_from};
use gpu::project::GpuSurfels;
use gpu::proxy::*;
use gpu::testing::test_context;
use mesh::points::{SampleMode, UnitCube};
use train::stage2::proxy::{ProxyChain, ProxyInputs};

/// Relative difference of two gradient groups (max abs difference / max abs of `b`).
fn rel(a: &[f32], b: &[f32]) -> f64 {
    let top = b.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    let d = a
        .iter()
        .zip(b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    f64::from(d / top.max(f32::MIN_POSITIVE))
}

#[test]
fn the_device_chain_matches_the_cpu_proxy_chain() {
    let Some(ctx) = test_context() else { return };
    let surfels = train::synthetic::sphere_surfels(1500);
    let n = surfels.count();
    let signs = vec![1.0f32; n];
    let cube = UnitCube::from_bounds([-1.2; 3], [1.2; 3], 0.1).expect("cube");
    let prior: Vec<[f32; 3]> = surfels.means.clone();
    for mode in [SampleMode::Paper, SampleMode::CentreOnly] {
        let (res, sigma) = (40, 0.5);
        let mut cpu =
            ProxyChain::<f32>::new(res, sigma, cube, mode, 0.05, Some(&prior)).expect("cpu");
        let inputs = ProxyInputs {
            means: &surfels.means,
            rotations: &surfels.rotations,
            log_scales: &surfels.log_scales,
            opacity_logits: &surfels.opacity_logits,
            normal_signs: &signs,
        };
        assert!(cpu.build(&inputs).expect("cpu build"));
        let gpu_surfels = GpuSurfels::upload(&ctx, &surfels.params()).expect("upload");
        let sign_buffer = storage_from(&ctx, "signs", &signs).expect("signs");
        let mut gpu = GpuProxyChain::new(&ctx, res, sigma, cube, mode, 0.05, Some(&prior))
            .expect("gpu chain");
        assert!(gpu
            .build(&ctx, &gpu_surfels, &sign_buffer)
            .expect("gpu build"));
        assert_eq!(gpu.point_count(), cpu.point_count());
        let m = gpu.read_mesh(&ctx).expect("mesh");
        let same_topology = m.triangles == cpu.triangles();
        let worst_vertex = if same_topology {
            m.positions
                .iter()
                .zip(cpu.vertices())
                .map(|(a, b)| (0..3).map(|d| (a[d] - b[d]).abs()).fold(0.0f32, f32::max))
                .fold(0.0f32, f32::max)
        } else {
            f32::NAN
        };
        // A loss pulling every vertex along a fixed direction: its surfel gradient hardly
        // depends on a few vertices more or less.
        let dir = [0.3f32, -0.5, 0.8];
        let grad_world_cpu = vec![dir; cpu.vertices().len()];
        let g_cpu = cpu
            .backward(&inputs, &grad_world_cpu)
            .expect("cpu backward");
        let grad_world =
            storage_from(&ctx, "grad world", &vec![dir; m.positions.len()]).expect("upload");
        let packed = gpu::buffers::storage_zeroed::<f32>(&ctx, "packed", 64 * n).expect("packed");
        gpu.backward(&ctx, &grad_world, &packed)
            .expect("gpu backward");
        let p: Vec<f32> = read_back(&ctx, "packed", &packed, 64 * n).expect("read");
        let col = |at: usize, w: usize| -> Vec<f32> {
            (0..n)
                .flat_map(|i| p[64 * i + at..64 * i + at + w].to_vec())
                .collect()
        };
        let d: [f64; 4] = [
            rel(&col(0, 3), g_cpu.means.as_flattened()),
            rel(&col(3, 4), g_cpu.rotations.as_flattened()),
            rel(&col(7, 3), g_cpu.log_scales.as_flattened()),
            rel(&col(10, 1), &g_cpu.opacity_logits),
        ];
        eprintln!(
            "{mode:?}: {} points, {} / {} vertices, same topology {same_topology} (worst \
             vertex {worst_vertex:.2e}); gradient differences (means, rotations, log-scales, \
             opacity) {d:?}",
            gpu.point_count(),
            m.positions.len(),
            cpu.vertices().len(),
        );
        let nv = m.positions.len() as f64 / cpu.vertices().len() as f64;
        assert!((0.99..1.01).contains(&nv), "vertex counts {nv}");
        // Measured on lavapipe (R = 40, 1500 sphere surfels): same topology in both modes,
        // vertices within 3.3e-6, gradients within 8.8e-5 of each group's largest. A few
        // flipped grid nodes would change some vertices, hence the looser bound then.
        assert!(!same_topology || worst_vertex < 2e-5, "{worst_vertex}");
        let bound = if same_topology { 5e-4 } else { 2e-2 };
        assert!(d.iter().all(|&x| x < bound), "{d:?}");
        // The slots the chain does not own stay zero.
        assert!((0..n).all(|i| p[64 * i + 11..64 * i + 64].iter().all(|&x| x == 0.0)));
    }
}
