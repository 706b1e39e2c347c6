//! The compositing kernels of f32 vectorised over pixels: one splat against a row of the tile
//! ([`TILE`] pixels: one AVX-512 vector, two AVX2 vectors, four NEON vectors, or sixteen scalars
//! at the baseline) at a time, written with `pulp`'s vector types so the instructions are ours,
//! not the auto-vectoriser's. Left to LLVM, the per-pixel branches of the reference loops became
//! masked loads and stores (`vmaskmovps`), microcoded on AMD cores: there the AVX2 build ran
//! slower than the SSE2 one. Here every branch is a select and every store unconditional.
//!
//! Each pixel sees exactly the operations of the reference loops in `composite.rs`, in the same
//! order (Rust never fuses a multiply and an add, and pulp's `mul` and `add` are separate
//! instructions), so the forward's images are bit-identical to them on every instruction set;
//! the backward's per-splat sums over pixels are kept per lane and reduced pairwise at the end of
//! the splat, which changes their rounding against the reference (never their terms) but not
//! between instruction sets. Rows with no pixel in play are skipped, and so is the splat once the
//! tile has no pixel left. The bodies are `#[inline(always)]`: [`simd::run_at`] builds them
//! inside a function compiled for the CPU's instruction set.
//!
//! [`simd::run_at`]: crate::simd::run_at

use super::{
    clip, column_coords, span_bits, IsectGrad, Replay, Splat, TileOut, ALPHA_MAX, ALPHA_MIN, FEAT,
    TILE, TILE_PIXELS, T_MIN,
};
use pulp::Simd;

/// Bit `l` of a row mask in lane `l`: rows of a mask become vector masks by one `and`.
const LANE_BITS: [u32; TILE] = {
    let mut bits = [0u32; TILE];
    let mut l = 0;
    while l < TILE {
        bits[l] = 1 << l;
        l += 1;
    }
    bits
};

/// The vectors of a row of the tile.
#[inline(always)]
fn row<S: Simd>(r: &[f32; TILE]) -> &[S::f32s] {
    S::as_simd_f32s(r).0
}

#[inline(always)]
fn row_mut<S: Simd>(r: &mut [f32; TILE]) -> &mut [S::f32s] {
    S::as_mut_simd_f32s(r).0
}

#[inline(always)]
fn row_u32_mut<S: Simd>(r: &mut [u32; TILE]) -> &mut [S::u32s] {
    S::as_mut_simd_u32s(r).0
}

/// A zero the optimiser cannot see, or-ed into the old value of every select that is stored
/// back where it was loaded from: LLVM folds `store(select(m, new, load p), p)` into a masked
/// store (`vmaskmovps`), microcoded on AMD cores (where it made the AVX2 lanes slower than
/// SSE2), and an `or` with an opaque zero (one cheap instruction) keeps the blend and a plain
/// store.
#[derive(Clone, Copy)]
struct Keep<S: Simd>(S::u32s);

impl<S: Simd> Keep<S> {
    #[inline(always)]
    fn new(simd: S) -> Self {
        Keep(simd.splat_u32s(std::hint::black_box(0)))
    }

    #[inline(always)]
    fn f32s(self, simd: S, old: S::f32s) -> S::f32s {
        simd.transmute_f32s_u32s(simd.or_u32s(simd.transmute_u32s_f32s(old), self.0))
    }

    #[inline(always)]
    fn u32s(self, simd: S, old: S::u32s) -> S::u32s {
        simd.or_u32s(old, self.0)
    }
}

/// The bitwise or of a vector's lanes.
#[inline(always)]
fn or_lanes<S: Simd>(v: S::u32s) -> u32 {
    let mut lanes = [0u32; TILE];
    row_u32_mut::<S>(&mut lanes)[0] = v;
    or_stored::<S>(&lanes)
}

/// The bitwise or of the lanes of the vector stored at the start of `row`.
#[inline(always)]
fn or_stored<S: Simd>(row: &[u32; TILE]) -> u32 {
    row[..S::F32_LANES].iter().fold(0, |a, &b| a | b)
}

/// The sum of a vector's lanes (counts: exact).
#[inline(always)]
fn sum_lanes<S: Simd>(v: S::u32s) -> u32 {
    let mut lanes = [0u32; TILE];
    row_u32_mut::<S>(&mut lanes)[0] = v;
    lanes.iter().sum()
}

/// `a x + b` (two roundings; closures would not inherit the vector instruction set, so helpers
/// like this one are functions).
#[inline(always)]
fn linear<S: Simd>(simd: S, a: f32, x: S::f32s, b: f32) -> S::f32s {
    simd.add_f32s(simd.mul_f32s(simd.splat_f32s(a), x), simd.splat_f32s(b))
}

/// `crate::exp_f32` on a vector, operation for operation (so bit for bit).
#[inline(always)]
fn exp<S: Simd>(simd: S, x: S::f32s) -> S::f32s {
    const SHIFT: f32 = 12_582_912.0;
    // `f32::clamp`: NaN stays NaN.
    let x = simd.select_f32s(
        simd.less_than_f32s(x, simd.splat_f32s(-87.0)),
        simd.splat_f32s(-87.0),
        x,
    );
    let x = simd.select_f32s(
        simd.greater_than_f32s(x, simd.splat_f32s(88.0)),
        simd.splat_f32s(88.0),
        x,
    );
    let k = simd.add_f32s(
        simd.mul_f32s(x, simd.splat_f32s(std::f32::consts::LOG2_E)),
        simd.splat_f32s(SHIFT),
    );
    let n = simd.sub_f32s(k, simd.splat_f32s(SHIFT));
    let r = simd.sub_f32s(
        simd.sub_f32s(x, simd.mul_f32s(n, simd.splat_f32s(0.693_359_4))),
        simd.mul_f32s(n, simd.splat_f32s(-2.121_944_4e-4)),
    );
    let r2 = simd.mul_f32s(r, r);
    let q0 = linear(simd, 0.166_666_66, r, 0.5);
    let q1 = linear(simd, 8.333_452e-3, r, 4.166_579_6e-2);
    let q2 = linear(simd, 1.987_569_1e-4, r, 1.398_199_9e-3);
    let p = simd.add_f32s(
        simd.add_f32s(q0, simd.mul_f32s(q1, r2)),
        simd.mul_f32s(q2, simd.mul_f32s(r2, r2)),
    );
    let y = simd.add_f32s(simd.add_f32s(simd.mul_f32s(p, r2), r), simd.splat_f32s(1.0));
    let n_bits = simd.sub_u32s(
        simd.transmute_u32s_f32s(k),
        simd.splat_u32s(SHIFT.to_bits()),
    );
    let scaled = simd.wrapping_dyn_shl_u32s(n_bits, simd.splat_u32s(23));
    simd.transmute_f32s_u32s(simd.add_u32s(simd.transmute_u32s_f32s(y), scaled))
}

/// One splat's values at the pixels of one row vector.
struct PixelAlpha<S: Simd> {
    /// Centre minus pixel x.
    dx: S::f32s,
    gauss: S::f32s,
    /// `opacity * gauss` (before the 0.99 clamp).
    oa: S::f32s,
    alpha: S::f32s,
    /// The lanes the reference composites: in `mask`, `power <= 0`, `alpha >= 1/255`.
    ok: S::m32s,
}

/// The splat's alpha at the pixels of row vector `v` (columns `xs`, mask bits `lane_bits`);
/// `c2dydy` is the row's `conic[2] dy dy`, a scalar as in the reference.
#[inline(always)]
fn pixel_alpha<S: Simd>(
    simd: S,
    s: &Splat<f32>,
    mask: S::u32s,
    lane_bits: S::u32s,
    dy: f32,
    c2dydy: f32,
    xs: S::f32s,
) -> PixelAlpha<S> {
    let dx = simd.sub_f32s(simd.splat_f32s(s.xy[0]), xs);
    // `eval_power`: -0.5 (a dx dx + c dy dy) - b dx dy.
    let quad = simd.add_f32s(
        simd.mul_f32s(simd.mul_f32s(simd.splat_f32s(s.conic[0]), dx), dx),
        simd.splat_f32s(c2dydy),
    );
    let power = simd.sub_f32s(
        simd.mul_f32s(simd.splat_f32s(-0.5), quad),
        simd.mul_f32s(
            simd.mul_f32s(simd.splat_f32s(s.conic[1]), dx),
            simd.splat_f32s(dy),
        ),
    );
    let gauss = exp(simd, power);
    let oa = simd.mul_f32s(simd.splat_f32s(s.opacity), gauss);
    let amax = simd.splat_f32s(ALPHA_MAX as f32);
    // `f32::min`: a NaN `oa` gives 0.99, as in the reference.
    let alpha = simd.select_f32s(simd.less_than_f32s(oa, amax), oa, amax);
    let in_mask =
        simd.not_m32s(simd.equal_u32s(simd.and_u32s(mask, lane_bits), simd.splat_u32s(0)));
    // Negated comparisons keep a NaN lane exactly as the reference keeps it.
    let kept = simd.and_m32s(
        simd.not_m32s(simd.greater_than_f32s(power, simd.splat_f32s(0.0))),
        simd.not_m32s(simd.less_than_f32s(alpha, simd.splat_f32s(ALPHA_MIN as f32))),
    );
    PixelAlpha {
        dx,
        gauss,
        oa,
        alpha,
        ok: simd.and_m32s(in_mask, kept),
    }
}

/// Pairwise sum of a row of lanes in a fixed tree (`w[i] += w[i + n]` for n = 8, 4, 2, 1), the
/// steps across vectors as vector adds and the rest in lanes: the same bits on every
/// instruction set.
#[inline(always)]
fn lane_sum<S: Simd>(simd: S, v: &[f32; TILE]) -> f32 {
    let mut w = *v;
    let vs = row_mut::<S>(&mut w);
    let mut n = vs.len();
    while n > 1 {
        n /= 2;
        for i in 0..n {
            vs[i] = simd.add_f32s(vs[i], vs[i + n]);
        }
    }
    let mut n = S::F32_LANES;
    while n > 1 {
        n /= 2;
        for i in 0..n {
            w[i] += w[i + n];
        }
    }
    w[0]
}

/// The row vectors a splat's columns `[x0, x1)` (tile-local) fall in.
#[inline(always)]
fn vectors<S: Simd>(x0: usize, x1: usize) -> std::ops::Range<usize> {
    x0 / S::F32_LANES..x1.div_ceil(S::F32_LANES)
}

/// [`forward_tile`] as a kernel for [`crate::simd::run_at`].
pub(super) struct Forward<'a, 'o>(pub &'a [Splat<f32>], pub [usize; 4], pub TileOut<'o, f32>);

impl pulp::WithSimd for Forward<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        forward_tile(simd, self.0, self.1, self.2)
    }
}

/// [`backward_tile`] as a kernel for [`crate::simd::run_at`].
pub(super) struct Backward<'a>(
    pub &'a Replay<f32>,
    pub [usize; 4],
    pub &'a [Splat<f32>],
    pub &'a mut [IsectGrad<f32>],
);

impl pulp::WithSimd for Backward<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        backward_tile(simd, self.0, self.1, self.2, self.3)
    }
}

/// The forward of one tile; the same outputs as `composite::forward_tile`.
#[inline(always)]
fn forward_tile<S: Simd>(simd: S, splats: &[Splat<f32>], b: [usize; 4], out: TileOut<'_, f32>) {
    let (w, h) = (b[1] - b[0], b[3] - b[2]);
    let mut live_bits = [0u32; TILE];
    for bits in &mut live_bits[..h] {
        *bits = span_bits(0, w);
    }
    let mut live = (w * h) as u32;
    let mut tf = [[1.0f32; TILE]; TILE];
    let mut last = [[0u32; TILE]; TILE];
    let mut median = [[0u32; TILE]; TILE];
    let mut acc = [[[0.0f32; TILE]; TILE]; FEAT];
    // Per row, the lane bits of the pixels the current splat terminated (first vector only).
    let mut ended = [[0u32; TILE]; TILE];
    let xs_row = column_coords::<f32>(b[0]);
    let xs = row::<S>(&xs_row);
    let lane_bits = S::as_simd_u32s(&LANE_BITS).0;
    let keep = Keep::new(simd);
    let (zero_u, one_u) = (simd.splat_u32s(0), simd.splat_u32s(1));
    let zero_f = simd.splat_f32s(0.0);
    for (k, s) in splats.iter().enumerate() {
        if live == 0 {
            break;
        }
        let Some(r) = clip(s.bbox, b) else { continue };
        let span = span_bits(r[0] - b[0], r[1] - b[0]);
        let columns = vectors::<S>(r[0] - b[0], r[1] - b[0]);
        let tag = simd.splat_u32s(k as u32 + 1);
        let mut sf = [simd.splat_f32s(0.0); FEAT];
        for (v, &f) in sf.iter_mut().zip(&s.feat) {
            *v = simd.splat_f32s(f);
        }
        let mut seen = zero_u;
        let mut any_ended = zero_u;
        for y in r[2]..r[3] {
            let ly = y - b[2];
            let mask = live_bits[ly] & span;
            if mask == 0 {
                continue;
            }
            let maskv = simd.splat_u32s(mask);
            let dy = s.xy[1] - y as f32;
            let c2dydy = s.conic[2] * dy * dy;
            let mut row_ended = zero_u;
            for v in columns.clone() {
                let px = pixel_alpha(simd, s, maskv, lane_bits[v], dy, c2dydy, xs[v]);
                let t = row::<S>(&tf[ly])[v];
                let test_t = simd.mul_f32s(t, simd.sub_f32s(simd.splat_f32s(1.0), px.alpha));
                let end = simd.and_m32s(
                    px.ok,
                    simd.less_than_f32s(test_t, simd.splat_f32s(T_MIN as f32)),
                );
                let hit = simd.and_m32s(px.ok, simd.not_m32s(end));
                // The weight is 0 off the hit lanes, so their features gain `f * 0 = ±0`: the
                // same bits, as a blend only ever adds to a feature it has already made
                // nonzero or +0 (never -0), and one select instead of one per channel.
                let wgt = simd.select_f32s(hit, simd.mul_f32s(px.alpha, t), zero_f);
                for (ch, f) in sf.iter().enumerate() {
                    let a = &mut row_mut::<S>(&mut acc[ch][ly])[v];
                    *a = simd.add_f32s(*a, simd.mul_f32s(*f, wgt));
                }
                let hit_above = simd.and_m32s(hit, simd.greater_than_f32s(t, simd.splat_f32s(0.5)));
                seen = simd.add_u32s(seen, simd.select_u32s(hit_above, one_u, zero_u));
                let crossed = simd.and_m32s(
                    hit_above,
                    simd.less_than_or_equal_f32s(test_t, simd.splat_f32s(0.5)),
                );
                let m = &mut row_u32_mut::<S>(&mut median[ly])[v];
                *m = simd.select_u32s(crossed, tag, keep.u32s(simd, *m));
                let l = &mut row_u32_mut::<S>(&mut last[ly])[v];
                *l = simd.select_u32s(hit, tag, keep.u32s(simd, *l));
                row_mut::<S>(&mut tf[ly])[v] = simd.select_f32s(hit, test_t, keep.f32s(simd, t));
                row_ended = simd.or_u32s(row_ended, simd.select_u32s(end, lane_bits[v], zero_u));
            }
            row_u32_mut::<S>(&mut ended[ly])[0] = row_ended;
            any_ended = simd.or_u32s(any_ended, row_ended);
        }
        // Pixels terminate once each, so this is rare: the rows' bits are gathered only then.
        if or_lanes::<S>(any_ended) != 0 {
            for y in r[2]..r[3] {
                let ly = y - b[2];
                if live_bits[ly] & span == 0 {
                    continue;
                }
                let bits = or_stored::<S>(&ended[ly]);
                live_bits[ly] &= !bits;
                live -= bits.count_ones();
            }
        }
        out.observe[k] += sum_lanes::<S>(seen);
    }
    for p in 0..TILE_PIXELS {
        let (ly, lx) = (p / TILE, p % TILE);
        out.t_final[p] = tf[ly][lx];
        out.last[p] = last[ly][lx];
        out.median[p] = median[ly][lx];
        for ch in 0..FEAT {
            out.feat[p][ch] = acc[ch][ly][lx];
        }
    }
}

/// Per-lane sums of one splat's gradient over the rows it covers.
struct LaneGrad {
    xy: [[f32; TILE]; 2],
    xy_abs: [[f32; TILE]; 2],
    conic: [[f32; TILE]; 3],
    opacity: [f32; TILE],
    feat: [[f32; TILE]; FEAT],
}

impl LaneGrad {
    #[inline(always)]
    fn zero() -> Self {
        let z = [0.0; TILE];
        LaneGrad {
            xy: [z; 2],
            xy_abs: [z; 2],
            conic: [z; 3],
            opacity: z,
            feat: [z; FEAT],
        }
    }

    #[inline(always)]
    fn reduce<S: Simd>(&self, simd: S) -> IsectGrad<f32> {
        let mut g = IsectGrad {
            opacity: lane_sum(simd, &self.opacity),
            ..IsectGrad::default()
        };
        for k in 0..2 {
            g.xy[k] = lane_sum(simd, &self.xy[k]);
            g.xy_abs[k] = lane_sum(simd, &self.xy_abs[k]);
        }
        for k in 0..3 {
            g.conic[k] = lane_sum(simd, &self.conic[k]);
        }
        for k in 0..FEAT {
            g.feat[k] = lane_sum(simd, &self.feat[k]);
        }
        g
    }
}

/// `acc[v] += x`.
#[inline(always)]
fn add_to<S: Simd>(simd: S, acc: &mut [f32; TILE], v: usize, x: S::f32s) {
    let a = &mut row_mut::<S>(acc)[v];
    *a = simd.add_f32s(*a, x);
}

/// The backward of one tile; the same gradients as `composite::backward_tile` up to the order
/// of the sums over pixels.
#[inline(always)]
fn backward_tile<S: Simd>(
    simd: S,
    px: &Replay<f32>,
    b: [usize; 4],
    splats: &[Splat<f32>],
    out: &mut [IsectGrad<f32>],
) {
    let mut rec = [[[0.0f32; TILE]; TILE]; FEAT];
    let mut tcur = px.tfin;
    let mut joined = 0;
    let mut active_bits = [0u32; TILE];
    let xs_row = column_coords::<f32>(b[0]);
    let xs = row::<S>(&xs_row);
    let lane_bits = S::as_simd_u32s(&LANE_BITS).0;
    let keep = Keep::new(simd);
    let zero_f = simd.splat_f32s(0.0);
    for k in (0..px.max_last() as usize).rev() {
        let s = &splats[k];
        px.join(k as u32, &mut joined, &mut active_bits);
        let Some(r) = clip(s.bbox, b) else {
            out[k] = IsectGrad::default();
            continue;
        };
        let span = span_bits(r[0] - b[0], r[1] - b[0]);
        let columns = vectors::<S>(r[0] - b[0], r[1] - b[0]);
        let mut sf = [simd.splat_f32s(0.0); FEAT];
        for (v, &f) in sf.iter_mut().zip(&s.feat) {
            *v = simd.splat_f32s(f);
        }
        let (conic0, conic1) = (simd.splat_f32s(s.conic[0]), simd.splat_f32s(s.conic[1]));
        let mut acc = LaneGrad::zero();
        let mut touched = false;
        for y in r[2]..r[3] {
            let ly = y - b[2];
            let mask = active_bits[ly] & span;
            if mask == 0 {
                continue;
            }
            touched = true;
            let maskv = simd.splat_u32s(mask);
            let dy = s.xy[1] - y as f32;
            let c2dydy = s.conic[2] * dy * dy;
            // Row constants, the same products the reference forms per pixel.
            let (c1dy, c2dy, half_dydy) = (s.conic[1] * dy, s.conic[2] * dy, 0.5 * dy * dy);
            for v in columns.clone() {
                let pa = pixel_alpha(simd, s, maskv, lane_bits[v], dy, c2dydy, xs[v]);
                let (dx, alpha, on) = (pa.dx, pa.alpha, pa.ok);
                let free = simd.and_m32s(
                    on,
                    simd.less_than_f32s(pa.oa, simd.splat_f32s(ALPHA_MAX as f32)),
                );
                let one_m = simd.sub_f32s(simd.splat_f32s(1.0), alpha);
                let t = &mut row_mut::<S>(&mut tcur[ly])[v];
                let inv_one_m = simd.div_f32s(simd.splat_f32s(1.0), one_m);
                let t_before = simd.mul_f32s(*t, inv_one_m);
                *t = simd.select_f32s(on, t_before, keep.f32s(simd, *t));
                // Off the lanes in play alpha and the weight are 0, so the sums and the colour
                // behind gain `x * 0 = ±0` there (only a zero's sign can change, within the
                // rounding the sums have anyway): no select per channel.
                let alpha_on = simd.select_f32s(on, alpha, zero_f);
                let one_m_on = simd.sub_f32s(simd.splat_f32s(1.0), alpha_on);
                let w = simd.mul_f32s(alpha_on, t_before);
                let mut dots = [zero_f; FEAT];
                for ch in 0..FEAT {
                    let df = row::<S>(&px.dfeat[ch][ly])[v];
                    let rc = &mut row_mut::<S>(&mut rec[ch][ly])[v];
                    add_to(simd, &mut acc.feat[ch], v, simd.mul_f32s(w, df));
                    dots[ch] = simd.mul_f32s(simd.sub_f32s(sf[ch], *rc), df);
                    *rc = simd.add_f32s(
                        simd.mul_f32s(alpha_on, sf[ch]),
                        simd.mul_f32s(one_m_on, *rc),
                    );
                }
                // The reference's pairwise order; its padding channel adds 0.
                let mut d_alpha = simd.add_f32s(
                    simd.add_f32s(
                        simd.add_f32s(dots[0], dots[4]),
                        simd.add_f32s(dots[2], dots[6]),
                    ),
                    simd.add_f32s(
                        simd.add_f32s(dots[1], dots[5]),
                        simd.add_f32s(dots[3], simd.splat_f32s(0.0)),
                    ),
                );
                let tfin = row::<S>(&px.tfin[ly])[v];
                let dextra = row::<S>(&px.dextra[ly])[v];
                d_alpha = simd.add_f32s(
                    simd.mul_f32s(d_alpha, t_before),
                    simd.mul_f32s(simd.mul_f32s(tfin, inv_one_m), dextra),
                );
                // Likewise 0 off the lanes whose alpha is below the clamp.
                let d_alpha = simd.select_f32s(free, d_alpha, zero_f);
                let dpow = simd.mul_f32s(alpha, d_alpha);
                let neg_dpow = simd.neg_f32s(dpow);
                let gx = simd.mul_f32s(
                    neg_dpow,
                    simd.add_f32s(simd.mul_f32s(conic0, dx), simd.splat_f32s(c1dy)),
                );
                let gy = simd.mul_f32s(
                    neg_dpow,
                    simd.add_f32s(simd.splat_f32s(c2dy), simd.mul_f32s(conic1, dx)),
                );
                let half_dxdx = simd.mul_f32s(simd.mul_f32s(simd.splat_f32s(0.5), dx), dx);
                let dxdy = simd.mul_f32s(dx, simd.splat_f32s(dy));
                add_to(simd, &mut acc.opacity, v, simd.mul_f32s(pa.gauss, d_alpha));
                add_to(
                    simd,
                    &mut acc.conic[0],
                    v,
                    simd.neg_f32s(simd.mul_f32s(half_dxdx, dpow)),
                );
                add_to(
                    simd,
                    &mut acc.conic[1],
                    v,
                    simd.neg_f32s(simd.mul_f32s(dxdy, dpow)),
                );
                add_to(
                    simd,
                    &mut acc.conic[2],
                    v,
                    simd.neg_f32s(simd.mul_f32s(simd.splat_f32s(half_dydy), dpow)),
                );
                add_to(simd, &mut acc.xy[0], v, gx);
                add_to(simd, &mut acc.xy[1], v, gy);
                add_to(simd, &mut acc.xy_abs[0], v, simd.abs_f32s(gx));
                add_to(simd, &mut acc.xy_abs[1], v, simd.abs_f32s(gy));
            }
        }
        out[k] = if touched {
            acc.reduce(simd)
        } else {
            IsectGrad::default()
        };
    }
}

#[cfg(test)]
mod tests {
    //! The lane kernels against the scalar reference loops on random splats, at every
    //! instruction set this CPU has: the forward bit for bit, the backward within rounding.
    use super::super::{backward_tile as ref_backward, forward_tile as ref_forward, FEAT_PAD};
    use super::*;
    use crate::simd::{self, Level};
    use scene::rng::SplitMix64;

    fn random_splats(seed: u64, n: usize) -> Vec<Splat<f32>> {
        let mut rng = SplitMix64::new(seed);
        (0..n)
            .map(|_| {
                let (sx, sy) = (rng.range(0.6, 6.0), rng.range(0.6, 6.0));
                let rho = rng.range(-0.8, 0.8);
                let cov = [sx * sx, rho * sx * sy, sy * sy];
                let det = cov[0] * cov[2] - cov[1] * cov[1];
                let xy = [rng.range(-4.0, 20.0), rng.range(-4.0, 20.0)];
                let r = 3.0 * sx.max(sy);
                let bbox = [xy[0] - r, xy[0] + r, xy[1] - r, xy[1] + r].map(|v| v.round() as i32);
                Splat {
                    xy: xy.map(|v| v as f32),
                    conic: [cov[2] / det, -cov[1] / det, cov[0] / det].map(|v| v as f32),
                    opacity: rng.range(0.05, 1.0) as f32,
                    feat: std::array::from_fn(|_| rng.range(-1.0, 1.0) as f32),
                    depth: 0.0,
                    bbox,
                    radius: r.ceil() as u32,
                }
            })
            .collect()
    }

    struct Outputs {
        t_final: Vec<f32>,
        last: Vec<u32>,
        median: Vec<u32>,
        feat: Vec<[f32; FEAT]>,
        observe: Vec<u32>,
    }

    fn forward_at(level: Level, splats: &[Splat<f32>], b: [usize; 4]) -> Outputs {
        let mut o = Outputs {
            t_final: vec![1.0; TILE_PIXELS],
            last: vec![0; TILE_PIXELS],
            median: vec![0; TILE_PIXELS],
            feat: vec![[0.0; FEAT]; TILE_PIXELS],
            observe: vec![0; splats.len()],
        };
        let out = TileOut {
            t_final: &mut o.t_final,
            last: &mut o.last,
            median: &mut o.median,
            feat: &mut o.feat,
            observe: &mut o.observe,
        };
        match level {
            Level::Reference => ref_forward(splats, b, out),
            level => simd::run_at(level, Forward(splats, b, out)),
        }
        o
    }

    fn replay(o: &Outputs, b: [usize; 4], seed: u64) -> Replay<f32> {
        let mut rng = SplitMix64::new(seed);
        let mut r = Replay {
            dfeat: [[[0.0; TILE]; TILE]; FEAT_PAD],
            dextra: [[0.0; TILE]; TILE],
            tfin: [[0.0; TILE]; TILE],
            last: [0; TILE_PIXELS],
            order: [0; TILE_PIXELS],
            n_order: 0,
        };
        for ly in 0..b[3] - b[2] {
            for lx in 0..b[1] - b[0] {
                let p = ly * TILE + lx;
                for c in 0..FEAT {
                    r.dfeat[c][ly][lx] = rng.range(-1.0, 1.0) as f32;
                }
                r.dextra[ly][lx] = rng.range(-1.0, 1.0) as f32;
                r.tfin[ly][lx] = o.t_final[p];
                r.last[p] = o.last[p];
                if r.last[p] > 0 {
                    r.order[r.n_order] = p as u16;
                    r.n_order += 1;
                }
            }
        }
        let last = r.last;
        r.order[..r.n_order].sort_unstable_by_key(|&p| std::cmp::Reverse(last[p as usize]));
        r
    }

    fn backward_at(level: Level, px: &Replay<f32>, b: [usize; 4], s: &[Splat<f32>]) -> Vec<f32> {
        let mut g = vec![IsectGrad::default(); s.len()];
        match level {
            Level::Reference => ref_backward(px, b, s, &mut g),
            level => simd::run_at(level, Backward(px, b, s, &mut g)),
        }
        g.iter()
            .flat_map(|g| {
                let mut v = vec![g.opacity];
                v.extend(g.xy.iter().chain(&g.xy_abs).chain(&g.conic).chain(&g.feat));
                v
            })
            .collect()
    }

    #[test]
    fn lane_kernels_match_the_reference_loops_at_every_instruction_set() {
        let mut levels = vec![Level::Baseline, simd::best()];
        if simd::best() == Level::Avx512 {
            levels.push(Level::Avx2);
        }
        // A full tile, an image-edge tile, and a tile where most pixels saturate.
        for (seed, n, b) in [
            (1, 60, [0, 16, 0, 16]),
            (2, 40, [16, 27, 32, 39]),
            (3, 400, [0, 16, 0, 16]),
        ] {
            let mut splats = random_splats(seed, n);
            // Shift the splats of the offset tile with it.
            for s in &mut splats {
                s.xy = [s.xy[0] + b[0] as f32, s.xy[1] + b[2] as f32];
                s.bbox = [
                    s.bbox[0] + b[0] as i32,
                    s.bbox[1] + b[0] as i32,
                    s.bbox[2] + b[2] as i32,
                    s.bbox[3] + b[2] as i32,
                ];
            }
            let reference = forward_at(Level::Reference, &splats, b);
            let composited = reference.last.iter().filter(|&&l| l > 0).count();
            assert!(composited > 50, "seed {seed}: only {composited} pixels hit");
            let px = replay(&reference, b, seed + 10);
            let g_ref = backward_at(Level::Reference, &px, b, &splats);
            let scale = g_ref.iter().fold(0f32, |m, v| m.max(v.abs()));
            assert!(scale > 0.1, "seed {seed}: gradients vanish");
            for &level in &levels {
                let o = forward_at(level, &splats, b);
                let name = level.name();
                assert_eq!(o.t_final, reference.t_final, "{name} seed {seed}");
                assert_eq!(o.last, reference.last, "{name} seed {seed}");
                assert_eq!(o.median, reference.median, "{name} seed {seed}");
                assert_eq!(o.feat, reference.feat, "{name} seed {seed}");
                assert_eq!(o.observe, reference.observe, "{name} seed {seed}");
                let g = backward_at(level, &px, b, &splats);
                for (i, (a, r)) in g.iter().zip(&g_ref).enumerate() {
                    let tol = 2e-5 * scale + 1e-5 * r.abs();
                    assert!((a - r).abs() <= tol, "{name} seed {seed} [{i}]: {a} vs {r}");
                }
            }
        }
    }
}
