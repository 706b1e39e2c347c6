// The sum of squared errors of a render against its ground truth (crates/gpu/src/surfel_terms.rs),
// the numerator of train::losses::psnr: sum over the first params.len values of
// (render - gt)^2. A fixed tree per workgroup (`partials`), then one fixed-order workgroup over
// the partials (`finish`): deterministic, no float atomics.

struct Params {
    len: u32,
    n_partials: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> render: array<f32>;
@group(0) @binding(2) var<storage, read> gt: array<f32>;
@group(0) @binding(3) var<storage, read_write> partial_sums: array<f32>;
// [sum of squared errors] of the last run.
@group(0) @binding(4) var<storage, read_write> result: array<f32>;

@compute @workgroup_size(WG)
fn partials(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = linear_index(lid, wid, nwg);
    var e = 0.0;
    if i < params.len {
        let d = render[i] - gt[i];
        e = d * d;
    }
    red[lid.x] = vec4<f32>(e, 0.0, 0.0, 0.0);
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
        result[0] = red[0].x;
    }
}
