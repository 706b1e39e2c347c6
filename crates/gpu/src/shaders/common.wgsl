// Shared by the projection, binning and compositing shaders (prepended to each source on the
// host): the projected-splat record, an explicit left-to-right dot product, 3DGS's tile
// rectangle and the compositor's exp. Everything here mirrors `splat` operation for operation
// (same association order, same f32 constants) so GPU and CPU round the same way wherever the
// driver does not contract multiplies and adds into FMAs.

// One projected splat, 19 scalars (the host twin is `project::GpuSplat`). Culled splats are all zero with the empty box
// (0, -1, 0, -1) and radius 0, as `splat::project::Splat::default()` plus `EMPTY_BOX`.
struct Splat {
    x: f32,
    y: f32,
    conic_a: f32,
    conic_b: f32,
    conic_c: f32,
    opacity: f32,
    r: f32,
    g: f32,
    b: f32,
    nx: f32,
    ny: f32,
    nz: f32,
    dist: f32,
    depth: f32,
    // Inclusive pixel box outside which alpha < 1/255 for sure.
    bx0: i32,
    bx1: i32,
    by0: i32,
    by1: i32,
    radius: u32,
}

// TILE, the tile edge in pixels, is splat's (crate::shader_constants::TILING).

// `a . b` summed left to right like the CPU's `dot3` (the builtin `dot` may reassociate).
fn dot3(a: vec3<f32>, b: vec3<f32>) -> f32 {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}

// Rust's `v.to_i64().unwrap_or(0).max(0) as usize` then `.min(hi)`: truncation toward zero, with
// NaN and values outside the i64 range mapping to 0 (not to the nearest bound).
fn trunc_to_tile(v: f32, hi: u32) -> u32 {
    if !(v >= -9223372036854775808.0 && v < 9223372036854775808.0) {
        return 0u;
    }
    if v < 1.0 {
        return 0u;
    }
    if v >= f32(hi) {
        return hi;
    }
    return u32(v);
}

// `splat::tiles::tile_rect`: tiles [x0, x1) x [y0, y1) touched by a splat (3DGS `getRect`),
// returned as (x0, x1, y0, y1).
fn tile_rect(xy: vec2<f32>, radius: u32, tiles_x: u32, tiles_y: u32) -> vec4<u32> {
    let r = f32(radius);
    let tile = f32(TILE);
    let edge = f32(TILE - 1u);
    return vec4<u32>(
        trunc_to_tile((xy.x - r) / tile, tiles_x),
        trunc_to_tile((xy.x + r + edge) / tile, tiles_x),
        trunc_to_tile((xy.y - r) / tile, tiles_y),
        trunc_to_tile((xy.y + r + edge) / tile, tiles_y),
    );
}

// `splat`'s `exp_f32` (Cephes expf: x = n ln2 + r, degree-7 polynomial by Estrin, 2^n added to
// the exponent bits), which the CPU compositor uses instead of libm, so both sides evaluate the
// same alphas.
// `round` is round-half-to-even, exactly what the CPU's add-and-subtract 1.5 * 2^23 trick does;
// it is written as `round` so no algebraic simplification of (k + C) - C can break it.
fn exp_cephes(x_in: f32) -> f32 {
    let x = clamp(x_in, -87.0, 88.0);
    let n = round(x * 1.4426950408889634);
    let r = x - n * 0.6933594 - n * -2.1219444e-4;
    // Estrin's scheme, the CPU's grouping term for term.
    let r2 = r * r;
    let q0 = 0.16666666 * r + 0.5;
    let q1 = 8.333452e-3 * r + 4.1665796e-2;
    let q2 = 1.9875691e-4 * r + 1.3981999e-3;
    let p = (q0 + q1 * r2) + q2 * (r2 * r2);
    let y = p * r2 + r + 1.0;
    let n_bits = i32(n);
    return bitcast<f32>(bitcast<i32>(y) + (n_bits << 23u));
}
