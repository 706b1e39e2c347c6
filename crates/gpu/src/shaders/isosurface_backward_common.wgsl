// The proxy chain's vertex step around marching cubes (crate::isosurface_backward), shared by
// its two kernels: the uniform and the 1D invocation index. Grid-index vertex positions v map to
// the world as x = (v inv_res - 0.5) world_scale + centre (mesh::points::UnitCube::inverse of
// v / R), so dx/dv = grad_scale = 2 half / R, precomputed on the host in the CPU's precision.

struct Params {
    // Lattice nodes per axis (the grid plus the padding layer when padded = 1).
    lx: u32,
    ly: u32,
    lz: u32,
    padded: u32,
    // Grid nodes per axis, and the mesh's vertex count.
    nx: u32,
    ny: u32,
    nz: u32,
    vertices: u32,
    iso: f32,
    pad: f32,
    inv_res: f32,
    grad_scale: f32,
    centre_x: f32,
    centre_y: f32,
    centre_z: f32,
    world_scale: f32,
}

@group(0) @binding(0) var<uniform> params: Params;

// Linear invocation index of a 1D dispatch split over y (pipeline.rs).
fn invocation(lid: vec3<u32>, wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * WG + lid.x;
}
