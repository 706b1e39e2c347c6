// `train::step::add_parameter_grads` on packed per-surfel gradient records (`GpuSurfelGrads`,
// `stride` f32 per surfel): dst += src for every slot of every record except [skip_from,
// skip_to), the screen-space densification signals (mean2d, mean2d_abs) and the padding after
// them, which stay those of dst's view. One invocation per value; each writes only its own.

struct Params {
    // Values in the records (surfels * stride).
    len: u32,
    stride: u32,
    skip_from: u32,
    skip_to: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(WG)
fn add_parameter_grads(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    if i >= params.len {
        return;
    }
    let slot = i % params.stride;
    if slot >= params.skip_from && slot < params.skip_to {
        return;
    }
    dst[i] = dst[i] + src[i];
}
