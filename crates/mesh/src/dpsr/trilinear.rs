//! Periodic trilinear scatter and sampling on an `R^3` grid with node `i` at `i / R`, and their
//! adjoints.
//!
//! A point `p` in `[0, 1]^3` has grid coordinate `x = p R`; its cell is `floor(x)` (wrapped mod R)
//! and its weights `(1 - f, f)` per axis with `f = x - floor(x)`. Scatter adds `w_c v` at the 8
//! corners; sampling reads `sum_c w_c grid[c]`. The two are adjoint in the values (scatter^T =
//! sample), and the position gradient of either is the gradient of the weights, `dw/dp = +-R`.
//!
//! Scatter runs in parallel over fixed chunks of axis-0 planes: points are bucketed by their cell
//! plane once ([`PlaneBuckets`]), and each chunk adds only the corners inside its own planes, so
//! writes never collide and the sum order is fixed (deterministic for any thread count).

use num_traits::Float;
use rayon::prelude::*;

/// Planes per scatter task.
const CHUNK_PLANES: usize = 4;

/// `floor(x)` as an integer (0 for NaN or out of range), without a libm call: the baseline
/// x86-64 build has no rounding instruction, and this runs for every point several times per
/// iteration.
#[inline(always)]
fn floor_i64<T: Float>(x: T) -> i64 {
    let t = x.to_i64().unwrap_or(0);
    match T::from(t) {
        Some(tf) if tf > x => t - 1,
        _ => t,
    }
}

/// `i mod r`, dividing only when `i` is outside `[0, r)` (points lie in the unit cube).
#[inline(always)]
fn wrap(i: i64, r: usize) -> usize {
    if (0..r as i64).contains(&i) {
        i as usize
    } else {
        i.rem_euclid(r as i64) as usize
    }
}

/// A point's trilinear cell: its 8 corner indices and weights (corner `c` takes the upper node
/// on axis `a` where bit `a` of `c` is set), and the fractional position the weights' gradients
/// come from. Computed once per point when the points are bucketed, then read by every scatter
/// and sample of the iteration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Cell<T> {
    pub(crate) idx: [u32; 8],
    pub(crate) w: [T; 8],
    f: [T; 3],
}

impl<T: Float> Cell<T> {
    /// The cell of `p` on the `r^3` grid.
    #[inline(always)]
    pub(crate) fn of(p: [T; 3], r: usize) -> Self {
        let rf = T::from(r).unwrap_or_else(T::one);
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        let mut f = [T::zero(); 3];
        for a in 0..3 {
            let x = p[a] * rf;
            let fl = floor_i64(x);
            f[a] = x - T::from(fl).unwrap_or_else(T::zero);
            lo[a] = wrap(fl, r);
            hi[a] = if lo[a] + 1 == r { 0 } else { lo[a] + 1 };
        }
        let mut idx = [0u32; 8];
        let mut w = [T::zero(); 8];
        for c in 0..8 {
            let mut n = [0usize; 3];
            let mut wa = [T::zero(); 3];
            for a in 0..3 {
                let upper = (c >> a) & 1 == 1;
                n[a] = if upper { hi[a] } else { lo[a] };
                wa[a] = if upper { f[a] } else { T::one() - f[a] };
            }
            idx[c] = ((n[0] * r + n[1]) * r + n[2]) as u32;
            w[c] = wa[0] * wa[1] * wa[2];
        }
        Cell { idx, w, f }
    }

    /// The weights' gradients with respect to the point, `dw_c/dp`.
    #[inline(always)]
    fn weight_grads(&self, r: usize) -> [[T; 3]; 8] {
        let rf = T::from(r).unwrap_or_else(T::one);
        let mut dw = [[T::zero(); 3]; 8];
        for (c, d) in dw.iter_mut().enumerate() {
            let mut wa = [T::zero(); 3];
            let mut da = [T::zero(); 3];
            for a in 0..3 {
                let upper = (c >> a) & 1 == 1;
                wa[a] = if upper {
                    self.f[a]
                } else {
                    T::one() - self.f[a]
                };
                da[a] = if upper { rf } else { -rf };
            }
            *d = [
                da[0] * wa[1] * wa[2],
                wa[0] * da[1] * wa[2],
                wa[0] * wa[1] * da[2],
            ];
        }
        dw
    }
}

/// Points bucketed by their cell's axis-0 plane (counting sort), with their cells and vectors
/// in bucket order so that scatters and samples read memory nearly sequentially.
pub(crate) struct PlaneBuckets<T> {
    start: Vec<usize>,
    pub(crate) vectors: Vec<[T; 3]>,
    /// The trilinear cell of each bucketed point.
    pub(crate) cells: Vec<Cell<T>>,
    /// The input index of each bucketed point.
    pub(crate) order: Vec<usize>,
}

impl<T: Float + Send + Sync> PlaneBuckets<T> {
    pub(crate) fn new() -> Self {
        Self {
            start: Vec::new(),
            vectors: Vec::new(),
            cells: Vec::new(),
            order: Vec::new(),
        }
    }

    pub(crate) fn build(&mut self, points: &[[T; 3]], vectors: &[[T; 3]], r: usize) {
        let rf = T::from(r).unwrap_or_else(T::one);
        let plane = |p: &[T; 3]| wrap(floor_i64(p[0] * rf), r);
        self.start.clear();
        self.start.resize(r + 1, 0);
        for p in points {
            self.start[plane(p) + 1] += 1;
        }
        for i in 0..r {
            self.start[i + 1] += self.start[i];
        }
        let zero = [T::zero(); 3];
        self.vectors.clear();
        self.vectors.resize(points.len(), zero);
        self.order.clear();
        self.order.resize(points.len(), 0);
        let mut fill = self.start.clone();
        for (n, (p, v)) in points.iter().zip(vectors).enumerate() {
            let i = plane(p);
            self.vectors[fill[i]] = *v;
            self.order[fill[i]] = n;
            fill[i] += 1;
        }
        self.cells.clear();
        let empty = Cell {
            idx: [0; 8],
            w: [T::zero(); 8],
            f: [T::zero(); 3],
        };
        self.cells.resize(points.len(), empty);
        self.cells
            .par_iter_mut()
            .zip(&self.order)
            .with_min_len(1024)
            .for_each(|(c, &n)| *c = Cell::of(points[n], r));
    }
}

/// `grid = 0`, then adds `w_c value` at the corners of every point, with `value` channel
/// `channel` of the point's vector, or the constant `constant` if given. `buckets` must be built.
pub(crate) fn scatter<T: Float + Send + Sync>(
    buckets: &PlaneBuckets<T>,
    channel: usize,
    constant: Option<T>,
    r: usize,
    grid: &mut [T],
) {
    let plane_len = r * r;
    grid.par_chunks_mut(CHUNK_PLANES * plane_len)
        .enumerate()
        .for_each(|(chunk, g)| {
            g.fill(T::zero());
            let a = chunk * CHUNK_PLANES;
            let b = a + g.len() / plane_len;
            // Cells whose lower plane is in a-1 ..= b-1 (mod R, each once) touch planes a..b.
            for t in 0..(b - a + 1).min(r) {
                let cell_plane = (a + r - 1 + t) % r;
                let range = buckets.start[cell_plane]..buckets.start[cell_plane + 1];
                for m in range {
                    let value = constant.unwrap_or(buckets.vectors[m][channel]);
                    let cell = &buckets.cells[m];
                    for c in 0..8 {
                        let n = cell.idx[c] as usize;
                        let plane = n / plane_len;
                        if plane >= a && plane < b {
                            let local = n - a * plane_len;
                            g[local] = g[local] + cell.w[c] * value;
                        }
                    }
                }
            }
        });
}

/// Sets `rows` (one flag per grid row `(i, j)`, layout `i R + j`) to whether a trilinear
/// corner of some cell lies on the row: the rows [`sample_grad`] reads.
pub(crate) fn mark_sampled_rows<T: Float>(cells: &[Cell<T>], r: usize, rows: &mut Vec<bool>) {
    rows.clear();
    rows.resize(r * r, false);
    for cell in cells {
        for &n in &cell.idx {
            rows[n as usize / r] = true;
        }
    }
}

/// Trilinear sample of `grid` in `cell`.
#[inline(always)]
pub(crate) fn sample<T: Float>(grid: &[T], cell: &Cell<T>) -> T {
    let mut v = T::zero();
    for c in 0..8 {
        v = v + cell.w[c] * grid[cell.idx[c] as usize];
    }
    v
}

/// Trilinear sample of `grid` in `cell` and its gradient w.r.t. the point.
#[inline(always)]
pub(crate) fn sample_grad<T: Float>(grid: &[T], cell: &Cell<T>, r: usize) -> (T, [T; 3]) {
    let dw = cell.weight_grads(r);
    let mut v = T::zero();
    let mut g = [T::zero(); 3];
    for c in 0..8 {
        let x = grid[cell.idx[c] as usize];
        v = v + cell.w[c] * x;
        for a in 0..3 {
            g[a] = g[a] + dw[c][a] * x;
        }
    }
    (v, g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_floor_and_wrap_agree_with_floor_and_rem_euclid() {
        for x in [
            -3.5f64, -1.0, -0.25, 0.0, 0.999_999, 1.0, 95.5, 96.0, 1e-300, -1e-300,
        ] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
            assert_eq!(floor_i64(x as f32), (x as f32).floor() as i64, "{x} f32");
        }
        assert_eq!(floor_i64(f32::NAN), 0);
        for i in [-97i64, -1, 0, 5, 95, 96, 200] {
            assert_eq!(wrap(i, 96), i.rem_euclid(96) as usize, "{i}");
        }
    }
}
