// Exclusive prefix sum of `len` u32 values in three dispatches:
//   reduce_blocks:   the sum of every block of BLOCK values -> sums[block];
//   scan_block_sums: one workgroup turns sums[0..n_blocks] into its exclusive prefix sum and
//                    writes the grand total to sums[n_blocks] (each thread scans a contiguous
//                    chunk serially, then a Hillis-Steele scan over the 256 chunk totals);
//   scan_blocks:     each block rescans its values (4 per thread, then Hillis-Steele over the
//                    thread totals) and adds its block offset.
// Integer sums are exact, so the result equals the CPU's running sum.

// BLOCK (values per block) comes from the host (crate::scan), which sizes the block sums by it.
const WG: u32 = 256u;
const PER: u32 = BLOCK / WG;

struct Params {
    len: u32,
    n_blocks: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> values: array<u32>;
@group(0) @binding(2) var<storage, read_write> out: array<u32>;
@group(0) @binding(3) var<storage, read_write> sums: array<u32>;

var<workgroup> partial: array<u32, WG>;

fn value(i: u32) -> u32 {
    if i < params.len {
        return values[i];
    }
    return 0u;
}

// In-place inclusive Hillis-Steele scan of `partial`; every invocation of the workgroup calls it.
fn scan_partial(lid: u32) {
    for (var off = 1u; off < WG; off *= 2u) {
        workgroupBarrier();
        var add = 0u;
        if lid >= off {
            add = partial[lid - off];
        }
        workgroupBarrier();
        partial[lid] += add;
    }
    workgroupBarrier();
}

@compute @workgroup_size(WG)
fn reduce_blocks(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = wid.x + wid.y * nwg.x;
    let base = block * BLOCK + lid.x * PER;
    var s = 0u;
    for (var k = 0u; k < PER; k++) {
        s += value(base + k);
    }
    partial[lid.x] = s;
    scan_partial(lid.x);
    if lid.x == WG - 1u && block < params.n_blocks {
        sums[block] = partial[WG - 1u];
    }
}

@compute @workgroup_size(WG)
fn scan_block_sums(@builtin(local_invocation_id) lid: vec3<u32>) {
    let total = params.n_blocks;
    let per = (total + WG - 1u) / WG;
    let start = min(lid.x * per, total);
    let end = min(start + per, total);
    var s = 0u;
    for (var i = start; i < end; i++) {
        s += sums[i];
    }
    partial[lid.x] = s;
    scan_partial(lid.x);
    var run = partial[lid.x] - s;
    for (var i = start; i < end; i++) {
        let v = sums[i];
        sums[i] = run;
        run += v;
    }
    if lid.x == WG - 1u {
        sums[total] = partial[WG - 1u];
    }
}

@compute @workgroup_size(WG)
fn scan_blocks(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = wid.x + wid.y * nwg.x;
    let base = block * BLOCK + lid.x * PER;
    var v: array<u32, PER>;
    var s = 0u;
    for (var k = 0u; k < PER; k++) {
        v[k] = value(base + k);
        s += v[k];
    }
    partial[lid.x] = s;
    scan_partial(lid.x);
    if block >= params.n_blocks {
        return;
    }
    var run = sums[block] + partial[lid.x] - s;
    for (var k = 0u; k < PER; k++) {
        if base + k < params.len {
            out[base + k] = run;
        }
        run += v[k];
    }
}
