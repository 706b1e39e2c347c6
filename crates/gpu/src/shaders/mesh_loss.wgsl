// The mesh losses of stage 2 between the surfel render and the proxy mesh rendered in the same
// view, as train::stage2::mesh_loss::mesh_losses (operation for operation). On pixels where both
// depths are positive:
//   depth, code form:  log(1 + |D_m - D_s| / E);  paper form: |log D_s - log D_m|;
//   normal:            1 - |<n_m, n_s / |n_s|>| (skipped where |n_s| is 0 or not finite);
// each averaged over the counted pixels, sign(0) = 0.
//
// Entry points, one invocation per pixel except the two `*_finish` (one workgroup):
//   count:        per-workgroup number of counted pixels into partials[g].z
//   count_finish: result[2] = count (as f32, exact below 2^24 pixels)
//   loss:         gradients with 1 / count: the surfel side added into the normal and depth
//                 planes of `upstream`, the mesh side written into `grad_mesh_depth` (1 per
//                 pixel) and `grad_mesh_normal` (3 per pixel), zero on pixels not counted;
//                 per-workgroup value sums
//   loss_finish:  result = [L_depth, L_normal, count, 0]
// Sums are fixed trees per workgroup plus one fixed-order workgroup over the partials.

struct Params {
    len: u32,
    n_partials: u32,
    // Plane offsets (in f32) into `maps` and `upstream`.
    normal_at: u32,
    depth_at: u32,
    grad_normal_at: u32,
    grad_depth_at: u32,
    // FORM_CODE (constants header) for the code form, else the paper form.
    form: u32,
    extent: f32,
    w_depth: f32,
    w_normal: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> maps: array<f32>;
@group(0) @binding(2) var<storage, read> mesh_depth: array<f32>;
@group(0) @binding(3) var<storage, read> mesh_normal: array<f32>;
@group(0) @binding(4) var<storage, read_write> upstream: array<f32>;
@group(0) @binding(5) var<storage, read_write> grad_mesh_depth: array<f32>;
@group(0) @binding(6) var<storage, read_write> grad_mesh_normal: array<f32>;
@group(0) @binding(7) var<storage, read_write> partials: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> result: array<f32>;

const MAX_F32: f32 = 3.4028235e38;

// log(1 + x) for x >= 0 without the cancellation of log(1 + x) at small x (Goldberg's trick:
// the rounding error of 1 + x is divided out).
fn log1p(x: f32) -> f32 {
    let u = 1.0 + x;
    if u == 1.0 {
        return x;
    }
    return log(u) * (x / (u - 1.0));
}

fn counted(p: u32) -> bool {
    return maps[params.depth_at + p] > 0.0 && mesh_depth[p] > 0.0;
}

@compute @workgroup_size(WG)
fn count(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    var c = 0.0;
    if p < params.len && counted(p) {
        c = 1.0;
    }
    red[lid.x] = vec4<f32>(0.0, 0.0, c, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_partials {
        partials[g] = red[0];
    }
}

@compute @workgroup_size(WG)
fn count_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    var acc = 0.0;
    for (var j = lid.x; j < params.n_partials; j += WG) {
        acc += partials[j].z;
    }
    red[lid.x] = vec4<f32>(0.0, 0.0, acc, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    if lid.x == 0u {
        result[0] = 0.0;
        result[1] = 0.0;
        result[2] = red[0].z;
        result[3] = 0.0;
    }
}

@compute @workgroup_size(WG)
fn loss(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let p = linear_index(lid, wid, nwg);
    var ld = 0.0;
    var ln = 0.0;
    if p < params.len {
        var gm_depth = 0.0;
        var gm_normal = vec3<f32>(0.0, 0.0, 0.0);
        if counted(p) {
            // The CPU's f32 reciprocal of the count.
            let inv = 1.0 / result[2];
            let ds = maps[params.depth_at + p];
            let dm = mesh_depth[p];
            var gs_depth = 0.0;
            if params.form == FORM_CODE {
                let d = dm - ds;
                ld = log1p(abs(d) / params.extent);
                let g = params.w_depth * inv * sign0(d) / (params.extent + abs(d));
                gm_depth = g;
                gs_depth = -g;
            } else {
                let d = log(ds) - log(dm);
                ld = abs(d);
                let g = params.w_depth * inv * sign0(d);
                gs_depth = g / ds;
                gm_depth = -g / dm;
            }
            let di = params.grad_depth_at + p;
            upstream[di] = upstream[di] + gs_depth;
            let na = params.normal_at + 3u * p;
            let ns = vec3<f32>(maps[na], maps[na + 1u], maps[na + 2u]);
            let len = sqrt(ns.x * ns.x + ns.y * ns.y + ns.z * ns.z);
            if len > 0.0 && len <= MAX_F32 {
                let u = ns / len;
                let m = vec3<f32>(
                    mesh_normal[3u * p],
                    mesh_normal[3u * p + 1u],
                    mesh_normal[3u * p + 2u],
                );
                let md = m.x * u.x + m.y * u.y + m.z * u.z;
                ln = 1.0 - abs(md);
                let s = params.w_normal * inv * sign0(md);
                gm_normal = -s * u;
                let gs = -s * (m - md * u) / len;
                let gi = params.grad_normal_at + 3u * p;
                upstream[gi] = upstream[gi] + gs.x;
                upstream[gi + 1u] = upstream[gi + 1u] + gs.y;
                upstream[gi + 2u] = upstream[gi + 2u] + gs.z;
            }
        }
        grad_mesh_depth[p] = gm_depth;
        grad_mesh_normal[3u * p] = gm_normal.x;
        grad_mesh_normal[3u * p + 1u] = gm_normal.y;
        grad_mesh_normal[3u * p + 2u] = gm_normal.z;
    }
    red[lid.x] = vec4<f32>(ld, ln, 0.0, 0.0);
    workgroupBarrier();
    reduce_sum(lid.x);
    let g = workgroup_index(wid, nwg);
    if lid.x == 0u && g < params.n_partials {
        partials[g] = red[0];
    }
}

@compute @workgroup_size(WG)
fn loss_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    var acc = vec4<f32>(0.0, 0.0, 0.0, 0.0);
    for (var j = lid.x; j < params.n_partials; j += WG) {
        acc += partials[j];
    }
    red[lid.x] = acc;
    workgroupBarrier();
    reduce_sum(lid.x);
    if lid.x == 0u {
        let c = result[2];
        if c > 0.0 {
            let inv = 1.0 / c;
            result[0] = red[0].x * inv;
            result[1] = red[0].y * inv;
        } else {
            result[0] = 0.0;
            result[1] = 0.0;
        }
    }
}
