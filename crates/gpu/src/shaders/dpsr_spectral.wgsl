// DPSR step 2, the spectral multiply on the full complex spectrum V^_d of one channel:
// acc (+)= conj(m_d V^_d), m_d = -i omega_d G / ((-|omega|^2 + 1e-6) R^3), m(0) = 0, with the
// CPU's f32 arithmetic (`mesh::dpsr::Operator::kernel * omega`). The conjugate is stored so the
// inverse transform can be run as a forward one: Re(ifft(X)) = Re(fft(conj X)) / N, and the
// 1 / N is already in m_d.
//
// The CPU uses rfftn / irfftn, whose inverse keeps only the real part of the DC and Nyquist bins
// of axis 2 after the inverse along axes 0 and 1. On the full spectrum that is equivalent to an
// effective integer frequency e_d per bin (checked against numpy): the signed fftfreq, except
//   axis 2 at its Nyquist index R/2:       0;
//   axes 0, 1 at their Nyquist index R/2:  0 if k2 is 0 or R/2, -R/2 if 0 < k2 < R/2, +R/2 above.
// With it the spectrum is Hermitian and the imaginary part of the inverse vanishes.

struct Params {
    res: u32,
    channel: u32,
    // 0: acc = value, 1: acc += value.
    accumulate: u32,
    n_nodes: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
// Per index along an axis: (signed fftfreq, Gaussian factor).
@group(0) @binding(1) var<storage, read> tables: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read> spec: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> acc: array<vec2<f32>>;

// TAU (2 pi) and LAPLACIAN_EPS come from the constants header (mesh::dpsr's regulariser).

@compute @workgroup_size(WG)
fn multiply(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let n = (wid.x + wid.y * nwg.x) * WG + lid;
    if n >= params.n_nodes {
        return;
    }
    let r = params.res;
    let idx = vec3<u32>(n / (r * r), (n / r) % r, n % r);
    var value = vec2<f32>(0.0, 0.0);
    if n != 0u {
        let ti = tables[idx.x];
        let tj = tables[idx.y];
        let tk = tables[idx.z];
        let k2 = ti.x * ti.x + tj.x * tj.x + tk.x * tk.x;
        let g = ti.y * tj.y * tk.y;
        let cube = f32(r * r * r);
        let kernel = g / ((-(TAU * TAU) * k2 + LAPLACIAN_EPS) * cube);
        let half = r / 2u;
        let even = (r % 2u) == 0u;
        let d = params.channel;
        var e = tables[idx[d]].x;
        if even && idx[d] == half {
            if d == 2u || idx.z == 0u || idx.z == half {
                e = 0.0;
            } else if idx.z < half {
                e = -f32(half);
            } else {
                e = f32(half);
            }
        }
        let s = kernel * (TAU * e);
        let v = spec[n];
        // (-i s)(a + i b) = s b - i s a, conjugated.
        value = vec2<f32>(s * v.y, s * v.x);
    }
    if params.accumulate == 1u {
        acc[n] = acc[n] + value;
    } else {
        acc[n] = value;
    }
}
