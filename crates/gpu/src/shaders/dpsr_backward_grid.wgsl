// DPSR backward, the per-node half: the adjoints of the prior blend (step 4) and of the shift and
// scale (step 3), ending in dL/dr, the gradient w.r.t. the raw solve r, as the input of the
// adjoint spectral solve (`mesh::dpsr::DpsrSolver::backward`, same f32 arithmetic order).
//
// With g = dL/dphi, ge = keep g (or g), phi_u = (r - s) 0.5 / c the unblended field,
// gc = -sum(ge phi_u) / c, gs = -(0.5 / c sum(ge) + gc):
//   dL/dr = 0.5 / c ge + gc [node 0] + gs / P scatter(1 at the points).
//
// save_field:    per node, phi_u from the forward's raw solve (the real part of the inverse
//                transform's grid), kept so the backward can run again after the transform
//                buffers are reused.
// node_partials: per node, workgroup tree sums of ge phi_u and ge -> partials[2 group + 0, 1].
// reduce_grads:  one workgroup, strided then tree sums of the partials (a fixed order, so the
//                result is deterministic), bstats = (gc, gs / P, 0.5 / c, 2 c).
// build_adjoint: per node, dL/dr with the fixed-point scatter of the ones (scattered by
//                `dpsr_backward_points.wgsl`, reset to 0 here), written negated as a complex grid:
//                the spectral operator is odd (m_d is imaginary, conj(m_d) = -m_d), so its
//                adjoint is the forward's pipeline applied to -dL/dr.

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
@group(0) @binding(1) var<storage, read> grad_phi: array<f32>;
@group(0) @binding(2) var<storage, read> keep: array<f32>;
// The forward's (s, c, 0.5 / c).
@group(0) @binding(3) var<storage, read> fstats: array<f32>;
@group(0) @binding(4) var<storage, read_write> phi_u: array<f32>;
@group(0) @binding(5) var<storage, read_write> partials: array<f32>;
@group(0) @binding(6) var<storage, read_write> bstats: array<f32>;
@group(0) @binding(7) var<storage, read_write> acc: array<atomic<i32>>;
@group(0) @binding(8) var<storage, read_write> grid: array<vec2<f32>>;

var<workgroup> sums_a: array<f32, WG>;
var<workgroup> sums_b: array<f32, WG>;

fn node_index(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wid.x + wid.y * nwg.x) * WG + lid;
}

fn effective_grad(n: u32) -> f32 {
    if params.has_prior == 1u {
        return keep[n] * grad_phi[n];
    }
    return grad_phi[n];
}

fn tree_sums(lid: u32) {
    for (var width = WG / 2u; width > 0u; width = width / 2u) {
        workgroupBarrier();
        if lid < width {
            sums_a[lid] = sums_a[lid] + sums_a[lid + width];
            sums_b[lid] = sums_b[lid] + sums_b[lid + width];
        }
    }
    workgroupBarrier();
}

@compute @workgroup_size(WG)
fn save_field(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let n = node_index(wid, nwg, lid);
    if n >= params.n_nodes {
        return;
    }
    phi_u[n] = (grid[n].x - fstats[0]) * fstats[2];
}

@compute @workgroup_size(WG)
fn node_partials(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let group = wid.x + wid.y * nwg.x;
    let n = group * WG + lid;
    var a = 0.0;
    var b = 0.0;
    if n < params.n_nodes {
        b = effective_grad(n);
        a = b * phi_u[n];
    }
    sums_a[lid] = a;
    sums_b[lid] = b;
    tree_sums(lid);
    if lid == 0u && group < params.n_partials {
        partials[2u * group] = sums_a[0];
        partials[2u * group + 1u] = sums_b[0];
    }
}

@compute @workgroup_size(WG)
fn reduce_grads(@builtin(local_invocation_index) lid: u32) {
    var a = 0.0;
    var b = 0.0;
    for (var m = lid; m < params.n_partials; m += WG) {
        a = a + partials[2u * m];
        b = b + partials[2u * m + 1u];
    }
    sums_a[lid] = a;
    sums_b[lid] = b;
    tree_sums(lid);
    if lid == 0u {
        let corner = fstats[1];
        let half_over_c = fstats[2];
        let gc = -sums_a[0] / corner;
        let gs = -(half_over_c * sums_b[0] + gc);
        bstats[0] = gc;
        bstats[1] = gs / f32(params.n_points);
        bstats[2] = half_over_c;
        bstats[3] = 2.0 * corner;
    }
}

@compute @workgroup_size(WG)
fn build_adjoint(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let n = node_index(wid, nwg, lid);
    if n >= params.n_nodes {
        return;
    }
    let q = atomicExchange(&acc[n], 0);
    var v = bstats[1] * (f32(q) * params.inv_scale) + bstats[2] * effective_grad(n);
    if n == 0u {
        v = v + bstats[0];
    }
    grid[n] = vec2<f32>(-v, 0.0);
}
