// One Adam step over a flat f32 parameter buffer (torch semantics, as train::adam::adam_step):
//   m = b1 m + (1 - b1) g
//   v = b2 v + (1 - b2) g^2
//   p -= lr(i) * step_scale * m / (sqrt(v) / sqrt_bc2 + eps)
// with step_scale = 1 / (1 - b1^t) and sqrt_bc2 = sqrt(1 - b2^t) computed on the host in f64,
// exactly as the CPU does. lr(i) = lr_head when (i % period) < head_len, else lr_tail: one
// buffer can hold groups with their own rates (SH DC and rest, 3 of every 48 values).
// The gradient of value i is read at grads[(i / g_width) * g_stride + g_offset + i % g_width], so
// a group can be updated straight from the backward's packed per-surfel records (64 floats per
// surfel, the group at an offset); (1, 1, 0) is a plain buffer aligned with the values.

struct Params {
    len: u32,
    period: u32,
    head_len: u32,
    lr_head: f32,
    lr_tail: f32,
    step_scale: f32,
    sqrt_bc2: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    g_width: u32,
    g_stride: u32,
    g_offset: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read_write> values: array<f32>;
@group(0) @binding(2) var<storage, read> grads: array<f32>;
@group(0) @binding(3) var<storage, read_write> m: array<f32>;
@group(0) @binding(4) var<storage, read_write> v: array<f32>;

@compute @workgroup_size(WG)
fn adam_step(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if i >= params.len {
        return;
    }
    let g = grads[(i / params.g_width) * params.g_stride + params.g_offset + i % params.g_width];
    let b1 = params.beta1;
    let b2 = params.beta2;
    let mi = b1 * m[i] + (1.0 - b1) * g;
    let vi = b2 * v[i] + (1.0 - b2) * g * g;
    m[i] = mi;
    v[i] = vi;
    var lr = params.lr_tail;
    if i % params.period < params.head_len {
        lr = params.lr_head;
    }
    values[i] = values[i] - lr * params.step_scale * mi / (sqrt(vi) / params.sqrt_bc2 + params.eps);
}
