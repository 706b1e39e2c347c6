// Node values of the marching-cubes lattice, for the kernels that read the grid.

@group(0) @binding(1) var<storage, read> values: array<f32>;

struct Node {
    value: f32,
    valid: bool,
}

// Non-finite by its exponent bits: a float test such as `v != v` may be folded away by a shader
// compiler that assumes finite math.
fn finite(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}

// Value of lattice node c: the grid's (invalid if not finite) or the padding constant.
fn lattice_value(c: vec3<u32>) -> Node {
    // Padding: grid coordinate c - 1 wraps to a huge u32 below the grid and equals n above it.
    let g = c - vec3<u32>(params.padded);
    if g.x >= params.nx || g.y >= params.ny || g.z >= params.nz {
        return Node(params.pad, true);
    }
    let v = values[(g.x * params.ny + g.y) * params.nz + g.z];
    return Node(v, finite(v));
}
