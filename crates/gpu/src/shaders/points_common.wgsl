// Shared by points_classify.wgsl, points_emit.wgsl and points_backward.wgsl (crates/gpu/src/points.rs):
// the uniform, the per-surfel record written by `classify`, the scratch layout, and the CPU's
// rotation algebra of mesh::points (unit_quat, column, column_jacobian, column_backward), written
// out term by term in the CPU's evaluation order so the f32 results agree to rounding.
// Included after workgroup_sum.wgsl (WG, red, linear_index, workgroup_index, reduce_sum).

struct Params {
    // Surfels.
    count: u32,
    // MODE_PAPER or MODE_CENTRE.
    mode: u32,
    // Workgroups of a per-surfel dispatch (= partials of each reduction).
    n_partials: u32,
    // Surfels with opacity <= min_opacity are skipped (the host refuses negative values, so a kept
    // opacity is > 0).
    min_opacity: f32,
    // UnitCube: p' = clamp((x - centre) * cube_scale + 0.5, clamp_lo, clamp_hi), all as the CPU's
    // f32 constants (cst::<f32> of the f64 values).
    clamp_lo: f32,
    clamp_hi: f32,
    cube_scale: f32,
    centre_x: f32,
    centre_y: f32,
    centre_z: f32,
}

// The constants header (crate::points) gives MODE_PAPER and MODE_CENTRE, NONE ("no surfel":
// the argmax when nothing is kept), REC (u32 words per surfel record, laid out here) and the
// scratch header's words S_* the host reads back.

// The per-surfel record (u32 words, floats as bits so integers never pass through an f32 lane):
// everything the emit and the backward need, computed once, so the backward sees exactly the
// forward's values (and the surfel buffers may change between the two, e.g. an Adam step).
const REC_MEAN: u32 = 0u; // 3 f32
const REC_QUAT: u32 = 3u; // 4 f32: the unit quaternion (w, x, y, z), identity for a degenerate one
const REC_NORM: u32 = 7u; // f32: its norm (1 for the identity fallback), divides column_backward
const REC_ALPHA: u32 = 8u; // f32: sigmoid(logit)
const REC_SIGN: u32 = 9u; // f32: the normal sign
const REC_TANGENT_SCALES: u32 = 10u; // 2 f32: exp(log-scale) of the two tangent axes
const REC_NORMAL_AXIS: u32 = 12u; // u32: smallest log-scale, first on ties
const REC_COUNT: u32 = 13u; // u32: points of this surfel, 0 when skipped

// The scratch buffer (u32 words): a header of S_HEADER words, then the partials of each
// reduction. Header words:
//   S_MAX:        f32: max opacity over kept surfels (0 when none)
//   S_ARG:        u32: its surfel, the first on ties (NONE when none)
//   S_TOTAL:      u32: points (copied from the scan's total by the host encoder)
//   S_CROSS:      f32: CentreOnly backward, sum over points of gw alpha / max^2
//   S_SUMS:       3 f32: per-channel sum of |vector| (the DPSR scatter's scale)
//   S_NON_FINITE: u32: points whose vector is not finite

// Max partials: (value bits, surfel) per workgroup.
fn max_partial_at(g: u32) -> u32 {
    return S_HEADER + 2u * g;
}

// Vector-sum partials: (|vx|, |vy|, |vz|, non-finite count) per workgroup.
fn sum_partial_at(g: u32) -> u32 {
    return S_HEADER + 2u * params.n_partials + 4u * g;
}

// Cross-term partials: one f32 per workgroup.
fn cross_partial_at(g: u32) -> u32 {
    return S_HEADER + 6u * params.n_partials + g;
}

// Exponent all ones: inf or NaN. A bit test, because WGSL has no isnan / isinf.
fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

// Tangent axes of normal axis n, in increasing order (mesh::points::axes).
fn tangent_axes(n: u32) -> vec2<u32> {
    if n == 0u {
        return vec2<u32>(1u, 2u);
    }
    if n == 1u {
        return vec2<u32>(0u, 2u);
    }
    return vec2<u32>(0u, 1u);
}

// Column a of the rotation of unit quaternion u = (w, x, y, z) (mesh::points::column).
fn column(u: vec4<f32>, a: u32) -> vec3<f32> {
    let w = u.x;
    let x = u.y;
    let y = u.z;
    let z = u.w;
    if a == 0u {
        return vec3<f32>(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y));
    }
    if a == 1u {
        return vec3<f32>(2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x));
    }
    return vec3<f32>(2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y));
}

// d column_a / d (w, x, y, z) of a unit quaternion, one vector per quaternion component
// (mesh::points::column_jacobian).
fn column_jacobian(u: vec4<f32>, a: u32) -> array<vec3<f32>, 4> {
    let w = u.x;
    let x = u.y;
    let y = u.z;
    let z = u.w;
    if a == 0u {
        return array<vec3<f32>, 4>(
            vec3<f32>(0.0, 2.0 * z, -2.0 * y),
            vec3<f32>(0.0, 2.0 * y, 2.0 * z),
            vec3<f32>(-4.0 * y, 2.0 * x, -2.0 * w),
            vec3<f32>(-4.0 * z, 2.0 * w, 2.0 * x),
        );
    }
    if a == 1u {
        return array<vec3<f32>, 4>(
            vec3<f32>(-2.0 * z, 0.0, 2.0 * x),
            vec3<f32>(2.0 * y, -4.0 * x, 2.0 * w),
            vec3<f32>(2.0 * x, 0.0, 2.0 * z),
            vec3<f32>(-2.0 * w, -4.0 * z, 2.0 * y),
        );
    }
    return array<vec3<f32>, 4>(
        vec3<f32>(2.0 * y, -2.0 * x, 0.0),
        vec3<f32>(2.0 * z, -2.0 * w, -4.0 * x),
        vec3<f32>(2.0 * w, 2.0 * z, -4.0 * y),
        vec3<f32>(2.0 * x, 2.0 * y, 0.0),
    );
}

// The gradient of g . column_a w.r.t. the unnormalised quaternion of unit u and norm n
// (mesh::points::column_backward, returned instead of added): the unit-quaternion gradient with
// its radial part removed, over n.
fn column_backward(u: vec4<f32>, n: f32, a: u32, g: vec3<f32>) -> vec4<f32> {
    // A var: WGSL indexes array values only by constants.
    var jac = column_jacobian(u, a);
    var gu: vec4<f32>;
    for (var m = 0u; m < 4u; m++) {
        let d = jac[m];
        gu[m] = d.x * g.x + d.y * g.y + d.z * g.z;
    }
    let dot_u = gu.x * u.x + gu.y * u.y + gu.z * u.z + gu.w * u.w;
    return (gu - u * dot_u) / n;
}

fn rec_f32(i: u32, k: u32) -> f32 {
    return bitcast<f32>(records[REC * i + k]);
}

fn rec_vec3(i: u32, k: u32) -> vec3<f32> {
    return vec3<f32>(rec_f32(i, k), rec_f32(i, k + 1u), rec_f32(i, k + 2u));
}

fn rec_quat(i: u32) -> vec4<f32> {
    return vec4<f32>(
        rec_f32(i, REC_QUAT),
        rec_f32(i, REC_QUAT + 1u),
        rec_f32(i, REC_QUAT + 2u),
        rec_f32(i, REC_QUAT + 3u),
    );
}

// The weight of offset k of a surfel of opacity alpha (mesh::points::sample_points): CentreOnly
// alpha / max; Paper alpha at the centre, 0.5 alpha at the 4 tangent offsets.
fn point_weight(alpha: f32, k: u32, max_alpha: f32) -> f32 {
    if params.mode == MODE_CENTRE {
        return alpha / max_alpha;
    }
    if k == 0u {
        return alpha;
    }
    return alpha * 0.5;
}

// Tangent offset k in 1..=4: (tangent slot m, factor c) with k = 1 + 2 m + side, c = +2 or -2.
fn offset_slot(k: u32) -> u32 {
    return (k - 1u) / 2u;
}

fn offset_factor(k: u32) -> f32 {
    return select(-2.0, 2.0, (k - 1u) % 2u == 0u);
}
