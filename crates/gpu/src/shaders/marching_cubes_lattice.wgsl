// Marching cubes on a dense grid, shared by its three kernels: the lattice the cubes walk and
// the uniform describing it (mesh::isosurface's `Dense` lattice). The lattice is the grid, or the
// grid surrounded by one virtual layer of nodes of value `pad` when `padded` is 1; node (i, j, k)
// of the lattice is n = (i ly + j) lz + k and sits at (i, j, k) - padded in grid-index units.
// Cell n is the cube with lower corner n (only for i < lx - 1, j < ly - 1, k < lz - 1), so
// numbering cells by their lower node keeps the CPU's cell order.

struct Params {
    // Lattice nodes per axis and in all.
    lx: u32,
    ly: u32,
    lz: u32,
    nodes: u32,
    // Grid nodes per axis.
    nx: u32,
    ny: u32,
    nz: u32,
    padded: u32,
    iso: f32,
    pad: f32,
}

@group(0) @binding(0) var<uniform> params: Params;

// From the constants header (crate::isosurface): INVALID, the code of an invalid cell (touching a
// non-finite node) or of a node that is no cell's lower corner, above every case index; and
// TABLE_STRIDE, u32 per case in the table: the triangle count, then the most triangles of 3 edge
// codes (corner of the edge's lower end | axis << 3).

fn lattice_dims() -> vec3<u32> {
    return vec3<u32>(params.lx, params.ly, params.lz);
}

fn node_coords(n: u32) -> vec3<u32> {
    let k = n % params.lz;
    let jk = n / params.lz;
    return vec3<u32>(jk / params.ly, jk % params.ly, k);
}

fn node_index(c: vec3<u32>) -> u32 {
    return (c.x * params.ly + c.y) * params.lz + c.z;
}

// Linear invocation index of a 1D dispatch split over y (pipeline.rs).
fn invocation(lid: vec3<u32>, wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * WG + lid.x;
}
