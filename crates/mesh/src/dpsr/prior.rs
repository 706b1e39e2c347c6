//! The optional surface prior of the authors' code: keep the field only near the initial mesh.
//!
//! `prior` = 1 splatted at the node nearest to each initial-mesh vertex (in the unit cube), then
//! 4 passes of a 3^3 box blur (periodic, like the grid; done as three 1D passes of width 3),
//! normalised by its maximum; `keep = sigmoid((prior - 0.1) / 0.05)`. The solver blends
//! `phi = keep phi + (1 - keep) 0.5`, pushing the field far from the mesh to "outside". `keep` is
//! a constant of the solve (it depends on the initial mesh only), so its backward is `g keep`.

use num_traits::Float;

/// Blur passes.
const PASSES: usize = 4;

/// Blend weights `keep` on the `R^3` grid for mesh vertices in `[0, 1]^3` (others are ignored).
/// An empty vertex list keeps nothing (all weights `sigmoid(-2)`).
pub fn surface_prior_keep<T: Float>(vertices: &[[T; 3]], r: usize) -> Vec<T> {
    let n = r * r * r;
    let rf = T::from(r).unwrap_or_else(T::one);
    let mut a = vec![T::zero(); n];
    for v in vertices {
        if !v.iter().all(|&x| x >= T::zero() && x <= T::one()) {
            continue;
        }
        let idx = v.map(|x| (x * rf).round().to_usize().unwrap_or(0) % r);
        a[(idx[0] * r + idx[1]) * r + idx[2]] = T::one();
    }
    let mut b = vec![T::zero(); n];
    let third = T::one() / (T::one() + T::one() + T::one());
    let strides = [r * r, r, 1];
    for _ in 0..PASSES {
        for &stride in &strides {
            for (m, out) in b.iter_mut().enumerate() {
                let c = (m / stride) % r;
                let base = m - c * stride;
                let prev = base + ((c + r - 1) % r) * stride;
                let next = base + ((c + 1) % r) * stride;
                *out = (a[prev] + a[m] + a[next]) * third;
            }
            std::mem::swap(&mut a, &mut b);
        }
    }
    let max = a.iter().fold(T::zero(), |m, &x| m.max(x));
    let scale = if max > T::zero() {
        T::one() / max
    } else {
        T::zero()
    };
    let tenth = T::from(0.1).unwrap_or_else(T::zero);
    let width = T::from(0.05).unwrap_or_else(T::one);
    a.iter()
        .map(|&p| T::one() / (T::one() + (-(p * scale - tenth) / width).exp()))
        .collect()
}
