// The SH colour of splat's projection as a function, shared by the SH kernel and the projection
// (prepended to both). It reads the module-scope `sh` array (3 SH_COEFFS f32 per surfel:
// coefficients x rgb, coefficient-major as `Surfels::sh`), which each including shader declares.
// The basis constants C0 .. C3_6 are splat's, from the constants header (crate::shader_constants).

fn sh_coeff(i: u32, k: u32) -> vec3<f32> {
    let base = (i * SH_COEFFS + k) * 3u;
    return vec3<f32>(sh[base], sh[base + 1u], sh[base + 2u]);
}

// `splat::sh::eval(degree, d, coeffs of surfel i)`: the raw colour before +0.5 and the clamp,
// summed in basis order with the CPU's constants, signs and association.
fn sh_eval(i: u32, d: vec3<f32>, degree: u32) -> vec3<f32> {
    let x = d.x;
    let y = d.y;
    let z = d.z;
    var c = C0 * sh_coeff(i, 0u);
    if degree >= 1u {
        c += (-C1 * y) * sh_coeff(i, 1u);
        c += (C1 * z) * sh_coeff(i, 2u);
        c += (-C1 * x) * sh_coeff(i, 3u);
    }
    if degree >= 2u {
        let xx = x * x;
        let yy = y * y;
        let zz = z * z;
        c += (C2_0 * (x * y)) * sh_coeff(i, 4u);
        c += (C2_1 * (y * z)) * sh_coeff(i, 5u);
        c += (C2_2 * (2.0 * zz - xx - yy)) * sh_coeff(i, 6u);
        c += (C2_3 * (x * z)) * sh_coeff(i, 7u);
        c += (C2_4 * (xx - yy)) * sh_coeff(i, 8u);
        if degree >= 3u {
            c += (C3_0 * y * (3.0 * xx - yy)) * sh_coeff(i, 9u);
            c += (C3_1 * (x * y) * z) * sh_coeff(i, 10u);
            c += (C3_2 * y * (4.0 * zz - xx - yy)) * sh_coeff(i, 11u);
            c += (C3_3 * z * (2.0 * zz - 3.0 * xx - 3.0 * yy)) * sh_coeff(i, 12u);
            c += (C3_4 * x * (4.0 * zz - xx - yy)) * sh_coeff(i, 13u);
            c += (C3_5 * z * (xx - yy)) * sh_coeff(i, 14u);
            c += (C3_6 * x * (xx - 3.0 * yy)) * sh_coeff(i, 15u);
        }
    }
    return c;
}
