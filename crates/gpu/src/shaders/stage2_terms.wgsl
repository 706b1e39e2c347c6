// Two small per-iteration terms of stage 2 on the device (crates/gpu/src/stage2_terms.rs):
//   masked_add:     the surfel-side gradients of the mesh losses (normal and depth planes of an
//                   upstream buffer, `src`) added into the render backward's upstream `dst`
//                   where the render's alpha is at least min_alpha, as
//                   train::stage2::coevolution's add_masked (the plane depth is near-singular
//                   where little is drawn);
//   zero_rotations: the rotation slots of every packed gradient record set to 0, the rotation
//                   freeze of the first stage-2 iterations (CoEvolution::add_surfel_grads).
// Each invocation writes only its own values: no atomics.

struct Params {
    count: u32,
    alpha_at: u32,
    normal_at: u32,
    depth_at: u32,
    min_alpha: f32,
}

// The packed gradient record (GRAD_STRIDE, ROTATIONS_AT) is crate::backward's, in the constants
// header.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> pixels: array<f32>;
@group(0) @binding(2) var<storage, read> src: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(WG)
fn masked_add(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    if i >= params.count || pixels[params.alpha_at + i] < params.min_alpha {
        return;
    }
    let d = params.depth_at + i;
    dst[d] += src[d];
    for (var c = 0u; c < 3u; c++) {
        let k = params.normal_at + 3u * i + c;
        dst[k] += src[k];
    }
}

@compute @workgroup_size(WG)
fn zero_rotations(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    if i >= params.count {
        return;
    }
    for (var c = 0u; c < 4u; c++) {
        dst[GRAD_STRIDE * i + ROTATIONS_AT + c] = 0.0;
    }
}
