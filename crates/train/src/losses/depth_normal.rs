//! PGSR's single-view geometric loss: the rendered normal must agree with the normal of the
//! back-projected plane depth, except across image edges where the ground truth itself changes
//! fast (depth discontinuities usually sit there):
//! `L_sv = mean_pixels( w * sum_c |depth_normal - normal| )`, `w = clamp(1 - G, 0, 1)^2`, with G
//! the min-max normalised image-gradient magnitude of the ground truth (max over x and y of the
//! channel-mean absolute central differences) and G = 1 (so w = 0) on the one-pixel border.
//! Gradients reach both maps (the depth-normal map then flows back through the plane depth).

use num_traits::Float;
use rayon::prelude::*;

/// The per-pixel weight `w = clamp(1 - G, 0, 1)^2` of an HWC ground-truth image, written into
/// `weight` (`width * height`). A constant image (max G = min G) gets weight 1 inside.
pub fn edge_weight<T: Float + Send + Sync>(
    gt: &[T],
    width: usize,
    height: usize,
    channels: usize,
    weight: &mut [T],
) {
    weight.fill(T::zero());
    if width < 3 || height < 3 || channels == 0 || gt.len() != width * height * channels {
        return;
    }
    let inv_c = T::one() / T::from(channels).unwrap_or_else(T::one);
    let at = |x: usize, y: usize, c: usize| gt[(y * width + x) * channels + c];
    weight
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(y, row)| {
            if y == 0 || y + 1 == height {
                return;
            }
            for (x, g) in row.iter_mut().enumerate().take(width - 1).skip(1) {
                let (mut gx, mut gy) = (T::zero(), T::zero());
                for c in 0..channels {
                    gx = gx + (at(x + 1, y, c) - at(x - 1, y, c)).abs();
                    gy = gy + (at(x, y - 1, c) - at(x, y + 1, c)).abs();
                }
                *g = (gx * inv_c).max(gy * inv_c);
            }
        });
    let interior = |i: usize| {
        let (x, y) = (i % width, i / width);
        x > 0 && y > 0 && x + 1 < width && y + 1 < height
    };
    let (mut lo, mut hi) = (T::infinity(), T::neg_infinity());
    for (i, g) in weight.iter().enumerate() {
        if interior(i) {
            lo = lo.min(*g);
            hi = hi.max(*g);
        }
    }
    let range = hi - lo;
    weight.par_iter_mut().enumerate().for_each(|(i, w)| {
        if !interior(i) {
            *w = T::zero();
            return;
        }
        let g = if range > T::zero() {
            (*w - lo) / range
        } else {
            T::zero()
        };
        let k = (T::one() - g).max(T::zero()).min(T::one());
        *w = k * k;
    });
}

/// `L_sv` for HWC normal maps (3 channels) and per-pixel weights; adds `scale * dL/d normal`
/// into `grad_normal` and `scale * dL/d depth_normal` into `grad_depth_normal`.
pub fn depth_normal_loss<T: Float + Send + Sync>(
    normal: &[T],
    depth_normal: &[T],
    weight: &[T],
    scale: T,
    grad_normal: &mut [T],
    grad_depth_normal: &mut [T],
) -> T {
    let n = weight.len();
    if normal.len() != 3 * n || depth_normal.len() != 3 * n || n == 0 {
        return T::nan();
    }
    let inv = T::one() / T::from(n).unwrap_or_else(T::one);
    let k = scale * inv;
    let sum: f64 = grad_normal
        .par_chunks_mut(3)
        .zip(grad_depth_normal.par_chunks_mut(3))
        .enumerate()
        .map(|(p, (gn, gd))| {
            let w = weight[p];
            let mut s = T::zero();
            for c in 0..3 {
                let d = depth_normal[3 * p + c] - normal[3 * p + c];
                s = s + d.abs();
                let sign = if d > T::zero() {
                    T::one()
                } else if d < T::zero() {
                    -T::one()
                } else {
                    T::zero()
                };
                gd[c] = gd[c] + k * w * sign;
                gn[c] = gn[c] - k * w * sign;
            }
            (w * s).to_f64().unwrap_or(f64::NAN)
        })
        .sum();
    T::from(sum).unwrap_or_else(T::nan) * inv
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::rng::Xoshiro256PlusPlus;

    #[test]
    fn edge_weight_is_zero_on_edges_and_border() {
        // Left half black, right half white: the step column has the largest gradient.
        let (w, h) = (8, 6);
        let gt: Vec<f64> = (0..w * h * 3)
            .map(|i| if (i / 3) % w >= 4 { 1.0 } else { 0.0 })
            .collect();
        let mut wt = vec![f64::NAN; w * h];
        edge_weight(&gt, w, h, 3, &mut wt);
        for y in 0..h {
            for x in 0..w {
                let v = wt[y * w + x];
                if x == 0 || y == 0 || x == w - 1 || y == h - 1 || x == 3 || x == 4 {
                    assert_eq!(v, 0.0, "({x},{y})");
                } else {
                    assert_eq!(v, 1.0, "({x},{y})");
                }
            }
        }
    }

    #[test]
    fn depth_normal_gradient_matches_finite_differences() {
        let n = 20;
        let mut rng = Xoshiro256PlusPlus::new(9);
        let a: Vec<f64> = (0..3 * n).map(|_| rng.uniform() - 0.5).collect();
        let b: Vec<f64> = (0..3 * n).map(|_| rng.uniform() - 0.5).collect();
        let w: Vec<f64> = (0..n).map(|_| rng.uniform()).collect();
        let mut ga = vec![0.0; 3 * n];
        let mut gb = vec![0.0; 3 * n];
        let l = depth_normal_loss(&a, &b, &w, 1.5, &mut ga, &mut gb);
        let eval = |a: &[f64], b: &[f64]| {
            let mut s1 = vec![0.0; 3 * n];
            let mut s2 = vec![0.0; 3 * n];
            depth_normal_loss(a, b, &w, 1.0, &mut s1, &mut s2)
        };
        assert!((l - eval(&a, &b)).abs() < 1e-15);
        let eps = 1e-7;
        for i in 0..3 * n {
            let (mut p, mut m) = (a.clone(), a.clone());
            p[i] += eps;
            m[i] -= eps;
            let fd = 1.5 * (eval(&p, &b) - eval(&m, &b)) / (2.0 * eps);
            assert!((fd - ga[i]).abs() < 1e-6, "normal {i}: {fd} vs {}", ga[i]);
            let (mut p, mut m) = (b.clone(), b.clone());
            p[i] += eps;
            m[i] -= eps;
            let fd = 1.5 * (eval(&a, &p) - eval(&a, &m)) / (2.0 * eps);
            assert!(
                (fd - gb[i]).abs() < 1e-6,
                "depth normal {i}: {fd} vs {}",
                gb[i]
            );
        }
    }
}
