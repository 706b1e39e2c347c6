//! Nearest-neighbour distances between point sets (k-d tree from kiddo, queries in parallel):
//! the core of every mesh metric.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

/// A static k-d tree over a non-empty point set.
pub struct NearestIndex {
    tree: ImmutableKdTree<f64, 3>,
}

impl NearestIndex {
    /// Builds the index; `points` must be non-empty and finite (checked by the callers).
    pub fn new(points: &[[f64; 3]]) -> Self {
        Self {
            tree: ImmutableKdTree::new_from_slice(points),
        }
    }

    /// Euclidean distance from each query to its nearest indexed point.
    pub fn distances(&self, queries: &[[f64; 3]]) -> Vec<f64> {
        queries
            .par_iter()
            .map(|q| self.tree.nearest_one::<SquaredEuclidean>(q).distance.sqrt())
            .collect()
    }
}

/// Distance from each of `queries` to the nearest of `targets` (non-empty).
pub fn nearest_distances(targets: &[[f64; 3]], queries: &[[f64; 3]]) -> Vec<f64> {
    NearestIndex::new(targets).distances(queries)
}

/// Mean of the values below `max` (all when `max` is infinite); `None` when none qualify.
pub fn mean_below(values: &[f64], max: f64) -> Option<f64> {
    let (sum, n) = values
        .iter()
        .filter(|&&d| d < max)
        .fold((0.0, 0usize), |(s, n), &d| (s + d, n + 1));
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::rng::SplitMix64;

    #[test]
    fn matches_brute_force_including_degenerate_sets() {
        let mut rng = SplitMix64::new(5);
        // A plane of points with many equal coordinates (z = 0 for all) and duplicates.
        let mut targets: Vec<[f64; 3]> = (0..2000)
            .map(|i| [f64::from(i % 40) * 0.1, f64::from(i / 40) * 0.1, 0.0])
            .collect();
        targets.extend_from_slice(&targets.clone()[..100]);
        let queries: Vec<[f64; 3]> = (0..500)
            .map(|_| {
                [
                    rng.next_f64() * 4.0,
                    rng.next_f64() * 5.0,
                    rng.next_f64() - 0.5,
                ]
            })
            .collect();
        let fast = nearest_distances(&targets, &queries);
        for (q, d) in queries.iter().zip(&fast) {
            let brute = targets
                .iter()
                .map(|t| {
                    ((t[0] - q[0]).powi(2) + (t[1] - q[1]).powi(2) + (t[2] - q[2]).powi(2)).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            assert!((brute - d).abs() < 1e-12);
        }
        assert_eq!(mean_below(&[1.0, 2.0, 30.0], 20.0), Some(1.5));
        assert_eq!(mean_below(&[30.0], 20.0), None);
    }
}
