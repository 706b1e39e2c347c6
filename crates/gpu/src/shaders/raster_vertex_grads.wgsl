// Backward of the mesh rasteriser, per vertex: the sum of its corners' camera-space gradients
// in increasing corner order (the corners are stably sorted by vertex on the host side, see
// raster.rs), rotated back to world axes.
// - check_corners: records the first face with an out-of-range vertex and writes the identity
//   permutation the sort starts from (per corner).
// - gather: per vertex, its run of sorted corners found by binary search.

@group(0) @binding(1) var<storage, read> triangles: array<u32>;
// Vertex of each corner, sorted (stably) by value.
@group(0) @binding(2) var<storage, read> sorted_vertex: array<u32>;
// corner_from_sorted: the corner index of each sorted entry.
@group(0) @binding(3) var<storage, read_write> corner_from_sorted: array<u32>;
@group(0) @binding(4) var<storage, read> corner_grad: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> grad_positions: array<f32>;
@group(0) @binding(6) var<storage, read_write> status: array<atomic<u32>>;

@compute @workgroup_size(WG)
fn check_corners(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let k = invocation(lid, wid, nwg);
    if k >= 3u * params.faces {
        return;
    }
    if triangles[k] >= params.vertices {
        atomicMin(&status[0], k / 3u);
    }
    corner_from_sorted[k] = k;
}

@compute @workgroup_size(WG)
fn gather(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let v = invocation(lid, wid, nwg);
    if v >= params.vertices {
        return;
    }
    let corners = 3u * params.faces;
    // First sorted entry with vertex >= v.
    var lo = 0u;
    var hi = corners;
    while lo < hi {
        let mid = lo + (hi - lo) / 2u;
        if sorted_vertex[mid] < v {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    var g = vec3<f32>(0.0);
    for (var k = lo; k < corners && sorted_vertex[k] == v; k++) {
        g += corner_grad[corner_from_sorted[k]].xyz;
    }
    let w = rotate_back(g);
    grad_positions[3u * v] = w.x;
    grad_positions[3u * v + 1u] = w.y;
    grad_positions[3u * v + 2u] = w.z;
}
