//! `gpu::mesh_loss::GpuMeshLoss` against `mesh::supervision::mesh_losses`, both depth forms,
//! on lavapipe or the local GPU.

use gpu::backward::upstream_len;
use gpu::buffers::read_back;
use gpu::buffers::storage_from;
use gpu::depth_normal::RenderMaps;
use gpu::mesh_loss::*;
use gpu::testing::test_context;
use gpu::testing::{rel_err, to64};
use mesh::supervision::{mesh_losses, MeshDepthLoss, MeshLossGrads, MeshLossInputs};
use scene::rng::SplitMix64;

/// Random maps of one view in the render's layout: surfel depth in [1, 3] and mesh depth
/// in [1, 3] each with ~10% zeros, surfel normals in [-1, 1]^3 with a few zero, unit mesh
/// normals.
struct Case {
    n: usize,
    planes: Vec<f32>,
    mesh_depth: Vec<f32>,
    mesh_normal: Vec<[f32; 3]>,
}

fn random_case(n: usize, seed: u64) -> Case {
    let mut rng = SplitMix64::new(seed);
    let mut planes: Vec<f32> = (0..9 * n).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    for p in 0..n {
        planes[8 * n + p] = if rng.next_u32().is_multiple_of(10) {
            0.0
        } else {
            rng.range_f32(1.0, 3.0)
        };
        if rng.next_u32().is_multiple_of(25) {
            planes[4 * n + 3 * p..4 * n + 3 * p + 3].fill(0.0);
        }
    }
    let mesh_depth = (0..n)
        .map(|_| {
            if rng.next_u32().is_multiple_of(10) {
                0.0
            } else {
                rng.range_f32(1.0, 3.0)
            }
        })
        .collect();
    let mesh_normal = (0..n)
        .map(|_| {
            let v = [0; 3].map(|_| rng.range_f32(-1.0, 1.0));
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-3);
            v.map(|x| x / l)
        })
        .collect();
    Case {
        n,
        planes,
        mesh_depth,
        mesh_normal,
    }
}

fn cpu<T: splat::Real>(
    c: &Case,
    conv: impl Fn(f32) -> T,
    extent: f32,
    form: MeshDepthLoss,
    w: (f32, f32),
) -> (mesh::supervision::MeshLossValues, MeshLossGrads<T>) {
    let n = c.n;
    let v = |s: &[f32]| s.iter().map(|&x| conv(x)).collect::<Vec<T>>();
    let (ds, ns, dm) = (
        v(&c.planes[8 * n..9 * n]),
        v(&c.planes[4 * n..7 * n]),
        v(&c.mesh_depth),
    );
    let nm: Vec<[T; 3]> = c.mesh_normal.iter().map(|m| m.map(&conv)).collect();
    let inputs = MeshLossInputs {
        surfel_depth: &ds,
        surfel_normal: &ns,
        mesh_depth: &dm,
        mesh_normal: &nm,
        extent: conv(extent),
        form,
    };
    let mut g = MeshLossGrads::default();
    let values = mesh_losses(&inputs, conv(w.0), conv(w.1), &mut g);
    (values, g)
}

#[test]
fn mesh_losses_match_the_cpu_for_both_forms() {
    let Some(ctx) = test_context() else { return };
    let (w, h) = (37usize, 23usize);
    let n = w * h;
    for (form, seed) in [(MeshDepthLoss::Code, 1u64), (MeshDepthLoss::Paper, 2)] {
        let c = random_case(n, seed);
        let settings = MeshLossSettings {
            extent: 2.5,
            form,
            w_depth: 0.7,
            w_normal: 0.3,
        };
        let wts = (settings.w_depth, settings.w_normal);
        let (v32, g32) = cpu(&c, |x| x, settings.extent, form, wts);
        let (v64, g64) = cpu(&c, f64::from, settings.extent, form, wts);
        assert_eq!(v32.count, v64.count);

        let maps_buf = storage_from(&ctx, "planes", &c.planes).expect("upload");
        let maps = RenderMaps::render_layout(&maps_buf, n);
        let md = storage_from(&ctx, "mesh depth", &c.mesh_depth).expect("upload");
        let mn = storage_from(&ctx, "mesh normal", &c.mesh_normal).expect("upload");
        // A non-zero upstream: the surfel side must add into it.
        let mut rng = SplitMix64::new(seed + 50);
        let up0: Vec<f32> = (0..upstream_len(n))
            .map(|_| rng.range_f32(-0.01, 0.01))
            .collect();
        let up = storage_from(&ctx, "upstream", &up0).expect("upload");
        let loss = GpuMeshLoss::new(&ctx, w, h).expect("alloc");
        loss.run(&ctx, &maps, &md, &mn, &settings, &up)
            .expect("run");
        let gv = loss.read(&ctx).expect("read");
        let (gd, gn) = loss.read_mesh_grads(&ctx).expect("read");
        let up1: Vec<f32> = read_back(&ctx, "upstream", &up, upstream_len(n)).expect("read");

        assert_eq!(gv.count, v64.count, "{form:?} count");
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-30);
        let (ed, en) = (rel(gv.depth, v64.depth), rel(gv.normal, v64.normal));
        let (ed32, en32) = (rel(gv.depth, v32.depth), rel(gv.normal, v32.normal));
        // Other planes untouched, bit for bit.
        let other = |i: usize| i < 4 * n || (7 * n..8 * n).contains(&i);
        assert!((0..upstream_len(n))
            .filter(|&i| other(i))
            .all(|i| up1[i].to_bits() == up0[i].to_bits()));
        // The added gradients against the CPU's, plus the initial upstream in f64.
        let added = |at: usize, g: &[f64]| -> Vec<f64> {
            g.iter()
                .enumerate()
                .map(|(i, &x)| f64::from(up0[at + i]) + x)
                .collect()
        };
        let added_err = |at: usize, len: usize, g: &[f64]| {
            // Error relative to the largest gradient (not to the upstream noise).
            let top = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let want = added(at, g);
            let err = up1[at..at + len]
                .iter()
                .zip(&want)
                .fold(0.0f64, |m, (x, y)| m.max((f64::from(*x) - y).abs()));
            err / top.max(1e-30)
        };
        let e_sd = added_err(8 * n, n, &g64.surfel_depth);
        let e_sn = added_err(4 * n, 3 * n, &g64.surfel_normal);
        let e_md = rel_err(&gd, &g64.mesh_depth);
        let flat = |v: &[[f32; 3]]| v.iter().flatten().copied().collect::<Vec<f32>>();
        let gm64: Vec<f64> = g64.mesh_normal.iter().flatten().copied().collect();
        let e_mn = rel_err(&flat(&gn), &gm64);
        let e_md32 = rel_err(&gd, &to64(&g32.mesh_depth));
        let e_mn32 = rel_err(&flat(&gn), &to64(&flat(&g32.mesh_normal)));
        eprintln!(
            "mesh loss {form:?} {w}x{h} ({} counted): values vs f64 {ed:.2e} {en:.2e}, vs \
             f32 {ed32:.2e} {en32:.2e}; grads (max abs err / max |grad|) vs f64: surfel \
             depth {e_sd:.2e} normal {e_sn:.2e}, mesh depth {e_md:.2e} normal {e_mn:.2e}; \
             mesh vs f32 {e_md32:.2e} {e_mn32:.2e}",
            gv.count
        );
        for (what, e) in [
            ("depth value", ed),
            ("normal value", en),
            ("surfel depth grad", e_sd),
            ("surfel normal grad", e_sn),
            ("mesh depth grad", e_md),
            ("mesh normal grad", e_mn),
        ] {
            assert!(e < 1e-5, "{form:?} {what}: {e:.3e}");
        }
        // Pixels not counted get exactly zero mesh gradient, as the CPU's.
        for p in 0..n {
            if !(c.planes[8 * n + p] > 0.0 && c.mesh_depth[p] > 0.0) {
                assert!(gd[p] == 0.0 && gn[p] == [0.0; 3]);
            }
        }
    }
}
