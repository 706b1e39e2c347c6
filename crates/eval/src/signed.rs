//! Signed distance from points to a closed triangle mesh, negative inside: the exact closest
//! point (the mesh crate's [`FaceIndex`], about O(log F) per query) signed by the angle-weighted
//! pseudo-normal of the feature it lies on (Baerentzen & Aanaes 2005, "Signed distance computation
//! using the angle weighted pseudonormal"): the face normal inside a face, the sum of the two face
//! normals on an edge, the angle-weighted sum of the incident face normals at a vertex. For a
//! closed, consistently oriented surface `(q - c) . n` then has the sign of the side `q` is on,
//! even near sharp edges and vertices where the normal of the nearest face alone gets it wrong.
//!
//! [`SignedSurface::new`] checks what the sign needs: every edge shared by exactly two faces
//! (closedness is per edge, checked as given and, failing that, after merging exactly coincident
//! vertices, so an STL-style triangle soup qualifies), faces that agree on orientation, and a
//! non-zero signed volume (negative means inward-facing normals: the sign is flipped to keep
//! "negative = inside").
//!
//! Cost: building is O(F log F); a query is about O(log F) when the faces are of similar size
//! (the exact search widens by the largest face's radius) and grows with the query's distance
//! (floaters far from the surface visit more faces). 100k queries on the surface of a 25k-face
//! torus knot take about 0.2 s on 2 cores.
//!
//! Limitation: a union of closed components that touch or overlap (the synthesiser makes such
//! shapes) passes the per-edge check and is signed correctly near its visible surface, but a query
//! whose closest point lies on a part buried inside another component is signed relative to that
//! part alone, and a vertex where two components touch (a pinch) sums both fans of normals.
//! Measured on the synthesiser's `chair` (legs and back buried in the seat): of 2000 points
//! within 0.02 of its surface, 22 disagree with the union's winding number, 21 of them near
//! buried parts; `rings`, `lattice` and `torus-knot`: none.

use crate::error::EvalError;
use crate::sampling::validate_mesh;
use crate::synth::shapes::signed_volume;
use glam::DVec3;
use mesh::cleanup::edge_manifold_report;
use mesh::spatial::FaceIndex;
use mesh::Mesh;
use rayon::prelude::*;
use std::borrow::Cow;
use std::collections::HashMap;

/// A closest point within this fraction of its face's longest edge from a vertex or an edge is
/// taken to lie on it. Rounding puts a computed closest point about 1e-16 (relative to the
/// coordinates) off its feature; and calling an interior point "on the edge" is harmless, because
/// the edge's pseudo-normal still makes an acute angle with the face normal.
const FEATURE_TOLERANCE: f64 = 1e-9;

/// Below this fraction of the bounding box's diagonal cubed, a signed volume counts as zero.
const ZERO_VOLUME: f64 = 1e-12;

/// `face_across_edge` entry of an edge with no second face (cannot happen once the mesh passed
/// the closedness check; kept so a lookup never panics).
const NO_FACE: u32 = u32::MAX;

/// Why a ground truth cannot give signed distances. The messages are written to be shown as is.
#[derive(Debug, thiserror::Error)]
pub enum Unsignable {
    #[error(transparent)]
    Invalid(#[from] EvalError),
    #[error(
        "the ground truth is not closed ({boundary_edges} boundary and {non_manifold_edges} \
         non-manifold edges; every edge must be shared by exactly two faces), so it has no inside"
    )]
    Open {
        boundary_edges: usize,
        non_manifold_edges: usize,
    },
    #[error(
        "the ground truth's faces disagree on orientation across {edges} edges, so their normals \
         cannot tell inside from outside"
    )]
    Inconsistent { edges: usize },
    #[error("the ground truth encloses no volume (signed volume {volume:e}), so it has no inside")]
    NoVolume { volume: f64 },
}

/// A closed mesh prepared for signed-distance queries.
pub struct SignedSurface {
    index: FaceIndex,
    positions: Vec<DVec3>,
    triangles: Vec<[u32; 3]>,
    /// Unit normal of each face (zero for a zero-area face).
    face_normals: Vec<DVec3>,
    /// Angle-weighted sum of the unit normals of the faces around each vertex.
    vertex_normals: Vec<DVec3>,
    /// `face_across_edge[f][k]`: the other face on edge `k` (corners `k`, `k + 1`) of face `f`.
    face_across_edge: Vec<[u32; 3]>,
    /// The ground truth's normals point inward; every sign is negated.
    flipped: bool,
}

impl SignedSurface {
    /// Prepares `gt`; fails (with the reason) when it is invalid, open, inconsistently oriented
    /// or flat.
    pub fn new(gt: &Mesh) -> Result<Self, Unsignable> {
        validate_mesh(gt, "ground-truth mesh")?;
        let mesh = closed_version(gt)?;
        let volume = signed_volume(&mesh);
        // Finite: the positions were validated.
        if volume.abs() <= ZERO_VOLUME * diagonal(&mesh).powi(3) {
            return Err(Unsignable::NoVolume { volume });
        }
        let index = FaceIndex::new(&mesh).ok_or(Unsignable::NoVolume { volume })?;
        let positions: Vec<DVec3> = mesh
            .positions
            .iter()
            .map(|p| DVec3::from_array(p.map(f64::from)))
            .collect();
        let triangles = mesh.triangles.clone();
        let face_normals: Vec<DVec3> = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| positions[v as usize]);
                (b - a).cross(c - a).normalize_or_zero()
            })
            .collect();
        let vertex_normals = angle_weighted_normals(&positions, &triangles, &face_normals);
        let face_across_edge = faces_across_edges(&triangles);
        Ok(Self {
            index,
            positions,
            triangles,
            face_normals,
            vertex_normals,
            face_across_edge,
            flipped: volume < 0.0,
        })
    }

    /// Whether the ground truth was inward-oriented (and the sign convention flipped to match).
    pub fn flipped(&self) -> bool {
        self.flipped
    }

    /// Signed distance from `q` to the surface: negative inside, zero on it.
    pub fn signed_distance(&self, q: DVec3) -> f64 {
        let nearest = self.index.nearest_exact(q);
        if nearest.distance == 0.0 {
            return 0.0;
        }
        let normal = self.pseudo_normal(nearest.face as usize, nearest.point);
        // A zero dot product (only possible for degenerate geometry) counts as outside.
        let outside = (q - nearest.point).dot(normal) >= 0.0;
        if outside != self.flipped {
            nearest.distance
        } else {
            -nearest.distance
        }
    }

    /// [`Self::signed_distance`] for every query, in parallel.
    pub fn signed_distances(&self, queries: &[[f64; 3]]) -> Vec<f64> {
        queries
            .par_iter()
            .map(|q| self.signed_distance(DVec3::from_array(*q)))
            .collect()
    }

    /// The pseudo-normal at `point`, the closest point to a query on face `f`.
    fn pseudo_normal(&self, f: usize, point: DVec3) -> DVec3 {
        let t = self.triangles[f];
        let corners = t.map(|v| self.positions[v as usize]);
        let longest = (0..3)
            .map(|k| corners[k].distance(corners[(k + 1) % 3]))
            .fold(0.0, f64::max);
        let tol2 = (FEATURE_TOLERANCE * longest).powi(2);
        if let Some(k) = (0..3).find(|&k| corners[k].distance_squared(point) <= tol2) {
            return self.vertex_normals[t[k] as usize];
        }
        let on_edge =
            |k: usize| segment_distance_squared(point, corners[k], corners[(k + 1) % 3]) <= tol2;
        if let Some(k) = (0..3).find(|&k| on_edge(k)) {
            let across = self.face_across_edge[f][k];
            let other = self
                .face_normals
                .get(across as usize)
                .copied()
                .unwrap_or(DVec3::ZERO);
            return self.face_normals[f] + other;
        }
        self.face_normals[f]
    }
}

/// `gt` if it is closed and consistently oriented as given, else the same mesh with exactly
/// coincident vertices merged (and the faces that became degenerate dropped), if that is.
/// Welding is the fallback, not the rule, so that separate closed components which merely touch
/// stay separate rather than becoming non-manifold where they meet.
fn closed_version(gt: &Mesh) -> Result<Cow<'_, Mesh>, Unsignable> {
    let mut report = edge_manifold_report(gt);
    let mut mesh = Cow::Borrowed(gt);
    if !report.is_watertight() {
        let welded = weld_coincident_vertices(gt);
        report = edge_manifold_report(&welded);
        mesh = Cow::Owned(welded);
    }
    if !report.is_watertight() {
        return Err(Unsignable::Open {
            boundary_edges: report.boundary_edges,
            non_manifold_edges: report.non_manifold_edges,
        });
    }
    if !report.is_consistently_oriented() {
        return Err(Unsignable::Inconsistent {
            edges: report.inconsistent_edges,
        });
    }
    Ok(mesh)
}

/// Merges vertices with bit-identical positions (-0 and +0 alike) and drops faces that then
/// repeat a vertex. Exact, O(V) with a hash map (a tolerance search is not needed for this).
fn weld_coincident_vertices(mesh: &Mesh) -> Mesh {
    let key = |p: [f32; 3]| p.map(|c| (c + 0.0).to_bits());
    let mut first_with_key: HashMap<[u32; 3], u32> = HashMap::with_capacity(mesh.positions.len());
    let welded_from_vertex: Vec<u32> = mesh
        .positions
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let i = u32::try_from(i).unwrap_or(u32::MAX);
            *first_with_key.entry(key(p)).or_insert(i)
        })
        .collect();
    let triangles = mesh
        .triangles
        .iter()
        .map(|t| t.map(|v| welded_from_vertex[v as usize]))
        .filter(|[a, b, c]| a != b && b != c && a != c)
        .collect();
    Mesh {
        positions: mesh.positions.clone(),
        triangles,
        ..Mesh::default()
    }
}

/// Length of the bounding box's diagonal (0 for a mesh without vertices).
fn diagonal(mesh: &Mesh) -> f64 {
    mesh.bounds().map_or(0.0, |(lo, hi)| {
        (0..3)
            .map(|k| (f64::from(hi[k]) - f64::from(lo[k])).powi(2))
            .sum::<f64>()
            .sqrt()
    })
}

/// Per vertex, the sum over incident faces of (the face's angle at the vertex) x (its normal).
/// Angle weighting makes the result independent of how the surface around the vertex is
/// triangulated, which is what makes the sign test exact at vertices.
fn angle_weighted_normals(
    positions: &[DVec3],
    triangles: &[[u32; 3]],
    face_normals: &[DVec3],
) -> Vec<DVec3> {
    let mut normals = vec![DVec3::ZERO; positions.len()];
    for (t, n) in triangles.iter().zip(face_normals) {
        for k in 0..3 {
            let p = positions[t[k] as usize];
            let u = positions[t[(k + 1) % 3] as usize] - p;
            let v = positions[t[(k + 2) % 3] as usize] - p;
            // atan2 stays finite (0) for zero-length edges, where acos of a normalised dot would not.
            let angle = u.cross(v).length().atan2(u.dot(v));
            normals[t[k] as usize] += angle * *n;
        }
    }
    normals
}

/// For every face and edge, the other face on that edge ([`NO_FACE`] if none, or the last of
/// several: only closed edge-manifold meshes reach here).
fn faces_across_edges(triangles: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut uses: Vec<(u64, u32, usize)> = Vec::with_capacity(3 * triangles.len());
    for (f, t) in triangles.iter().enumerate() {
        let f = u32::try_from(f).unwrap_or(u32::MAX);
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            uses.push(((u64::from(a.min(b)) << 32) | u64::from(a.max(b)), f, k));
        }
    }
    uses.sort_unstable();
    let mut across = vec![[NO_FACE; 3]; triangles.len()];
    for pair in uses.chunk_by(|x, y| x.0 == y.0) {
        if let [(_, f, k), (_, g, j)] = pair {
            across[*f as usize][*k] = *g;
            across[*g as usize][*j] = *f;
        }
    }
    across
}

/// Squared distance from `p` to segment `ab`.
fn segment_distance_squared(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let l2 = ab.length_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + t * ab).distance_squared(p)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::synth::shapes::{bumpy_sphere, torus_knot};
    use scene::rng::SplitMix64;

    /// The unit cube [0, 1]^3 as 12 outward (counter-clockwise) triangles on 8 shared vertices.
    pub(crate) fn cube() -> Mesh {
        Mesh::cuboid([0.0; 3], [1.0; 3])
    }

    /// Every face reversed.
    pub(crate) fn inverted(mesh: &Mesh) -> Mesh {
        let mut m = mesh.clone();
        for t in &mut m.triangles {
            t.swap(1, 2);
        }
        m
    }

    fn v(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }

    /// Points around the cube's corner (1, 1, 1) and its edges, with their exact signed distances.
    fn cube_cases(e: f64) -> Vec<(DVec3, f64)> {
        vec![
            // Outside a corner (closest point: the vertex), on the diagonal and off it.
            (v(1.0 + e, 1.0 + e, 1.0 + e), e * 3f64.sqrt()),
            (v(1.0 + 2.0 * e, 1.0 + e, 1.0 + 0.1 * e), e * 5.01f64.sqrt()),
            (v(-e, -e, -e), e * 3f64.sqrt()),
            (v(-e, 1.0 + 0.1 * e, -3.0 * e), e * 10.01f64.sqrt()),
            // Outside an edge (closest point: on the edge).
            (v(1.0 + e, 0.5, 1.0 + e), e * 2f64.sqrt()),
            (v(0.3, -e, -2.0 * e), e * 5f64.sqrt()),
            (v(1.0 + 3.0 * e, 0.7, 1.0 + 0.01 * e), e * 9.0001f64.sqrt()),
            // Inside near the corner and the edges (closest point: a face).
            (v(1.0 - e, 1.0 - e, 1.0 - e), -e),
            (v(1.0 - e, 1.0 - 2.0 * e, 1.0 - 3.0 * e), -e),
            (v(1.0 - e, 0.5, 1.0 - 2.0 * e), -e),
            (v(2.0 * e, e, 0.5), -e),
            // Over the diagonal that splits a face in two (a flat edge) and a face interior.
            (v(0.5, 0.5, 1.0 + e), e),
            (v(0.25, 0.75, -e), e),
            (v(0.5, 0.5, 1.0 - e), -e),
        ]
    }

    fn assert_cube_signs(surface: &SignedSurface) {
        for e in [1e-2, 1e-4, 1e-6] {
            for (q, want) in cube_cases(e) {
                let got = surface.signed_distance(q);
                assert!(
                    (got - want).abs() <= 1e-9 * want.abs() + 1e-15,
                    "{q}: got {got}, want {want}"
                );
            }
        }
        assert!(surface.signed_distance(v(1.0, 0.5, 0.5)).abs() < 1e-15);
    }

    #[test]
    fn cube_points_near_corners_and_edges_get_the_right_sign_and_distance() {
        let surface = SignedSurface::new(&cube()).expect("closed");
        assert!(!surface.flipped());
        assert_cube_signs(&surface);
    }

    #[test]
    fn inward_cubes_and_triangle_soups_are_signed_like_the_outward_cube() {
        let surface = SignedSurface::new(&inverted(&cube())).expect("closed");
        assert!(surface.flipped());
        assert_cube_signs(&surface);
        // Every triangle on its own three vertices, as an STL export writes them.
        let c = cube();
        let soup = Mesh {
            positions: c
                .triangles
                .iter()
                .flat_map(|t| t.map(|i| c.positions[i as usize]))
                .collect(),
            triangles: (0..12u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect(),
            ..Mesh::default()
        };
        assert_cube_signs(&SignedSurface::new(&soup).expect("closed after welding"));
    }

    #[test]
    fn open_inconsistent_flat_and_invalid_meshes_are_refused_with_the_reason() {
        let mut open = cube();
        open.triangles.truncate(10);
        let e = SignedSurface::new(&open).err().expect("open");
        assert!(matches!(
            e,
            Unsignable::Open {
                boundary_edges: 4,
                non_manifold_edges: 0
            }
        ));
        assert!(e.to_string().contains("not closed"), "{e}");
        let mut flipped_face = cube();
        flipped_face.triangles[3].swap(1, 2);
        let e = SignedSurface::new(&flipped_face)
            .err()
            .expect("inconsistent");
        assert!(matches!(e, Unsignable::Inconsistent { edges: 3 }), "{e}");
        // A triangle and its reverse: closed, consistent, no volume.
        let flat = Mesh {
            positions: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            triangles: vec![[0, 1, 2], [0, 2, 1]],
            ..Mesh::default()
        };
        assert!(matches!(
            SignedSurface::new(&flat),
            Err(Unsignable::NoVolume { .. })
        ));
        let mut bad = cube();
        bad.triangles[0][0] = 99;
        assert!(matches!(
            SignedSurface::new(&bad),
            Err(Unsignable::Invalid(_))
        ));
    }

    /// Inside test for a convex polytope: below every face plane.
    fn inside_convex(m: &Mesh, q: DVec3) -> bool {
        m.triangles.iter().all(|t| {
            let [a, b, c] = t.map(|i| DVec3::from_array(m.positions[i as usize].map(f64::from)));
            (b - a).cross(c - a).dot(q - a) < 0.0
        })
    }

    #[test]
    fn sharp_tetrahedron_edges_and_vertices_need_the_pseudo_normal() {
        // A regular tetrahedron: dihedral angles of 70.5 degrees, so outside an edge or a vertex
        // the offset from the closest point can make an obtuse angle with a face's normal.
        let s = 1.0 / 3f32.sqrt();
        let tetra = Mesh {
            positions: vec![[s, s, s], [s, -s, -s], [-s, s, -s], [-s, -s, s]],
            triangles: vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]],
            ..Mesh::default()
        };
        let surface = SignedSurface::new(&tetra).expect("closed");
        assert!(!surface.flipped());
        let mut rng = SplitMix64::new(9);
        let mut face_normal_wrong = 0;
        for _ in 0..4000 {
            let q = v(rng.next_f64(), rng.next_f64(), rng.next_f64()) * 1.6 - DVec3::splat(0.8);
            let d = surface.signed_distance(q);
            assert_eq!(d < 0.0, inside_convex(&tetra, q), "{q}: {d}");
            let nearest = surface.index.nearest_exact(q);
            let n = surface.face_normals[nearest.face as usize];
            face_normal_wrong += usize::from(((q - nearest.point).dot(n) < 0.0) != (d < 0.0));
        }
        // The test is discriminating: the nearest face's own normal fails for some of these.
        assert!(face_normal_wrong > 50, "{face_normal_wrong}");
    }

    /// The unit cube with its top replaced by a pyramidal pit down to the apex (0.5, 0.5, 0.1)
    /// (vertex 8), the wall on the y = 0 side split into `m + 1` thin triangles at the apex
    /// (vertices 9.. on its top edge, which the y = 0 side face shares). Returns the mesh.
    fn pit(m: u32) -> Mesh {
        let mut mesh = cube();
        mesh.triangles.retain(|t| !t.iter().all(|&v| v >= 4)); // the top face (z = 1)
        mesh.triangles
            .retain(|t| *t != [0, 1, 5] && *t != [0, 5, 4]); // the y = 0 face
        mesh.positions.push([0.5, 0.5, 0.1]);
        let edge: Vec<u32> = std::iter::once(4)
            .chain((1..=m).map(|j| {
                mesh.positions.push([j as f32 / (m + 1) as f32, 0.0, 1.0]);
                8 + j
            }))
            .chain(std::iter::once(5))
            .collect();
        for w in edge.windows(2) {
            mesh.triangles.push([w[0], w[1], 8]); // pit wall, up and towards +y
            mesh.triangles.push([0, w[1], w[0]]); // side face y = 0, fanned from vertex 0
        }
        mesh.triangles.push([0, 1, 5]);
        mesh.triangles
            .extend_from_slice(&[[5, 7, 8], [7, 6, 8], [6, 4, 8]]);
        mesh
    }

    #[test]
    fn angle_weighting_signs_points_under_an_unevenly_triangulated_pit() {
        let mesh = pit(30);
        let surface = SignedSurface::new(&mesh).expect("closed");
        let apex = DVec3::from_array(mesh.positions[8].map(f64::from)); // (0.5, 0.5, 0.1) in f32
                                                                        // Without angle weights the 31 thin triangles of one wall would tilt the apex normal
                                                                        // towards +y; the sum of the face normals around the apex, counted once per face:
        let unweighted: DVec3 = (0..mesh.triangles.len())
            .filter(|&f| mesh.triangles[f].contains(&8))
            .map(|f| surface.face_normals[f])
            .sum();
        let mut rng = SplitMix64::new(2);
        let mut unweighted_wrong = 0;
        for _ in 0..200 {
            // Below the apex, tilted up to 56 degrees towards -y or +y: inside the solid, in the
            // cone of directions at least 90 degrees from every wall edge (u . (0.5, 0.5, 0.9) < 0),
            // whose closest point is the apex. Beyond 31 degrees towards +y the unweighted normal
            // is wrong.
            let (a, b) = (0.4 * rng.next_f64() - 0.2, 3.0 * rng.next_f64() - 1.5);
            let u = v(a, b, -1.0).normalize();
            let q = apex + 0.01 * u;
            assert!((surface.index.nearest_exact(q).point - apex).length() < 1e-9);
            let d = surface.signed_distance(q);
            assert!((d + 0.01).abs() < 1e-9, "{q}: {d}");
            unweighted_wrong += usize::from((q - apex).dot(unweighted) >= 0.0);
        }
        assert!(unweighted_wrong > 20, "{unweighted_wrong}");
        // Just above the apex, in the pit: outside.
        assert!(surface.signed_distance(apex + v(0.0, 0.0, 1e-3)) > 0.0);
    }

    /// Generalised winding number of a closed mesh at `q` (van Oosterom & Strackee solid angles):
    /// 1 inside, 0 outside, an independent reference for the sign.
    fn winding_number(m: &Mesh, q: DVec3) -> f64 {
        let total: f64 = m
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] =
                    t.map(|i| DVec3::from_array(m.positions[i as usize].map(f64::from)) - q);
                let (la, lb, lc) = (a.length(), b.length(), c.length());
                let det = a.dot(b.cross(c));
                let div = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
                2.0 * det.atan2(div)
            })
            .sum();
        total / (4.0 * std::f64::consts::PI)
    }

    #[test]
    fn signs_agree_with_the_winding_number_near_non_convex_surfaces() {
        for (name, m) in [
            ("bumpy sphere", bumpy_sphere(3)),
            ("torus knot", torus_knot(2, 3, 128, 12)),
        ] {
            let surface = SignedSurface::new(&m).expect("closed");
            let samples = crate::sampling::sample_surface_uniform(&m, 600, 4);
            let mut rng = SplitMix64::new(5);
            let mut inside = 0;
            for p in &samples {
                // Offsets in random directions and at random scales, so queries land near faces,
                // edges and vertices, concave and convex, on both sides.
                let dir = v(rng.next_f64(), rng.next_f64(), rng.next_f64()) - DVec3::splat(0.5);
                let q = DVec3::from_array(*p) + dir.normalize_or_zero() * 0.05 * rng.next_f64();
                let d = surface.signed_distance(q);
                let w = winding_number(&m, q);
                assert!((w - w.round()).abs() < 1e-6, "{name}: winding {w}");
                assert_eq!(d < 0.0, w > 0.5, "{name}: {q} d={d} w={w}");
                inside += usize::from(d < 0.0);
            }
            assert!((200..400).contains(&inside), "{name}: {inside} of 600");
        }
    }
}
