// Normal orientation, view statistics (train::stage2::orientation::Orientation::accumulate), one
// invocation per surfel: a surfel the view sees (radius > 0) adds the unit direction to the
// camera centre to its accumulator, with glam's Vec3::normalize_or_zero arithmetic so results
// match the CPU's: d = c - mu, len = sqrt((dx dx + dy dy) + dz dz), r = 1 / len, and d r if r is
// finite and positive, else zero (a surfel at the camera centre, or a non-finite mean). The
// zero is still added, as on the CPU (it turns a -0 accumulator into +0).

struct Params {
    count: u32,
    centre_x: f32,
    centre_y: f32,
    centre_z: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> radii: array<u32>;
@group(0) @binding(3) var<storage, read_write> view_acc: array<f32>;

// Finite by the exponent bits: a float test may be folded away by a compiler that assumes
// finite math.
fn finite(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}

@compute @workgroup_size(WG)
fn accumulate(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if i >= params.count || radii[i] == 0u {
        return;
    }
    let d = vec3<f32>(
        params.centre_x - means[3u * i],
        params.centre_y - means[3u * i + 1u],
        params.centre_z - means[3u * i + 2u],
    );
    let len = sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
    let rcp = 1.0 / len;
    var dir = vec3<f32>(0.0);
    if finite(rcp) && rcp > 0.0 {
        dir = d * rcp;
    }
    for (var a = 0u; a < 3u; a++) {
        view_acc[3u * i + a] = view_acc[3u * i + a] + dir[a];
    }
}
