// Marching cubes, triangle pass (one invocation per cell): cell n's triangles from the case
// table, written from tri_offset[n] on, each corner the vertex of a cube edge looked up through
// the edge's lower node m: vert_offset[m] + (marked edges of m with a smaller axis).

@group(0) @binding(1) var<storage, read> table: array<u32>;
@group(0) @binding(2) var<storage, read> cell_case: array<u32>;
@group(0) @binding(3) var<storage, read> node_mask: array<u32>;
@group(0) @binding(4) var<storage, read> vert_offset: array<u32>;
@group(0) @binding(5) var<storage, read> tri_offset: array<u32>;
@group(0) @binding(6) var<storage, read_write> triangles: array<u32>;

@compute @workgroup_size(WG)
fn emit_triangles(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let n = invocation(lid, wid, nwg);
    if n >= params.nodes {
        return;
    }
    let code = cell_case[n];
    if code >= INVALID {
        return;
    }
    let row = code * TABLE_STRIDE;
    let count = table[row];
    let base = tri_offset[n];
    let slab = params.ly * params.lz;
    for (var t = 0u; t < count; t++) {
        for (var k = 0u; k < 3u; k++) {
            let e = table[row + 1u + 3u * t + k];
            let corner = e & 7u;
            let axis = e >> 3u;
            let m = n + (corner & 1u) * slab + ((corner >> 1u) & 1u) * params.lz
                + ((corner >> 2u) & 1u);
            let below = node_mask[m] & ((1u << axis) - 1u);
            triangles[3u * (base + t) + k] = vert_offset[m] + countOneBits(below);
        }
    }
}
