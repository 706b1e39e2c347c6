// PGSR's multi-view NCC term, `train::losses::multiview::ncc_loss` (`ncc_sample`) in f32, same
// operations and association order: per sampled reference pixel, a 7x7 patch of the grey
// reference image around the pixel's position at the grey scale (corner convention), each point
// warped by the plane-induced homography H = K_n (R - t n^T / d) K_r^-1 of the reference
// render's normal n and distance d (intrinsics at the grey sizes), both images sampled
// bilinearly with zeros outside; ncc = clamp(1 - cov^2 / (var_r var_s + 1e-8), 0, 2). A sample
// is dropped if d <= 0, n is not finite or a warped point is not in front of the neighbour
// (z <= 1e-6); the kept ones (ncc < 0.9) give L = mean_kept(ncc w) with the pixel's detached
// geometric weight w, and the gradient reaches n and d through the warped positions.
//
// Entry points, in order, one submission after the host drew the samples (bindings below):
//   ncc_forward: one invocation per sample: its record and per-workgroup partials (sum of
//                ncc w over kept samples, kept count) by a fixed tree.
//   ncc_finish:  one workgroup: RESULT.y = L, RESULT.w = kept count, STATE.w = 1 / kept.
//   ncc_grads:   per sample: scale w / kept times the sample's gradient added into the normal
//                and distance planes of the upstream buffer where the reference alpha >=
//                min_alpha. Samples are distinct pixels, so no two invocations write one value.
//
// The patch's 49 grey values of each image stay in private arrays; the warp and the bilinear
// slopes are recomputed in the backward loop rather than kept (10 more floats per point).

struct Params {
    // neighbour_from_reference rotation rows and translation (w unused).
    rot0: vec4<f32>,
    rot1: vec4<f32>,
    rot2: vec4<f32>,
    trans: vec4<f32>,
    // (fx, fy, px, py) of the grey images (the pair resized to the grey sizes).
    ref_cam: vec4<f32>,
    nb_cam: vec4<f32>,
    render_width: u32,
    render_height: u32,
    ref_grey_width: u32,
    ref_grey_height: u32,
    nb_grey_width: u32,
    nb_grey_height: u32,
    n_samples: u32,
    n_groups: u32,
    // Plane offsets (in f32) into the reference render and its upstream buffer.
    normal_at: u32,
    distance_at: u32,
    alpha_at: u32,
    up_normal_at: u32,
    up_distance_at: u32,
    // Grey size over render size per axis (the host's f32 division, as the CPU's).
    sx: f32,
    sy: f32,
    // The term's weight in the total loss.
    scale: f32,
    min_alpha: f32,
    keep_below: f32,
    min_z: f32,
    eps: f32,
}

// One sample's result (the host twin is `multiview::NccRec`).
struct NccRec {
    // 1: valid and ncc < keep_below.
    keep: u32,
    ncc: f32,
    weight: f32,
    d_distance: f32,
    d_normal_x: f32,
    d_normal_y: f32,
    d_normal_z: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> ref_px: array<f32>;
@group(0) @binding(2) var<storage, read> ref_grey: array<f32>;
@group(0) @binding(3) var<storage, read> nb_grey: array<f32>;
// Reference pixel of each sample, increasing (drawn on the host).
@group(0) @binding(4) var<storage, read> samples: array<u32>;
@group(0) @binding(5) var<storage, read> geo: array<GeoRec>;
@group(0) @binding(6) var<storage, read_write> recs: array<NccRec>;
@group(0) @binding(7) var<storage, read_write> scalars: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> up: array<f32>;

var<workgroup> kept: array<u32, WG>;

// Grey value at integer (x, y) of the reference (which = 0) or neighbour image, 0 outside.
fn grey_at(which: u32, x: i32, y: i32, w: u32, h: u32) -> f32 {
    if x < 0 || y < 0 || x >= i32(w) || y >= i32(h) {
        return 0.0;
    }
    let i = u32(y) * w + u32(x);
    if which == 0u {
        return ref_grey[i];
    }
    return nb_grey[i];
}

// `bilinear_zero`: (value, d/du, d/dv) at index coordinates (u, v), zero outside.
fn bilinear_zero(which: u32, w: u32, h: u32, u: f32, v: f32) -> vec3<f32> {
    if !(u > -1.0 && u < f32(w) && v > -1.0 && v < f32(h)) {
        return vec3<f32>(0.0);
    }
    let fu = floor(u);
    let fv = floor(v);
    let x0 = i32(fu);
    let y0 = i32(fv);
    let fx = u - fu;
    let fy = v - fv;
    let i00 = grey_at(which, x0, y0, w, h);
    let i10 = grey_at(which, x0 + 1, y0, w, h);
    let i01 = grey_at(which, x0, y0 + 1, w, h);
    let i11 = grey_at(which, x0 + 1, y0 + 1, w, h);
    return vec3<f32>(
        (1.0 - fx) * (1.0 - fy) * i00 + fx * (1.0 - fy) * i10 + (1.0 - fx) * fy * i01
            + fx * fy * i11,
        (1.0 - fy) * (i10 - i00) + fy * (i11 - i01),
        (1.0 - fx) * (i01 - i00) + fx * (i11 - i10),
    );
}

// Patch point k's position in the reference grey image around (uc, vc).
fn patch_point(uc: f32, vc: f32, k: u32) -> vec2<f32> {
    let ox = f32(i32(k % PATCH_EDGE) - PATCH_RADIUS);
    let oy = f32(i32(k / PATCH_EDGE) - PATCH_RADIUS);
    return vec2<f32>(uc + ox, vc + oy);
}

// The homogeneous neighbour point q = K_n m, m = R a - t (n . a) / d, of reference ray a.
fn warp(a: vec3<f32>, n: vec3<f32>, d: f32) -> vec3<f32> {
    let na = dot3(n, a) / d;
    let b = rotate_rows(params.rot0, params.rot1, params.rot2, a);
    let t = params.trans.xyz;
    let m = vec3<f32>(b.x - t.x * na, b.y - t.y * na, b.z - t.z * na);
    let c = params.nb_cam;
    return vec3<f32>(c.x * m.x + c.z * m.z, c.y * m.y + c.w * m.z, m.z);
}

struct Sample {
    valid: bool,
    ncc: f32,
    d_normal: vec3<f32>,
    d_distance: f32,
}

// `ncc_sample` of reference pixel `pixel`. The negated comparisons reject NaN as the CPU's do.
fn ncc_sample(pixel: u32) -> Sample {
    let invalid = Sample(false, 0.0, vec3<f32>(0.0), 0.0);
    let n = vec3<f32>(
        ref_px[params.normal_at + 3u * pixel],
        ref_px[params.normal_at + 3u * pixel + 1u],
        ref_px[params.normal_at + 3u * pixel + 2u],
    );
    let d = ref_px[params.distance_at + pixel];
    if !(d > 0.0) || !(is_finite(n.x) && is_finite(n.y) && is_finite(n.z)) {
        return invalid;
    }
    let rw = params.render_width;
    let uc = params.sx * (f32(pixel % rw) + 0.5) - 0.5;
    let vc = params.sy * (f32(pixel / rw) + 0.5) - 0.5;
    let rgw = params.ref_grey_width;
    let rgh = params.ref_grey_height;
    let ngw = params.nb_grey_width;
    let ngh = params.nb_grey_height;
    var r: array<f32, PATCH_POINTS>;
    var s: array<f32, PATCH_POINTS>;
    for (var k = 0u; k < PATCH_POINTS; k++) {
        let uv = patch_point(uc, vc, k);
        r[k] = bilinear_zero(0u, rgw, rgh, uv.x, uv.y).x;
        let q = warp(pinhole_ray(params.ref_cam, uv.x, uv.y), n, d);
        if !(q.z > params.min_z) {
            return invalid;
        }
        s[k] = bilinear_zero(1u, ngw, ngh, q.x / q.z, q.y / q.z).x;
    }
    let count = f32(PATCH_POINTS);
    var sr = 0.0;
    var ss = 0.0;
    for (var k = 0u; k < PATCH_POINTS; k++) {
        sr = sr + r[k];
        ss = ss + s[k];
    }
    let mr = sr / count;
    let ms = ss / count;
    var cross = 0.0;
    var var_r = 0.0;
    var var_s = 0.0;
    for (var k = 0u; k < PATCH_POINTS; k++) {
        cross = cross + (r[k] - mr) * (s[k] - ms);
        var_r = var_r + (r[k] - mr) * (r[k] - mr);
        var_s = var_s + (s[k] - ms) * (s[k] - ms);
    }
    let den = var_r * var_s + params.eps;
    let raw = 1.0 - cross * cross / den;
    let ncc = min(max(raw, 0.0), 2.0);
    var d_normal = vec3<f32>(0.0);
    var d_distance = 0.0;
    if raw > 0.0 && raw < 2.0 {
        let t = params.trans.xyz;
        let c = params.nb_cam;
        for (var k = 0u; k < PATCH_POINTS; k++) {
            let g = -(2.0 * cross * (r[k] - mr) / den
                - 2.0 * cross * cross * var_r * (s[k] - ms) / (den * den));
            let uv = patch_point(uc, vc, k);
            let a = pinhole_ray(params.ref_cam, uv.x, uv.y);
            let q = warp(a, n, d);
            let gs = bilinear_zero(1u, ngw, ngh, q.x / q.z, q.y / q.z);
            let gu = g * gs.y;
            let gv = g * gs.z;
            let iq = 1.0 / q.z;
            let gq = vec3<f32>(gu * iq, gv * iq, -(gu * q.x + gv * q.y) * iq * iq);
            let gm = vec3<f32>(c.x * gq.x, c.y * gq.y, c.z * gq.x + c.w * gq.y + gq.z);
            let gt = dot3(gm, t);
            d_normal = vec3<f32>(
                d_normal.x - gt * a.x / d,
                d_normal.y - gt * a.y / d,
                d_normal.z - gt * a.z / d,
            );
            d_distance = d_distance + gt * dot3(n, a) / (d * d);
        }
    }
    return Sample(true, ncc, d_normal, d_distance);
}

@compute @workgroup_size(WG)
fn ncc_forward(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let j = linear_index(lid, wid, nwg);
    var term = 0.0;
    var keep = 0u;
    if j < params.n_samples {
        let pixel = samples[j];
        let smp = ncc_sample(pixel);
        let weight = geo[pixel].weight;
        keep = select(0u, 1u, smp.valid && smp.ncc < params.keep_below);
        recs[j] = NccRec(
            keep,
            smp.ncc,
            weight,
            smp.d_distance,
            smp.d_normal.x,
            smp.d_normal.y,
            smp.d_normal.z,
        );
        // The CPU's f32 product `rec.ncc * s.weight`.
        term = select(0.0, smp.ncc * weight, keep == 1u);
    }
    red[lid.x] = vec4<f32>(term, 0.0, 0.0, 0.0);
    kept[lid.x] = keep;
    workgroupBarrier();
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off {
            red[lid.x] = red[lid.x] + red[lid.x + off];
            kept[lid.x] = kept[lid.x] + kept[lid.x + off];
        }
        workgroupBarrier();
    }
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_groups {
        scalars[PARTIALS + g] = vec4<f32>(red[0].x, f32(kept[0]), 0.0, 0.0);
    }
}

@compute @workgroup_size(WG)
fn ncc_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    var sum = 0.0;
    var count = 0u;
    for (var j = lid.x; j < params.n_groups; j += WG) {
        let v = scalars[PARTIALS + j];
        sum = sum + v.x;
        count = count + u32(v.y);
    }
    red[lid.x] = vec4<f32>(sum, 0.0, 0.0, 0.0);
    kept[lid.x] = count;
    workgroupBarrier();
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off {
            red[lid.x] = red[lid.x] + red[lid.x + off];
            kept[lid.x] = kept[lid.x] + kept[lid.x + off];
        }
        workgroupBarrier();
    }
    if lid.x != 0u {
        return;
    }
    let n = kept[0];
    var value = 0.0;
    var inv = 0.0;
    if n > 0u {
        inv = 1.0 / f32(n);
        value = red[0].x * inv;
    }
    // The geometric pass's fields stay.
    let result = scalars[RESULT];
    scalars[RESULT] = vec4<f32>(result.x, value, result.z, f32(n));
    let state = scalars[STATE];
    scalars[STATE] = vec4<f32>(state.x, state.y, state.z, inv);
}

@compute @workgroup_size(WG)
fn ncc_grads(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let j = linear_index(lid, wid, nwg);
    if j >= params.n_samples {
        return;
    }
    let rec = recs[j];
    if rec.keep != 1u {
        return;
    }
    let p = samples[j];
    if !(ref_px[params.alpha_at + p] >= params.min_alpha) {
        return;
    }
    // The CPU's `scale * s.weight * inv`.
    let k = params.scale * rec.weight * scalars[STATE].w;
    let i = params.up_normal_at + 3u * p;
    up[i] = up[i] + k * rec.d_normal_x;
    up[i + 1u] = up[i + 1u] + k * rec.d_normal_y;
    up[i + 2u] = up[i + 2u] + k * rec.d_normal_z;
    let id = params.up_distance_at + p;
    up[id] = up[id] + k * rec.d_distance;
}
