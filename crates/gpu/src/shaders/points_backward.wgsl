// Point sampling backward (crates/gpu/src/points.rs): the surfel gradients of
// train::stage2::proxy::ProxyChain::backward from dL/d(unit-cube position) and dL/d(vector) per
// point: UnitCube::backward, mesh::points::sample_points_backward, and the opacity chain through
// the sigmoid, g * alpha * (1 - alpha), added into the packed per-surfel gradient records.
//   cross_partials, cross_finish (CentreOnly only): w = alpha / max makes every point depend on
//       the argmax surfel's opacity, d w_k / d max = -alpha_k / max^2; the sum over points of
//       gw_k alpha_k / max^2 (gw = dL/dw) as a fixed-order tree per workgroup, then one workgroup
//       over the partials
//   gather (per surfel): the surfel's points are contiguous (first_point[i] .., in offset order),
//       so each invocation sums its own points in the CPU's order and adds the result into its
//       own record: no two invocations write one value, no float atomics. The argmax surfel
//       subtracts the cross sum before the sigmoid chain.
// Everything the CPU recomputes from the surfel (unit quaternion, axes, tangent scales, opacity,
// sign, max) comes from classify's record and the forward's scratch, i.e. the forward's values.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> records: array<u32>;
@group(0) @binding(2) var<storage, read> first_point: array<u32>;
// The forward's unit-cube positions: the clamp is active where a coordinate sits on a bound.
@group(0) @binding(3) var<storage, read> positions: array<f32>;
// dL/d(unit-cube position) and dL/d(vector), 3 f32 per point.
@group(0) @binding(4) var<storage, read> grad_positions: array<f32>;
@group(0) @binding(5) var<storage, read> grad_vectors: array<f32>;
@group(0) @binding(6) var<storage, read_write> scratch: array<u32>;
// Packed per-surfel records, GRAD_STRIDE f32 each (crate::backward's layout, in the constants
// header).
@group(0) @binding(7) var<storage, read_write> grads: array<f32>;

fn load3(j: u32, which: u32) -> vec3<f32> {
    if which == 0u {
        return vec3<f32>(grad_positions[3u * j], grad_positions[3u * j + 1u], grad_positions[3u * j + 2u]);
    }
    return vec3<f32>(grad_vectors[3u * j], grad_vectors[3u * j + 1u], grad_vectors[3u * j + 2u]);
}

// UnitCube::backward of one coordinate: grad * scale where the forward did not clamp. p' lies
// strictly inside (lo, hi) exactly when the unclamped p did, so the stored position decides it
// as the CPU's recomputed p does.
fn from_unit(g: f32, unit: f32) -> f32 {
    return select(0.0, g * params.cube_scale, unit > params.clamp_lo && unit < params.clamp_hi);
}

// dL/dw of a point: gv . (sign n), as the CPU's fold of gv[d] * sign * col_n[d].
fn grad_weight(gv: vec3<f32>, sign: f32, col_n: vec3<f32>) -> f32 {
    return gv.x * sign * col_n.x + gv.y * sign * col_n.y + gv.z * sign * col_n.z;
}

@compute @workgroup_size(WG)
fn cross_partials(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    var term = 0.0;
    if i < params.count && records[REC * i + REC_COUNT] > 0u {
        // CentreOnly: one point per kept surfel.
        let j = first_point[i];
        let alpha = rec_f32(i, REC_ALPHA);
        let col_n = column(rec_quat(i), records[REC * i + REC_NORMAL_AXIS]);
        let gw = grad_weight(load3(j, 1u), rec_f32(i, REC_SIGN), col_n);
        let max_alpha = bitcast<f32>(scratch[S_MAX]);
        term = gw * alpha / (max_alpha * max_alpha);
    }
    red[lid.x] = vec4<f32>(term, 0.0, 0.0, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_partials {
        scratch[cross_partial_at(g)] = bitcast<u32>(red[0].x);
    }
}

@compute @workgroup_size(WG)
fn cross_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    var acc = 0.0;
    for (var j = lid.x; j < params.n_partials; j += WG) {
        acc += bitcast<f32>(scratch[cross_partial_at(j)]);
    }
    red[lid.x] = vec4<f32>(acc, 0.0, 0.0, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    if lid.x == 0u {
        scratch[S_CROSS] = bitcast<u32>(red[0].x);
    }
}

@compute @workgroup_size(WG)
fn gather(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    if i >= params.count {
        return;
    }
    let count = records[REC * i + REC_COUNT];
    // Skipped surfels get no gradient and keep their records bit for bit.
    if count == 0u {
        return;
    }
    let first = first_point[i];
    let u = rec_quat(i);
    let n = rec_f32(i, REC_NORM);
    let alpha = rec_f32(i, REC_ALPHA);
    let sign = rec_f32(i, REC_SIGN);
    let na = records[REC * i + REC_NORMAL_AXIS];
    let t = tangent_axes(na);
    let max_alpha = bitcast<f32>(scratch[S_MAX]);
    let col_n = column(u, na);
    var g_mean = vec3<f32>(0.0);
    var g_rot = vec4<f32>(0.0);
    var g_ls = vec3<f32>(0.0);
    var g_alpha = 0.0;
    for (var k = 0u; k < count; k++) {
        let j = first + k;
        let gu = load3(j, 0u);
        let gp = vec3<f32>(
            from_unit(gu.x, positions[3u * j]),
            from_unit(gu.y, positions[3u * j + 1u]),
            from_unit(gu.z, positions[3u * j + 2u]),
        );
        let gv = load3(j, 1u);
        let w = point_weight(alpha, k, max_alpha);
        // vector = w sign col_n.
        let gw = grad_weight(gv, sign, col_n);
        g_rot += column_backward(u, n, na, gv * w * sign);
        if params.mode == MODE_CENTRE {
            // The own term of w = alpha / max; the max's term is the cross sum below.
            g_alpha += gw / max_alpha;
        } else {
            g_alpha += gw * select(0.5, 1.0, k == 0u);
        }
        g_mean += gp;
        if k > 0u {
            let m = offset_slot(k);
            let c = offset_factor(k);
            let a = t[m];
            let s = rec_f32(i, REC_TANGENT_SCALES + m);
            let col = column(u, a);
            // p = mu + c s col_a: d/dlog s_a = c s (gp . col_a), d/dcol_a = c s gp.
            let dot_col = gp.x * col.x + gp.y * col.y + gp.z * col.z;
            g_ls[a] += c * s * dot_col;
            g_rot += column_backward(u, n, a, gp * c * s);
        }
    }
    if params.mode == MODE_CENTRE && i == scratch[S_ARG] {
        g_alpha -= bitcast<f32>(scratch[S_CROSS]);
    }
    // ProxyChain::backward: dL/dlogit = dL/dalpha * alpha * (1 - alpha).
    let g_logit = g_alpha * alpha * (1.0 - alpha);
    let at = GRAD_STRIDE * i;
    for (var d = 0u; d < 3u; d++) {
        grads[at + MEANS_AT + d] += g_mean[d];
        grads[at + LOG_SCALES_AT + d] += g_ls[d];
    }
    for (var d = 0u; d < 4u; d++) {
        grads[at + ROTATIONS_AT + d] += g_rot[d];
    }
    grads[at + OPACITY_AT] += g_logit;
}
