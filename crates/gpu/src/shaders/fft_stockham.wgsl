// One pass of a mixed-radix (2, 3, 4, 5) Stockham autosort FFT along one axis of an R^3 complex
// grid (layout (i R + j) R + k), batched over the R^2 lines of that axis. Forward transform,
// exp(-2 pi i / R) convention, unnormalised.
//
// Pass with radix p after passes whose radices multiply to ns (Govindaraju et al. 2008): thread j
// of a line (0 <= j < R / p) reads elements j + r R / p, multiplies element r by the twiddle
// w_{ns p}^{r (j mod ns)}, does a radix-p DFT and writes element q to (j / ns) ns p + (j mod ns)
// + q ns. After the last pass the line is in natural order; passes ping-pong between two buffers.
// Twiddles come from a host table exp(-2 pi i m / R) computed in f64, indexed by
// m = r (j mod ns) R / (ns p) < R.
//
// Threads are ordered so that neighbours touch neighbouring addresses: along the contiguous axis
// (stride 1) a line's butterflies are adjacent; along strided axes neighbouring lines are.

struct Params {
    // Transform length R.
    n: u32,
    radix: u32,
    // Product of the radices of the earlier passes.
    ns: u32,
    // Element stride of the axis: 1, R or R^2.
    stride: u32,
    // Lines per grid: R^2.
    lines: u32,
    // Butterflies per pass: R^2 R / radix.
    count: u32,
    // R / (ns radix): twiddle index step.
    tw_step: u32,
    // 1 when stride == 1.
    contiguous: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> twiddle: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read> src: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> dst: array<vec2<f32>>;

fn cmul(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x);
}

// -i z
fn mul_neg_i(z: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(z.y, -z.x);
}

@compute @workgroup_size(WG)
fn fft_pass(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = (wid.x + wid.y * nwg.x) * WG + lid;
    if t >= params.count {
        return;
    }
    let p = params.radix;
    let m = params.n / p;
    var line: u32;
    var j: u32;
    if params.contiguous == 1u {
        line = t / m;
        j = t % m;
    } else {
        j = t / params.lines;
        line = t % params.lines;
    }
    let s = params.stride;
    let base = (line / s) * s * params.n + line % s;
    let k = j % params.ns;

    var v: array<vec2<f32>, 5>;
    for (var r = 0u; r < p; r++) {
        var x = src[base + (j + r * m) * s];
        if r > 0u && k > 0u {
            x = cmul(x, twiddle[r * k * params.tw_step]);
        }
        v[r] = x;
    }

    var y: array<vec2<f32>, 5>;
    if p == 2u {
        y[0] = v[0] + v[1];
        y[1] = v[0] - v[1];
    } else if p == 4u {
        let t0 = v[0] + v[2];
        let t1 = v[0] - v[2];
        let t2 = v[1] + v[3];
        let t3 = mul_neg_i(v[1] - v[3]);
        y[0] = t0 + t2;
        y[1] = t1 + t3;
        y[2] = t0 - t2;
        y[3] = t1 - t3;
    } else if p == 3u {
        // w = exp(-2 pi i / 3) = -1/2 - i sqrt(3)/2.
        let sum = v[1] + v[2];
        let u = v[0] - 0.5 * sum;
        let d = 0.8660254037844386 * mul_neg_i(v[1] - v[2]);
        y[0] = v[0] + sum;
        y[1] = u + d;
        y[2] = u - d;
    } else {
        // Radix 5 with c_q = cos(2 pi q / 5), s_q = sin(2 pi q / 5).
        let c1 = 0.30901699437494745;
        let c2 = -0.8090169943749475;
        let s1 = 0.9510565162951535;
        let s2 = 0.5877852522924731;
        let b1 = v[1] + v[4];
        let b2 = v[2] + v[3];
        let d1 = v[1] - v[4];
        let d2 = v[2] - v[3];
        let e1 = v[0] + c1 * b1 + c2 * b2;
        let e2 = v[0] + c2 * b1 + c1 * b2;
        let f1 = mul_neg_i(s1 * d1 + s2 * d2);
        let f2 = mul_neg_i(s2 * d1 - s1 * d2);
        y[0] = v[0] + b1 + b2;
        y[1] = e1 + f1;
        y[4] = e1 - f1;
        y[2] = e2 + f2;
        y[3] = e2 - f2;
    }

    let out = (j / params.ns) * params.ns * p + k;
    for (var q = 0u; q < p; q++) {
        dst[base + (out + q * params.ns) * s] = y[q];
    }
}
