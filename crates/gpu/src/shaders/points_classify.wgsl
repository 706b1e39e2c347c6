// Point sampling, step 1 (crates/gpu/src/points.rs), one invocation per surfel: the opacity
// sigmoid(logit) (train::stage2::proxy::ProxyChain::build), the kept test of mesh::points::kept
// (opacity > min_opacity and a finite mean), the unit quaternion, the normal and tangent axes and
// the tangent scales of mesh::points::sample_points, written to the surfel's record; its point
// count (5 Paper, 1 CentreOnly, 0 skipped) for the host's exclusive scan, which places the points
// of kept surfels in index order, as the CPU pushes them; and per workgroup the (max opacity,
// first surfel with it) over kept surfels, finished by points_emit.wgsl's finish_max. Max with
// the lowest index on ties is associative and commutative, so the tree gives the CPU's sequential
// argmax (first strict improvement over 0) exactly, in any order.

@group(0) @binding(0) var<uniform> params: Params;
// GpuSurfels: 3, 4, 3 and 1 f32 per surfel.
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> rotations: array<f32>;
@group(0) @binding(3) var<storage, read> log_scales: array<f32>;
@group(0) @binding(4) var<storage, read> opacity_logits: array<f32>;
// +1 or -1 per surfel.
@group(0) @binding(5) var<storage, read> normal_signs: array<f32>;
@group(0) @binding(6) var<storage, read_write> records: array<u32>;
@group(0) @binding(7) var<storage, read_write> point_counts: array<u32>;
@group(0) @binding(8) var<storage, read_write> scratch: array<u32>;

var<workgroup> red_max: array<f32, WG>;
var<workgroup> red_arg: array<u32, WG>;

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

fn put_f32(i: u32, k: u32, v: f32) {
    records[REC * i + k] = bitcast<u32>(v);
}

@compute @workgroup_size(WG)
fn classify(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    var best = 0.0;
    var arg = NONE;
    if i < params.count {
        let mu = vec3<f32>(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]);
        let alpha = sigmoid(opacity_logits[i]);
        // A NaN opacity fails the comparison on the CPU; the explicit test keeps it out here
        // whatever the device does with NaN comparisons.
        let kept = is_finite(mu.x) && is_finite(mu.y) && is_finite(mu.z) && is_finite(alpha)
            && alpha > params.min_opacity;
        let q = vec4<f32>(
            rotations[4u * i],
            rotations[4u * i + 1u],
            rotations[4u * i + 2u],
            rotations[4u * i + 3u],
        );
        // mesh::points::unit_quat: the identity for a zero or non-finite norm.
        let norm = sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w);
        var u = vec4<f32>(1.0, 0.0, 0.0, 0.0);
        var n = 1.0;
        if norm > 0.0 && is_finite(norm) {
            u = q / norm;
            n = norm;
        }
        let ls = vec3<f32>(log_scales[3u * i], log_scales[3u * i + 1u], log_scales[3u * i + 2u]);
        // mesh::points::axes: the smallest log-scale, first on ties.
        var na = 0u;
        if ls.y < ls[na] {
            na = 1u;
        }
        if ls.z < ls[na] {
            na = 2u;
        }
        let t = tangent_axes(na);
        var count = 0u;
        if kept {
            count = select(5u, 1u, params.mode == MODE_CENTRE);
            best = alpha;
            arg = i;
        }
        point_counts[i] = count;
        put_f32(i, REC_MEAN, mu.x);
        put_f32(i, REC_MEAN + 1u, mu.y);
        put_f32(i, REC_MEAN + 2u, mu.z);
        put_f32(i, REC_QUAT, u.x);
        put_f32(i, REC_QUAT + 1u, u.y);
        put_f32(i, REC_QUAT + 2u, u.z);
        put_f32(i, REC_QUAT + 3u, u.w);
        put_f32(i, REC_NORM, n);
        put_f32(i, REC_ALPHA, alpha);
        put_f32(i, REC_SIGN, normal_signs[i]);
        put_f32(i, REC_TANGENT_SCALES, exp(ls[t.x]));
        put_f32(i, REC_TANGENT_SCALES + 1u, exp(ls[t.y]));
        records[REC * i + REC_NORMAL_AXIS] = na;
        records[REC * i + REC_COUNT] = count;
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
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_partials {
        scratch[max_partial_at(g)] = bitcast<u32>(red_max[0]);
        scratch[max_partial_at(g) + 1u] = red_arg[0];
    }
}
