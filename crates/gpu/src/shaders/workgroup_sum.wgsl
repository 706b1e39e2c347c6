// Shared by the per-pixel loss shaders (depth_normal.wgsl, mesh_loss.wgsl): 1D workgroups of WG
// invocations (the host module's workgroup size, from the constants header) over a 2D dispatch
// grid, a fixed-order tree sum in workgroup memory (deterministic, no float atomics) and the
// CPU's sign with sign(0) = 0.

var<workgroup> red: array<vec4<f32>, WG>;

fn linear_index(lid: vec3<u32>, wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * WG + lid.x;
}

fn workgroup_index(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

// Sign of d with 0 at ties (the CPU's subgradient).
fn sign0(d: f32) -> f32 {
    return select(select(0.0, -1.0, d < 0.0), 1.0, d > 0.0);
}

fn reduce_sum(i: u32) {
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if i < off {
            red[i] = red[i] + red[i + off];
        }
        workgroupBarrier();
    }
}
