// Backward, one invocation per grid node (padding nodes have none, so they receive nothing):
// dL/dphi of the node as mesh::isosurface::vertex_positions_backward leaves it, gathered over
// the node's six incident lattice edges instead of scattered per vertex, so no float atomics are
// needed and every node is written (0 without an incident vertex: no clear beforehand).
//
// A vertex on edge (lower node l, axis a) moves along a with dv/dphi_l = (iso - phi_u) / d^2 and
// dv/dphi_u = (phi_l - iso) / d^2, d = phi_u - phi_l. The vertex of an edge is found by binary
// search of its key 3 l + a in the crossing records, whose keys increase strictly with the
// vertex index (marching cubes numbers vertices in (node, axis) order); only edges whose two
// values lie on both sides of iso are searched (no other edge can hold a vertex), which keeps
// the searches to the nodes next to the surface. The six edges are visited in increasing key
// order, 3 (l - s_x) + 0 < 3 (l - s_y) + 1 < 3 (l - s_z) + 2 < 3 l < 3 l + 1 < 3 l + 2 (s the
// lattice strides), which is the CPU's vertex order, and each term is formed with the CPU's
// operations, ((g_a grad_scale) (iso - phi_u)) / (d d): the sums agree with the CPU's up to the
// device's division rounding.

@group(0) @binding(1) var<storage, read> values: array<f32>;
@group(0) @binding(2) var<storage, read> crossings: array<u32>;
@group(0) @binding(3) var<storage, read> grad_world: array<f32>;
@group(0) @binding(4) var<storage, read_write> grad_field: array<f32>;

const NONE: u32 = 0xffffffffu;

// Value of lattice node c: the grid's, or the padding constant outside it (a coordinate below
// the grid wraps to a huge u32).
fn lattice_value(c: vec3<u32>) -> f32 {
    let g = c - vec3<u32>(params.padded);
    if g.x >= params.nx || g.y >= params.ny || g.z >= params.nz {
        return params.pad;
    }
    return values[(g.x * params.ny + g.y) * params.nz + g.z];
}

fn lattice_index(c: vec3<u32>) -> u32 {
    return (c.x * params.ly + c.y) * params.lz + c.z;
}

// Index of the vertex on lattice edge `key`, NONE if the edge has none: a lower-bound search
// over the crossing records (two u32 each, the key first).
fn vertex_of_edge(key: u32) -> u32 {
    var lo = 0u;
    var hi = params.vertices;
    while lo < hi {
        let mid = lo + (hi - lo) / 2u;
        if crossings[2u * mid] < key {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    if lo < params.vertices && crossings[2u * lo] == key {
        return lo;
    }
    return NONE;
}

@compute @workgroup_size(WG)
fn field_gradient(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let n = invocation(lid, wid, nwg);
    if n >= params.nx * params.ny * params.nz {
        return;
    }
    let g = vec3<u32>(n / (params.ny * params.nz), (n / params.nz) % params.ny, n % params.nz);
    let c = g + vec3<u32>(params.padded);
    let dims = vec3<u32>(params.lx, params.ly, params.lz);
    let phi = values[n];
    let inside = phi < params.iso;
    var acc = 0.0;
    // Edges where this node is the upper end (the lower node one step down along a).
    for (var a = 0u; a < 3u; a++) {
        if c[a] == 0u {
            continue;
        }
        var m = c;
        m[a] -= 1u;
        let phi0 = lattice_value(m);
        if (phi0 < params.iso) == inside {
            continue;
        }
        let v = vertex_of_edge(3u * lattice_index(m) + a);
        if v == NONE {
            continue;
        }
        let d = phi - phi0;
        let ga = grad_world[3u * v + a] * params.grad_scale;
        acc += ga * (phi0 - params.iso) / (d * d);
    }
    // Edges where this node is the lower end.
    let l = lattice_index(c);
    for (var a = 0u; a < 3u; a++) {
        if c[a] + 1u >= dims[a] {
            continue;
        }
        var m = c;
        m[a] += 1u;
        let phi1 = lattice_value(m);
        if (phi1 < params.iso) == inside {
            continue;
        }
        let v = vertex_of_edge(3u * l + a);
        if v == NONE {
            continue;
        }
        let d = phi1 - phi;
        let ga = grad_world[3u * v + a] * params.grad_scale;
        acc += ga * (params.iso - phi1) / (d * d);
    }
    grad_field[n] = acc;
}
