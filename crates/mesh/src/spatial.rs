//! Spatial queries on meshes and point sets: exact point-to-triangle distance and closest point
//! (Ericson, Real-Time Collision Detection 5.1.5, in f64), nearest face for many query points and
//! nearest point in a point set, parallel over queries.
//!
//! [`FaceIndex`] is a k-d tree (kiddo) over face centroids. Its centroid mode returns the face
//! whose centroid is nearest, as the authors' code does for mesh-guided surfel evolution; its
//! exact mode returns the truly nearest face: the nearest-centroid face gives an upper bound `D`
//! on the distance, and any face closer than `D` has its centroid within `D + r_f` of the query
//! (`r_f` the face's centroid-to-vertex radius), so checking the centroids within
//! `D + max r_f` (each pruned by its own `r_f`) is exact.

use crate::Mesh;
use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

/// Closest point to `p` on triangle `abc` (degenerate triangles included).
pub fn closest_point_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    // The edge branches divide by an edge's squared length (d1 - d3 = |ab|^2, d2 - d6 = |ac|^2,
    // (d4 - d3) + (d5 - d6) = |bc|^2): a triangle with two equal corners reaches them with 0 / 0,
    // so it goes to its edges instead.
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        if d1 - d3 <= 0.0 {
            return closest_on_edges(p, a, b, c);
        }
        let v = d1 / (d1 - d3);
        return a + v * ab;
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        if d2 - d6 <= 0.0 {
            return closest_on_edges(p, a, b, c);
        }
        let w = d2 / (d2 - d6);
        return a + w * ac;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        if (d4 - d3) + (d5 - d6) <= 0.0 {
            return closest_on_edges(p, a, b, c);
        }
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + w * (c - b);
    }
    let denom = va + vb + vc;
    if denom.abs() <= f64::MIN_POSITIVE {
        // Degenerate (zero-area) triangle not caught above: fall back to its edges.
        return closest_on_edges(p, a, b, c);
    }
    let v = vb / denom;
    let w = vc / denom;
    a + ab * v + ac * w
}

fn closest_on_segment(p: DVec3, a: DVec3, b: DVec3) -> DVec3 {
    let ab = b - a;
    let l2 = ab.length_squared();
    if l2 <= 0.0 {
        return a;
    }
    a + ab * ((p - a).dot(ab) / l2).clamp(0.0, 1.0)
}

fn closest_on_edges(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    [
        closest_on_segment(p, a, b),
        closest_on_segment(p, b, c),
        closest_on_segment(p, c, a),
    ]
    .into_iter()
    .min_by(|x, y| x.distance_squared(p).total_cmp(&y.distance_squared(p)))
    .unwrap_or(a)
}

/// Squared distance from `p` to triangle `abc`.
pub fn point_triangle_distance_squared(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> f64 {
    closest_point_on_triangle(p, a, b, c).distance_squared(p)
}

/// Result of a nearest-face query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NearestFace {
    pub face: u32,
    /// Closest point on that face.
    pub point: DVec3,
    /// Euclidean distance from the query to `point`.
    pub distance: f64,
}

/// A k-d tree over a mesh's face centroids with the triangles kept for exact distances.
pub struct FaceIndex {
    tree: ImmutableKdTree<f64, 3>,
    /// Corners of each face, f64.
    corners: Vec<[DVec3; 3]>,
    /// Centroid-to-farthest-corner radius of each face.
    radius: Vec<f64>,
    max_radius: f64,
}

impl FaceIndex {
    /// Builds the index; `None` for a mesh without faces.
    pub fn new(mesh: &Mesh) -> Option<Self> {
        if mesh.triangles.is_empty() {
            return None;
        }
        let corners: Vec<[DVec3; 3]> = mesh
            .triangles
            .iter()
            .map(|t| t.map(|v| glam::Vec3::from(mesh.positions[v as usize]).as_dvec3()))
            .collect();
        let centroids: Vec<[f64; 3]> = corners
            .iter()
            .map(|[a, b, c]| ((*a + *b + *c) / 3.0).to_array())
            .collect();
        let radius: Vec<f64> = corners
            .iter()
            .zip(&centroids)
            .map(|(t, c)| {
                let c = DVec3::from_array(*c);
                t.iter().map(|v| v.distance(c)).fold(0.0, f64::max)
            })
            .collect();
        let max_radius = radius.iter().copied().fold(0.0, f64::max);
        Some(Self {
            tree: ImmutableKdTree::new_from_slice(&centroids),
            corners,
            radius,
            max_radius,
        })
    }

    fn exact(&self, face: usize, q: DVec3) -> NearestFace {
        let [a, b, c] = self.corners[face];
        let point = closest_point_on_triangle(q, a, b, c);
        NearestFace {
            face: u32::try_from(face).unwrap_or(u32::MAX),
            point,
            distance: point.distance(q),
        }
    }

    /// The face whose centroid is nearest to `q` (with the exact closest point on that face).
    pub fn nearest_by_centroid(&self, q: DVec3) -> NearestFace {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&q.to_array());
        self.exact(usize::try_from(nn.item).unwrap_or(0), q)
    }

    /// The truly nearest face to `q` (ties: the lower face index).
    pub fn nearest_exact(&self, q: DVec3) -> NearestFace {
        let mut best = self.nearest_by_centroid(q);
        let bound = best.distance + self.max_radius;
        for nn in self
            .tree
            .within_unsorted::<SquaredEuclidean>(&q.to_array(), bound * bound)
        {
            let f = usize::try_from(nn.item).unwrap_or(0);
            if nn.distance.sqrt() - self.radius[f] > best.distance {
                continue;
            }
            let cand = self.exact(f, q);
            if cand.distance < best.distance
                || (cand.distance == best.distance && cand.face < best.face)
            {
                best = cand;
            }
        }
        best
    }

    /// Nearest face for every query, in parallel; `exact` picks the mode (see the module docs).
    pub fn nearest_faces(&self, queries: &[[f32; 3]], exact: bool) -> Vec<NearestFace> {
        queries
            .par_iter()
            .map(|q| {
                let q = glam::Vec3::from(*q).as_dvec3();
                if exact {
                    self.nearest_exact(q)
                } else {
                    self.nearest_by_centroid(q)
                }
            })
            .collect()
    }
}

/// For each query, the index of and distance to the nearest of `points` (`None` if `points` is
/// empty), in parallel.
pub fn nearest_points(points: &[[f32; 3]], queries: &[[f32; 3]]) -> Option<Vec<(u32, f64)>> {
    if points.is_empty() {
        return None;
    }
    let p64: Vec<[f64; 3]> = points.iter().map(|p| p.map(f64::from)).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&p64);
    Some(
        queries
            .par_iter()
            .map(|q| {
                let nn = tree.nearest_one::<SquaredEuclidean>(&q.map(f64::from));
                (
                    u32::try_from(nn.item).unwrap_or(u32::MAX),
                    nn.distance.sqrt(),
                )
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    use scene::rng::SplitMix64;

    /// A vector with coordinates uniform in [-s/2, s/2).
    fn random_vec(rng: &mut SplitMix64, s: f64) -> DVec3 {
        DVec3::new(
            rng.next_f64() - 0.5,
            rng.next_f64() - 0.5,
            rng.next_f64() - 0.5,
        ) * s
    }

    /// Reference: minimise over a dense barycentric grid, then refine locally.
    fn brute_distance(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> f64 {
        let n = 400;
        let mut best = f64::INFINITY;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, v) = (f64::from(i) / f64::from(n), f64::from(j) / f64::from(n));
                let x = a + (b - a) * u + (c - a) * v;
                best = best.min(x.distance(p));
            }
        }
        best
    }

    #[test]
    fn closest_point_matches_dense_sampling_in_every_region() {
        let mut r = SplitMix64::new(7);
        for _ in 0..60 {
            let (a, b, c) = (
                random_vec(&mut r, 2.0),
                random_vec(&mut r, 2.0),
                random_vec(&mut r, 2.0),
            );
            let p = random_vec(&mut r, 4.0);
            let q = closest_point_on_triangle(p, a, b, c);
            let d = q.distance(p);
            let brute = brute_distance(p, a, b, c);
            // The grid spacing bounds the sampling error.
            assert!(d <= brute + 1e-12 && brute - d < 0.02, "{d} vs {brute}");
            // q lies in the triangle's plane, inside it (barycentrics >= 0).
            let n = (b - a).cross(c - a);
            assert!((q - a).dot(n).abs() < 1e-9 * n.length().max(1.0));
            let area = |x: DVec3, y: DVec3, z: DVec3| (y - x).cross(z - x).length();
            assert!((area(q, b, c) + area(a, q, c) + area(a, b, q) - area(a, b, c)).abs() < 1e-9);
        }
        // Degenerate triangles: a segment and a point.
        let (a, b) = (DVec3::ZERO, DVec3::X);
        let p = DVec3::new(0.5, 1.0, 0.0);
        assert!(
            (closest_point_on_triangle(p, a, b, b) - DVec3::new(0.5, 0.0, 0.0)).length() < 1e-12
        );
        assert!(
            (closest_point_on_triangle(p, a, b, DVec3::new(2.0, 0.0, 0.0))
                - DVec3::new(0.5, 0.0, 0.0))
            .length()
                < 1e-12
        );
        assert_eq!(closest_point_on_triangle(p, b, b, b), b);
    }

    fn random_mesh(r: &mut SplitMix64, faces: usize) -> Mesh {
        let mut m = Mesh::default();
        for f in 0..faces {
            let c = random_vec(r, 2.0);
            // Mix of small and a few large triangles, so the radius bound matters.
            let s = if f % 25 == 0 { 1.0 } else { 0.1 };
            for _ in 0..3 {
                m.positions
                    .push((c + random_vec(r, s)).as_vec3().to_array());
            }
            let b = u32::try_from(3 * f).expect("small");
            m.triangles.push([b, b + 1, b + 2]);
        }
        m
    }

    #[test]
    fn triangles_with_two_equal_corners_are_their_segment() {
        // Before the guard, a == b with p beside the segment a-c gave 0 / 0 (the Stanford
        // bunny has such faces).
        let mut r = SplitMix64::new(21);
        for _ in 0..200 {
            let (a, c, p) = (
                random_vec(&mut r, 2.0),
                random_vec(&mut r, 2.0),
                random_vec(&mut r, 4.0),
            );
            let want = closest_on_segment(p, a, c);
            for (x, y, z) in [(a, a, c), (a, c, a), (c, a, a)] {
                let q = closest_point_on_triangle(p, x, y, z);
                assert!(
                    q.is_finite() && (q - want).length() < 1e-12,
                    "{q} vs {want}"
                );
            }
            let q = closest_point_on_triangle(p, a, a, a);
            assert!((q - a).length() < 1e-12);
        }
    }

    #[test]
    fn exact_nearest_face_matches_brute_force() {
        let mut r = SplitMix64::new(11);
        let m = random_mesh(&mut r, 300);
        let index = FaceIndex::new(&m).expect("faces");
        let queries: Vec<[f32; 3]> = (0..400)
            .map(|_| random_vec(&mut r, 3.0).as_vec3().to_array())
            .collect();
        let exact = index.nearest_faces(&queries, true);
        let by_centroid = index.nearest_faces(&queries, false);
        let mut centroid_worse = 0;
        for ((q, e), c) in queries.iter().zip(&exact).zip(&by_centroid) {
            let q = glam::Vec3::from(*q).as_dvec3();
            let brute = (0..m.face_count())
                .map(|f| {
                    let [a, b, c] = m.triangles[f]
                        .map(|v| glam::Vec3::from(m.positions[v as usize]).as_dvec3());
                    point_triangle_distance_squared(q, a, b, c).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                (e.distance - brute).abs() < 1e-12,
                "{} vs {brute}",
                e.distance
            );
            assert!((e.point.distance(q) - e.distance).abs() < 1e-12);
            assert!(c.distance >= e.distance - 1e-12);
            centroid_worse += usize::from(c.distance > e.distance + 1e-9);
        }
        // The centroid mode is an approximation that is sometimes wrong on this mesh.
        assert!(centroid_worse > 0);
        assert!(FaceIndex::new(&Mesh::default()).is_none());
    }

    #[test]
    fn nearest_points_matches_brute_force() {
        let mut r = SplitMix64::new(3);
        // Grid points share coordinates on every axis (a hard case for k-d trees).
        let points: Vec<[f32; 3]> = (0..1000)
            .map(|i| [(i % 10) as f32, ((i / 10) % 10) as f32, (i / 100) as f32])
            .collect();
        let queries: Vec<[f32; 3]> = (0..200)
            .map(|_| (random_vec(&mut r, 12.0) + 4.5).as_vec3().to_array())
            .collect();
        let got = nearest_points(&points, &queries).expect("non-empty");
        for (q, (i, d)) in queries.iter().zip(&got) {
            let dist = |p: &[f32; 3]| {
                (0..3)
                    .map(|a| (f64::from(p[a]) - f64::from(q[a])).powi(2))
                    .sum::<f64>()
                    .sqrt()
            };
            let brute = points.iter().map(dist).fold(f64::INFINITY, f64::min);
            assert!((d - brute).abs() < 1e-9 && (dist(&points[*i as usize]) - brute).abs() < 1e-9);
        }
        assert!(nearest_points(&[], &queries).is_none());
    }
}
