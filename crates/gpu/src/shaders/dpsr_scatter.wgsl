// DPSR step 1: periodic trilinear scatter of one channel of the point vectors onto the R^3 grid
// (`mesh::dpsr::trilinear`: cell floor(p R) mod R, weights (1 - f, f) per axis, node i at i / R).
//
// WGSL has no float atomics, so each contribution w_c v is rounded to a fixed-point integer
// q = round(w_c v scale) and added with atomicAdd on i32: integer addition is associative, so the
// grid is bit-identical whatever the order the invocations run in. The host picks
// scale = 2^30 / sum_p |v_p| over the channel, which bounds every partial sum of a node by
// 2^30 + (points) / 2 < 2^31: no overflow is possible.
//
// scatter:    one invocation per point, 8 atomic adds.
// to_complex: one invocation per node: grid = (q / scale, 0), and the accumulator is reset to 0
//             for the next channel.

struct Params {
    res: u32,
    n_points: u32,
    channel: u32,
    n_nodes: u32,
    scale: f32,
    inv_scale: f32,
    res_f: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
// xyz per point, packed (no vec3 padding).
@group(0) @binding(1) var<storage, read> points: array<f32>;
@group(0) @binding(2) var<storage, read> vectors: array<f32>;
@group(0) @binding(3) var<storage, read_write> acc: array<atomic<i32>>;
@group(0) @binding(4) var<storage, read_write> grid: array<vec2<f32>>;

@compute @workgroup_size(WG)
fn scatter(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = (wid.x + wid.y * nwg.x) * WG + lid;
    if t >= params.n_points {
        return;
    }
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
    let value = vectors[3u * t + params.channel];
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
        let q = i32(round(w * value * params.scale));
        if q != 0 {
            atomicAdd(&acc[(n[0] * params.res + n[1]) * params.res + n[2]], q);
        }
    }
}

@compute @workgroup_size(WG)
fn to_complex(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let n = (wid.x + wid.y * nwg.x) * WG + lid;
    if n >= params.n_nodes {
        return;
    }
    let q = atomicExchange(&acc[n], 0);
    grid[n] = vec2<f32>(f32(q) * params.inv_scale, 0.0);
}
