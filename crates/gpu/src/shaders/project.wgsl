// Per-surfel projection, `splat::project::{geometry, project_one}` in f32: activations, SH
// colour, 3D covariance R S S^T R^T, EWA 2D covariance J W Sigma W^T J^T + dilation I with the x/z and
// y/z ratios clamped to 1.3 tan(half fov), conic, 3-sigma radius, tile-rectangle culling,
// the 1/255 pixel box, and PGSR's camera-facing normal and plane distance. The host prepends
// common.wgsl, sh_eval.wgsl and camera.wgsl. Expressions keep the CPU's association order (explicit `dot3`,
// left-to-right sums) so both round alike. Parameter buffers are flat f32 arrays (means 3,
// quaternions 4, log-scales 3, logits 1, SH 48 per surfel).

@group(0) @binding(0) var<uniform> cam: Camera;
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> rotations: array<f32>;
@group(0) @binding(3) var<storage, read> log_scales: array<f32>;
@group(0) @binding(4) var<storage, read> opacity_logits: array<f32>;
@group(0) @binding(5) var<storage, read> sh: array<f32>;
@group(0) @binding(6) var<storage, read_write> splats: array<Splat>;
@group(0) @binding(7) var<storage, read_write> radii: array<u32>;

fn culled() -> Splat {
    var s: Splat;
    s.x = 0.0;
    s.y = 0.0;
    s.conic_a = 0.0;
    s.conic_b = 0.0;
    s.conic_c = 0.0;
    s.opacity = 0.0;
    s.r = 0.0;
    s.g = 0.0;
    s.b = 0.0;
    s.nx = 0.0;
    s.ny = 0.0;
    s.nz = 0.0;
    s.dist = 0.0;
    s.depth = 0.0;
    s.bx0 = 0;
    s.bx1 = -1;
    s.by0 = 0;
    s.by1 = -1;
    s.radius = 0u;
    return s;
}

// Finite test on the bits: WGSL has no isfinite, and a comparison-based test could be folded
// away by a driver that assumes no NaN.
fn is_finite(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}

// 3DGS's ratio clamp: `ratio` limited to [-lim, lim].
fn clamp_ratio(ratio: f32, lim: f32) -> f32 {
    if ratio > lim {
        return lim;
    }
    if ratio < -lim {
        return -lim;
    }
    return ratio;
}

// `v.ceil().to_i32().unwrap_or(i32::MIN).max(-1)`.
fn box_lo(v: f32) -> i32 {
    let c = ceil(v);
    if c >= -2147483648.0 && c < 2147483648.0 {
        return max(i32(c), -1);
    }
    return -1;
}

// `v.floor().to_i32().unwrap_or(i32::MAX).min(i32::MAX - 1)`.
fn box_hi(v: f32) -> i32 {
    let f = floor(v);
    if f >= -2147483648.0 && f < 2147483648.0 {
        return min(i32(f), 2147483646);
    }
    return 2147483646;
}

fn project_surfel(i: u32) -> Splat {
    let mean = vec3<f32>(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]);
    let w0 = cam.rot0.xyz;
    let w1 = cam.rot1.xyz;
    let w2 = cam.rot2.xyz;
    let p_c = vec3<f32>(
        dot3(w0, mean) + cam.trans.x,
        dot3(w1, mean) + cam.trans.y,
        dot3(w2, mean) + cam.trans.z,
    );
    // Written negated so a NaN depth is culled too.
    if !(p_c.z > cam.near) {
        return culled();
    }
    let q = vec4<f32>(
        rotations[4u * i],
        rotations[4u * i + 1u],
        rotations[4u * i + 2u],
        rotations[4u * i + 3u],
    );
    let q_len = sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w);
    let qn = q / q_len;
    let qw = qn.x;
    let qx = qn.y;
    let qy = qn.z;
    let qz = qn.w;
    let rot0 = vec3<f32>(
        1.0 - 2.0 * (qy * qy + qz * qz),
        2.0 * (qx * qy - qw * qz),
        2.0 * (qx * qz + qw * qy),
    );
    let rot1 = vec3<f32>(
        2.0 * (qx * qy + qw * qz),
        1.0 - 2.0 * (qx * qx + qz * qz),
        2.0 * (qy * qz - qw * qx),
    );
    let rot2 = vec3<f32>(
        2.0 * (qx * qz - qw * qy),
        2.0 * (qy * qz + qw * qx),
        1.0 - 2.0 * (qx * qx + qy * qy),
    );
    let ls = vec3<f32>(log_scales[3u * i], log_scales[3u * i + 1u], log_scales[3u * i + 2u]);
    let scale = exp(ls);
    // M = R S (row r scaled per column), Sigma = M M^T (symmetric bit for bit: the products
    // commute exactly, so rows double as columns below).
    let m0 = rot0 * scale;
    let m1 = rot1 * scale;
    let m2 = rot2 * scale;
    let sig0 = vec3<f32>(dot3(m0, m0), dot3(m0, m1), dot3(m0, m2));
    let sig1 = vec3<f32>(dot3(m1, m0), dot3(m1, m1), dot3(m1, m2));
    let sig2 = vec3<f32>(dot3(m2, m0), dot3(m2, m1), dot3(m2, m2));
    let z = p_c.z;
    let rx = clamp_ratio(p_c.x / z, 1.3 * cam.tan_x);
    let ry = clamp_ratio(p_c.y / z, 1.3 * cam.tan_y);
    let zero = 0.0;
    let j00 = cam.fx / z;
    let j02 = -cam.fx * rx / z;
    let j11 = cam.fy / z;
    let j12 = -cam.fy * ry / z;
    // T = J W, 2 x 3.
    let t0 = j00 * w0 + zero * w1 + j02 * w2;
    let t1 = zero * w0 + j11 * w1 + j12 * w2;
    // (T Sigma) rows: column c of Sigma is row c.
    let ts0 = vec3<f32>(dot3(t0, sig0), dot3(t0, sig1), dot3(t0, sig2));
    let ts1 = vec3<f32>(dot3(t1, sig0), dot3(t1, sig1), dot3(t1, sig2));
    let cov = vec3<f32>(dot3(ts0, t0) + cam.dilation, dot3(ts0, t1), dot3(ts1, t1) + cam.dilation);
    let det = cov.x * cov.z - cov.y * cov.y;
    if det == 0.0 || !is_finite(det) {
        return culled();
    }
    let conic = vec3<f32>(cov.z / det, -cov.y / det, cov.x / det);
    // Normal: the rotation column of the smallest scale (first on ties), in camera axes,
    // flipped to face the camera.
    var axis = 0u;
    if ls.y < ls.x {
        axis = 1u;
    }
    if ls.z < ls[axis] {
        axis = 2u;
    }
    let n_w = vec3<f32>(rot0[axis], rot1[axis], rot2[axis]);
    let n0 = vec3<f32>(dot3(w0, n_w), dot3(w1, n_w), dot3(w2, n_w));
    var sign = 1.0;
    if dot3(n0, p_c) > 0.0 {
        sign = -1.0;
    }
    let n_c = n0 * sign;
    let dist = -dot3(n_c, p_c);
    // project_one: radius, centre, tiles, opacity, pixel box, colour.
    let mid = 0.5 * (cov.x + cov.z);
    let lambda = mid + sqrt(max(mid * mid - det, 0.1));
    let rad_f = ceil(3.0 * sqrt(lambda));
    var radius = 0u;
    // `to_u32().unwrap_or(0)`: NaN and values past u32 give 0 (culled).
    if rad_f >= 0.0 && rad_f < 4294967296.0 {
        radius = u32(rad_f);
    }
    let xy = vec2<f32>(cam.fx * p_c.x / z + cam.px, cam.fy * p_c.y / z + cam.py);
    let rect = tile_rect(xy, radius, cam.tiles_x, cam.tiles_y);
    if radius == 0u || (rect.y - rect.x) * (rect.w - rect.z) == 0u {
        return culled();
    }
    let v = mean - cam.centre.xyz;
    let dir = v / sqrt(dot3(v, v));
    let color = max(sh_eval(i, dir, cam.degree) + vec3<f32>(0.5), vec3<f32>(0.0));
    var compensation = 1.0;
    if cam.compensate != 0u {
        let det_raw = (cov.x - cam.dilation) * (cov.z - cam.dilation) - cov.y * cov.y;
        compensation = sqrt(max(det_raw, 0.0) / det);
    }
    let opacity = (1.0 / (1.0 + exp(-opacity_logits[i]))) * compensation;
    // alpha >= 1/255 needs d^T conic d <= k = 2 ln(255 o); the ellipse's x extent is
    // sqrt(k cov_xx).
    let k = 2.0 * log(255.0 * opacity);
    var s: Splat;
    if k > 0.0 {
        let ex = sqrt(k * cov.x) * 1.001 + 0.01;
        let ey = sqrt(k * cov.z) * 1.001 + 0.01;
        s.bx0 = box_lo(xy.x - ex);
        s.bx1 = box_hi(xy.x + ex);
        s.by0 = box_lo(xy.y - ey);
        s.by1 = box_hi(xy.y + ey);
    } else {
        s.bx0 = 0;
        s.bx1 = -1;
        s.by0 = 0;
        s.by1 = -1;
    }
    s.x = xy.x;
    s.y = xy.y;
    s.conic_a = conic.x;
    s.conic_b = conic.y;
    s.conic_c = conic.z;
    s.opacity = opacity;
    s.r = color.x;
    s.g = color.y;
    s.b = color.z;
    s.nx = n_c.x;
    s.ny = n_c.y;
    s.nz = n_c.z;
    s.dist = dist;
    s.depth = z;
    s.radius = radius;
    return s;
}

@compute @workgroup_size(WG)
fn project(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if i >= cam.count {
        return;
    }
    let s = project_surfel(i);
    splats[i] = s;
    radii[i] = s.radius;
}
