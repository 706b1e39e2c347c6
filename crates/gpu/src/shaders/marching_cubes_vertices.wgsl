// Marching cubes, vertex pass (one invocation per lattice node): the vertices of node n's marked
// edges, numbered vert_offset[n] + (marked edges of n with a smaller axis). A vertex is
// node0 + t e_axis with t = (iso - phi0) / (phi1 - phi0), the CPU's arithmetic; its crossing
// record is (lattice edge 3 n + axis, bits of t), from which the host rebuilds the EdgeCrossing.

@group(0) @binding(2) var<storage, read> node_mask: array<u32>;
@group(0) @binding(3) var<storage, read> vert_offset: array<u32>;
@group(0) @binding(4) var<storage, read_write> positions: array<f32>;
@group(0) @binding(5) var<storage, read_write> crossings: array<u32>;

@compute @workgroup_size(WG)
fn emit_vertices(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let n = invocation(lid, wid, nwg);
    if n >= params.nodes {
        return;
    }
    let mask = node_mask[n];
    if mask == 0u {
        return;
    }
    let c = node_coords(n);
    let phi0 = lattice_value(c).value;
    let node0 = vec3<f32>(vec3<i32>(c) - vec3<i32>(i32(params.padded)));
    var v = vert_offset[n];
    for (var axis = 0u; axis < 3u; axis++) {
        if (mask & (1u << axis)) == 0u {
            continue;
        }
        var m = c;
        m[axis] += 1u;
        let phi1 = lattice_value(m).value;
        let t = (params.iso - phi0) / (phi1 - phi0);
        var p = node0;
        p[axis] += t;
        positions[3u * v] = p.x;
        positions[3u * v + 1u] = p.y;
        positions[3u * v + 2u] = p.z;
        crossings[2u * v] = 3u * n + axis;
        crossings[2u * v + 1u] = bitcast<u32>(t);
        v += 1u;
    }
}
