// One pass of a stable LSD radix sort over 4-bit digits of (key, value) pairs. Keys are one or
// two u32 words (`words`; two words = a little-endian u64, low word first); the pass sorts by
// bits [shift, shift + 4) of word `word`. Three entry points, dispatched in order per pass:
//   count:   per block of BLOCK pairs, a 16-bin digit histogram, stored digit-major
//            (hist[digit * n_blocks + block]) so that ...
//   scan:    ... one exclusive prefix sum over hist gives every (digit, block) its first output
//            slot: all pairs with a smaller digit, then the same digit in earlier blocks;
//   scatter: each block re-reads its pairs in rounds of 256 and writes pair j of digit d to
//            offset[d] + (number of earlier pairs in the round with digit d): stable.
// The scan runs in one workgroup (each thread sums a contiguous chunk, then a Hillis-Steele
// scan of the 256 chunk sums): hist has n / 64 entries, which one workgroup handles well up to
// millions of pairs.

const WG: u32 = 256u;
const ROUNDS: u32 = 4u;
const BLOCK: u32 = 1024u; // WG * ROUNDS
const BINS: u32 = 16u;

struct Params {
    len: u32,
    shift: u32,
    words: u32,
    word: u32,
    n_blocks: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> keys_in: array<u32>;
@group(0) @binding(2) var<storage, read> values_in: array<u32>;
@group(0) @binding(3) var<storage, read_write> keys_out: array<u32>;
@group(0) @binding(4) var<storage, read_write> values_out: array<u32>;
@group(0) @binding(5) var<storage, read_write> hist: array<u32>;

var<workgroup> local_hist: array<atomic<u32>, 16>;
var<workgroup> chunk_sums: array<u32, 256>;
var<workgroup> round_digits: array<u32, 256>;
var<workgroup> offsets: array<u32, 16>;

fn digit_of(i: u32) -> u32 {
    return (keys_in[i * params.words + params.word] >> params.shift) & (BINS - 1u);
}

@compute @workgroup_size(256)
fn count(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = wid.x + wid.y * nwg.x;
    if lid.x < BINS {
        atomicStore(&local_hist[lid.x], 0u);
    }
    workgroupBarrier();
    if block < params.n_blocks {
        for (var r = 0u; r < ROUNDS; r++) {
            let i = block * BLOCK + r * WG + lid.x;
            if i < params.len {
                atomicAdd(&local_hist[digit_of(i)], 1u);
            }
        }
    }
    workgroupBarrier();
    if block < params.n_blocks && lid.x < BINS {
        hist[lid.x * params.n_blocks + block] = atomicLoad(&local_hist[lid.x]);
    }
}

@compute @workgroup_size(256)
fn scan(@builtin(local_invocation_id) lid: vec3<u32>) {
    let total = BINS * params.n_blocks;
    let per = (total + WG - 1u) / WG;
    let start = min(lid.x * per, total);
    let end = min(start + per, total);
    var sum = 0u;
    for (var i = start; i < end; i++) {
        sum += hist[i];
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
    for (var i = start; i < end; i++) {
        let h = hist[i];
        hist[i] = running;
        running += h;
    }
}

@compute @workgroup_size(256)
fn scatter(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = wid.x + wid.y * nwg.x;
    let in_range = block < params.n_blocks;
    if in_range && lid.x < BINS {
        offsets[lid.x] = hist[lid.x * params.n_blocks + block];
    }
    for (var r = 0u; r < ROUNDS; r++) {
        let i = block * BLOCK + r * WG + lid.x;
        let valid = in_range && i < params.len;
        // BINS marks an empty slot: it matches no real digit.
        var d = BINS;
        if valid {
            d = digit_of(i);
        }
        round_digits[lid.x] = d;
        if lid.x < BINS {
            atomicStore(&local_hist[lid.x], 0u);
        }
        workgroupBarrier();
        if valid {
            var rank = 0u;
            for (var j = 0u; j < lid.x; j++) {
                rank += select(0u, 1u, round_digits[j] == d);
            }
            let dst = offsets[d] + rank;
            for (var w = 0u; w < params.words; w++) {
                keys_out[dst * params.words + w] = keys_in[i * params.words + w];
            }
            values_out[dst] = values_in[i];
            atomicAdd(&local_hist[d], 1u);
        }
        workgroupBarrier();
        if lid.x < BINS {
            offsets[lid.x] += atomicLoad(&local_hist[lid.x]);
        }
        workgroupBarrier();
    }
}
