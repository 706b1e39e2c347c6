// Point sampling, step 2 (crates/gpu/src/points.rs), after points_classify.wgsl and the exclusive
// scan of the point counts (first_point[i] = points of the kept surfels before i):
//   finish_max  (one workgroup): the max opacity and its surfel from classify's partials
//   emit        (per surfel): the points of mesh::points::sample_points, in its order (centre,
//               then +a, -a, +b, -b over the tangent axes a < b), at first_point[i] ..:
//               the unit-cube position UnitCube::forward(p), the vector w sign n, the surfel and
//               the offset; and per workgroup the sums of |vector| per channel and the number of
//               non-finite vectors
//   finish_sums (one workgroup): those sums over the partials, the scale of the DPSR scatter
// Each point is written by exactly one invocation and every sum is a fixed-order tree, so the
// outputs are deterministic (no float atomics).

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> records: array<u32>;
@group(0) @binding(2) var<storage, read> first_point: array<u32>;
@group(0) @binding(3) var<storage, read_write> scratch: array<u32>;
// 3 f32 per point: the position in the unit cube (what DPSR reads).
@group(0) @binding(4) var<storage, read_write> positions: array<f32>;
// 3 f32 per point: w sign n.
@group(0) @binding(5) var<storage, read_write> vectors: array<f32>;
@group(0) @binding(6) var<storage, read_write> surfel_from_point: array<u32>;
// 0 the centre, 1..=4 the tangent offsets (+a, -a, +b, -b).
@group(0) @binding(7) var<storage, read_write> offset_of_point: array<u32>;

var<workgroup> red_max: array<f32, WG>;
var<workgroup> red_arg: array<u32, WG>;

@compute @workgroup_size(WG)
fn finish_max(@builtin(local_invocation_id) lid: vec3<u32>) {
    var best = 0.0;
    var arg = NONE;
    for (var j = lid.x; j < params.n_partials; j += WG) {
        let v = bitcast<f32>(scratch[max_partial_at(j)]);
        let a = scratch[max_partial_at(j) + 1u];
        if v > best || (v == best && a < arg) {
            best = v;
            arg = a;
        }
    }
    red_max[lid.x] = best;
    red_arg[lid.x] = arg;
    workgroupBarrier();
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off {
            let v = red_max[lid.x + off];
            let a = red_arg[lid.x + off];
            if v > red_max[lid.x] || (v == red_max[lid.x] && a < red_arg[lid.x]) {
                red_max[lid.x] = v;
                red_arg[lid.x] = a;
            }
        }
        workgroupBarrier();
    }
    if lid.x == 0u {
        scratch[S_MAX] = bitcast<u32>(red_max[0]);
        scratch[S_ARG] = red_arg[0];
    }
}

// UnitCube::forward of one coordinate. The clamp is written as the CPU's f32::max / f32::min
// (a NaN goes to the lower bound, as `NaN.max(lo)` returns lo), not WGSL's clamp, whose NaN
// result is unspecified.
fn to_unit(x: f32, c: f32) -> f32 {
    let p = (x - c) * params.cube_scale + 0.5;
    let lo = select(params.clamp_lo, p, p > params.clamp_lo);
    return select(params.clamp_hi, lo, lo < params.clamp_hi);
}

fn put_point(j: u32, i: u32, k: u32, p: vec3<f32>, v: vec3<f32>) {
    positions[3u * j] = to_unit(p.x, params.centre_x);
    positions[3u * j + 1u] = to_unit(p.y, params.centre_y);
    positions[3u * j + 2u] = to_unit(p.z, params.centre_z);
    vectors[3u * j] = v.x;
    vectors[3u * j + 1u] = v.y;
    vectors[3u * j + 2u] = v.z;
    surfel_from_point[j] = i;
    offset_of_point[j] = k;
}

fn finite3(v: vec3<f32>) -> bool {
    return is_finite(v.x) && is_finite(v.y) && is_finite(v.z);
}

@compute @workgroup_size(WG)
fn emit(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    // Sums of |v| over this surfel's points, then the non-finite count.
    var acc = vec4<f32>(0.0);
    if i < params.count && records[REC * i + REC_COUNT] > 0u {
        let first = first_point[i];
        let mu = rec_vec3(i, REC_MEAN);
        let u = rec_quat(i);
        let alpha = rec_f32(i, REC_ALPHA);
        let sign = rec_f32(i, REC_SIGN);
        let na = records[REC * i + REC_NORMAL_AXIS];
        let t = tangent_axes(na);
        let max_alpha = bitcast<f32>(scratch[S_MAX]);
        // The oriented normal sign n, then w times it (the CPU's order).
        let normal = sign * column(u, na);
        let n_points = select(5u, 1u, params.mode == MODE_CENTRE);
        for (var k = 0u; k < n_points; k++) {
            var p = mu;
            if k > 0u {
                let m = offset_slot(k);
                let s = rec_f32(i, REC_TANGENT_SCALES + m);
                let col = column(u, t[m]);
                // mu + c s col_a, as mu[d] + c * s * col[d].
                p = mu + offset_factor(k) * s * col;
            }
            let v = point_weight(alpha, k, max_alpha) * normal;
            put_point(first + k, i, k, p, v);
            acc += vec4<f32>(abs(v), select(1.0, 0.0, finite3(v)));
        }
    }
    red[lid.x] = acc;
    workgroupBarrier();
    reduce_sum(lid.x);
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_partials {
        let at = sum_partial_at(g);
        scratch[at] = bitcast<u32>(red[0].x);
        scratch[at + 1u] = bitcast<u32>(red[0].y);
        scratch[at + 2u] = bitcast<u32>(red[0].z);
        scratch[at + 3u] = bitcast<u32>(red[0].w);
    }
}

@compute @workgroup_size(WG)
fn finish_sums(@builtin(local_invocation_id) lid: vec3<u32>) {
    var acc = vec4<f32>(0.0);
    for (var j = lid.x; j < params.n_partials; j += WG) {
        let at = sum_partial_at(j);
        acc += vec4<f32>(
            bitcast<f32>(scratch[at]),
            bitcast<f32>(scratch[at + 1u]),
            bitcast<f32>(scratch[at + 2u]),
            bitcast<f32>(scratch[at + 3u]),
        );
    }
    red[lid.x] = acc;
    workgroupBarrier();
    reduce_sum(lid.x);
    if lid.x == 0u {
        scratch[S_SUMS] = bitcast<u32>(red[0].x);
        scratch[S_SUMS + 1u] = bitcast<u32>(red[0].y);
        scratch[S_SUMS + 2u] = bitcast<u32>(red[0].z);
        // Counts are whole numbers below 2^24 per workgroup and in total for any realistic
        // point count, so the f32 lane holds them exactly.
        scratch[S_NON_FINITE] = u32(red[0].w);
    }
}
