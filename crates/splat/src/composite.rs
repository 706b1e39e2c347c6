//! Front-to-back alpha compositing per 16x16 tile (forward) and its back-to-front replay
//! (backward), in parallel over tiles with rayon.
//!
//! Per pixel, exactly as the 3DGS/PGSR rasteriser: `alpha = min(0.99, o exp(power))`, skipped
//! when `power > 0` or `alpha < 1/255`; the pixel stops as soon as `T (1 - alpha) < 1e-4` (that
//! splat is not added). Blended features: rgb, camera-space normal, plane distance (and alpha).
//! `exp` is [`Real::fast_exp`] (exact for f64, a ~2 ulp polynomial for f32), the same in both
//! passes, so the backward sees exactly the alphas the forward composited.
//!
//! Loop order: splat-major inside a tile. Per row of the tile a 16-bit mask holds the pixels still
//! in play: in the forward those not yet terminated, in the backward those whose last contributor
//! is the current splat or one behind it (pixels join as the replay passes their last
//! contributor). Each splat visits the rows of its `bbox` (where alpha can reach 1/255) and, by
//! iterating the set bits of `mask & bbox columns`, only the pixels in play: no per-pixel `done`
//! or `last` test, and rows with nothing left are skipped. A pixel still sees its splats in the
//! same front-to-back order with the same termination rule, so every image equals the
//! pixel-major reference loop. The features are padded to 8 channels inside the loops so blending
//! and the backward's per-channel terms are a few SIMD operations (the backward sums its 8
//! `dL/dalpha` terms pairwise: float rounding only). No allocation per pixel or per tile. The
//! backward recovers T by dividing by `1 - alpha` (3DGS) and writes gradients per (tile, splat)
//! intersection into that tile's own slice: no atomics, no races, and a fixed summation order
//! (deterministic for any thread count).

use crate::camera_f::{cast, CameraF};
use crate::plane_depth;
use crate::project::Splat;
use crate::render::{RenderGrads, RenderSettings, RenderState, TILE};
use crate::simd::{self, Level};
use crate::Real;
use rayon::prelude::*;

mod lanes;

/// Blended features per splat: rgb (3), camera-space normal (3), plane distance (1).
pub const FEAT: usize = 7;
const TILE_PIXELS: usize = TILE * TILE;
/// Features padded to 8 inside the tile loops, so per-pixel blending is two or one SIMD vectors.
const FEAT_PAD: usize = 8;
/// Largest alpha of one splat at one pixel (3DGS's clamp).
pub const ALPHA_MAX: f64 = 0.99;
/// Splats below this alpha at a pixel are skipped there.
pub const ALPHA_MIN: f64 = 1.0 / 255.0;
/// Compositing stops before the splat that would bring the transmittance below this.
pub const T_MIN: f64 = 1e-4;

/// Gradient of the loss with respect to one splat's compositing inputs (summed over pixels).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IsectGrad<F> {
    /// Of the centre, pixel-index units.
    pub xy: [F; 2],
    pub conic: [F; 3],
    pub opacity: F,
    pub feat: [F; FEAT],
    /// Per axis, the sum over pixels of the absolute per-pixel centre gradient (AbsGS).
    pub xy_abs: [F; 2],
}

impl<F: Real> IsectGrad<F> {
    /// `self += other`.
    pub fn add(&mut self, o: &Self) {
        for k in 0..2 {
            self.xy[k] = self.xy[k] + o.xy[k];
            self.xy_abs[k] = self.xy_abs[k] + o.xy_abs[k];
        }
        for k in 0..3 {
            self.conic[k] = self.conic[k] + o.conic[k];
        }
        self.opacity = self.opacity + o.opacity;
        for k in 0..FEAT {
            self.feat[k] = self.feat[k] + o.feat[k];
        }
    }
}

/// Pixel bounds `[x0, x1) x [y0, y1)` of tile `t`, clipped to the image.
fn tile_bounds(t: usize, tiles_x: usize, width: usize, height: usize) -> [usize; 4] {
    let (tx, ty) = (t % tiles_x, t / tiles_x);
    let x0 = tx * TILE;
    let y0 = ty * TILE;
    [x0, (x0 + TILE).min(width), y0, (y0 + TILE).min(height)]
}

/// The pixels of `bbox` inside the tile bounds, or `None`.
fn clip(bbox: [i32; 4], b: [usize; 4]) -> Option<[usize; 4]> {
    let x0 = (bbox[0].max(0) as usize).max(b[0]);
    let x1 = ((bbox[1] + 1).max(0) as usize).min(b[1]);
    let y0 = (bbox[2].max(0) as usize).max(b[2]);
    let y1 = ((bbox[3] + 1).max(0) as usize).min(b[3]);
    (x0 < x1 && y0 < y1).then_some([x0, x1, y0, y1])
}

/// `power` and `alpha` of splat `s` at offset `(dx, dy)` (centre minus pixel); `None` when the
/// pixel skips it. Also returns the Gaussian `exp(power)` and whether alpha is below the 0.99
/// clamp (so it depends on o and G).
#[inline(always)]
fn eval<F: Real>(s: &Splat<F>, dx: F, dy: F) -> Option<(F, F, bool)> {
    let power = eval_power(s, dx, dy);
    if power > F::zero() {
        return None;
    }
    let gauss = power.fast_exp();
    let oa = s.opacity * gauss;
    let amax: F = cast(ALPHA_MAX);
    let alpha = oa.min(amax);
    if alpha < cast(ALPHA_MIN) {
        return None;
    }
    Some((gauss, alpha, oa < amax))
}

/// The Gaussian's exponent at offset `(dx, dy)`.
#[inline(always)]
fn eval_power<F: Real>(s: &Splat<F>, dx: F, dy: F) -> F {
    let half: F = cast(0.5);
    -half * (s.conic[0] * dx * dx + s.conic[2] * dy * dy) - s.conic[1] * dx * dy
}

/// `f` padded with a zero to [`FEAT_PAD`] channels.
#[inline(always)]
fn pad<F: Real>(f: &[F; FEAT]) -> [F; FEAT_PAD] {
    std::array::from_fn(|c| if c < FEAT { f[c] } else { F::zero() })
}

/// Pixel x coordinates of the tile's columns.
#[inline(always)]
fn column_coords<F: Real>(x0: usize) -> [F; TILE] {
    std::array::from_fn(|i| cast((x0 + i) as f64))
}

/// Bits `lo..hi` of a row mask.
fn span_bits(lo: usize, hi: usize) -> u32 {
    if lo >= hi {
        0
    } else {
        ((1u32 << (hi - lo)) - 1) << lo
    }
}

/// Splits `buf` into one slice per tile following `bins`' ranges.
fn split_by_tile<'a, T>(mut buf: &'a mut [T], state_offsets: &[u32]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(state_offsets.len().saturating_sub(1));
    for w in state_offsets.windows(2) {
        let (head, tail) = buf.split_at_mut((w[1] - w[0]) as usize);
        out.push(head);
        buf = tail;
    }
    out
}

/// Forward over all tiles: fills `t_final`, `last`, `median`, `feat` (tile-major) and `observe`.
pub fn forward<F: Real>(state: &mut RenderState<F>) {
    let _span = tracing::trace_span!("splat_composite").entered();
    let Some(cam) = state.camera else { return };
    let bins = &state.bins;
    let n_tiles = bins.tiles();
    let n_pix = n_tiles * TILE_PIXELS;
    state.t_final.clear();
    state.t_final.resize(n_pix, F::one());
    state.last.clear();
    state.last.resize(n_pix, 0);
    state.median.clear();
    state.median.resize(n_pix, 0);
    state.feat.clear();
    state.feat.resize(n_pix, [F::zero(); FEAT]);
    state.observe.clear();
    state.observe.resize(bins.surfel_from_isect.len(), 0);
    let observe = split_by_tile(&mut state.observe, &bins.isect_from_tile);
    let splats = &state.splats;
    state
        .t_final
        .par_chunks_mut(TILE_PIXELS)
        .zip(state.last.par_chunks_mut(TILE_PIXELS))
        .zip(state.median.par_chunks_mut(TILE_PIXELS))
        .zip(state.feat.par_chunks_mut(TILE_PIXELS))
        .zip(observe.into_par_iter())
        .enumerate()
        .for_each_init(
            Vec::new,
            |scratch, (t, ((((tf, last), median), feat), obs))| {
                scratch.clear();
                scratch.extend(
                    bins.surfel_from_isect[bins.range(t)]
                        .iter()
                        .map(|&i| splats[i as usize]),
                );
                let b = tile_bounds(t, bins.tiles_x, cam.width, cam.height);
                let out = TileOut {
                    t_final: tf,
                    last,
                    median,
                    feat,
                    observe: obs,
                };
                F::tile_forward(scratch, b, out);
            },
        );
}

/// The per-tile kernels of one float type: f32 runs the lane kernels at the process's
/// instruction set (the reference loops at `TOPOSURFEL_SIMD=reference`), f64 (the
/// finite-difference tests) the reference loops. Sealed: this module is private.
pub trait TileKernels: Sized {
    fn tile_forward(splats: &[Splat<Self>], b: [usize; 4], out: TileOut<'_, Self>);
    fn tile_backward(
        px: &Replay<Self>,
        b: [usize; 4],
        splats: &[Splat<Self>],
        out: &mut [IsectGrad<Self>],
    );
}

impl TileKernels for f32 {
    fn tile_forward(splats: &[Splat<f32>], b: [usize; 4], out: TileOut<'_, f32>) {
        match simd::level() {
            Level::Reference => forward_tile(splats, b, out),
            level => simd::run_at(level, lanes::Forward(splats, b, out)),
        }
    }

    fn tile_backward(
        px: &Replay<f32>,
        b: [usize; 4],
        splats: &[Splat<f32>],
        out: &mut [IsectGrad<f32>],
    ) {
        match simd::level() {
            Level::Reference => backward_tile(px, b, splats, out),
            level => simd::run_at(level, lanes::Backward(px, b, splats, out)),
        }
    }
}

impl TileKernels for f64 {
    fn tile_forward(splats: &[Splat<f64>], b: [usize; 4], out: TileOut<'_, f64>) {
        forward_tile(splats, b, out)
    }

    fn tile_backward(
        px: &Replay<f64>,
        b: [usize; 4],
        splats: &[Splat<f64>],
        out: &mut [IsectGrad<f64>],
    ) {
        backward_tile(px, b, splats, out)
    }
}

/// One tile's slices of the forward's per-pixel outputs (and its intersections' `observe`).
pub struct TileOut<'a, F> {
    t_final: &'a mut [F],
    last: &'a mut [u32],
    /// 1 + index of the splat after which T first fell to 0.5 or below (0: it never did).
    median: &'a mut [u32],
    feat: &'a mut [[F; FEAT]],
    observe: &'a mut [u32],
}

// Kept out of line: one call per tile, and profiles attribute the cost.
#[inline(never)]
fn forward_tile<F: Real>(splats: &[Splat<F>], b: [usize; 4], out: TileOut<'_, F>) {
    let TileOut {
        t_final: tf,
        last,
        median,
        feat,
        observe,
    } = out;
    let one = F::one();
    let (w, h) = (b[1] - b[0], b[3] - b[2]);
    // Per row, the bits of the pixels still compositing.
    let mut live_bits = [0u32; TILE];
    for bits in &mut live_bits[..h] {
        *bits = span_bits(0, w);
    }
    let mut live = w * h;
    // Blended features per pixel, padded (copied out at the end).
    let mut acc = [[F::zero(); FEAT_PAD]; TILE_PIXELS];
    let xs = column_coords::<F>(b[0]);
    let t_min: F = cast(T_MIN);
    let half: F = cast(0.5);
    for (k, s) in splats.iter().enumerate() {
        if live == 0 {
            break;
        }
        let Some(r) = clip(s.bbox, b) else { continue };
        let span = span_bits(r[0] - b[0], r[1] - b[0]);
        let sf = pad(&s.feat);
        let tag = k as u32 + 1;
        let mut seen = 0u32;
        for y in r[2]..r[3] {
            let ly = y - b[2];
            if live_bits[ly] == 0 {
                continue;
            }
            let mut m = live_bits[ly] & span;
            let dy = s.xy[1] - cast(y as f64);
            while m != 0 {
                let lx = m.trailing_zeros() as usize;
                m &= m - 1;
                let Some((_, alpha, _)) = eval(s, s.xy[0] - xs[lx], dy) else {
                    continue;
                };
                let p = ly * TILE + lx;
                let t = tf[p];
                let test_t = t * (one - alpha);
                if test_t < t_min {
                    live_bits[ly] &= !(1 << lx);
                    live -= 1;
                    continue;
                }
                let wgt = alpha * t;
                let f = &mut acc[p];
                for c in 0..FEAT_PAD {
                    f[c] = f[c] + sf[c] * wgt;
                }
                let above = t > half;
                seen += u32::from(above);
                if above && test_t <= half {
                    median[p] = tag;
                }
                tf[p] = test_t;
                last[p] = tag;
            }
        }
        observe[k] += seen;
    }
    for (f, a) in feat.iter_mut().zip(&acc) {
        f.copy_from_slice(&a[..FEAT]);
    }
}

/// Backward over all tiles: per-intersection gradients aligned with `bins.surfel_from_isect`.
pub fn backward<F: Real>(
    state: &RenderState<F>,
    cam: &CameraF<F>,
    settings: &RenderSettings,
    grads: &RenderGrads<'_, F>,
    out: &mut Vec<IsectGrad<F>>,
) {
    let _span = tracing::trace_span!("splat_composite_backward").entered();
    let bins = &state.bins;
    // Every entry is written below (the tile kernels write each of their intersections).
    out.resize(bins.surfel_from_isect.len(), IsectGrad::default());
    let per_tile = split_by_tile(out, &bins.isect_from_tile);
    let bg = settings.background.map(|v| cast::<F>(f64::from(v)));
    per_tile
        .into_par_iter()
        .enumerate()
        .for_each_init(Vec::new, |scratch, (t, g)| {
            scratch.clear();
            scratch.extend(
                bins.surfel_from_isect[bins.range(t)]
                    .iter()
                    .map(|&i| state.splats[i as usize]),
            );
            let b = tile_bounds(t, bins.tiles_x, cam.width, cam.height);
            let px = Replay::gather(state, cam, bg, grads, t, b);
            // The kernels write the intersections up to the tile's last contributor; the ones
            // behind it get no gradient (the buffer is reused between calls).
            let written = (px.max_last() as usize).min(g.len());
            g[written..].fill(IsectGrad::default());
            F::tile_backward(&px, b, scratch, g);
        });
}

/// Upstream gradients of one pixel (row-major index `p`), with the plane-depth chain folded into
/// the normal and distance gradients: `(dL/dfeat, dL/dalpha_out - bg . dL/drgb)`.
fn pixel_grads<F: Real>(
    grads: &RenderGrads<'_, F>,
    bg: [F; 3],
    p: usize,
    feat: &[F; FEAT],
    ray: [F; 2],
) -> ([F; FEAT], F) {
    let mut g = [F::zero(); FEAT];
    let mut extra = F::zero();
    if !grads.d_rgb.is_empty() {
        for c in 0..3 {
            g[c] = grads.d_rgb[3 * p + c];
            extra = extra - bg[c] * g[c];
        }
    }
    if !grads.d_alpha.is_empty() {
        extra = extra + grads.d_alpha[p];
    }
    if !grads.d_normal.is_empty() {
        for c in 0..3 {
            g[3 + c] = grads.d_normal[3 * p + c];
        }
    }
    if !grads.d_distance.is_empty() {
        g[6] = grads.d_distance[p];
    }
    if !grads.d_depth.is_empty() {
        let (dd, dn) = plane_depth::depth_backward(
            feat[6],
            [feat[3], feat[4], feat[5]],
            ray,
            grads.d_depth[p],
        );
        g[6] = g[6] + dd;
        for c in 0..3 {
            g[3 + c] = g[3 + c] + dn[c];
        }
    }
    (g, extra)
}

/// One tile's per-pixel inputs to the backward, rows of [`TILE`] pixels (structure of arrays).
pub struct Replay<F> {
    /// Upstream feature gradients (the padding channel stays 0).
    dfeat: [[[F; TILE]; TILE]; FEAT_PAD],
    /// The alpha-output gradient.
    dextra: [[F; TILE]; TILE],
    /// Final transmittance.
    tfin: [[F; TILE]; TILE],
    /// Last contributor (1 + its index in the tile's list; 0: none).
    last: [u32; TILE_PIXELS],
    /// The pixels with a contributor, latest last contributor first: pixel p joins the replay
    /// at splat `last[p] - 1`.
    order: [u16; TILE_PIXELS],
    n_order: usize,
}

impl<F: Real> Replay<F> {
    fn gather(
        state: &RenderState<F>,
        cam: &CameraF<F>,
        bg: [F; 3],
        grads: &RenderGrads<'_, F>,
        t: usize,
        b: [usize; 4],
    ) -> Self {
        let zero = F::zero();
        let base = t * TILE_PIXELS;
        let mut r = Replay {
            dfeat: [[[zero; TILE]; TILE]; FEAT_PAD],
            dextra: [[zero; TILE]; TILE],
            tfin: [[zero; TILE]; TILE],
            last: [0; TILE_PIXELS],
            order: [0; TILE_PIXELS],
            n_order: 0,
        };
        for y in b[2]..b[3] {
            let ly = y - b[2];
            for x in b[0]..b[1] {
                let lx = x - b[0];
                let lp = ly * TILE + lx;
                let (g, e) = pixel_grads(
                    grads,
                    bg,
                    y * cam.width + x,
                    &state.feat[base + lp],
                    cam.pixel_ray(x, y),
                );
                for c in 0..FEAT {
                    r.dfeat[c][ly][lx] = g[c];
                }
                r.dextra[ly][lx] = e;
                r.tfin[ly][lx] = state.t_final[base + lp];
                r.last[lp] = state.last[base + lp];
                if r.last[lp] > 0 {
                    r.order[r.n_order] = lp as u16;
                    r.n_order += 1;
                }
            }
        }
        let last = r.last;
        r.order[..r.n_order].sort_unstable_by_key(|&p| std::cmp::Reverse(last[p as usize]));
        r
    }

    /// 1 + the index of the latest splat any pixel of the tile composited.
    fn max_last(&self) -> u32 {
        self.order[..self.n_order]
            .first()
            .map_or(0, |&p| self.last[p as usize])
    }

    /// Sets the bits of the pixels whose last contributor is splat `k` or one behind it in
    /// `active` (rows of the tile); `joined` counts the pixels of `order` already in.
    fn join(&self, k: u32, joined: &mut usize, active: &mut [u32; TILE]) {
        while let Some(&p) = self.order[..self.n_order].get(*joined) {
            if self.last[p as usize] <= k {
                break;
            }
            active[p as usize / TILE] |= 1 << (p as usize % TILE);
            *joined += 1;
        }
    }
}

// Kept out of line: one call per tile, and profiles attribute the cost.
#[inline(never)]
fn backward_tile<F: Real>(
    px: &Replay<F>,
    b: [usize; 4],
    splats: &[Splat<F>],
    out: &mut [IsectGrad<F>],
) {
    let zero = F::zero();
    let one = F::one();
    // Per pixel: the features blended behind the current splat, T before it.
    let mut rec = [[[zero; TILE]; TILE]; FEAT_PAD];
    let mut tcur = px.tfin;
    let mut joined = 0;
    // Per row, the bits of the pixels whose last contributor is this splat or one behind it.
    let mut active_bits = [0u32; TILE];
    let xs = column_coords::<F>(b[0]);
    let half: F = cast(0.5);
    for k in (0..px.max_last() as usize).rev() {
        let s = &splats[k];
        px.join(k as u32, &mut joined, &mut active_bits);
        let Some(r) = clip(s.bbox, b) else {
            out[k] = IsectGrad::default();
            continue;
        };
        let span = span_bits(r[0] - b[0], r[1] - b[0]);
        let sf = pad(&s.feat);
        let mut acc = IsectGrad::default();
        let mut acc_feat = [zero; FEAT_PAD];
        for y in r[2]..r[3] {
            let ly = y - b[2];
            if active_bits[ly] == 0 {
                continue;
            }
            let mut m = active_bits[ly] & span;
            let dy = s.xy[1] - cast(y as f64);
            while m != 0 {
                let lx = m.trailing_zeros() as usize;
                m &= m - 1;
                let dx = s.xy[0] - xs[lx];
                let Some((gauss, alpha, free)) = eval(s, dx, dy) else {
                    continue;
                };
                let one_m = one - alpha;
                // One division for both quotients by 1 - alpha (divisions bound the lanes).
                let inv_one_m = one / one_m;
                let t_before = tcur[ly][lx] * inv_one_m;
                tcur[ly][lx] = t_before;
                let w = alpha * t_before;
                let mut dots = [zero; FEAT_PAD];
                for c in 0..FEAT_PAD {
                    let df = px.dfeat[c][ly][lx];
                    let rc = &mut rec[c][ly][lx];
                    acc_feat[c] = acc_feat[c] + w * df;
                    dots[c] = (sf[c] - *rc) * df;
                    *rc = alpha * sf[c] + one_m * *rc;
                }
                // Pairwise sum of the channel terms (the padding channel adds 0).
                let mut d_alpha = ((dots[0] + dots[4]) + (dots[2] + dots[6]))
                    + ((dots[1] + dots[5]) + (dots[3] + dots[7]));
                d_alpha = d_alpha * t_before + px.tfin[ly][lx] * inv_one_m * px.dextra[ly][lx];
                if free {
                    acc.opacity = acc.opacity + gauss * d_alpha;
                    let dpow = alpha * d_alpha;
                    acc.conic[0] = acc.conic[0] - half * dx * dx * dpow;
                    acc.conic[1] = acc.conic[1] - dx * dy * dpow;
                    acc.conic[2] = acc.conic[2] - half * dy * dy * dpow;
                    let gx = -dpow * (s.conic[0] * dx + s.conic[1] * dy);
                    let gy = -dpow * (s.conic[2] * dy + s.conic[1] * dx);
                    acc.xy[0] = acc.xy[0] + gx;
                    acc.xy[1] = acc.xy[1] + gy;
                    acc.xy_abs[0] = acc.xy_abs[0] + gx.abs();
                    acc.xy_abs[1] = acc.xy_abs[1] + gy.abs();
                }
            }
        }
        acc.feat.copy_from_slice(&acc_feat[..FEAT]);
        out[k] = acc;
    }
}

/// Splat-pixel pairs the last forward visited: per tile, the bbox-clipped pixel counts of the
/// splats up to the tile's last contributor (an upper bound: pixels already saturated skip).
pub fn visited_pairs<F: Real>(state: &RenderState<F>) -> u64 {
    let Some(cam) = state.camera else { return 0 };
    let bins = &state.bins;
    (0..bins.tiles())
        .into_par_iter()
        .map(|t| {
            let b = tile_bounds(t, bins.tiles_x, cam.width, cam.height);
            let px = &state.last[t * TILE_PIXELS..(t + 1) * TILE_PIXELS];
            let max_last = px.iter().copied().max().unwrap_or(0) as usize;
            bins.surfel_from_isect[bins.range(t)]
                .iter()
                .take(max_last)
                .filter_map(|&i| clip(state.splats[i as usize].bbox, b))
                .map(|r| ((r[1] - r[0]) * (r[3] - r[2])) as u64)
                .sum::<u64>()
        })
        .sum()
}
