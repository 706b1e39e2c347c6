// DPSR backward, the per-point half (`mesh::dpsr::DpsrSolver::backward` and
// `mesh::dpsr::trilinear::sample_grad`: cell floor(p R) mod R, weights (1 - f, f) per axis, the
// weights' gradient +-R). Every output is written by its own point's invocation: no atomics on
// floats, deterministic.
//
// scatter_ones:   the shift's adjoint spreads gs / P over the points' trilinear weights; the
//                 weights are scattered as fixed point (scale 2^30 / P, so no node overflows) with
//                 integer atomics, order-independent like the forward's scatter.
// shift_grad:     grad_points = (gs / P) (2 c) grad phi_u(p): the shift's dependence on the points
//                 (grad r = 2 c grad phi_u).
// sample_channel: channel d of the adjoint field dL/dV_d (the real part of `grid`):
//                 grad_vectors[d] = dL/dV_d(p), grad_points += v_d grad dL/dV_d(p).

struct Params {
    res: u32,
    n_points: u32,
    has_prior: u32,
    n_nodes: u32,
    res_f: f32,
    n_partials: u32,
    channel: u32,
    scale: f32,
    inv_scale: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
// xyz per point, packed (no vec3 padding), as the forward's.
@group(0) @binding(1) var<storage, read> points: array<f32>;
@group(0) @binding(2) var<storage, read> vectors: array<f32>;
@group(0) @binding(3) var<storage, read> phi_u: array<f32>;
// (gc, gs / P, 0.5 / c, 2 c) from `dpsr_backward_grid.wgsl`.
@group(0) @binding(4) var<storage, read> bstats: array<f32>;
@group(0) @binding(5) var<storage, read_write> acc: array<atomic<i32>>;
@group(0) @binding(6) var<storage, read> grid: array<vec2<f32>>;
@group(0) @binding(7) var<storage, read_write> grad_points: array<f32>;
@group(0) @binding(8) var<storage, read_write> grad_vectors: array<f32>;

struct Corners {
    idx: array<u32, 8>,
    w: array<f32, 8>,
    dw: array<vec3<f32>, 8>,
}

fn corners(t: u32) -> Corners {
    let r = i32(params.res);
    var lo: array<u32, 3>;
    var hi: array<u32, 3>;
    var f: array<f32, 3>;
    for (var a = 0u; a < 3u; a++) {
        let x = points[3u * t + a] * params.res_f;
        let fl = floor(x);
        f[a] = x - fl;
        let i = ((i32(fl) % r) + r) % r;
        lo[a] = u32(i);
        hi[a] = u32((i + 1) % r);
    }
    var out: Corners;
    for (var c = 0u; c < 8u; c++) {
        var n: array<u32, 3>;
        var wa: array<f32, 3>;
        var da: array<f32, 3>;
        for (var a = 0u; a < 3u; a++) {
            if ((c >> a) & 1u) == 1u {
                n[a] = hi[a];
                wa[a] = f[a];
                da[a] = params.res_f;
            } else {
                n[a] = lo[a];
                wa[a] = 1.0 - f[a];
                da[a] = -params.res_f;
            }
        }
        out.idx[c] = (n[0] * params.res + n[1]) * params.res + n[2];
        out.w[c] = wa[0] * wa[1] * wa[2];
        out.dw[c] = vec3<f32>(da[0] * wa[1] * wa[2], wa[0] * da[1] * wa[2], wa[0] * wa[1] * da[2]);
    }
    return out;
}

fn point_index(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wid.x + wid.y * nwg.x) * WG + lid;
}

@compute @workgroup_size(WG)
fn scatter_ones(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = point_index(wid, nwg, lid);
    if t >= params.n_points {
        return;
    }
    let c8 = corners(t);
    for (var c = 0u; c < 8u; c++) {
        let q = i32(round(c8.w[c] * params.scale));
        if q != 0 {
            atomicAdd(&acc[c8.idx[c]], q);
        }
    }
}

@compute @workgroup_size(WG)
fn shift_grad(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = point_index(wid, nwg, lid);
    if t >= params.n_points {
        return;
    }
    let c8 = corners(t);
    var g = vec3<f32>(0.0);
    for (var c = 0u; c < 8u; c++) {
        g = g + c8.dw[c] * phi_u[c8.idx[c]];
    }
    let factor = bstats[1] * bstats[3];
    grad_points[3u * t] = factor * g.x;
    grad_points[3u * t + 1u] = factor * g.y;
    grad_points[3u * t + 2u] = factor * g.z;
}

@compute @workgroup_size(WG)
fn sample_channel(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = point_index(wid, nwg, lid);
    if t >= params.n_points {
        return;
    }
    let c8 = corners(t);
    var v = 0.0;
    var g = vec3<f32>(0.0);
    for (var c = 0u; c < 8u; c++) {
        let x = grid[c8.idx[c]].x;
        v = v + c8.w[c] * x;
        g = g + c8.dw[c] * x;
    }
    let d = params.channel;
    grad_vectors[3u * t + d] = v;
    let vd = vectors[3u * t + d];
    grad_points[3u * t] = grad_points[3u * t] + vd * g.x;
    grad_points[3u * t + 1u] = grad_points[3u * t + 1u] + vd * g.y;
    grad_points[3u * t + 2u] = grad_points[3u * t + 2u] + vd * g.z;
}
