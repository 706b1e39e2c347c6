// Projection backward per surfel, `splat::project::backward_one` in f32, given each surfel's
// summed compositing gradient (16 floats: xy 2 | conic 3 | opacity 1 | feat 7 | xy_abs 2 | 0).
// The forward intermediates are recomputed exactly as project.wgsl computes them (same
// operations, same order), then differentiated in the CPU's order: colour clamp and SH (to the
// coefficients and, through the view direction, the mean), opacity sigmoid, normal and plane
// distance (to the rotation column of the smallest scale and the camera-space centre), pixel
// centre, conic -> 2D covariance -> (T = J W, Sigma) with 3DGS's ratio clamp (a clamped ratio has
// zero derivative) -> M = R S -> quaternion (through its normalisation) and log-scales. The host
// prepends common.wgsl, sh_eval.wgsl and camera.wgsl.
//
// Output: GRAD_STRIDE f32 per surfel (crate::backward's record, in the constants header):
//   means 3 | rotations 4 | log_scales 3 | opacity logit 1 | mean2d 2 | mean2d_abs 2 | 0 |
//   sh 48 (16 coefficients x rgb, coefficient-major).
// Culled surfels (radius 0) are not written (the buffer starts zeroed), as the CPU leaves them.

@group(0) @binding(0) var<uniform> cam: Camera;
@group(0) @binding(1) var<storage, read> means: array<f32>;
@group(0) @binding(2) var<storage, read> rotations: array<f32>;
@group(0) @binding(3) var<storage, read> log_scales: array<f32>;
@group(0) @binding(4) var<storage, read> opacity_logits: array<f32>;
@group(0) @binding(5) var<storage, read> sh: array<f32>;
@group(0) @binding(6) var<storage, read> radii: array<u32>;
@group(0) @binding(7) var<storage, read> summed: array<f32>;
@group(0) @binding(8) var<storage, read_write> out: array<f32>;

// `splat::sh::basis` with gradients: values b[k] and d b[k] / d dir for the active degree.
fn sh_basis(
    degree: u32,
    d: vec3<f32>,
    b: ptr<function, array<f32, SH_COEFFS>>,
    g: ptr<function, array<vec3<f32>, SH_COEFFS>>,
) {
    let z0 = 0.0;
    for (var k = 0u; k < SH_COEFFS; k++) {
        (*b)[k] = 0.0;
        (*g)[k] = vec3<f32>(0.0);
    }
    (*b)[0] = C0;
    if degree == 0u {
        return;
    }
    let x = d.x;
    let y = d.y;
    let z = d.z;
    (*b)[1] = -C1 * y;
    (*b)[2] = C1 * z;
    (*b)[3] = -C1 * x;
    (*g)[1] = vec3<f32>(z0, -C1, z0);
    (*g)[2] = vec3<f32>(z0, z0, C1);
    (*g)[3] = vec3<f32>(-C1, z0, z0);
    if degree == 1u {
        return;
    }
    let xx = x * x;
    let yy = y * y;
    let zz = z * z;
    let xy = x * y;
    let yz = y * z;
    let xz = x * z;
    (*b)[4] = C2_0 * xy;
    (*b)[5] = C2_1 * yz;
    (*b)[6] = C2_2 * (2.0 * zz - xx - yy);
    (*b)[7] = C2_3 * xz;
    (*b)[8] = C2_4 * (xx - yy);
    (*g)[4] = vec3<f32>(C2_0 * y, C2_0 * x, z0);
    (*g)[5] = vec3<f32>(z0, C2_1 * z, C2_1 * y);
    (*g)[6] = vec3<f32>(-2.0 * C2_2 * x, -2.0 * C2_2 * y, 4.0 * C2_2 * z);
    (*g)[7] = vec3<f32>(C2_3 * z, z0, C2_3 * x);
    (*g)[8] = vec3<f32>(2.0 * C2_4 * x, -2.0 * C2_4 * y, z0);
    if degree == 2u {
        return;
    }
    (*b)[9] = C3_0 * y * (3.0 * xx - yy);
    (*b)[10] = C3_1 * xy * z;
    (*b)[11] = C3_2 * y * (4.0 * zz - xx - yy);
    (*b)[12] = C3_3 * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
    (*b)[13] = C3_4 * x * (4.0 * zz - xx - yy);
    (*b)[14] = C3_5 * z * (xx - yy);
    (*b)[15] = C3_6 * x * (xx - 3.0 * yy);
    (*g)[9] = vec3<f32>(6.0 * C3_0 * xy, C3_0 * (3.0 * xx - 3.0 * yy), z0);
    (*g)[10] = vec3<f32>(C3_1 * yz, C3_1 * xz, C3_1 * xy);
    (*g)[11] = vec3<f32>(-2.0 * C3_2 * xy, C3_2 * (4.0 * zz - xx - 3.0 * yy), 8.0 * C3_2 * yz);
    (*g)[12] = vec3<f32>(
        -6.0 * C3_3 * xz,
        -6.0 * C3_3 * yz,
        C3_3 * (6.0 * zz - 3.0 * xx - 3.0 * yy),
    );
    (*g)[13] = vec3<f32>(C3_4 * (4.0 * zz - 3.0 * xx - yy), -2.0 * C3_4 * xy, 8.0 * C3_4 * xz);
    (*g)[14] = vec3<f32>(2.0 * C3_5 * xz, -2.0 * C3_5 * yz, C3_5 * (xx - yy));
    (*g)[15] = vec3<f32>(C3_6 * (3.0 * xx - 3.0 * yy), -6.0 * C3_6 * xy, z0);
}

// `R^T v` for the camera rotation (a camera-space gradient in world axes).
fn world_from_camera(v: vec3<f32>) -> vec3<f32> {
    let r0 = cam.rot0.xyz;
    let r1 = cam.rot1.xyz;
    let r2 = cam.rot2.xyz;
    return vec3<f32>(
        r0.x * v.x + r1.x * v.y + r2.x * v.z,
        r0.y * v.x + r1.y * v.y + r2.y * v.z,
        r0.z * v.x + r1.z * v.y + r2.z * v.z,
    );
}

fn project_backward_surfel(i: u32) {
    let gbase = i * REC;
    let g_xy = vec2<f32>(summed[gbase], summed[gbase + 1u]);
    let g_conic = vec3<f32>(summed[gbase + 2u], summed[gbase + 3u], summed[gbase + 4u]);
    let g_opacity = summed[gbase + 5u];
    var g_feat: array<f32, 7>;
    for (var c = 0u; c < 7u; c++) {
        g_feat[c] = summed[gbase + 6u + c];
    }
    let g_xy_abs = vec2<f32>(summed[gbase + 13u], summed[gbase + 14u]);
    let obase = i * GRAD_STRIDE;
    let sx = 0.5 * f32(cam.width);
    let sy = 0.5 * f32(cam.height);
    out[obase + MEAN2D_AT] = g_xy.x * sx;
    out[obase + MEAN2D_AT + 1u] = g_xy.y * sy;
    out[obase + MEAN2D_ABS_AT] = g_xy_abs.x * sx;
    out[obase + MEAN2D_ABS_AT + 1u] = g_xy_abs.y * sy;

    // ---- forward intermediates (project.wgsl's `project_surfel`) ----
    let mean = vec3<f32>(means[3u * i], means[3u * i + 1u], means[3u * i + 2u]);
    var w: array<vec3<f32>, 3>;
    w[0] = cam.rot0.xyz;
    w[1] = cam.rot1.xyz;
    w[2] = cam.rot2.xyz;
    let p_c = vec3<f32>(
        dot3(w[0], mean) + cam.trans.x,
        dot3(w[1], mean) + cam.trans.y,
        dot3(w[2], mean) + cam.trans.z,
    );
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
    var rot: array<vec3<f32>, 3>;
    rot[0] = vec3<f32>(
        1.0 - 2.0 * (qy * qy + qz * qz),
        2.0 * (qx * qy - qw * qz),
        2.0 * (qx * qz + qw * qy),
    );
    rot[1] = vec3<f32>(
        2.0 * (qx * qy + qw * qz),
        1.0 - 2.0 * (qx * qx + qz * qz),
        2.0 * (qy * qz - qw * qx),
    );
    rot[2] = vec3<f32>(
        2.0 * (qx * qz - qw * qy),
        2.0 * (qy * qz + qw * qx),
        1.0 - 2.0 * (qx * qx + qy * qy),
    );
    let ls = vec3<f32>(log_scales[3u * i], log_scales[3u * i + 1u], log_scales[3u * i + 2u]);
    let scale = exp(ls);
    var m: array<vec3<f32>, 3>;
    for (var r = 0u; r < 3u; r++) {
        m[r] = rot[r] * scale;
    }
    var sigma: array<vec3<f32>, 3>;
    for (var r = 0u; r < 3u; r++) {
        sigma[r] = vec3<f32>(dot3(m[r], m[0]), dot3(m[r], m[1]), dot3(m[r], m[2]));
    }
    let z = p_c.z;
    let lim_x = 1.3 * cam.tan_x;
    let lim_y = 1.3 * cam.tan_y;
    let ratio_x = p_c.x / z;
    let ratio_y = p_c.y / z;
    let clamped_x = ratio_x > lim_x || ratio_x < -lim_x;
    let clamped_y = ratio_y > lim_y || ratio_y < -lim_y;
    let rx = select(ratio_x, select(-lim_x, lim_x, ratio_x > lim_x), clamped_x);
    let ry = select(ratio_y, select(-lim_y, lim_y, ratio_y > lim_y), clamped_y);
    let zero = 0.0;
    let j00 = cam.fx / z;
    let j02 = -cam.fx * rx / z;
    let j11 = cam.fy / z;
    let j12 = -cam.fy * ry / z;
    var t: array<vec3<f32>, 2>;
    t[0] = j00 * w[0] + zero * w[1] + j02 * w[2];
    t[1] = zero * w[0] + j11 * w[1] + j12 * w[2];
    var ts: array<vec3<f32>, 2>;
    for (var r = 0u; r < 2u; r++) {
        ts[r] = vec3<f32>(dot3(t[r], sigma[0]), dot3(t[r], sigma[1]), dot3(t[r], sigma[2]));
    }
    let cov = vec3<f32>(dot3(ts[0], t[0]) + cam.dilation, dot3(ts[0], t[1]), dot3(ts[1], t[1]) + cam.dilation);
    let det = cov.x * cov.z - cov.y * cov.y;
    var axis = 0u;
    if ls.y < ls.x {
        axis = 1u;
    }
    if ls.z < ls[axis] {
        axis = 2u;
    }
    let n_w = vec3<f32>(rot[0][axis], rot[1][axis], rot[2][axis]);
    let n0 = vec3<f32>(dot3(w[0], n_w), dot3(w[1], n_w), dot3(w[2], n_w));
    var sign = 1.0;
    if dot3(n0, p_c) > 0.0 {
        sign = -1.0;
    }
    let n_c = n0 * sign;
    let v = mean - cam.centre.xyz;
    let dir_len = sqrt(dot3(v, v));
    let dir = v / dir_len;
    let color_raw = sh_eval(i, dir, cam.degree) + vec3<f32>(0.5);

    // ---- backward (`backward_one`) ----
    var dp = vec3<f32>(0.0);
    // Colour: clamp at 0, SH, view direction.
    var d_color = vec3<f32>(g_feat[0], g_feat[1], g_feat[2]);
    for (var c = 0u; c < 3u; c++) {
        if color_raw[c] < 0.0 {
            d_color[c] = 0.0;
        }
    }
    var b: array<f32, SH_COEFFS>;
    var gb: array<vec3<f32>, SH_COEFFS>;
    sh_basis(cam.degree, dir, &b, &gb);
    let active_degree = min(cam.degree, MAX_SH_DEGREE);
    let n_coeffs = (active_degree + 1u) * (active_degree + 1u);
    var d_dir = vec3<f32>(0.0);
    for (var k = 0u; k < SH_COEFFS; k++) {
        let base = obase + SH_AT + 3u * k;
        if k >= n_coeffs {
            out[base] = 0.0;
            out[base + 1u] = 0.0;
            out[base + 2u] = 0.0;
            continue;
        }
        let coeff = sh_coeff(i, k);
        var cd = 0.0;
        for (var ch = 0u; ch < 3u; ch++) {
            out[base + ch] = b[k] * d_color[ch];
            cd = cd + coeff[ch] * d_color[ch];
        }
        d_dir = d_dir + cd * gb[k];
    }
    let dd = dot3(dir, d_dir);
    let dm = (d_dir - dir * dd) / dir_len;
    // Opacity.
    // Opacity: the splat's is o * compensation.
    let o = 1.0 / (1.0 + exp(-opacity_logits[i]));
    var compensation = 1.0;
    var det_raw = 0.0;
    if cam.compensate != 0u {
        det_raw = (cov.x - cam.dilation) * (cov.z - cam.dilation) - cov.y * cov.y;
        compensation = sqrt(max(det_raw, 0.0) / det);
    }
    out[obase + OPACITY_AT] = g_opacity * compensation * o * (1.0 - o);
    // Normal and plane distance: dist = -(n_c . p_c), n_c = sign W n_w.
    let d_dist = g_feat[6];
    let d_nc = vec3<f32>(g_feat[3], g_feat[4], g_feat[5]) - d_dist * p_c;
    dp = dp - d_dist * n_c;
    let d_nw = world_from_camera(d_nc) * sign;
    var d_rot: array<vec3<f32>, 3>;
    for (var r = 0u; r < 3u; r++) {
        d_rot[r] = vec3<f32>(0.0);
        d_rot[r][axis] = d_nw[r];
    }
    // Mean in pixels.
    let gx = g_xy.x;
    let gy = g_xy.y;
    dp.x = dp.x + gx * cam.fx / z;
    dp.y = dp.y + gy * cam.fy / z;
    dp.z = dp.z - (gx * cam.fx * p_c.x + gy * cam.fy * p_c.y) / (z * z);
    // Conic from the 2D covariance.
    let a = cov.x;
    let bb = cov.y;
    let c = cov.z;
    let det2 = det * det;
    let dca = g_conic.x;
    let dcb = g_conic.y;
    let dcc = g_conic.z;
    var da = dca * (-c * c / det2) + dcb * (bb * c / det2) + dcc * (-bb * bb / det2);
    var db = dca * (2.0 * bb * c / det2) + dcb * (-1.0 / det - 2.0 * bb * bb / det2)
        + dcc * (2.0 * a * bb / det2);
    var dc = dca * (-bb * bb / det2) + dcb * (a * bb / det2) + dcc * (-a * a / det2);
    if cam.compensate != 0u && compensation > 0.0 {
        // compensation^2 = det_raw / det with det_raw = (a - s)(c - s) - b^2, det = ac - b^2.
        let dil = cam.dilation;
        let d_sq = g_opacity * o / (2.0 * compensation);
        da = da + d_sq * ((c - dil) / det - det_raw * c / det2);
        db = db + d_sq * (2.0 * bb * (det_raw / det2 - 1.0 / det));
        dc = dc + d_sq * ((a - dil) / det - det_raw * a / det2);
    }
    // cov2 = T Sigma T^T: with G = [[da, db/2], [db/2, dc]], dT = 2 G T Sigma, dSigma = T^T G T.
    var gm: array<vec2<f32>, 2>;
    gm[0] = vec2<f32>(da, 0.5 * db);
    gm[1] = vec2<f32>(0.5 * db, dc);
    var gt: array<vec3<f32>, 2>;
    for (var r = 0u; r < 2u; r++) {
        gt[r] = gm[r].x * t[0] + gm[r].y * t[1];
    }
    var d_t: array<vec3<f32>, 2>;
    for (var r = 0u; r < 2u; r++) {
        for (var k = 0u; k < 3u; k++) {
            var s = 0.0;
            for (var l = 0u; l < 3u; l++) {
                s = s + gt[r][l] * sigma[l][k];
            }
            d_t[r][k] = 2.0 * s;
        }
    }
    var d_sigma: array<vec3<f32>, 3>;
    for (var r = 0u; r < 3u; r++) {
        d_sigma[r] = t[0][r] * gt[0] + t[1][r] * gt[1];
    }
    // T = J W -> dJ = dT W^T.
    var d_j: array<vec3<f32>, 2>;
    for (var r = 0u; r < 2u; r++) {
        d_j[r] = vec3<f32>(dot3(d_t[r], w[0]), dot3(d_t[r], w[1]), dot3(d_t[r], w[2]));
    }
    dp.z = dp.z - d_j[0].x * cam.fx / (z * z) - d_j[1].y * cam.fy / (z * z);
    // J02 = -fx rx / z with rx = x/z (free) or a clamped constant.
    if clamped_x {
        dp.z = dp.z + d_j[0].z * cam.fx * rx / (z * z);
    } else {
        dp.x = dp.x - d_j[0].z * cam.fx / (z * z);
        dp.z = dp.z + d_j[0].z * 2.0 * cam.fx * p_c.x / (z * z * z);
    }
    if clamped_y {
        dp.z = dp.z + d_j[1].z * cam.fy * ry / (z * z);
    } else {
        dp.y = dp.y - d_j[1].z * cam.fy / (z * z);
        dp.z = dp.z + d_j[1].z * 2.0 * cam.fy * p_c.y / (z * z * z);
    }
    // Sigma = M M^T (dSigma symmetric): dM = 2 dSigma M; M = R S.
    var d_ls = vec3<f32>(0.0);
    for (var r = 0u; r < 3u; r++) {
        for (var k = 0u; k < 3u; k++) {
            var s = 0.0;
            for (var l = 0u; l < 3u; l++) {
                s = s + d_sigma[r][l] * m[l][k];
            }
            let d_mrk = 2.0 * s;
            d_rot[r][k] = d_rot[r][k] + d_mrk * scale[k];
            d_ls[k] = d_ls[k] + d_mrk * rot[r][k] * scale[k];
        }
    }
    // `rotation_backward`: dL/d(unit quaternion), then through the normalisation.
    let d00 = d_rot[0].x;
    let d01 = d_rot[0].y;
    let d02 = d_rot[0].z;
    let d10 = d_rot[1].x;
    let d11 = d_rot[1].y;
    let d12 = d_rot[1].z;
    let d20 = d_rot[2].x;
    let d21 = d_rot[2].y;
    let d22 = d_rot[2].z;
    let dqw = 2.0 * (-qz * d01 + qy * d02 + qz * d10 - qx * d12 - qy * d20 + qx * d21);
    let dqx = 2.0 * (qy * d01 + qz * d02 + qy * d10 - qw * d12 + qz * d20 + qw * d21)
        - 4.0 * qx * (d11 + d22);
    let dqy = 2.0 * (qx * d01 + qw * d02 + qx * d10 + qz * d12 - qw * d20 + qz * d21)
        - 4.0 * qy * (d00 + d22);
    let dqz = 2.0 * (-qw * d01 + qx * d02 + qw * d10 + qy * d12 + qx * d20 + qy * d21)
        - 4.0 * qz * (d00 + d11);
    let d_qn = vec4<f32>(dqw, dqx, dqy, dqz);
    let qd = qn.x * d_qn.x + qn.y * d_qn.y + qn.z * d_qn.z + qn.w * d_qn.w;
    let d_quat = (d_qn - qn * qd) / q_len;
    let d_mean = dm + world_from_camera(dp);
    for (var k = 0u; k < 3u; k++) {
        out[obase + MEANS_AT + k] = d_mean[k];
        out[obase + LOG_SCALES_AT + k] = d_ls[k];
    }
    for (var k = 0u; k < 4u; k++) {
        out[obase + ROTATIONS_AT + k] = d_quat[k];
    }
}

@compute @workgroup_size(WG)
fn project_backward(
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let i = (wid.x + wid.y * nwg.x) * WG + lid.x;
    if i >= cam.count || radii[i] == 0u {
        return;
    }
    project_backward_surfel(i);
}
