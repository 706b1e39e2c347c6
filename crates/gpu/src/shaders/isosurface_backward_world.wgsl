// Forward, one invocation per vertex: the world-space vertex from marching cubes' grid-index
// position, in ProxyChain::build's order of operations (scale by 1/R, then UnitCube::inverse).
// The positions are marching cubes' own (node0 + t e_axis, t = (iso - phi0) / (phi1 - phi0)),
// which is mesh::isosurface::vertex_positions of the same f32 field, so nothing is recomputed.

@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read_write> world: array<f32>;

@compute @workgroup_size(WG)
fn world_vertices(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let v = invocation(lid, wid, nwg);
    if v >= params.vertices {
        return;
    }
    let centre = vec3<f32>(params.centre_x, params.centre_y, params.centre_z);
    for (var a = 0u; a < 3u; a++) {
        let p = positions[3u * v + a] * params.inv_res;
        world[3u * v + a] = (p - 0.5) * params.world_scale + centre[a];
    }
}
