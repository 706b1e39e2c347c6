// View-dependent colour of every surfel from its spherical harmonics, as splat's projection
// computes it: dir = normalise(mean - camera centre), colour = max(sum_k b_k(dir) c_k + 0.5, 0)
// per channel (`sh_eval`, from sh_eval.wgsl which the host prepends). Buffers are flat f32: means
// 3 per surfel, sh 48 per surfel, colours 3 per surfel. Flat arrays rather than
// array<vec3<f32>> because storage vec3 has a 16-byte stride that the host layout does not.

struct Params {
    centre: vec4<f32>,
    count: u32,
    degree: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> sh: array<f32>;
@group(0) @binding(3) var<storage, read_write> colors: array<f32>;

@compute @workgroup_size(WG)
fn sh_colors(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if i >= params.count {
        return;
    }
    let v = vec3<f32>(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]) - params.centre.xyz;
    // sqrt(v . v) summed left to right, as the CPU's `dot3`.
    let d = v / sqrt(v.x * v.x + v.y * v.y + v.z * v.z);
    let rgb = max(sh_eval(i, d, params.degree) + vec3<f32>(0.5), vec3<f32>(0.0));
    colors[3u * i] = rgb.x;
    colors[3u * i + 1u] = rgb.y;
    colors[3u * i + 2u] = rgb.z;
}
