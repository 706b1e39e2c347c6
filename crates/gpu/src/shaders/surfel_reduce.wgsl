// Per-surfel reduction of the per-intersection gradient records, in three entry points:
//   iota:     keys[j] = surfel_from_isect[j], order[j] = j (the input of a stable sort by surfel);
//   segments: after the sort, each surfel's run [start, end) in the sorted list (surfels without
//             intersections keep the zeroed [0, 0));
//   reduce:   one invocation per surfel sums its run's 16-float records in sorted order.
// The sort is stable, so a surfel's records are summed in intersection-list order starting from
// zero, which is the order `splat::project::backward_all` adds them in: no float atomics, and the
// sums equal the CPU's given equal records.

struct Params {
    total: u32,
    count: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> surfel_from_isect: array<u32>;
@group(0) @binding(2) var<storage, read> isect_grads: array<f32>;
@group(0) @binding(3) var<storage, read_write> keys: array<u32>;
@group(0) @binding(4) var<storage, read_write> order: array<u32>;
@group(0) @binding(5) var<storage, read_write> seg: array<u32>;
@group(0) @binding(6) var<storage, read_write> summed: array<f32>;

const REC: u32 = 16u;

fn linear(lid: vec3<u32>, wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * 256u + lid.x;
}

@compute @workgroup_size(256)
fn iota(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let j = linear(lid, wid, nwg);
    if j >= params.total {
        return;
    }
    keys[j] = surfel_from_isect[j];
    order[j] = j;
}

@compute @workgroup_size(256)
fn segments(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let j = linear(lid, wid, nwg);
    if j >= params.total {
        return;
    }
    let s = keys[j];
    if j == 0u || keys[j - 1u] != s {
        seg[2u * s] = j;
    }
    if j + 1u == params.total || keys[j + 1u] != s {
        seg[2u * s + 1u] = j + 1u;
    }
}

@compute @workgroup_size(256)
fn reduce(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear(lid, wid, nwg);
    if i >= params.count {
        return;
    }
    let start = seg[2u * i];
    let end = seg[2u * i + 1u];
    var acc: array<f32, 16>;
    for (var c = 0u; c < REC; c++) {
        acc[c] = 0.0;
    }
    for (var j = start; j < end; j++) {
        let src0 = order[j] * REC;
        for (var c = 0u; c < REC; c++) {
            acc[c] += isect_grads[src0 + c];
        }
    }
    for (var c = 0u; c < REC; c++) {
        summed[i * REC + c] = acc[c];
    }
}
