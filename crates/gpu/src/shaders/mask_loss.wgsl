// The mask loss on the device (crates/gpu/src/mask_loss.rs), twin of splat::mask_loss::mask_loss:
//   L_mask = (sum over pixels of -(m ln a + (1 - m) ln(1 - a))) * (1 / n),
//   a = clamp(alpha, ALPHA_CLAMP, 1 - ALPHA_CLAMP),
// and weight * (1 / n) * ((1 - m) / (1 - a) - m / a) ADDED into the alpha plane of the render
// backward's upstream buffer (other losses write the other planes) where the clamp is inactive.
// alpha is the render's alpha plane (ALPHA_PLANE of crate::composite's layout), m the view's mask.
//
// Entry points:
//   partials: one invocation per pixel: the gradient, and per workgroup the sum of the terms
//   finish:   one workgroup over the partials: result[0] = L_mask
// A fixed tree per workgroup, then one fixed-order workgroup: deterministic, no float atomics.

struct Params {
    pixels: u32,
    n_partials: u32,
    weight: f32,
    // 1 / pixels in f32, as the CPU's reciprocal of the count.
    inv: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
// The render's planes (crate::composite::GpuImages::pixels).
@group(0) @binding(1) var<storage, read> planes: array<f32>;
@group(0) @binding(2) var<storage, read> mask: array<f32>;
@group(0) @binding(3) var<storage, read_write> upstream: array<f32>;
@group(0) @binding(4) var<storage, read_write> partial_sums: array<f32>;
// [L_mask] of the last run.
@group(0) @binding(5) var<storage, read_write> result: array<f32>;

@compute @workgroup_size(WG)
fn partials(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    var term = 0.0;
    if p < params.pixels {
        let alpha = planes[ALPHA_PLANE * params.pixels + p];
        let m = mask[p];
        let lo = ALPHA_CLAMP;
        let hi = 1.0 - ALPHA_CLAMP;
        let a = min(max(alpha, lo), hi);
        let one_minus = 1.0 - a;
        term = -(m * log(a) + (1.0 - m) * log(one_minus));
        if alpha > lo && alpha < hi {
            let at = ALPHA_PLANE * params.pixels + p;
            upstream[at] = upstream[at] + params.weight * params.inv * ((1.0 - m) / one_minus - m / a);
        }
    }
    red[lid.x] = vec4<f32>(term, 0.0, 0.0, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_partials {
        partial_sums[g] = red[0].x;
    }
}

@compute @workgroup_size(WG)
fn finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    var acc = 0.0;
    for (var j = lid.x; j < params.n_partials; j += WG) {
        acc += partial_sums[j];
    }
    red[lid.x] = vec4<f32>(acc, 0.0, 0.0, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    if lid.x == 0u {
        result[0] = red[0].x * params.inv;
    }
}
