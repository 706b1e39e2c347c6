// Backward of the mesh rasteriser, per face: the gradient of sum_px g_z z + g_n . normal with
// respect to the face's three camera-space vertices, summed over the face's pixels in row-major
// order, so the sum is deterministic without float atomics.
// - clear_boxes: empty pixel boxes (per face).
// - face_boxes: the box of the pixels each face owns, from the face ids with integer atomics
//   (per pixel). Boxes come from the ids, not from the face's projection, so face ids made by
//   another rasteriser (the CPU's) are summed in full.
// - face_grads: per face, the CPU's `shade_pixel_backward` over its box's owned pixels.

@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> triangles: array<u32>;
@group(0) @binding(3) var<storage, read> rays: array<f32>;
@group(0) @binding(4) var<storage, read> face_id: array<u32>;
@group(0) @binding(5) var<storage, read> grad_depth: array<f32>;
@group(0) @binding(6) var<storage, read> grad_normal: array<f32>;
// (i0, i1, j0, j1) per face.
@group(0) @binding(7) var<storage, read_write> boxes: array<atomic<u32>>;
// Three camera-space gradients (xyz, 0) per face, corner order.
@group(0) @binding(8) var<storage, read_write> corner_grad: array<vec4<f32>>;

fn position(v: u32) -> vec3<f32> {
    return vec3<f32>(positions[3u * v], positions[3u * v + 1u], positions[3u * v + 2u]);
}

@compute @workgroup_size(WG)
fn clear_boxes(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let f = invocation(lid, wid, nwg);
    if f >= params.faces {
        return;
    }
    atomicStore(&boxes[4u * f], 0xffffffffu);
    atomicStore(&boxes[4u * f + 1u], 0u);
    atomicStore(&boxes[4u * f + 2u], 0xffffffffu);
    atomicStore(&boxes[4u * f + 3u], 0u);
}

@compute @workgroup_size(WG)
fn face_boxes(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = invocation(lid, wid, nwg);
    if p >= params.width * params.height {
        return;
    }
    let f = face_id[p];
    if f >= params.faces {
        return;
    }
    let i = p % params.width;
    let j = p / params.width;
    atomicMin(&boxes[4u * f], i);
    atomicMax(&boxes[4u * f + 1u], i);
    atomicMin(&boxes[4u * f + 2u], j);
    atomicMax(&boxes[4u * f + 3u], j);
}

@compute @workgroup_size(WG)
fn face_grads(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let f = invocation(lid, wid, nwg);
    if f >= params.faces {
        return;
    }
    var g0 = vec3<f32>(0.0);
    var g1 = vec3<f32>(0.0);
    var g2 = vec3<f32>(0.0);
    let b = vec4<u32>(
        atomicLoad(&boxes[4u * f]),
        atomicLoad(&boxes[4u * f + 1u]),
        atomicLoad(&boxes[4u * f + 2u]),
        atomicLoad(&boxes[4u * f + 3u]),
    );
    let t = vec3<u32>(triangles[3u * f], triangles[3u * f + 1u], triangles[3u * f + 2u]);
    if b.x <= b.y && all(t < vec3<u32>(params.vertices)) {
        let w0 = position(t.x);
        let p0 = rotate(w0) + params.trans.xyz;
        let e1 = camera_edge(w0, position(t.y));
        let e2 = camera_edge(w0, position(t.z));
        let n = cross(e1, e2);
        let len = sqrt(dot(n, n));
        let unit = n / len;
        let np0 = dot(n, p0);
        for (var j = b.z; j <= b.w; j++) {
            for (var i = b.x; i <= b.y; i++) {
                let p = j * params.width + i;
                if face_id[p] != f {
                    continue;
                }
                let ray = vec3<f32>(rays[i], rays[params.width + j], 1.0);
                let gz = grad_depth[p];
                let gn = vec3<f32>(grad_normal[3u * p], grad_normal[3u * p + 1u], grad_normal[3u * p + 2u]);
                let bn = dot(n, ray);
                let z = np0 / bn;
                let proj = dot(unit, gn);
                // dz/dn = (p0 - z r) / b; d unit / dn = (I - u u^T) / |n|.
                let g_n = gz * (p0 - z * ray) / bn + (gn - unit * proj) / len;
                let ge1 = cross(e2, g_n);
                let ge2 = cross(g_n, e1);
                g0 += gz * n / bn - ge1 - ge2;
                g1 += ge1;
                g2 += ge2;
            }
        }
    }
    corner_grad[3u * f] = vec4<f32>(g0, 0.0);
    corner_grad[3u * f + 1u] = vec4<f32>(g1, 0.0);
    corner_grad[3u * f + 2u] = vec4<f32>(g2, 0.0);
}
