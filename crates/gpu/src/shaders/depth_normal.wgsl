// PGSR's single-view geometric loss and its pieces, as splat::depth_normal and
// train::losses::depth_normal (operation for operation, same association order):
//
//   depth normal: P(x, y) = depth * (ray_x, ray_y, 1) with the plane depth's pixel rays; at an
//                 interior pixel n = c / max(|c|, 1e-12), c = (P(x, y+1) - P(x, y-1)) x
//                 (P(x+1, y) - P(x-1, y)); 0 on the one-pixel border.
//   edge weight:  G = max over x, y of the channel-mean absolute central difference of the
//                 ground truth, min-max normalised over the interior, w = clamp(1 - G, 0, 1)^2,
//                 0 on the border.
//   loss:         L = mean_p w sum_c |alpha n_dn - n|, the trainer's composition: the depth
//                 normal times the (detached) alpha, the depth-normal gradient times alpha again
//                 through the depth-normal backward, the depth gradient dropped where
//                 alpha < min_alpha.
//
// Every kernel but the two `*_finish`/`edge_minmax` reductions runs one invocation per pixel.
// The depth-normal backward is a gather: a pixel's depth enters the difference vectors of its
// four neighbours, so each invocation recomputes those neighbours' (cheap) cross products and
// their upstream gradients instead of writing per-pixel partials to a scratch buffer and
// reading them back in a second pass; the sum per pixel keeps the CPU's order (up, down, left,
// right). The loss sum is a fixed tree per workgroup plus one workgroup over the partials, so
// it is deterministic without float atomics.
//
// Entry points (bindings below; `maps` holds planes at the offsets of `Params`):
//   forward_map:   out[3p + c] = depth normal (maps: depth plane)
//   backward_map:  out[p] = dL/d depth for aux = dL/d depth normal (3 per pixel)
//   loss:          aux = edge weight; subtracts/adds the gradients into the planes of `out`
//                  (the render backward's upstream buffer) and writes per-workgroup sums
//   loss_finish:   result = [L, scale L]
//   edge_gradient: out[p] = G (maps: HWC ground truth), per-workgroup (min, max) of the interior
//   edge_minmax:   result = [min, max]
//   edge_weight:   out[p] = w from out[p] = G

struct Params {
    width: u32,
    height: u32,
    channels: u32,
    // Number of pixels.
    len: u32,
    n_partials: u32,
    // Plane offsets (in f32) into `maps`.
    normal_at: u32,
    depth_at: u32,
    alpha_at: u32,
    // Plane offsets into `out` for the loss.
    grad_normal_at: u32,
    grad_depth_at: u32,
    fx: f32,
    fy: f32,
    px: f32,
    py: f32,
    // scale / len (the CPU's f32 product): the magnitude of the L1 subgradient before w.
    k: f32,
    // 1 / len in f32.
    inv_n: f32,
    // 1 / channels in f32.
    inv_c: f32,
    scale: f32,
    min_alpha: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> maps: array<f32>;
@group(0) @binding(2) var<storage, read> aux: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
@group(0) @binding(4) var<storage, read_write> partials: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> result: array<f32>;

// Neutral elements of min and max over finite values (an image without interior keeps them,
// and then no pixel reads them).
const BIG: f32 = 3.4028235e38;

fn interior(x: u32, y: u32) -> bool {
    return x > 0u && y > 0u && x + 1u < params.width && y + 1u < params.height;
}

// `CameraF::pixel_ray`: the z = 1 ray through the centre of pixel (x, y).
fn ray(x: u32, y: u32) -> vec2<f32> {
    return vec2<f32>((f32(x) - params.px) / params.fx, (f32(y) - params.py) / params.fy);
}

fn point(x: u32, y: u32) -> vec3<f32> {
    let d = maps[params.depth_at + y * params.width + x];
    let r = ray(x, y);
    return vec3<f32>(d * r.x, d * r.y, d);
}

// The CPU's component order (the builtin may be evaluated differently).
fn cross3(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

// The vertical and horizontal difference vectors at an interior pixel and their cross product.
struct Diffs {
    a: vec3<f32>,
    b: vec3<f32>,
    c: vec3<f32>,
}

fn diffs(x: u32, y: u32) -> Diffs {
    let a = point(x, y + 1u) - point(x, y - 1u);
    let b = point(x + 1u, y) - point(x - 1u, y);
    return Diffs(a, b, cross3(a, b));
}

fn unit(c: vec3<f32>) -> vec3<f32> {
    return c / max(sqrt(dot3(c, c)), EPS);
}

// The depth normal at any pixel (0 on the border).
fn depth_normal_at(x: u32, y: u32) -> vec3<f32> {
    if !interior(x, y) {
        return vec3<f32>(0.0);
    }
    return unit(diffs(x, y).c);
}

fn rendered_normal(p: u32) -> vec3<f32> {
    let i = params.normal_at + 3u * p;
    return vec3<f32>(maps[i], maps[i + 1u], maps[i + 2u]);
}

// dL/d depth normal at interior pixel (x, y) with difference vectors `d`: the given map in
// backward_map (mode 0), the loss's alpha-scaled L1 subgradient in the loss (mode 1).
fn upstream_at(x: u32, y: u32, d: Diffs, mode: u32) -> vec3<f32> {
    let p = y * params.width + x;
    if mode == 0u {
        return vec3<f32>(aux[3u * p], aux[3u * p + 1u], aux[3u * p + 2u]);
    }
    let alpha = maps[params.alpha_at + p];
    let diff = unit(d.c) * alpha - rendered_normal(p);
    let kw = params.k * aux[p];
    return vec3<f32>(kw * sign0(diff.x), kw * sign0(diff.y), kw * sign0(diff.z)) * alpha;
}

// Gradients of the difference vectors (a, b) of interior pixel (x, y).
struct Dab {
    a: vec3<f32>,
    b: vec3<f32>,
}

fn dab_at(x: u32, y: u32, mode: u32) -> Dab {
    let d = diffs(x, y);
    let g = upstream_at(x, y, d, mode);
    let norm = sqrt(dot3(d.c, d.c));
    var dc: vec3<f32>;
    if norm > EPS {
        let n = d.c / norm;
        let gn = dot3(g, n);
        dc = (g - n * gn) / norm;
    } else {
        dc = g / EPS;
    }
    // c = a x b: dL/da = b x dc, dL/db = dc x a.
    return Dab(cross3(d.b, dc), cross3(dc, d.a));
}

// dL/d depth at (x, y): P(x, y) enters a of (x, y-1) with +, a of (x, y+1) with -, b of
// (x-1, y) with +, b of (x+1, y) with -; border pixels have no difference vectors.
fn depth_grad(x: u32, y: u32, mode: u32) -> f32 {
    var dp = vec3<f32>(0.0);
    if y >= 1u && interior(x, y - 1u) {
        dp = dp + dab_at(x, y - 1u, mode).a;
    }
    if y + 1u < params.height && interior(x, y + 1u) {
        dp = dp - dab_at(x, y + 1u, mode).a;
    }
    if x >= 1u && interior(x - 1u, y) {
        dp = dp + dab_at(x - 1u, y, mode).b;
    }
    if x + 1u < params.width && interior(x + 1u, y) {
        dp = dp - dab_at(x + 1u, y, mode).b;
    }
    let r = ray(x, y);
    return dp.x * r.x + dp.y * r.y + dp.z;
}

@compute @workgroup_size(WG)
fn forward_map(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    if p >= params.len {
        return;
    }
    let n = depth_normal_at(p % params.width, p / params.width);
    out[3u * p] = n.x;
    out[3u * p + 1u] = n.y;
    out[3u * p + 2u] = n.z;
}

@compute @workgroup_size(WG)
fn backward_map(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    if p >= params.len {
        return;
    }
    out[p] = depth_grad(p % params.width, p / params.width, 0u);
}

// Sums red[0..256) into red[0] by a fixed tree (x: sum).
// red[i].x: min, red[i].y: max.
fn reduce_min_max(i: u32) {
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if i < off {
            let a = red[i];
            let b = red[i + off];
            red[i] = vec4<f32>(min(a.x, b.x), max(a.y, b.y), 0.0, 0.0);
        }
        workgroupBarrier();
    }
}

@compute @workgroup_size(WG)
fn loss(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    var term = 0.0;
    if p < params.len {
        let x = p % params.width;
        let y = p / params.width;
        let alpha = maps[params.alpha_at + p];
        let dn = depth_normal_at(x, y) * alpha;
        let n = rendered_normal(p);
        let w = aux[p];
        let kw = params.k * w;
        var s = 0.0;
        for (var c = 0u; c < 3u; c++) {
            let d = dn[c] - n[c];
            s = s + abs(d);
            let i = params.grad_normal_at + 3u * p + c;
            out[i] = out[i] - kw * sign0(d);
        }
        term = w * s;
        // As the trainer: the plane depth D / -(N . r) has a near-singular derivative where the
        // accumulated normal N (and so alpha) is almost zero.
        if !(alpha < params.min_alpha) {
            let i = params.grad_depth_at + p;
            out[i] = out[i] + depth_grad(x, y, 1u);
        }
    }
    red[lid.x] = vec4<f32>(term, 0.0, 0.0, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_partials {
        partials[g] = red[0];
    }
}

@compute @workgroup_size(WG)
fn loss_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    // Each invocation sums a fixed strided subset in order, then a tree: deterministic.
    var acc = 0.0;
    for (var j = lid.x; j < params.n_partials; j += WG) {
        acc += partials[j].x;
    }
    red[lid.x] = vec4<f32>(acc, 0.0, 0.0, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    if lid.x == 0u {
        let l = red[0].x * params.inv_n;
        result[0] = l;
        result[1] = params.scale * l;
        result[2] = 0.0;
        result[3] = 0.0;
    }
}

fn gt_at(x: u32, y: u32, c: u32) -> f32 {
    return maps[(y * params.width + x) * params.channels + c];
}

@compute @workgroup_size(WG)
fn edge_gradient(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    var lo = BIG;
    var hi = -BIG;
    if p < params.len {
        let x = p % params.width;
        let y = p / params.width;
        var g = 0.0;
        if interior(x, y) {
            var gx = 0.0;
            var gy = 0.0;
            for (var c = 0u; c < params.channels; c++) {
                gx = gx + abs(gt_at(x + 1u, y, c) - gt_at(x - 1u, y, c));
                gy = gy + abs(gt_at(x, y - 1u, c) - gt_at(x, y + 1u, c));
            }
            g = max(gx * params.inv_c, gy * params.inv_c);
            lo = g;
            hi = g;
        }
        out[p] = g;
    }
    red[lid.x] = vec4<f32>(lo, hi, 0.0, 0.0);
    workgroupBarrier();
    reduce_min_max(lid.x);
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_partials {
        partials[g] = red[0];
    }
}

@compute @workgroup_size(WG)
fn edge_minmax(@builtin(local_invocation_id) lid: vec3<u32>) {
    var lo = BIG;
    var hi = -BIG;
    for (var j = lid.x; j < params.n_partials; j += WG) {
        lo = min(lo, partials[j].x);
        hi = max(hi, partials[j].y);
    }
    red[lid.x] = vec4<f32>(lo, hi, 0.0, 0.0);
    workgroupBarrier();
    reduce_min_max(lid.x);
    if lid.x == 0u {
        result[0] = red[0].x;
        result[1] = red[0].y;
    }
}

@compute @workgroup_size(WG)
fn edge_weight(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    if p >= params.len {
        return;
    }
    if !interior(p % params.width, p / params.width) {
        out[p] = 0.0;
        return;
    }
    let lo = result[0];
    let range = result[1] - lo;
    let g = select(0.0, (out[p] - lo) / range, range > 0.0);
    let k = clamp(1.0 - g, 0.0, 1.0);
    out[p] = k * k;
}
