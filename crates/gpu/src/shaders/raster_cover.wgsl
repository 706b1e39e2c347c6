// Coverage of the mesh rasteriser, one invocation per face for the face passes:
// - clear_pixels: depth bits to +inf, face ids to NO_FACE (per pixel).
// - setup_faces: camera and screen vertices, near-plane and degeneracy skips, pixel box, plane.
// - depth_test: atomicMin of the depth's bits (positive finite f32 bits order like the values)
//   over every covered pixel centre.
// - resolve_ids: atomicMin of the face id among faces whose depth bits equal the minimum, which
//   is the CPU's "nearer, then lower id" rule without a 64-bit atomic.
// A pixel centre is covered when all three edge functions (times the area's sign) are >= 0, so
// a centre on a shared edge is covered by both faces, as on the CPU.

@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> triangles: array<u32>;
@group(0) @binding(3) var<storage, read> rays: array<f32>;
@group(0) @binding(4) var<storage, read_write> faces: array<Face>;
@group(0) @binding(5) var<storage, read_write> depth_bits: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read_write> face_id: array<atomic<u32>>;
@group(0) @binding(7) var<storage, read_write> status: array<atomic<u32>>;

fn position(v: u32) -> vec3<f32> {
    return vec3<f32>(positions[3u * v], positions[3u * v + 1u], positions[3u * v + 2u]);
}

@compute @workgroup_size(WG)
fn clear_pixels(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = invocation(lid, wid, nwg);
    if p >= params.width * params.height {
        return;
    }
    atomicStore(&depth_bits[p], EXP_BITS);
    atomicStore(&face_id[p], NO_FACE);
}

// Inclusive range of pixel-centre indices in [a, b] (continuous coordinates), clamped to
// [0, n - 1]; lo > hi when empty.
fn centre_range(a: f32, b: f32, n: u32) -> vec2<u32> {
    let lo = max(ceil(a - 0.5), 0.0);
    let hi = min(floor(b - 0.5), f32(n) - 1.0);
    if lo > hi {
        return vec2<u32>(1u, 0u);
    }
    return vec2<u32>(u32(lo), u32(hi));
}

@compute @workgroup_size(WG)
fn setup_faces(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let f = invocation(lid, wid, nwg);
    if f >= params.faces {
        return;
    }
    var out: Face;
    out.bounds = vec4<u32>(1u, 0u, 1u, 0u);
    let t = vec3<u32>(triangles[3u * f], triangles[3u * f + 1u], triangles[3u * f + 2u]);
    if any(t >= vec3<u32>(params.vertices)) {
        atomicMin(&status[0], f);
        faces[f] = out;
        return;
    }
    let w0 = position(t.x);
    let w1 = position(t.y);
    let w2 = position(t.z);
    let c0 = rotate(w0) + params.trans.xyz;
    let c1 = rotate(w1) + params.trans.xyz;
    let c2 = rotate(w2) + params.trans.xyz;
    let zs = vec3<f32>(c0.z, c1.z, c2.z);
    if !(finite(zs.x) && finite(zs.y) && finite(zs.z)) || any(zs <= vec3<f32>(params.near)) {
        faces[f] = out;
        return;
    }
    let s0 = vec2<f32>(params.fx * c0.x / c0.z + params.cx, params.fy * c0.y / c0.z + params.cy);
    let s1 = vec2<f32>(params.fx * c1.x / c1.z + params.cx, params.fy * c1.y / c1.z + params.cy);
    let s2 = vec2<f32>(params.fx * c2.x / c2.z + params.cx, params.fy * c2.y / c2.z + params.cy);
    let area = (s1.x - s0.x) * (s2.y - s0.y) - (s1.y - s0.y) * (s2.x - s0.x);
    if !finite(area) || area == 0.0 {
        faces[f] = out;
        return;
    }
    let cols = centre_range(min(min(s0.x, s1.x), s2.x), max(max(s0.x, s1.x), s2.x), params.width);
    let rows = centre_range(min(min(s0.y, s1.y), s2.y), max(max(s0.y, s1.y), s2.y), params.height);
    if cols.x > cols.y || rows.x > rows.y {
        faces[f] = out;
        return;
    }
    let n = cross(camera_edge(w0, w1), camera_edge(w0, w2));
    out.s01 = vec4<f32>(s0, s1);
    out.s2 = vec4<f32>(s2, select(-1.0, 1.0, area > 0.0), 0.0);
    out.plane = vec4<f32>(n, dot(n, c0));
    out.bounds = vec4<u32>(cols, rows);
    faces[f] = out;
}

fn edge(a: vec2<f32>, b: vec2<f32>, x: f32, y: f32) -> f32 {
    return (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x);
}

// Bits of the face's depth at pixel (i, j) when its centre is covered and the depth is positive
// and finite, else 0 (never a valid depth's bits).
fn covered_depth_bits(face: Face, i: u32, j: u32) -> u32 {
    let x = f32(i) + 0.5;
    let y = f32(j) + 0.5;
    let s0 = face.s01.xy;
    let s1 = face.s01.zw;
    let s2 = face.s2.xy;
    let sign = face.s2.z;
    let w0 = edge(s1, s2, x, y) * sign;
    let w1 = edge(s2, s0, x, y) * sign;
    let w2 = edge(s0, s1, x, y) * sign;
    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
        return 0u;
    }
    let ray = vec3<f32>(rays[i], rays[params.width + j], 1.0);
    let bits = bitcast<u32>(plane_depth(face.plane, ray));
    // z > 0 and finite: +0 is 0, negatives have the sign bit, inf and NaN the full exponent.
    if bits >= EXP_BITS {
        return 0u;
    }
    return bits;
}

@compute @workgroup_size(WG)
fn depth_test(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let f = invocation(lid, wid, nwg);
    if f >= params.faces {
        return;
    }
    let face = faces[f];
    let b = face.bounds;
    if b.x > b.y {
        return;
    }
    for (var j = b.z; j <= b.w; j++) {
        for (var i = b.x; i <= b.y; i++) {
            let bits = covered_depth_bits(face, i, j);
            if bits != 0u {
                atomicMin(&depth_bits[j * params.width + i], bits);
            }
        }
    }
}

@compute @workgroup_size(WG)
fn resolve_ids(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let f = invocation(lid, wid, nwg);
    if f >= params.faces {
        return;
    }
    let face = faces[f];
    let b = face.bounds;
    if b.x > b.y {
        return;
    }
    for (var j = b.z; j <= b.w; j++) {
        for (var i = b.x; i <= b.y; i++) {
            let bits = covered_depth_bits(face, i, j);
            let p = j * params.width + i;
            if bits != 0u && bits == atomicLoad(&depth_bits[p]) {
                atomicMin(&face_id[p], f);
            }
        }
    }
}
