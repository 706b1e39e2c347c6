//! The compositing kernels vectorised over pixels: one splat against a whole row of the tile
//! ([`TILE`] pixels, one AVX-512 or two AVX2 vectors of f32) at a time, the per-pixel branches
//! of the reference loops turned into selects.
//!
//! Each pixel sees exactly the operations of the reference loops in `composite.rs`, in the same
//! order, so the forward's images are bit-identical to them; the backward's per-splat sums over
//! pixels are kept per lane and reduced pairwise at the end of the splat, which changes their
//! rounding (never their terms). Rows with no pixel in play are skipped, and so is the splat once
//! the tile has no pixel left. The bodies are `#[inline(always)]`: [`simd::run_at`] builds them
//! inside a function compiled for the CPU's widest instruction set.

use super::{
    cast, clip, column_coords, eval_power, pad, span_bits, IsectGrad, Real, Replay, Splat, TileOut,
    ALPHA_MAX, ALPHA_MIN, FEAT, FEAT_PAD, TILE, TILE_PIXELS, T_MIN,
};

/// Whether bit `l` of a row mask is set.
#[inline(always)]
fn bit(mask: u32, l: usize) -> bool {
    (mask >> l) & 1 != 0
}

/// The splat's alpha at every pixel of a row: `(power, gauss, o * gauss, alpha)` per lane, with
/// the lanes the reference skips (`power > 0`, `alpha < 1/255`, or not in `mask`) false in the
/// returned mask.
#[inline(always)]
fn row_alpha<F: Real>(
    s: &Splat<F>,
    mask: u32,
    dy: F,
    xs: &[F; TILE],
) -> ([F; TILE], [F; TILE], [F; TILE], [bool; TILE]) {
    let zero = F::zero();
    let amax: F = cast(ALPHA_MAX);
    let amin: F = cast(ALPHA_MIN);
    let mut gauss = [zero; TILE];
    let mut oa = [zero; TILE];
    let mut alpha = [zero; TILE];
    let mut ok = [false; TILE];
    for l in 0..TILE {
        let power = eval_power(s, s.xy[0] - xs[l], dy);
        gauss[l] = power.fast_exp();
        oa[l] = s.opacity * gauss[l];
        alpha[l] = oa[l].min(amax);
        // Negated so a NaN lane is kept exactly as the reference keeps it.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        let kept = !(power > zero) & !(alpha[l] < amin);
        ok[l] = bit(mask, l) & kept;
    }
    (gauss, oa, alpha, ok)
}

/// Pairwise sum of a row of lanes (fixed order: deterministic).
#[inline(always)]
fn lane_sum<F: Real>(v: &[F; TILE]) -> F {
    let mut w = *v;
    let mut n = TILE;
    while n > 1 {
        n /= 2;
        for i in 0..n {
            w[i] = w[i] + w[i + n];
        }
    }
    w[0]
}

/// [`forward_tile`] as a kernel for [`crate::simd::run_at`].
pub(super) struct Forward<'a, 'o, F>(pub &'a [Splat<F>], pub [usize; 4], pub TileOut<'o, F>);

impl<F: Real> pulp::WithSimd for Forward<'_, '_, F> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        forward_tile(self.0, self.1, self.2)
    }
}

/// [`backward_tile`] as a kernel for [`crate::simd::run_at`].
pub(super) struct Backward<'a, F>(
    pub &'a Replay<F>,
    pub [usize; 4],
    pub &'a [Splat<F>],
    pub &'a mut [IsectGrad<F>],
);

impl<F: Real> pulp::WithSimd for Backward<'_, F> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        backward_tile(self.0, self.1, self.2, self.3)
    }
}

/// The forward of one tile; the same outputs as `composite::forward_tile`.
#[inline(always)]
fn forward_tile<F: Real>(splats: &[Splat<F>], b: [usize; 4], out: TileOut<'_, F>) {
    let zero = F::zero();
    let one = F::one();
    let half: F = cast(0.5);
    let t_min: F = cast(T_MIN);
    let (w, h) = (b[1] - b[0], b[3] - b[2]);
    let mut live_bits = [0u32; TILE];
    for bits in &mut live_bits[..h] {
        *bits = span_bits(0, w);
    }
    let mut live = (w * h) as u32;
    let mut tf = [[one; TILE]; TILE];
    let mut last = [[0u32; TILE]; TILE];
    let mut median = [[0u32; TILE]; TILE];
    let mut acc = [[[zero; TILE]; TILE]; FEAT];
    let xs = column_coords::<F>(b[0]);
    for (k, s) in splats.iter().enumerate() {
        if live == 0 {
            break;
        }
        let Some(r) = clip(s.bbox, b) else { continue };
        let span = span_bits(r[0] - b[0], r[1] - b[0]);
        let tag = k as u32 + 1;
        let sf = s.feat;
        let mut seen = 0u32;
        for y in r[2]..r[3] {
            let ly = y - b[2];
            let mask = live_bits[ly] & span;
            if mask == 0 {
                continue;
            }
            let dy = s.xy[1] - cast(y as f64);
            let (_, _, alpha, ok) = row_alpha(s, mask, dy, &xs);
            let mut ended = 0u32;
            for l in 0..TILE {
                let t = tf[ly][l];
                let test_t = t * (one - alpha[l]);
                let end = ok[l] & (test_t < t_min);
                let hit = ok[l] & !end;
                let wgt = alpha[l] * t;
                for c in 0..FEAT {
                    // Computed unconditionally: a select, not a masked gather of the feature.
                    let a = acc[c][ly][l];
                    let blended = a + sf[c] * wgt;
                    acc[c][ly][l] = if hit { blended } else { a };
                }
                let above = t > half;
                seen += u32::from(hit & above);
                if hit & above & (test_t <= half) {
                    median[ly][l] = tag;
                }
                if hit {
                    tf[ly][l] = test_t;
                    last[ly][l] = tag;
                }
                ended |= u32::from(end) << l;
            }
            live_bits[ly] &= !ended;
            live -= ended.count_ones();
        }
        out.observe[k] += seen;
    }
    for p in 0..TILE_PIXELS {
        let (ly, lx) = (p / TILE, p % TILE);
        out.t_final[p] = tf[ly][lx];
        out.last[p] = last[ly][lx];
        out.median[p] = median[ly][lx];
        for c in 0..FEAT {
            out.feat[p][c] = acc[c][ly][lx];
        }
    }
}

/// Per-lane sums of one splat's gradient over the rows it covers.
struct LaneGrad<F> {
    xy: [[F; TILE]; 2],
    xy_abs: [[F; TILE]; 2],
    conic: [[F; TILE]; 3],
    opacity: [F; TILE],
    feat: [[F; TILE]; FEAT],
}

impl<F: Real> LaneGrad<F> {
    #[inline(always)]
    fn zero() -> Self {
        let z = [F::zero(); TILE];
        LaneGrad {
            xy: [z; 2],
            xy_abs: [z; 2],
            conic: [z; 3],
            opacity: z,
            feat: [z; FEAT],
        }
    }

    #[inline(always)]
    fn reduce(&self) -> IsectGrad<F> {
        IsectGrad {
            xy: [lane_sum(&self.xy[0]), lane_sum(&self.xy[1])],
            conic: [
                lane_sum(&self.conic[0]),
                lane_sum(&self.conic[1]),
                lane_sum(&self.conic[2]),
            ],
            opacity: lane_sum(&self.opacity),
            feat: std::array::from_fn(|c| lane_sum(&self.feat[c])),
            xy_abs: [lane_sum(&self.xy_abs[0]), lane_sum(&self.xy_abs[1])],
        }
    }
}

/// `acc += v` where `on`, else unchanged (a select, so the lane stays exact when off).
#[inline(always)]
fn add_if<F: Real>(acc: &mut F, on: bool, v: F) {
    *acc = if on { *acc + v } else { *acc };
}

/// The backward of one tile; the same gradients as `composite::backward_tile` up to the order
/// of the sums over pixels.
#[inline(always)]
fn backward_tile<F: Real>(
    px: &Replay<F>,
    b: [usize; 4],
    splats: &[Splat<F>],
    out: &mut [IsectGrad<F>],
) {
    let zero = F::zero();
    let one = F::one();
    let half: F = cast(0.5);
    let amax: F = cast(ALPHA_MAX);
    let mut rec = [[[zero; TILE]; TILE]; FEAT];
    let mut tcur = px.tfin;
    let mut joined = 0;
    let mut active_bits = [0u32; TILE];
    let xs = column_coords::<F>(b[0]);
    for k in (0..px.max_last() as usize).rev() {
        let s = &splats[k];
        px.join(k as u32, &mut joined, &mut active_bits);
        let Some(r) = clip(s.bbox, b) else { continue };
        let span = span_bits(r[0] - b[0], r[1] - b[0]);
        let sf = pad(&s.feat);
        let mut acc = LaneGrad::zero();
        for y in r[2]..r[3] {
            let ly = y - b[2];
            let mask = active_bits[ly] & span;
            if mask == 0 {
                continue;
            }
            let dy = s.xy[1] - cast(y as f64);
            let (gauss, oa, alpha, ok) = row_alpha(s, mask, dy, &xs);
            for l in 0..TILE {
                let dx = s.xy[0] - xs[l];
                let on = ok[l];
                let free = on & (oa[l] < amax);
                let one_m = one - alpha[l];
                let t_before = tcur[ly][l] / one_m;
                if on {
                    tcur[ly][l] = t_before;
                }
                let w = alpha[l] * t_before;
                let mut dots = [zero; FEAT_PAD];
                for c in 0..FEAT {
                    let df = px.dfeat[c][ly][l];
                    let rc = rec[c][ly][l];
                    add_if(&mut acc.feat[c][l], on, w * df);
                    dots[c] = (sf[c] - rc) * df;
                    if on {
                        rec[c][ly][l] = alpha[l] * sf[c] + one_m * rc;
                    }
                }
                // The reference's pairwise order (its padding channel adds 0).
                let mut d_alpha = ((dots[0] + dots[4]) + (dots[2] + dots[6]))
                    + ((dots[1] + dots[5]) + (dots[3] + dots[7]));
                d_alpha = d_alpha * t_before + px.tfin[ly][l] / one_m * px.dextra[ly][l];
                let dpow = alpha[l] * d_alpha;
                let gx = -dpow * (s.conic[0] * dx + s.conic[1] * dy);
                let gy = -dpow * (s.conic[2] * dy + s.conic[1] * dx);
                add_if(&mut acc.opacity[l], free, gauss[l] * d_alpha);
                add_if(&mut acc.conic[0][l], free, -(half * dx * dx * dpow));
                add_if(&mut acc.conic[1][l], free, -(dx * dy * dpow));
                add_if(&mut acc.conic[2][l], free, -(half * dy * dy * dpow));
                add_if(&mut acc.xy[0][l], free, gx);
                add_if(&mut acc.xy[1][l], free, gy);
                add_if(&mut acc.xy_abs[0][l], free, gx.abs());
                add_if(&mut acc.xy_abs[1][l], free, gy.abs());
            }
        }
        out[k] = acc.reduce();
    }
}

#[cfg(test)]
mod tests {
    //! The lane kernels against the scalar reference loops on random splats, at every
    //! instruction set this CPU has: the forward bit for bit, the backward within rounding.
    use super::super::{backward_tile as ref_backward, forward_tile as ref_forward};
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
