// Per-surfel sum of the per-intersection gradient records of one chunk of the sorted
// intersection list (the intersections of a tile range, [isect_begin, isect_end); the records
// buffer holds just that chunk, record j at j - isect_begin).
//
// Surfel i's intersections are isect_from_slot[offsets[i] .. offsets[i] + counts[i]], in
// increasing list position (see bins.wgsl), so one invocation per surfel walks them in
// intersection-list order, skips those before the chunk, stops at the first after it, and adds
// the chunk's records to its running sum in `summed` (zero before the first chunk). Chunks run
// in tile order, so each sum is formed in exactly the order of one pass over the whole list,
// which is the order `splat::project::backward_all` adds them in: no float atomics, and the sums
// equal the CPU's given equal records, whatever the chunking.

struct Params {
    count: u32,
    isect_begin: u32,
    isect_end: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> counts: array<u32>;
@group(0) @binding(2) var<storage, read> offsets: array<u32>;
@group(0) @binding(3) var<storage, read> isect_from_slot: array<u32>;
@group(0) @binding(4) var<storage, read> isect_grads: array<f32>;
@group(0) @binding(5) var<storage, read_write> summed: array<f32>;

// REC, the f32 of one record, comes from the constants header (crate::backward).

@compute @workgroup_size(WG)
fn reduce(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if i >= params.count {
        return;
    }
    let first = offsets[i];
    let end = first + counts[i];
    var acc: array<f32, REC>;
    for (var c = 0u; c < REC; c++) {
        acc[c] = summed[i * REC + c];
    }
    var added = false;
    for (var slot = first; slot < end; slot++) {
        let j = isect_from_slot[slot];
        if j < params.isect_begin {
            continue;
        }
        if j >= params.isect_end {
            break;
        }
        let src0 = (j - params.isect_begin) * REC;
        for (var c = 0u; c < REC; c++) {
            acc[c] += isect_grads[src0 + c];
        }
        added = true;
    }
    if added {
        for (var c = 0u; c < REC; c++) {
            summed[i * REC + c] = acc[c];
        }
    }
}
