// Shared by the mesh rasteriser's shaders (raster.rs prepends it): the uniform, the per-face
// record and the plane depth. Every pass that needs a pixel's depth calls `plane_depth` on the
// same record, so the depth test's two passes and the shading see the same bits.

struct Params {
    // camera_from_world rotation rows (xyz) and translation (xyz).
    rot0: vec4<f32>,
    rot1: vec4<f32>,
    rot2: vec4<f32>,
    trans: vec4<f32>,
    fx: f32,
    fy: f32,
    // Principal point in continuous coordinates (pixel centres at i + 0.5).
    cx: f32,
    cy: f32,
    near: f32,
    width: u32,
    height: u32,
    faces: u32,
    vertices: u32,
}

// One face after `setup_faces`: screen vertices, the sign of the screen area, the camera-space
// plane (n, n . p0) and the inclusive box of covered pixel centres (i0, i1, j0, j1); i0 > i1
// marks a skipped face (near plane, degenerate, bad index, off screen).
struct Face {
    s01: vec4<f32>,
    // s2.xy, area sign, unused.
    s2: vec4<f32>,
    plane: vec4<f32>,
    bounds: vec4<u32>,
}

@group(0) @binding(0) var<uniform> params: Params;

// WG (the host's workgroup size) and NO_FACE (mesh::raster's "no face") come from the constants
// header.
const EXP_BITS: u32 = 0x7f800000u;

// Linear invocation index of a 1D dispatch split over y (pipeline.rs).
fn invocation(lid: vec3<u32>, wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * WG + lid.x;
}

// Finite test on the bits: a comparison-based test could be folded away by a driver that
// assumes no NaN.
fn finite(x: f32) -> bool {
    return (bitcast<u32>(x) & EXP_BITS) != EXP_BITS;
}

fn rotate(v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(params.rot0.xyz, v), dot(params.rot1.xyz, v), dot(params.rot2.xyz, v));
}

// R^T g: a camera-space gradient in world axes.
fn rotate_back(g: vec3<f32>) -> vec3<f32> {
    return params.rot0.xyz * g.x + params.rot1.xyz * g.y + params.rot2.xyz * g.z;
}

// Camera-space edges of a face. They are rotated differences of world positions (no
// translation), which keeps the plane normal accurate to the rounding of the edges themselves
// when the mesh is far from the camera's origin.
fn camera_edge(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return rotate(b - a);
}

// The CPU's `z = (n . p0) / (n . r)` for the ray r of a pixel.
fn plane_depth(plane: vec4<f32>, ray: vec3<f32>) -> f32 {
    return plane.w / dot(plane.xyz, ray);
}
