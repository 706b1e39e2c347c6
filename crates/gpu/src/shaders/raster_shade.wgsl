// Shading of the mesh rasteriser, one invocation per pixel: the plane depth and the flat unit
// normal of the pixel's face (zeros off the mesh), and the face's visibility flag.

@group(0) @binding(1) var<storage, read> rays: array<f32>;
@group(0) @binding(2) var<storage, read> faces: array<Face>;
@group(0) @binding(3) var<storage, read> face_id: array<u32>;
@group(0) @binding(4) var<storage, read_write> depth: array<f32>;
@group(0) @binding(5) var<storage, read_write> normal: array<f32>;
@group(0) @binding(6) var<storage, read_write> visible: array<atomic<u32>>;

@compute @workgroup_size(WG)
fn shade(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = invocation(lid, wid, nwg);
    if p >= params.width * params.height {
        return;
    }
    let f = face_id[p];
    var z = 0.0;
    var n = vec3<f32>(0.0);
    if f < params.faces {
        let plane = faces[f].plane;
        let ray = vec3<f32>(rays[p % params.width], rays[params.width + p / params.width], 1.0);
        z = plane_depth(plane, ray);
        n = plane.xyz / sqrt(dot(plane.xyz, plane.xyz));
        atomicStore(&visible[f], 1u);
    }
    depth[p] = z;
    normal[3u * p] = n.x;
    normal[3u * p + 1u] = n.y;
    normal[3u * p + 2u] = n.z;
}
