// Shared by multiview_geometric.wgsl and multiview_ncc.wgsl (prepended after common.wgsl and
// workgroup_sum.wgsl): the per-pixel record of the geometric term, the layout of the scalars
// buffer both passes write, and the pinhole helpers of `splat::multiview` (`Pinhole::ray`,
// `ViewPair::rotate`), operation for operation in f32 so GPU and CPU round alike wherever the
// driver does not contract multiplies and adds.

// `GeoPixel` of one reference pixel (the host twin is `multiview::GeoRec`). Every field is 0
// where `valid` is 0.
struct GeoRec {
    // 1: in the mask (in bounds, neighbour z > 0.1, forward-backward error below the threshold).
    valid: u32,
    // Row-major index of the top-left bilinear tap in the neighbour's depth plane.
    tap: u32,
    // exp(-e), the detached weight, and e in pixels.
    weight: f32,
    error: f32,
    // de / d z_ref and de / d z_n (the sampled neighbour depth).
    d_reference: f32,
    d_sample: f32,
    // Position between the taps.
    fx: f32,
    fy: f32,
}

// vec4 slots of the scalars buffer: the public result [L_geo, L_ncc, mask pixels, NCC samples
// kept], the state the gradient kernels read [k_geo, fixed-point scale, its inverse, 1 / kept],
// then, from PARTIALS (the host's header length, in the constants header), one partial sum per
// workgroup of the pass running now.
const RESULT: u32 = 0u;
const STATE: u32 = 1u;

// `Pinhole::ray`: K^-1 (u, v, 1) for cam = (fx, fy, px, py).
fn pinhole_ray(cam: vec4<f32>, u: f32, v: f32) -> vec3<f32> {
    return vec3<f32>((u - cam.z) / cam.x, (v - cam.w) / cam.y, 1.0);
}

// `ViewPair::rotate`: the rows r0, r1, r2 times v, each summed left to right.
fn rotate_rows(r0: vec4<f32>, r1: vec4<f32>, r2: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        r0.x * v.x + r0.y * v.y + r0.z * v.z,
        r1.x * v.x + r1.y * v.y + r1.z * v.z,
        r2.x * v.x + r2.y * v.y + r2.z * v.z,
    );
}

// `ViewPair::rotate_back`: the transpose of the rows times v.
fn rotate_rows_back(r0: vec4<f32>, r1: vec4<f32>, r2: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        r0.x * v.x + r1.x * v.y + r2.x * v.z,
        r0.y * v.x + r1.y * v.y + r2.y * v.z,
        r0.z * v.x + r1.z * v.y + r2.z * v.z,
    );
}

// Neither NaN nor infinite, by the exponent bits (a comparison could be folded away by a
// compiler that assumes finite floats).
fn is_finite(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}
