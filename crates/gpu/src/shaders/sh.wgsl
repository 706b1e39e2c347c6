// View-dependent colour of every surfel from its spherical harmonics, as splat's projection
// computes it: dir = normalise(mean - camera centre), colour = max(sum_k b_k(dir) c_k + 0.5, 0)
// per channel, with the real SH basis of the 3DGS rasteriser (constants, signs, order) up to
// `degree`. Buffers are flat f32: means 3 per surfel, sh 48 per surfel (16 coefficients x rgb,
// coefficient-major as `Surfels::sh`), colours 3 per surfel. Flat arrays rather than
// array<vec3<f32>> because storage vec3 has a 16-byte stride that the host layout does not.

struct Params {
    centre: vec4<f32>,
    count: u32,
    degree: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> sh: array<f32>;
@group(0) @binding(3) var<storage, read_write> colors: array<f32>;

const C0: f32 = 0.28209479177387814;
const C1: f32 = 0.4886025119029199;
const C2_0: f32 = 1.0925484305920792;
const C2_1: f32 = -1.0925484305920792;
const C2_2: f32 = 0.31539156525252005;
const C2_3: f32 = -1.0925484305920792;
const C2_4: f32 = 0.5462742152960396;
const C3_0: f32 = -0.5900435899266435;
const C3_1: f32 = 2.890611442640554;
const C3_2: f32 = -0.4570457994644658;
const C3_3: f32 = 0.3731763325901154;
const C3_4: f32 = -0.4570457994644658;
const C3_5: f32 = 1.445305721320277;
const C3_6: f32 = -0.5900435899266435;

fn coeff(i: u32, k: u32) -> vec3<f32> {
    let base = (i * 16u + k) * 3u;
    return vec3<f32>(sh[base], sh[base + 1u], sh[base + 2u]);
}

@compute @workgroup_size(256)
fn sh_colors(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if i >= params.count {
        return;
    }
    let v = vec3<f32>(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]) - params.centre.xyz;
    let d = v / sqrt(dot(v, v));
    let x = d.x;
    let y = d.y;
    let z = d.z;
    // Summed in basis order, as the CPU does.
    var c = C0 * coeff(i, 0u);
    if params.degree >= 1u {
        c += (-C1 * y) * coeff(i, 1u);
        c += (C1 * z) * coeff(i, 2u);
        c += (-C1 * x) * coeff(i, 3u);
    }
    if params.degree >= 2u {
        let xx = x * x;
        let yy = y * y;
        let zz = z * z;
        c += (C2_0 * (x * y)) * coeff(i, 4u);
        c += (C2_1 * (y * z)) * coeff(i, 5u);
        c += (C2_2 * (2.0 * zz - xx - yy)) * coeff(i, 6u);
        c += (C2_3 * (x * z)) * coeff(i, 7u);
        c += (C2_4 * (xx - yy)) * coeff(i, 8u);
        if params.degree >= 3u {
            c += (C3_0 * y * (3.0 * xx - yy)) * coeff(i, 9u);
            c += (C3_1 * (x * y) * z) * coeff(i, 10u);
            c += (C3_2 * y * (4.0 * zz - xx - yy)) * coeff(i, 11u);
            c += (C3_3 * z * (2.0 * zz - 3.0 * xx - 3.0 * yy)) * coeff(i, 12u);
            c += (C3_4 * x * (4.0 * zz - xx - yy)) * coeff(i, 13u);
            c += (C3_5 * z * (xx - yy)) * coeff(i, 14u);
            c += (C3_6 * x * (xx - 3.0 * yy)) * coeff(i, 15u);
        }
    }
    let rgb = max(c + vec3<f32>(0.5), vec3<f32>(0.0));
    colors[3u * i] = rgb.x;
    colors[3u * i + 1u] = rgb.y;
    colors[3u * i + 2u] = rgb.z;
}
