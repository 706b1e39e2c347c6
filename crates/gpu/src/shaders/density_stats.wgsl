// The densification statistics of one view on the device (crates/gpu/src/surfel_terms.rs), as
// train::step::accumulate_density_stats (3DGS add_densification_stats): for every surfel with
// radii[i] > 0,
//   grad_accum[i]     += |d L / d mean2d|      (packed record slots MEAN2D_AT + 0, 1)
//   abs_grad_accum[i] += |mean2d_abs|          (packed record slots MEAN2D_ABS_AT + 0, 1; AbsGS)
// The record layout (GRAD_STRIDE f32 per surfel) is crate::backward's, in the constants header.
//   denom[i]          += 1
//   max_radii[i]       = max(max_radii[i], radii[i])
// One invocation per surfel; each writes only its own entries, so no atomics are needed.

struct Params {
    count: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> radii: array<u32>;
@group(0) @binding(2) var<storage, read> grads: array<f32>;
@group(0) @binding(3) var<storage, read_write> grad_accum: array<f32>;
@group(0) @binding(4) var<storage, read_write> abs_grad_accum: array<f32>;
@group(0) @binding(5) var<storage, read_write> denom: array<u32>;
@group(0) @binding(6) var<storage, read_write> max_radii: array<f32>;

@compute @workgroup_size(WG)
fn accumulate(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    if i >= params.count || radii[i] == 0u {
        return;
    }
    let r = GRAD_STRIDE * i;
    let gx = grads[r + MEAN2D_AT];
    let gy = grads[r + MEAN2D_AT + 1u];
    let ax = grads[r + MEAN2D_ABS_AT];
    let ay = grads[r + MEAN2D_ABS_AT + 1u];
    // sqrt(x * x + y * y) as splat::SurfelGrads::mean2d_norm, rather than length(), whose
    // formula is the implementation's.
    grad_accum[i] = grad_accum[i] + sqrt(gx * gx + gy * gy);
    abs_grad_accum[i] = abs_grad_accum[i] + sqrt(ax * ax + ay * ay);
    denom[i] = denom[i] + 1u;
    max_radii[i] = max(max_radii[i], f32(radii[i]));
}
