// Tile binning, `splat::tiles::bin_and_sort` as 3DGS does it on the GPU. The host prepends
// common.wgsl and runs, in order:
//   count_tiles: per splat, the number of tiles of its `tile_rect` (0 when culled, radius 0);
//   (an exclusive scan of the counts -> each splat's first intersection slot, and the total);
//   emit:        per splat, one (key, slot) pair per tile, rows then columns as the CPU loops,
//                key = tile in the high word and the depth's f32 bits in the low word
//                (`sort::tile_depth_key`), and slot_map[slot] = splat;
//   (the stable radix sort of the pairs: by tile, then depth; equal depths keep surfel order,
//   which is what the CPU's stable per-tile sort of surfel-ordered lists gives);
//   gather:      per sorted intersection j of slot s = values[j]: values[j] = slot_map[s] (the
//                surfel) and slot_map[s] = j. Both are permutations, so each entry is read and
//                rewritten by one invocation only: in place. Afterwards slot_map maps a surfel's
//                slots (offsets[i] .. offsets[i] + counts[i], increasing tile ids) to its
//                positions in the sorted list, which are then increasing too (one per tile);
//                the backward enumerates a surfel's intersections in list order this way
//                without a second sort;
//   tile_ranges: per sorted intersection j, tile offsets: isect_from_tile[t] = j for every tile t
//                after the previous intersection's tile up to its own (each entry is written by
//                exactly one invocation; the last one also fills the trailing tiles with the
//                total). Empty lists keep the zero-initialised offsets.

struct Params {
    count: u32,
    tiles_x: u32,
    tiles_y: u32,
    total: u32,
    n_tiles: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> splats: array<Splat>;
@group(0) @binding(2) var<storage, read_write> counts: array<u32>;
@group(0) @binding(3) var<storage, read> offsets: array<u32>;
@group(0) @binding(4) var<storage, read_write> keys: array<u32>;
@group(0) @binding(5) var<storage, read_write> values: array<u32>;
@group(0) @binding(6) var<storage, read_write> isect_from_tile: array<u32>;
@group(0) @binding(7) var<storage, read_write> slot_map: array<u32>;

fn linear_id(lid: vec3<u32>, wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * WG + lid.x;
}

fn rect_of(i: u32) -> vec4<u32> {
    let s = splats[i];
    if s.radius == 0u {
        return vec4<u32>(0u);
    }
    return tile_rect(vec2<f32>(s.x, s.y), s.radius, params.tiles_x, params.tiles_y);
}

@compute @workgroup_size(WG)
fn count_tiles(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_id(lid, wid, nwg);
    if i >= params.count {
        return;
    }
    let r = rect_of(i);
    counts[i] = (r.y - r.x) * (r.w - r.z);
}

@compute @workgroup_size(WG)
fn emit(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_id(lid, wid, nwg);
    if i >= params.count {
        return;
    }
    let r = rect_of(i);
    let depth_bits = bitcast<u32>(splats[i].depth);
    var slot = offsets[i];
    for (var ty = r.z; ty < r.w; ty++) {
        for (var tx = r.x; tx < r.y; tx++) {
            keys[2u * slot] = depth_bits;
            keys[2u * slot + 1u] = ty * params.tiles_x + tx;
            values[slot] = slot;
            slot_map[slot] = i;
            slot++;
        }
    }
}

@compute @workgroup_size(WG)
fn tile_ranges(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let j = linear_id(lid, wid, nwg);
    if j >= params.total {
        return;
    }
    let tile = keys[2u * j + 1u];
    var first = 0u;
    if j > 0u {
        first = keys[2u * (j - 1u) + 1u] + 1u;
    }
    for (var t = first; t <= tile; t++) {
        isect_from_tile[t] = j;
    }
    if j + 1u == params.total {
        for (var t = tile + 1u; t <= params.n_tiles; t++) {
            isect_from_tile[t] = params.total;
        }
    }
}

@compute @workgroup_size(WG)
fn gather(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let j = linear_id(lid, wid, nwg);
    if j >= params.total {
        return;
    }
    let slot = values[j];
    values[j] = slot_map[slot];
    slot_map[slot] = j;
}
