// The photometric loss of training, L_rgb = (1 - lambda) L1(exp(a) render + b, gt)
//                                           + lambda (1 - SSIM(render, gt)),
// and d L_rgb / d render, as train::losses::photometric::{rgb_loss, rgb_loss_exposed} with
// train::losses::ssim (3DGS SSIM: 11-tap Gaussian, sigma 1.5, zero-padded "same" convolution per
// channel, C1 = 0.01^2, C2 = 0.03^2, mean over every pixel and channel). a = b = 0 is the plain
// loss: exp(0) r + 0 == r exactly in f32.
//
// Images are HWC interleaved f32, `len` = width * height * channels values; every kernel but
// `finish` runs one invocation per value. Entry points, in dispatch order:
//   blur_h_moments: horizontal blur of a, b, a^2, b^2, ab            -> tmp[0..5 len]
//   blur_v_moments: vertical blur -> moments -> SSIM map and its partials w.r.t. (mu_a, E[a^2],
//                   E[ab]) (already divided by len) -> terms[0..3 len]; per-workgroup sums of
//                   (map, |c - gt|, sign(c - gt) r, sign(c - gt)) -> partials
//   finish:         one workgroup sums the partials -> result [total, l1, ssim, dL/da, dL/db]
//   blur_h_grad:    horizontal blur of the three partial planes     -> tmp[0..3 len]
//   blur_v_grad:    vertical blur, dL/dr = -lambda (G*g1 + 2 r G*g11 + gt G*g12)
//                   + exp(a) (1 - lambda) / len sign(c - gt)         -> grad
// The blur is its own adjoint (symmetric kernel, zero padding), which is why the backward is
// again two blur passes (see ssim.rs in train).
//
// Summation order is fixed (a tree in each workgroup, then a strided loop plus a tree in one
// workgroup), so results are deterministic run to run; no float atomics. The blur loops visit
// taps in the same order as the CPU (lo..=hi) so the moments match its f32 values closely.

struct Params {
    width: u32,
    height: u32,
    channels: u32,
    len: u32,
    n_partials: u32,
    lambda: f32,
    // 1 / len (as the CPU's f64 reciprocal rounded to f32): scales the map's partials.
    inv_n: f32,
    // (1 - lambda) / len: the L1 subgradient's magnitude.
    k_l1: f32,
    // exp(a) and b of the exposure compensation (1 and 0 for the plain loss).
    exp_a: f32,
    exp_b: f32,
    c1: f32,
    c2: f32,
    // The 2 RADIUS + 1 normalised Gaussian taps (computed on the host in f64 as the CPU does),
    // zero-padded to TAP_VEC4S vec4s.
    taps: array<vec4<f32>, TAP_VEC4S>,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> render: array<f32>;
@group(0) @binding(2) var<storage, read> gt: array<f32>;
@group(0) @binding(3) var<storage, read_write> tmp: array<f32>;
@group(0) @binding(4) var<storage, read_write> terms: array<f32>;
@group(0) @binding(5) var<storage, read_write> partials: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> result: array<f32>;
@group(0) @binding(7) var<storage, read_write> grad: array<f32>;

var<workgroup> red: array<vec4<f32>, WG>;

fn tap(k: i32) -> f32 {
    let u = u32(k);
    return params.taps[u / 4u][u % 4u];
}

fn linear_index(lid: vec3<u32>, wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * WG + lid.x;
}

// Sign of d with 0 at ties (the CPU's subgradient).
fn sign0(d: f32) -> f32 {
    return select(select(0.0, -1.0, d < 0.0), 1.0, d > 0.0);
}

// The horizontal blur window of value `i` (HWC): its channel, column, the row's first pixel and
// the in-image tap range [lo, hi] (zero padding outside), shared by both horizontal passes.
struct RowWindow {
    ch: u32,
    c: u32,
    x: i32,
    row: u32,
    lo: i32,
    hi: i32,
}

fn row_window(i: u32) -> RowWindow {
    let ch = params.channels;
    let p = i / ch;
    let x = i32(p % params.width);
    return RowWindow(
        ch,
        i - p * ch,
        x,
        p - u32(x),
        max(x - RADIUS, 0),
        min(x + RADIUS, i32(params.width) - 1),
    );
}

@compute @workgroup_size(WG)
fn blur_h_moments(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    let n = params.len;
    if i >= n {
        return;
    }
    let win = row_window(i);
    let ch = win.ch;
    let c = win.c;
    let x = win.x;
    let row = win.row;
    let lo = win.lo;
    let hi = win.hi;
    var m = vec4<f32>(0.0);
    var e_ab = 0.0;
    for (var xs = lo; xs <= hi; xs++) {
        let w = tap(xs + RADIUS - x);
        let j = (row + u32(xs)) * ch + c;
        let a = render[j];
        let b = gt[j];
        m += w * vec4<f32>(a, b, a * a, b * b);
        e_ab += w * (a * b);
    }
    tmp[i] = m.x;
    tmp[n + i] = m.y;
    tmp[2u * n + i] = m.z;
    tmp[3u * n + i] = m.w;
    tmp[4u * n + i] = e_ab;
}

@compute @workgroup_size(WG)
fn blur_v_moments(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let group = wid.x + wid.y * nwg.x;
    let i = group * WG + lid.x;
    let n = params.len;
    var acc = vec4<f32>(0.0);
    // No early return: every invocation must reach the barriers of the reduction below.
    if i < n {
        let stride = params.width * params.channels;
        let y = i32(i / stride);
        let col = i % stride;
        let lo = max(y - RADIUS, 0);
        let hi = min(y + RADIUS, i32(params.height) - 1);
        var m = vec4<f32>(0.0);
        var e_ab = 0.0;
        for (var ys = lo; ys <= hi; ys++) {
            let w = tap(ys + RADIUS - y);
            let j = u32(ys) * stride + col;
            m += w * vec4<f32>(tmp[j], tmp[n + j], tmp[2u * n + j], tmp[3u * n + j]);
            e_ab += w * tmp[4u * n + j];
        }
        let ma = m.x;
        let mb = m.y;
        let a1 = 2.0 * ma * mb + params.c1;
        let a2 = 2.0 * (e_ab - ma * mb) + params.c2;
        let b1 = ma * ma + mb * mb + params.c1;
        let b2 = m.z - ma * ma + m.w - mb * mb + params.c2;
        let s = a1 * a2 / (b1 * b2);
        // dS/dmu_a through all four factors (the CPU's expression, term for term).
        let ds_dma = (2.0 * mb * a2 - 2.0 * mb * a1) / (b1 * b2)
            - s * (2.0 * ma / b1 - 2.0 * ma / b2);
        terms[i] = ds_dma * params.inv_n;
        terms[n + i] = -s / b2 * params.inv_n;
        terms[2u * n + i] = 2.0 * a1 / (b1 * b2) * params.inv_n;

        let r = render[i];
        let d = params.exp_a * r + params.exp_b - gt[i];
        let sg = sign0(d);
        acc = vec4<f32>(s, abs(d), sg * r, sg);
    }
    red[lid.x] = acc;
    workgroupBarrier();
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off {
            red[lid.x] += red[lid.x + off];
        }
        workgroupBarrier();
    }
    if lid.x == 0u && group < params.n_partials {
        partials[group] = red[0];
    }
}

@compute @workgroup_size(WG)
fn finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    // Each invocation sums a fixed strided subset in order, then a tree: deterministic.
    var acc = vec4<f32>(0.0);
    for (var j = lid.x; j < params.n_partials; j += WG) {
        acc += partials[j];
    }
    red[lid.x] = acc;
    workgroupBarrier();
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off {
            red[lid.x] += red[lid.x + off];
        }
        workgroupBarrier();
    }
    if lid.x == 0u {
        let t = red[0];
        let nf = f32(params.len);
        let ssim = t.x / nf;
        let l1 = t.y / nf;
        result[0] = (1.0 - params.lambda) * l1 + params.lambda * (1.0 - ssim);
        result[1] = l1;
        result[2] = ssim;
        // d/da = exp(a) sum(r dL/dc), d/db = sum(dL/dc), dL/dc = k_l1 sign(c - gt).
        result[3] = params.exp_a * (params.k_l1 * t.z);
        result[4] = params.k_l1 * t.w;
    }
}

@compute @workgroup_size(WG)
fn blur_h_grad(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    let n = params.len;
    if i >= n {
        return;
    }
    let win = row_window(i);
    let ch = win.ch;
    let c = win.c;
    let x = win.x;
    let row = win.row;
    let lo = win.lo;
    let hi = win.hi;
    var f = vec3<f32>(0.0);
    for (var xs = lo; xs <= hi; xs++) {
        let w = tap(xs + RADIUS - x);
        let j = (row + u32(xs)) * ch + c;
        f += w * vec3<f32>(terms[j], terms[n + j], terms[2u * n + j]);
    }
    tmp[i] = f.x;
    tmp[n + i] = f.y;
    tmp[2u * n + i] = f.z;
}

@compute @workgroup_size(WG)
fn blur_v_grad(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    let n = params.len;
    if i >= n {
        return;
    }
    let stride = params.width * params.channels;
    let y = i32(i / stride);
    let col = i % stride;
    let lo = max(y - RADIUS, 0);
    let hi = min(y + RADIUS, i32(params.height) - 1);
    var f = vec3<f32>(0.0);
    for (var ys = lo; ys <= hi; ys++) {
        let w = tap(ys + RADIUS - y);
        let j = u32(ys) * stride + col;
        f += w * vec3<f32>(tmp[j], tmp[n + j], tmp[2u * n + j]);
    }
    let r = render[i];
    let g = gt[i];
    let d_ssim = f.x + 2.0 * r * f.y + g * f.z;
    // The CPU writes -lambda dSSIM first, then adds exp(a) times the L1 subgradient.
    let d = params.exp_a * r + params.exp_b - g;
    grad[i] = -params.lambda * d_ssim + params.exp_a * (sign0(d) * params.k_l1);
}
