// DPSR steps 3 and 4: shift by the mean of the raw solve r sampled trilinearly at the points,
// scale so the corner is +0.5 (phi = 0.5 (r - s) / c, c = r[0] - s), optionally blend with the
// surface prior (phi = keep phi + (1 - keep) 0.5).
//
// sample_partials: one invocation per point, tree sum per workgroup -> partials[workgroup].
// reduce_stats:    one workgroup: strided sums of the partials, tree sum, then
//                  stats = (s, c, 0.5 / c). Both sums have a fixed order (deterministic).
// normalise:       one invocation per node.
// The raw solve is the real part of the inverse transform's complex grid.

struct Params {
    res: u32,
    n_points: u32,
    has_prior: u32,
    n_nodes: u32,
    res_f: f32,
    n_partials: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> points: array<f32>;
@group(0) @binding(2) var<storage, read> raw: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> partials: array<f32>;
@group(0) @binding(4) var<storage, read_write> stats: array<f32>;
@group(0) @binding(5) var<storage, read_write> phi: array<f32>;
@group(0) @binding(6) var<storage, read> keep: array<f32>;

var<workgroup> sums: array<f32, WG>;

fn sample(t: u32) -> f32 {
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
    var v = 0.0;
    for (var c = 0u; c < 8u; c++) {
        var n: array<u32, 3>;
        var wa: array<f32, 3>;
        for (var a = 0u; a < 3u; a++) {
            if ((c >> a) & 1u) == 1u {
                n[a] = hi[a];
                wa[a] = f[a];
            } else {
                n[a] = lo[a];
                wa[a] = 1.0 - f[a];
            }
        }
        let w = wa[0] * wa[1] * wa[2];
        v = v + w * raw[(n[0] * params.res + n[1]) * params.res + n[2]].x;
    }
    return v;
}

fn tree_sum(lid: u32) {
    for (var width = WG / 2u; width > 0u; width = width / 2u) {
        workgroupBarrier();
        if lid < width {
            sums[lid] = sums[lid] + sums[lid + width];
        }
    }
    workgroupBarrier();
}

@compute @workgroup_size(WG)
fn sample_partials(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let group = wid.x + wid.y * nwg.x;
    let t = group * WG + lid;
    var v = 0.0;
    if t < params.n_points {
        v = sample(t);
    }
    sums[lid] = v;
    tree_sum(lid);
    if lid == 0u && group < params.n_partials {
        partials[group] = sums[0];
    }
}

@compute @workgroup_size(WG)
fn reduce_stats(@builtin(local_invocation_index) lid: u32) {
    var v = 0.0;
    for (var m = lid; m < params.n_partials; m += WG) {
        v = v + partials[m];
    }
    sums[lid] = v;
    tree_sum(lid);
    if lid == 0u {
        let shift = sums[0] / f32(params.n_points);
        let corner = raw[0].x - shift;
        stats[0] = shift;
        stats[1] = corner;
        stats[2] = 0.5 / corner;
    }
}

@compute @workgroup_size(WG)
fn normalise(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let n = (wid.x + wid.y * nwg.x) * WG + lid;
    if n >= params.n_nodes {
        return;
    }
    var v = (raw[n].x - stats[0]) * stats[2];
    if params.has_prior == 1u {
        let k = keep[n];
        v = k * v + (1.0 - k) * 0.5;
    }
    phi[n] = v;
}
