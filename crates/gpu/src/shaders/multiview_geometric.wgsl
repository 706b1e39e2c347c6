// PGSR's multi-view geometric term, `train::losses::multiview::geometric_loss` in f32 (same
// operations, same association order; see that module for the geometry): per reference pixel
// of plane depth z > 0, X_n = R z K_r^-1 x + t, the neighbour's plane depth sampled bilinearly at
// pi_n(X_n), the point on the neighbour's ray taken back and reprojected; e = |x' - x| in
// pixels; the mask keeps pixels in bounds with X_n.z > 0.1, a reprojection in front of the
// reference (z > 1e-6) and e < max_error. L = mean_mask(exp(-e) e) with exp(-e) detached.
//
// Entry points, in order, one submission (bindings below):
//   geo_forward:   one invocation per reference pixel: the pixel's GeoRec, the mask bit (the
//                  workgroup's 256 flags packed into 8 words, no atomics) and per-workgroup
//                  partials (sum of w e, mask count, max |w de/dz_n|) by a fixed tree.
//   geo_finish:    one workgroup: the fixed-order sum of the partials; RESULT = (L, 0, count, 0)
//                  and STATE = (k = scale / count, fixed-point scale, its inverse, 0).
//   geo_grads:     per reference pixel: up[depth] += k w de/dz_ref where the reference alpha
//                  >= min_alpha (`add_where_covered`), and the four bilinear taps' k w de/dz_n
//                  scattered into the neighbour's fixed-point accumulator.
//   geo_neighbour: per neighbour pixel: the accumulator back to f32 into the neighbour
//                  upstream's depth plane, 0 where the neighbour alpha < min_alpha.
//
// The tap scatter is the one place where several reference pixels write one value. It is made
// deterministic with integer atomics on 64-bit fixed point (two u32 words, carry propagated by
// hand; integer sums do not depend on the order). With B = |k| max |w de/dz_n| >= every
// |term| and 2^(b-1) <= B < 2^b, the scale is 2^(30-b): scaling is exact, no scaled term
// reaches 2^30, every term is rounded once to a multiple of 2^(b-30) (error <= 2^(b-31) <=
// 2^-30 B), so a neighbour pixel fed by m terms is off by at most m 2^-30 B from the exact sum,
// plus one f32 rounding at the end. The CPU sums the same terms in f32 in pixel order, with
// its own rounding per addition (relative 2^-24 each).

struct Params {
    // neighbour_from_reference rotation rows (w unused) and translation (w unused).
    rot0: vec4<f32>,
    rot1: vec4<f32>,
    rot2: vec4<f32>,
    trans: vec4<f32>,
    // (fx, fy, px, py) of each render, principal point in pixel-index coordinates.
    ref_cam: vec4<f32>,
    nb_cam: vec4<f32>,
    ref_width: u32,
    ref_height: u32,
    nb_width: u32,
    nb_height: u32,
    // Pixels of each render.
    ref_len: u32,
    nb_len: u32,
    // Workgroups of geo_forward / geo_grads (ceil(ref_len / 256)) and mask words (ceil(ref_len / 32)).
    n_groups: u32,
    n_words: u32,
    // Plane offsets (in f32) into the render buffers and the upstream buffers.
    ref_alpha_at: u32,
    ref_depth_at: u32,
    nb_alpha_at: u32,
    nb_depth_at: u32,
    up_depth_at: u32,
    nb_up_depth_at: u32,
    max_error: f32,
    // The term's weight in the total loss (gradients are scale dL/d depth).
    scale: f32,
    min_alpha: f32,
    min_neighbour_z: f32,
    min_z: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
// The two renders' planes (`GpuImages::pixels`).
@group(0) @binding(1) var<storage, read> ref_px: array<f32>;
@group(0) @binding(2) var<storage, read> nb_px: array<f32>;
@group(0) @binding(3) var<storage, read_write> geo: array<GeoRec>;
@group(0) @binding(4) var<storage, read_write> scalars: array<vec4<f32>>;
// The reference render backward's upstream buffer (added into).
@group(0) @binding(5) var<storage, read_write> up: array<f32>;
// Per neighbour pixel, the fixed-point sum as (low word, high word) of a two's complement i64.
@group(0) @binding(6) var<storage, read_write> acc: array<atomic<u32>>;
@group(0) @binding(7) var<storage, read_write> mask: array<u32>;
// The neighbour render backward's upstream buffer (cleared by the host, depth plane written).
@group(0) @binding(8) var<storage, read_write> nb_up: array<f32>;

var<workgroup> flags: array<u32, WG>;

// `Pinhole::project`: pixel-index coordinates of a camera-space point (p.z > 0).
fn project(cam: vec4<f32>, p: vec3<f32>) -> vec2<f32> {
    return vec2<f32>(cam.x * p.x / p.z + cam.z, cam.y * p.y / p.z + cam.w);
}

// `Pinhole::project_dir`: the derivative of `project` at p along dp.
fn project_dir(cam: vec4<f32>, p: vec3<f32>, dp: vec3<f32>) -> vec2<f32> {
    let iz2 = 1.0 / (p.z * p.z);
    return vec2<f32>(
        cam.x * (dp.x * p.z - p.x * dp.z) * iz2,
        cam.y * (dp.y * p.z - p.y * dp.z) * iz2,
    );
}

fn rotate(v: vec3<f32>) -> vec3<f32> {
    return rotate_rows(params.rot0, params.rot1, params.rot2, v);
}

fn rotate_back(v: vec3<f32>) -> vec3<f32> {
    return rotate_rows_back(params.rot0, params.rot1, params.rot2, v);
}

fn nb_depth(i: u32) -> f32 {
    return nb_px[params.nb_depth_at + i];
}

// de along a change `dyn_` of the neighbour-side point Y_n (`geo_pixel`'s closure `de`).
fn de_along(yr: vec3<f32>, ex: f32, ey: f32, e: f32, dyn_: vec3<f32>) -> f32 {
    let d = project_dir(params.ref_cam, yr, rotate_back(dyn_));
    if e > 0.0 {
        return (ex * d.x + ey * d.y) / e;
    }
    return 0.0;
}

// `geo_pixel` at reference pixel (x, y). The negated comparisons reject NaN as the CPU's do.
fn geo_pixel(x: u32, y: u32) -> GeoRec {
    let invalid = GeoRec(0u, 0u, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let w = params.nb_width;
    let h = params.nb_height;
    let z = ref_px[params.ref_depth_at + y * params.ref_width + x];
    if !(z > 0.0) || w < 2u || h < 2u {
        return invalid;
    }
    let a = pinhole_ray(params.ref_cam, f32(x), f32(y));
    let b = rotate(a);
    let t = params.trans.xyz;
    let p = vec3<f32>(z * b.x + t.x, z * b.y + t.y, z * b.z + t.z);
    if !(p.z > params.min_neighbour_z) {
        return invalid;
    }
    let uv = project(params.nb_cam, p);
    let wm = f32(w - 1u);
    let hm = f32(h - 1u);
    if !(uv.x >= 0.0 && uv.x <= wm && uv.y >= 0.0 && uv.y <= hm) {
        return invalid;
    }
    // In bounds; the top-left tap stays one short of the last row and column.
    let x0 = min(u32(floor(uv.x)), w - 2u);
    let y0 = min(u32(floor(uv.y)), h - 2u);
    let fx = uv.x - f32(x0);
    let fy = uv.y - f32(y0);
    let tap = y0 * w + x0;
    let d00 = nb_depth(tap);
    let d10 = nb_depth(tap + 1u);
    let d01 = nb_depth(tap + w);
    let d11 = nb_depth(tap + w + 1u);
    let zs = (1.0 - fx) * (1.0 - fy) * d00 + fx * (1.0 - fy) * d10 + (1.0 - fx) * fy * d01
        + fx * fy * d11;
    let gu = (1.0 - fy) * (d10 - d00) + fy * (d11 - d01);
    let gv = (1.0 - fx) * (d01 - d00) + fx * (d11 - d10);
    let ray = vec3<f32>(p.x / p.z, p.y / p.z, 1.0);
    let yn = vec3<f32>(ray.x * zs, ray.y * zs, ray.z * zs);
    let yr = rotate_back(vec3<f32>(yn.x - t.x, yn.y - t.y, yn.z - t.z));
    if !(yr.z > params.min_z) {
        return invalid;
    }
    let xr = project(params.ref_cam, yr);
    let ex = xr.x - f32(x);
    let ey = xr.y - f32(y);
    let e = sqrt(ex * ex + ey * ey);
    if !(e < params.max_error) {
        return invalid;
    }
    // Forward-mode derivatives of e along z_ref and along the sampled depth z_n.
    let duv = project_dir(params.nb_cam, p, b);
    let dzs = gu * duv.x + gv * duv.y;
    let dray = vec3<f32>(
        (b.x - ray.x * b.z) / p.z,
        (b.y - ray.y * b.z) / p.z,
        (b.z - ray.z * b.z) / p.z,
    );
    let dyn_dz = vec3<f32>(
        dray.x * zs + ray.x * dzs,
        dray.y * zs + ray.y * dzs,
        dray.z * zs + ray.z * dzs,
    );
    return GeoRec(
        1u,
        tap,
        exp(-e),
        e,
        de_along(yr, ex, ey, e, dyn_dz),
        de_along(yr, ex, ey, e, ray),
        fx,
        fy,
    );
}

// red[i]: (sum w e, count, max |w de/dz_n|, 0), reduced by a fixed tree.
fn reduce_geo(i: u32) {
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if i < off {
            let a = red[i];
            let b = red[i + off];
            red[i] = vec4<f32>(a.x + b.x, a.y + b.y, max(a.z, b.z), 0.0);
        }
        workgroupBarrier();
    }
}

@compute @workgroup_size(WG)
fn geo_forward(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    var rec = GeoRec(0u, 0u, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    if p < params.ref_len {
        rec = geo_pixel(p % params.ref_width, p / params.ref_width);
        geo[p] = rec;
    }
    let valid = rec.valid == 1u;
    red[lid.x] = vec4<f32>(
        select(0.0, rec.weight * rec.error, valid),
        select(0.0, 1.0, valid),
        select(0.0, abs(rec.weight * rec.d_sample), valid),
        0.0,
    );
    flags[lid.x] = rec.valid;
    workgroupBarrier();
    reduce_geo(lid.x);
    let g = workgroup_index(wid, nwg);
    if g >= params.n_groups {
        return;
    }
    if lid.x == 0u {
        scalars[PARTIALS + g] = red[0];
    }
    // A workgroup's WG pixels are words (WG / 32) g .. (WG / 32) (g + 1) of the mask (bit i of
    // word j: pixel 32j + i).
    let words = WG / 32u;
    let word = words * g + lid.x;
    if lid.x < words && word < params.n_words {
        var bits = 0u;
        for (var i = 0u; i < 32u; i++) {
            bits = bits | (flags[32u * lid.x + i] << i);
        }
        mask[word] = bits;
    }
}

@compute @workgroup_size(WG)
fn geo_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    // Each invocation sums a fixed strided subset in order, then a tree: deterministic. Counts
    // are exact (at most 256 per partial, summed as integers).
    var sum = 0.0;
    var top = 0.0;
    var count = 0u;
    for (var j = lid.x; j < params.n_groups; j += WG) {
        let v = scalars[PARTIALS + j];
        sum = sum + v.x;
        top = max(top, v.z);
        count = count + u32(v.y);
    }
    red[lid.x] = vec4<f32>(sum, 0.0, top, 0.0);
    flags[lid.x] = count;
    workgroupBarrier();
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off {
            let a = red[lid.x];
            let b = red[lid.x + off];
            red[lid.x] = vec4<f32>(a.x + b.x, 0.0, max(a.z, b.z), 0.0);
            flags[lid.x] = flags[lid.x] + flags[lid.x + off];
        }
        workgroupBarrier();
    }
    if lid.x != 0u {
        return;
    }
    let n = flags[0];
    var value = 0.0;
    var k = 0.0;
    var fixed_scale = 0.0;
    var fixed_inv = 0.0;
    if n > 0u {
        // The CPU's f32 arithmetic: inv = 1 / count, L = sum * inv, k = scale * inv.
        let inv = 1.0 / f32(n);
        value = red[0].x * inv;
        k = params.scale * inv;
        // Bound on every scattered term: |k| max |w de/dz_n| (tap weights are <= 1). With
        // bound < 2^b (b from the exponent bits), 2^(30 - b) keeps every scaled term below 2^30
        // in magnitude (rounding of the term itself stays far below 2^31). Clamped to normal
        // powers of two; a zero or non-finite bound scatters nothing.
        let bound = abs(k) * red[0].z;
        if bound > 0.0 && is_finite(bound) {
            let b = i32((bitcast<u32>(bound) >> 23u) & 0xffu) - 126;
            let s = clamp(30 - b, -126, 126);
            fixed_scale = bitcast<f32>(u32(s + 127) << 23u);
            fixed_inv = bitcast<f32>(u32(127 - s) << 23u);
        }
    }
    scalars[RESULT] = vec4<f32>(value, 0.0, f32(n), 0.0);
    scalars[STATE] = vec4<f32>(k, fixed_scale, fixed_inv, 0.0);
}

// Adds v (rounded to a multiple of 1 / fixed_scale) to neighbour pixel q's i64 accumulator.
fn add_fixed(q: u32, v: f32, fixed_scale: f32) {
    let f = i32(round(v * fixed_scale));
    if f == 0 {
        return;
    }
    let lo = bitcast<u32>(f);
    let hi = select(0u, 0xffffffffu, f < 0);
    let old = atomicAdd(&acc[2u * q], lo);
    // The low word wrapped: carry into the high word (with the sign extension, mod 2^32).
    let carry = select(0u, 1u, old > 0xffffffffu - lo);
    let h = hi + carry;
    if h != 0u {
        atomicAdd(&acc[2u * q + 1u], h);
    }
}

@compute @workgroup_size(WG)
fn geo_grads(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    if p >= params.ref_len {
        return;
    }
    let rec = geo[p];
    if rec.valid != 1u {
        return;
    }
    let state = scalars[STATE];
    // The CPU's `k * p.weight * p.d_reference`, added where covered.
    let kw = state.x * rec.weight;
    if ref_px[params.ref_alpha_at + p] >= params.min_alpha {
        let i = params.up_depth_at + p;
        up[i] = up[i] + kw * rec.d_reference;
    }
    if state.y > 0.0 {
        let g = kw * rec.d_sample;
        let fx = rec.fx;
        let fy = rec.fy;
        let w = params.nb_width;
        add_fixed(rec.tap, g * (1.0 - fx) * (1.0 - fy), state.y);
        add_fixed(rec.tap + 1u, g * fx * (1.0 - fy), state.y);
        add_fixed(rec.tap + w, g * (1.0 - fx) * fy, state.y);
        add_fixed(rec.tap + w + 1u, g * fx * fy, state.y);
    }
}

@compute @workgroup_size(WG)
fn geo_neighbour(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let q = linear_index(lid, wid, nwg);
    if q >= params.nb_len {
        return;
    }
    let lo = atomicLoad(&acc[2u * q]);
    let hi = atomicLoad(&acc[2u * q + 1u]);
    var v = 0.0;
    // The CPU zeroes the neighbour gradient where alpha < min_alpha (NaN alpha keeps it).
    if !(nb_px[params.nb_alpha_at + q] < params.min_alpha) {
        // Magnitude of the two's complement value, then its sign: converting the words of a
        // small negative value directly would cancel 2^32 against the low word.
        let negative = (hi & 0x80000000u) != 0u;
        var l = lo;
        var h = hi;
        if negative {
            l = ~lo + 1u;
            h = ~hi + select(0u, 1u, l == 0u);
        }
        let magnitude = (f32(h) * 4294967296.0 + f32(l)) * scalars[STATE].z;
        v = select(magnitude, -magnitude, negative);
    }
    nb_up[params.nb_up_depth_at + q] = v;
}
