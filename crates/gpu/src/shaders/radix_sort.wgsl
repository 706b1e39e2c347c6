// One pass of a stable LSD radix sort over 6-bit digits of (key, value) pairs. Keys are one or
// two u32 words (`words`; two words = a little-endian u64, low word first); the pass sorts by
// bits [shift, shift + 6) of word `word`, continued into word `word + 1` when the digit
// straddles the two (6 does not divide 32). Three entry points, dispatched in order per pass:
//   count:   per block of BLOCK pairs, a 64-bin digit histogram, stored digit-major
//            (hist[digit * n_blocks + block]) so that ...
//   scan:    ... one exclusive prefix sum over hist gives every (digit, block) its first output
//            slot: all pairs with a smaller digit, then the same digit in earlier blocks;
//   scatter: each invocation owns ELEMS consecutive pairs of the block. It counts its own
//            digits into a (digit, invocation) table in workgroup memory, the workgroup scans
//            the table digit-major, and then each invocation walks its pairs in order and
//            writes pair j of digit d to offset[d] + (pairs of digit d in earlier invocations
//            of the block) + (earlier pairs of digit d of its own): stable, and O(1) work per
//            pair (a rank by comparing with every earlier pair of the block cost O(block)).
// The scan runs in one workgroup (each thread sums a contiguous chunk, then a Hillis-Steele
// scan of the 256 chunk sums): hist has n / 32 entries, which one workgroup handles well up to
// millions of pairs.
//
// 6-bit digits sort a 42-bit tile-depth key (32 depth bits, 10 tile bits: 1024 tiles) in 7
// passes where 4-bit digits took 11; the (digit, invocation) table stays at 2048 entries
// (8 KiB) with 32 invocations of 64 pairs each.

// BLOCK (pairs per block) and DIGIT_BITS come from the host (crate::sort), which sizes the
// histogram and the dispatches by them.
const WG: u32 = 32u;
const ELEMS: u32 = BLOCK / WG;
const BINS: u32 = 1u << DIGIT_BITS;
const SCAN_WG: u32 = 256u;

struct Params {
    len: u32,
    shift: u32,
    words: u32,
    word: u32,
    n_blocks: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> keys_in: array<u32>;
@group(0) @binding(2) var<storage, read> values_in: array<u32>;
@group(0) @binding(3) var<storage, read_write> keys_out: array<u32>;
@group(0) @binding(4) var<storage, read_write> values_out: array<u32>;
@group(0) @binding(5) var<storage, read_write> hist: array<u32>;

var<workgroup> local_hist: array<atomic<u32>, BINS>;
var<workgroup> chunk_sums: array<u32, SCAN_WG>;
// (digit, invocation) counts, digit-major: table[digit * WG + invocation]. 8 KiB.
var<workgroup> table: array<u32, BINS * WG>;
var<workgroup> offsets: array<u32, BINS>;
var<workgroup> digit_start: array<u32, BINS>;

fn digit_of(i: u32) -> u32 {
    var d = keys_in[i * params.words + params.word] >> params.shift;
    if params.shift + DIGIT_BITS > 32u && params.word + 1u < params.words {
        d |= keys_in[i * params.words + params.word + 1u] << (32u - params.shift);
    }
    return d & (BINS - 1u);
}

@compute @workgroup_size(WG)
fn count(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = wid.x + wid.y * nwg.x;
    for (var d = lid.x; d < BINS; d += WG) {
        atomicStore(&local_hist[d], 0u);
    }
    workgroupBarrier();
    if block < params.n_blocks {
        let base = block * BLOCK + lid.x * ELEMS;
        let end = min(base + ELEMS, params.len);
        for (var i = base; i < end; i++) {
            atomicAdd(&local_hist[digit_of(i)], 1u);
        }
    }
    workgroupBarrier();
    if block < params.n_blocks {
        for (var d = lid.x; d < BINS; d += WG) {
            hist[d * params.n_blocks + block] = atomicLoad(&local_hist[d]);
        }
    }
}

@compute @workgroup_size(SCAN_WG)
fn scan(@builtin(local_invocation_id) lid: vec3<u32>) {
    let total = BINS * params.n_blocks;
    let per = (total + SCAN_WG - 1u) / SCAN_WG;
    let start = min(lid.x * per, total);
    let end = min(start + per, total);
    var sum = 0u;
    for (var i = start; i < end; i++) {
        sum += hist[i];
    }
    chunk_sums[lid.x] = sum;
    workgroupBarrier();
    for (var off = 1u; off < SCAN_WG; off <<= 1u) {
        var add = 0u;
        if lid.x >= off {
            add = chunk_sums[lid.x - off];
        }
        workgroupBarrier();
        chunk_sums[lid.x] += add;
        workgroupBarrier();
    }
    var running = chunk_sums[lid.x] - sum;
    for (var i = start; i < end; i++) {
        let h = hist[i];
        hist[i] = running;
        running += h;
    }
}

@compute @workgroup_size(WG)
fn scatter(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = wid.x + wid.y * nwg.x;
    let in_range = block < params.n_blocks;
    for (var d = 0u; d < BINS; d++) {
        table[d * WG + lid.x] = 0u;
    }
    if in_range {
        for (var d = lid.x; d < BINS; d += WG) {
            offsets[d] = hist[d * params.n_blocks + block];
        }
    }
    let base = block * BLOCK + lid.x * ELEMS;
    var end = base;
    if in_range {
        end = min(base + ELEMS, params.len);
    }
    // Only this invocation touches its column of the table here.
    for (var i = base; i < end; i++) {
        table[digit_of(i) * WG + lid.x] += 1u;
    }
    workgroupBarrier();
    // Exclusive scan of the table, digit-major: its BINS * WG entries split evenly, invocation t
    // owns [t * BINS, (t + 1) * BINS).
    let own = lid.x * BINS;
    var sum = 0u;
    for (var e = 0u; e < BINS; e++) {
        sum += table[own + e];
    }
    chunk_sums[lid.x] = sum;
    workgroupBarrier();
    for (var off = 1u; off < WG; off <<= 1u) {
        var add = 0u;
        if lid.x >= off {
            add = chunk_sums[lid.x - off];
        }
        workgroupBarrier();
        chunk_sums[lid.x] += add;
        workgroupBarrier();
    }
    var running = chunk_sums[lid.x] - sum;
    for (var e = 0u; e < BINS; e++) {
        let c = table[own + e];
        table[own + e] = running;
        running += c;
    }
    workgroupBarrier();
    // The scanned table counts every pair of a smaller digit in the block too; the global
    // offsets already do, so subtract each digit's start within the block.
    for (var d = lid.x; d < BINS; d += WG) {
        digit_start[d] = table[d * WG];
    }
    workgroupBarrier();
    for (var i = base; i < end; i++) {
        let d = digit_of(i);
        let at = d * WG + lid.x;
        let dst = offsets[d] + (table[at] - digit_start[d]);
        table[at] += 1u;
        for (var w = 0u; w < params.words; w++) {
            keys_out[dst * params.words + w] = keys_in[i * params.words + w];
        }
        values_out[dst] = values_in[i];
    }
}
