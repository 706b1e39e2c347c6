// Backward compositing per 16x16 tile, `splat::composite::backward`: one workgroup of 128
// invocations per tile, each owning two pixels (rows y and y + 8 of one column), replaying the
// tile's list back to front from the forward's final transmittance and last contributor. The
// host prepends common.wgsl.
//
// Per pixel, exactly as the CPU: a pixel joins the replay at its last contributor; a splat whose
// pixel box misses the pixel, or with `power > 0` or `alpha < 1/255`, is skipped; T before the
// splat is recovered by dividing by 1 - alpha; the features blended behind it are rebuilt as
// `alpha f + (1 - alpha) rec`; dL/dalpha sums the eight channel terms pairwise in the CPU's
// order. Upstream gradients are folded per pixel as the CPU's `pixel_grads` (plane-depth chain
// into the normal and distance gradients, background and alpha output into one scalar).
//
// Reduction: for each splat, every invocation adds its two pixels' 15 gradient terms, writes
// them to workgroup memory, 120 invocations sum 16 consecutive invocations each (one channel, one
// eighth of the tile), and 15 invocations sum those 8 partials and write the splat's record.
// A fixed order, no float atomics: the result is deterministic. 128 invocations x 2 pixels keep
// the reduction buffer at 7.5 KiB, so the kernel fits the 16 KiB of workgroup memory every
// adapter offers.
//
// Chunks: one dispatch covers the tiles [tile_begin, tile_end) (workgroup w takes tile
// tile_begin + w), whose intersections are the contiguous [isect_begin, ..) of the sorted list;
// record j goes to out[j - isect_begin], so `out` only needs to hold one chunk (the host keeps
// it within the adapter's storage binding size).
//
// Output: REC f32 per intersection (crate::backward's, in the constants header; aligned with the
// sorted list):
//   xy 2 | conic 3 | opacity 1 | feat 7 (rgb, normal, distance) | xy_abs 2 | 0.
// Intersections after the tile's last contributor, and splats whose box misses every pixel of
// the tile, are not written (the buffer starts zeroed).

struct Params {
    background: vec4<f32>,
    fx: f32,
    fy: f32,
    px: f32,
    py: f32,
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    // 1 when a depth gradient is given (the CPU skips the plane-depth chain otherwise, whose
    // 1 / den is huge on empty pixels).
    has_depth: u32,
    tile_begin: u32,
    tile_end: u32,
    isect_begin: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> splats: array<Splat>;
@group(0) @binding(2) var<storage, read> isect_from_tile: array<u32>;
@group(0) @binding(3) var<storage, read> surfel_from_isect: array<u32>;
// The forward's planes [rgb 3n | alpha n | normal 3n | distance n | depth n | t_final n].
@group(0) @binding(4) var<storage, read> pixels: array<f32>;
@group(0) @binding(5) var<storage, read> last_buf: array<u32>;
// Upstream gradients, planes [d_rgb 3n | d_alpha n | d_normal 3n | d_distance n | d_depth n]
// (zeros for an absent output).
@group(0) @binding(6) var<storage, read> upstream: array<f32>;
@group(0) @binding(7) var<storage, read_write> out: array<f32>;

const WG: u32 = 128u;
const BATCH: u32 = 128u;
const CH: u32 = 15u;

var<workgroup> s_xy: array<vec2<f32>, BATCH>;
var<workgroup> s_conic_o: array<vec4<f32>, BATCH>;
var<workgroup> s_bbox: array<vec4<i32>, BATCH>;
var<workgroup> s_f0: array<vec4<f32>, BATCH>;
var<workgroup> s_f1: array<vec3<f32>, BATCH>;
var<workgroup> s_skip: array<u32, BATCH>;
var<workgroup> s_red: array<f32, 1920>; // CH * WG
var<workgroup> s_part: array<f32, 120>; // CH * 8
var<workgroup> s_range: vec2<u32>;
var<workgroup> s_max_last: atomic<u32>;
var<workgroup> s_max_copy: u32;

// Per owned pixel (slot 0: row ly, slot 1: row ly + 8).
var<private> p_inside: array<bool, 2>;
var<private> p_fx: array<f32, 2>;
var<private> p_fy: array<f32, 2>;
var<private> p_ix: array<i32, 2>;
var<private> p_iy: array<i32, 2>;
var<private> p_last: array<u32, 2>;
// Upstream feature gradients (rgb, normal x | normal y, z, distance).
var<private> p_df0: array<vec4<f32>, 2>;
var<private> p_df1: array<vec3<f32>, 2>;
var<private> p_dextra: array<f32, 2>;
var<private> p_tcur: array<f32, 2>;
var<private> p_tfin: array<f32, 2>;
// Features blended behind the current splat.
var<private> p_rec0: array<vec4<f32>, 2>;
var<private> p_rec1: array<vec3<f32>, 2>;

// The 15 gradient terms of one pixel for one splat.
struct Terms {
    xy: vec2<f32>,
    conic: vec3<f32>,
    opacity: f32,
    f0: vec4<f32>,
    f1: vec3<f32>,
    xy_abs: vec2<f32>,
}

fn zero_terms() -> Terms {
    var t: Terms;
    t.xy = vec2<f32>(0.0);
    t.conic = vec3<f32>(0.0);
    t.opacity = 0.0;
    t.f0 = vec4<f32>(0.0);
    t.f1 = vec3<f32>(0.0);
    t.xy_abs = vec2<f32>(0.0);
    return t;
}

fn add_terms(a: Terms, b: Terms) -> Terms {
    var t: Terms;
    t.xy = a.xy + b.xy;
    t.conic = a.conic + b.conic;
    t.opacity = a.opacity + b.opacity;
    t.f0 = a.f0 + b.f0;
    t.f1 = a.f1 + b.f1;
    t.xy_abs = a.xy_abs + b.xy_abs;
    return t;
}

fn term(t: Terms, c: u32) -> f32 {
    switch c {
        case 0u: { return t.xy.x; }
        case 1u: { return t.xy.y; }
        case 2u: { return t.conic.x; }
        case 3u: { return t.conic.y; }
        case 4u: { return t.conic.z; }
        case 5u: { return t.opacity; }
        case 6u: { return t.f0.x; }
        case 7u: { return t.f0.y; }
        case 8u: { return t.f0.z; }
        case 9u: { return t.f0.w; }
        case 10u: { return t.f1.x; }
        case 11u: { return t.f1.y; }
        case 12u: { return t.f1.z; }
        case 13u: { return t.xy_abs.x; }
        default: { return t.xy_abs.y; }
    }
}

// `splat::composite::pixel_grads` for pixel (x, y) into slot `s`.
fn load_pixel(s: u32, x: u32, y: u32) {
    let np = params.width * params.height;
    let p = y * params.width + x;
    let bg = params.background.xyz;
    var g0 = vec4<f32>(upstream[3u * p], upstream[3u * p + 1u], upstream[3u * p + 2u], 0.0);
    var extra = 0.0;
    extra = extra - bg.x * g0.x;
    extra = extra - bg.y * g0.y;
    extra = extra - bg.z * g0.z;
    extra = extra + upstream[ALPHA_PLANE * np + p];
    g0.w = upstream[NORMAL_PLANE * np + 3u * p];
    var g1 = vec3<f32>(
        upstream[NORMAL_PLANE * np + 3u * p + 1u],
        upstream[NORMAL_PLANE * np + 3u * p + 2u],
        0.0,
    );
    g1.z = upstream[DISTANCE_PLANE * np + p];
    if params.has_depth != 0u {
        let n = vec3<f32>(
            pixels[NORMAL_PLANE * np + 3u * p],
            pixels[NORMAL_PLANE * np + 3u * p + 1u],
            pixels[NORMAL_PLANE * np + 3u * p + 2u],
        );
        let d = pixels[DISTANCE_PLANE * np + p];
        let rx = (f32(x) - params.px) / params.fx;
        let ry = (f32(y) - params.py) / params.fy;
        let gd = upstream[DEPTH_PLANE * np + p];
        let den = -(n.x * rx + n.y * ry + n.z + PLANE_DEPTH_EPS);
        let inv = 1.0 / den;
        let sc = gd * d * inv * inv;
        g1.z = g1.z + gd * inv;
        g0.w = g0.w + sc * rx;
        g1.x = g1.x + sc * ry;
        g1.y = g1.y + sc;
    }
    p_df0[s] = g0;
    p_df1[s] = g1;
    p_dextra[s] = extra;
    let t = pixels[T_FINAL_PLANE * np + p];
    p_tcur[s] = t;
    p_tfin[s] = t;
    p_last[s] = last_buf[p];
}

// One pixel's terms for splat `k` of the batch (list index `idx` in the tile).
fn pixel_terms(s: u32, k: u32, idx: u32) -> Terms {
    if !p_inside[s] || idx >= p_last[s] {
        return zero_terms();
    }
    let bb = s_bbox[k];
    if p_ix[s] < bb.x || p_ix[s] > bb.y || p_iy[s] < bb.z || p_iy[s] > bb.w {
        return zero_terms();
    }
    let xy = s_xy[k];
    let co = s_conic_o[k];
    let dx = xy.x - p_fx[s];
    let dy = xy.y - p_fy[s];
    let power = -0.5 * (co.x * dx * dx + co.z * dy * dy) - co.y * dx * dy;
    if power > 0.0 {
        return zero_terms();
    }
    let gauss = exp_cephes(power);
    let oa = co.w * gauss;
    let alpha = min(oa, ALPHA_MAX);
    if alpha < ALPHA_MIN {
        return zero_terms();
    }
    let one_m = 1.0 - alpha;
    let t_before = p_tcur[s] / one_m;
    p_tcur[s] = t_before;
    let w = alpha * t_before;
    let sf0 = s_f0[k];
    let sf1 = s_f1[k];
    let df0 = p_df0[s];
    let df1 = p_df1[s];
    var t = zero_terms();
    t.f0 = w * df0;
    t.f1 = w * df1;
    let d0 = (sf0 - p_rec0[s]) * df0;
    let d1 = (sf1 - p_rec1[s]) * df1;
    p_rec0[s] = alpha * sf0 + one_m * p_rec0[s];
    p_rec1[s] = alpha * sf1 + one_m * p_rec1[s];
    // The CPU's pairwise order over 8 channels (d1 is channels 4..6, channel 7 is 0):
    // ((c0 + c4) + (c2 + c6)) + ((c1 + c5) + (c3 + c7)).
    var d_alpha = ((d0.x + d1.x) + (d0.z + d1.z)) + ((d0.y + d1.y) + (d0.w + 0.0));
    d_alpha = d_alpha * t_before + p_tfin[s] / one_m * p_dextra[s];
    if oa < ALPHA_MAX {
        t.opacity = gauss * d_alpha;
        let dpow = alpha * d_alpha;
        t.conic = vec3<f32>(
            -(0.5 * dx * dx * dpow),
            -(dx * dy * dpow),
            -(0.5 * dy * dy * dpow),
        );
        let gx = -dpow * (co.x * dx + co.y * dy);
        let gy = -dpow * (co.z * dy + co.y * dx);
        t.xy = vec2<f32>(gx, gy);
        t.xy_abs = vec2<f32>(abs(gx), abs(gy));
    }
    return t;
}

@compute @workgroup_size(128)
fn composite_backward(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let tile = params.tile_begin + wid.x + wid.y * nwg.x;
    if tile >= params.tile_end {
        return;
    }
    let tx0 = (tile % params.tiles_x) * TILE;
    let ty0 = (tile / params.tiles_x) * TILE;
    let lx = lid.x % TILE;
    let ly = lid.x / TILE;
    if lid.x == 0u {
        s_range = vec2<u32>(isect_from_tile[tile], isect_from_tile[tile + 1u]);
        atomicStore(&s_max_last, 0u);
    }
    workgroupBarrier();
    for (var s = 0u; s < 2u; s++) {
        let x = tx0 + lx;
        let y = ty0 + ly + 8u * s;
        let inside = x < params.width && y < params.height;
        p_inside[s] = inside;
        p_fx[s] = f32(x);
        p_fy[s] = f32(y);
        p_ix[s] = i32(x);
        p_iy[s] = i32(y);
        p_rec0[s] = vec4<f32>(0.0);
        p_rec1[s] = vec3<f32>(0.0);
        p_last[s] = 0u;
        if inside {
            load_pixel(s, x, y);
            atomicMax(&s_max_last, p_last[s]);
        }
    }
    let range = workgroupUniformLoad(&s_range);
    // The barrier inside workgroupUniformLoad orders every atomicMax before this read; the
    // copy makes the maximum a uniform value (atomics cannot be loaded uniformly).
    if lid.x == 0u {
        s_max_copy = atomicLoad(&s_max_last);
    }
    let max_last = workgroupUniformLoad(&s_max_copy);
    // The tile's pixel bounds (clipped to the image), for skipping splats that touch none.
    let bx1 = i32(min(tx0 + TILE, params.width)) - 1;
    let by1 = i32(min(ty0 + TILE, params.height)) - 1;
    let rounds = (max_last + BATCH - 1u) / BATCH;
    for (var rr = rounds; rr > 0u; rr--) {
        let base = (rr - 1u) * BATCH;
        let count = min(BATCH, max_last - base);
        workgroupBarrier();
        if lid.x < count {
            let j = range.x + base + lid.x;
            let sp = splats[surfel_from_isect[j]];
            s_xy[lid.x] = vec2<f32>(sp.x, sp.y);
            s_conic_o[lid.x] = vec4<f32>(sp.conic_a, sp.conic_b, sp.conic_c, sp.opacity);
            s_bbox[lid.x] = vec4<i32>(sp.bx0, sp.bx1, sp.by0, sp.by1);
            s_f0[lid.x] = vec4<f32>(sp.r, sp.g, sp.b, sp.nx);
            s_f1[lid.x] = vec3<f32>(sp.ny, sp.nz, sp.dist);
            let miss = sp.bx0 > bx1 || sp.bx1 < i32(tx0) || sp.by0 > by1 || sp.by1 < i32(ty0);
            s_skip[lid.x] = select(0u, 1u, miss);
        }
        workgroupBarrier();
        for (var kk = count; kk > 0u; kk--) {
            let k = kk - 1u;
            if workgroupUniformLoad(&s_skip[k]) != 0u {
                continue;
            }
            let idx = base + k;
            let t0 = pixel_terms(0u, k, idx);
            let t1 = pixel_terms(1u, k, idx);
            let t = add_terms(t0, t1);
            for (var c = 0u; c < CH; c++) {
                s_red[c * WG + lid.x] = term(t, c);
            }
            workgroupBarrier();
            if lid.x < CH * 8u {
                let c = lid.x / 8u;
                let src0 = c * WG + (lid.x % 8u) * 16u;
                var sum = 0.0;
                for (var i = 0u; i < 16u; i++) {
                    sum += s_red[src0 + i];
                }
                s_part[lid.x] = sum;
            }
            workgroupBarrier();
            if lid.x < CH {
                var sum = 0.0;
                for (var i = 0u; i < 8u; i++) {
                    sum += s_part[lid.x * 8u + i];
                }
                out[(range.x - params.isect_begin + idx) * REC + lid.x] = sum;
            }
        }
    }
}
