// Marching cubes, counting pass (one invocation per lattice node; see marching_cubes_lattice):
//   classify_cells: cell n's case (bit c set when corner c = di + 2 dj + 4 dk is inside,
//                   value < iso) or INVALID, and its triangle count from the table;
//   mark_edges:     which of node n's three edges toward +x, +y, +z get a vertex (bit axis of
//                   node_mask) and how many (vert_count). An edge gets one when its two nodes
//                   are valid, one inside and one outside, and at least one cell around it is
//                   valid: the CPU keeps exactly the vertices some triangle uses, and every
//                   crossing edge of a valid cell is used by its case's triangles.
// Exclusive scans of tri_count and vert_count (host side) then number triangles in cell order
// and vertices in (node, axis) order, the CPU's orders.

@group(0) @binding(2) var<storage, read> table: array<u32>;
@group(0) @binding(3) var<storage, read_write> cell_case: array<u32>;
@group(0) @binding(4) var<storage, read_write> tri_count: array<u32>;
@group(0) @binding(5) var<storage, read_write> node_mask: array<u32>;
@group(0) @binding(6) var<storage, read_write> vert_count: array<u32>;

@compute @workgroup_size(WG)
fn classify_cells(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let n = invocation(lid, wid, nwg);
    if n >= params.nodes {
        return;
    }
    let c = node_coords(n);
    var code = INVALID;
    var tris = 0u;
    if all(c + vec3<u32>(1u) < lattice_dims()) {
        code = 0u;
        for (var corner = 0u; corner < 8u; corner++) {
            let q = c + vec3<u32>(corner & 1u, (corner >> 1u) & 1u, (corner >> 2u) & 1u);
            let v = lattice_value(q);
            if !v.valid {
                code = INVALID;
                break;
            }
            if v.value < params.iso {
                code |= 1u << corner;
            }
        }
        if code < INVALID {
            tris = table[code * TABLE_STRIDE];
        }
    }
    cell_case[n] = code;
    tri_count[n] = tris;
}

// Whether a valid cell contains the edge from node c along `axis` (cells with lower corner c
// minus 0 or 1 along each of the other two axes; cell_case is INVALID past the upper faces).
fn edge_in_valid_cell(c: vec3<u32>, axis: u32) -> bool {
    let b = (axis + 1u) % 3u;
    let d = (axis + 2u) % 3u;
    for (var db = 0u; db < 2u; db++) {
        for (var dd = 0u; dd < 2u; dd++) {
            if c[b] < db || c[d] < dd {
                continue;
            }
            var q = c;
            q[b] -= db;
            q[d] -= dd;
            if cell_case[node_index(q)] < INVALID {
                return true;
            }
        }
    }
    return false;
}

@compute @workgroup_size(WG)
fn mark_edges(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let n = invocation(lid, wid, nwg);
    if n >= params.nodes {
        return;
    }
    let c = node_coords(n);
    let dims = lattice_dims();
    let a = lattice_value(c);
    var mask = 0u;
    if a.valid {
        let inside = a.value < params.iso;
        for (var axis = 0u; axis < 3u; axis++) {
            var m = c;
            m[axis] += 1u;
            if m[axis] >= dims[axis] {
                continue;
            }
            let b = lattice_value(m);
            if !b.valid || (b.value < params.iso) == inside {
                continue;
            }
            if edge_in_valid_cell(c, axis) {
                mask |= 1u << axis;
            }
        }
    }
    node_mask[n] = mask;
    vert_count[n] = countOneBits(mask);
}
