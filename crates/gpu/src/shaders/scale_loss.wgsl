// The scale (flattening) loss of PGSR on the device (crates/gpu/src/surfel_terms.rs), as
// train::losses::scale::scale_loss through train::step::add_scale_loss:
//   L_s = (sum over visible surfels of exp(s_k)) * (1 / count),  k = min_axis(s) (first on ties),
// visible meaning radii[i] > 0, and weight * exp(s_k) * (1 / count) added into the log-scale slot
// LOG_SCALES_AT + k of surfel i's packed gradient record (crate::backward's layout, in the
// constants header; other slots untouched). No visible surfel: L_s = 0
// and nothing added.
//
// Entry points, one invocation per surfel except scale_finish (one workgroup):
//   scale_partials: per workgroup, the sum of exp(s_k) and the number of visible surfels
//   scale_finish:   total[0] = count (u32), result = [L_s, count as f32]
//   scale_grad:     the gradient, which needs 1 / count
// The count stays an integer (a workgroup's count, at most 256, is exact in the f32 lane of the
// tree; the partials are summed in u32); the value is a fixed tree per workgroup plus one
// fixed-order workgroup over the partials: deterministic, no float atomics.

struct Params {
    count: u32,
    n_partials: u32,
    weight: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> radii: array<u32>;
// Three f32 per surfel, as GpuSurfels::log_scales.
@group(0) @binding(2) var<storage, read> log_scales: array<f32>;
@group(0) @binding(3) var<storage, read_write> grads: array<f32>;
@group(0) @binding(4) var<storage, read_write> partial_sums: array<f32>;
@group(0) @binding(5) var<storage, read_write> partial_counts: array<u32>;
// [count] of the last run, read by scale_grad.
@group(0) @binding(6) var<storage, read_write> total: array<u32>;
// [L_s, count as f32] of the last run.
@group(0) @binding(7) var<storage, read_write> result: array<f32>;

var<workgroup> red_count: array<u32, WG>;

// Index of the smallest component, the first on ties (train::losses::scale::min_axis; a NaN
// component never wins a comparison, as on the CPU).
fn min_axis(s: vec3<f32>) -> u32 {
    var k = 0u;
    var m = s.x;
    if s.y < m {
        k = 1u;
        m = s.y;
    }
    if s.z < m {
        k = 2u;
    }
    return k;
}

fn scales_of(i: u32) -> vec3<f32> {
    return vec3<f32>(log_scales[3u * i], log_scales[3u * i + 1u], log_scales[3u * i + 2u]);
}

@compute @workgroup_size(WG)
fn scale_partials(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    var e = 0.0;
    var c = 0.0;
    if i < params.count && radii[i] > 0u {
        let s = scales_of(i);
        e = exp(s[min_axis(s)]);
        c = 1.0;
    }
    red[lid.x] = vec4<f32>(e, c, 0.0, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_partials {
        partial_sums[g] = red[0].x;
        partial_counts[g] = u32(red[0].y);
    }
}

@compute @workgroup_size(WG)
fn scale_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    var acc = 0.0;
    var n = 0u;
    for (var j = lid.x; j < params.n_partials; j += WG) {
        acc += partial_sums[j];
        n += partial_counts[j];
    }
    red[lid.x] = vec4<f32>(acc, 0.0, 0.0, 0.0);
    red_count[lid.x] = n;
    workgroupBarrier();
    reduce_sum(lid.x);
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off {
            red_count[lid.x] = red_count[lid.x] + red_count[lid.x + off];
        }
        workgroupBarrier();
    }
    if lid.x == 0u {
        let count = red_count[0];
        total[0] = count;
        if count > 0u {
            // The CPU's f32 reciprocal of the count, then sum * inv.
            let inv = 1.0 / f32(count);
            result[0] = red[0].x * inv;
        } else {
            result[0] = 0.0;
        }
        result[1] = f32(count);
    }
}

@compute @workgroup_size(WG)
fn scale_grad(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    let count = total[0];
    if i >= params.count || radii[i] == 0u || count == 0u {
        return;
    }
    let s = scales_of(i);
    let k = min_axis(s);
    let e = exp(s[k]);
    let inv = 1.0 / f32(count);
    let at = GRAD_STRIDE * i + LOG_SCALES_AT + k;
    // (weight * e) * inv, the CPU's order.
    grads[at] = grads[at] + params.weight * e * inv;
}
