//! Mesh cleanup for extracted surfaces (ALGORITHM.md section 8): connected components, keeping
//! the K largest, dropping degenerate faces and unreferenced vertices, merging near-duplicate
//! vertices, and an edge report for watertightness and orientation checks.
//!
//! Every operation returns a new `Mesh` and keeps the optional attributes in step: per-vertex
//! normals/colours follow their vertices, per-corner UVs follow their faces.

use crate::Mesh;
use std::collections::HashMap;

/// Keeps the faces for which `keep(face)` is true (with their corner UVs); vertices untouched.
pub(crate) fn filter_faces(mesh: &Mesh, keep: impl Fn(usize) -> bool) -> Mesh {
    let kept: Vec<usize> = (0..mesh.triangles.len()).filter(|&f| keep(f)).collect();
    Mesh {
        triangles: kept.iter().map(|&f| mesh.triangles[f]).collect(),
        corner_uvs: mesh
            .corner_uvs
            .as_ref()
            .filter(|u| u.len() == mesh.triangles.len())
            .map(|u| kept.iter().map(|&f| u[f]).collect()),
        ..mesh.clone()
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

/// Connected components of faces sharing a vertex: `(component_of_face, count)`, components
/// numbered 0.. in order of their first face.
pub fn connected_components(mesh: &Mesh) -> (Vec<u32>, usize) {
    let n = u32::try_from(mesh.positions.len()).unwrap_or(u32::MAX);
    let mut parent: Vec<u32> = (0..n).collect();
    for t in &mesh.triangles {
        for &v in &t[1..] {
            let (a, b) = (find(&mut parent, t[0]), find(&mut parent, v));
            // Attach to the smaller root so labels do not depend on union order.
            parent[a.max(b) as usize] = a.min(b);
        }
    }
    let mut label_of_root: HashMap<u32, u32> = HashMap::new();
    let mut component_of_face = Vec::with_capacity(mesh.triangles.len());
    for t in &mesh.triangles {
        let r = find(&mut parent, t[0]);
        let next = u32::try_from(label_of_root.len()).unwrap_or(u32::MAX);
        component_of_face.push(*label_of_root.entry(r).or_insert(next));
    }
    let count = label_of_root.len();
    (component_of_face, count)
}

/// Keeps the `k` components with the most faces (ties: the earlier component), then drops the
/// vertices no kept face uses.
pub fn keep_largest_components(mesh: &Mesh, k: usize) -> Mesh {
    let (component_of_face, count) = connected_components(mesh);
    let mut sizes = vec![0usize; count];
    for &c in &component_of_face {
        sizes[c as usize] += 1;
    }
    let mut order: Vec<usize> = (0..count).collect();
    order.sort_by_key(|&c| (std::cmp::Reverse(sizes[c]), c));
    let mut keep = vec![false; count];
    for &c in order.iter().take(k) {
        keep[c] = true;
    }
    remove_unreferenced_vertices(&filter_faces(mesh, |f| keep[component_of_face[f] as usize]))
}

/// Drops vertices no face references, renumbering faces and per-vertex attributes.
pub fn remove_unreferenced_vertices(mesh: &Mesh) -> Mesh {
    let mut new_from_old = vec![u32::MAX; mesh.positions.len()];
    let mut old_from_new = Vec::new();
    for t in &mesh.triangles {
        for &v in t {
            if new_from_old[v as usize] == u32::MAX {
                new_from_old[v as usize] = u32::try_from(old_from_new.len()).unwrap_or(u32::MAX);
                old_from_new.push(v as usize);
            }
        }
    }
    let n = mesh.positions.len();
    let pick = |a: &Option<Vec<[f32; 3]>>| {
        a.as_ref()
            .filter(|a| a.len() == n)
            .map(|a| old_from_new.iter().map(|&o| a[o]).collect())
    };
    Mesh {
        positions: old_from_new.iter().map(|&o| mesh.positions[o]).collect(),
        triangles: mesh
            .triangles
            .iter()
            .map(|t| t.map(|v| new_from_old[v as usize]))
            .collect(),
        normals: pick(&mesh.normals),
        colors: pick(&mesh.colors),
        corner_uvs: mesh.corner_uvs.clone(),
        texture: mesh.texture.clone(),
    }
}

/// Twice the area of face `f`, in f64.
fn double_area(mesh: &Mesh, f: usize) -> f64 {
    let [a, b, c] = mesh.triangles[f].map(|i| mesh.positions[i as usize].map(f64::from));
    let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ];
    (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
}

/// Drops faces with a repeated vertex index or an area `<= min_area` (0 drops exactly
/// collinear faces only).
pub fn remove_degenerate_faces(mesh: &Mesh, min_area: f64) -> Mesh {
    filter_faces(mesh, |f| {
        let [a, b, c] = mesh.triangles[f];
        a != b && b != c && a != c && 0.5 * double_area(mesh, f) > min_area
    })
}

/// Merges vertices within `tolerance` of an earlier vertex into it (the earliest such vertex;
/// chains are not followed, so every merged vertex is within `tolerance` of its representative),
/// then drops faces that became degenerate and vertices left unused. Representatives keep their
/// own normals and colours.
pub fn merge_close_vertices(mesh: &Mesh, tolerance: f32) -> Mesh {
    let tol = f64::from(tolerance.max(0.0));
    let cell = if tol > 0.0 { tol } else { 1.0 };
    #[allow(clippy::cast_possible_truncation)]
    let key = |p: [f32; 3]| p.map(|x| (f64::from(x) / cell).floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    let mut rep = Vec::with_capacity(mesh.positions.len());
    for (i, &p) in mesh.positions.iter().enumerate() {
        let k = key(p);
        let mut best: Option<u32> = None;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) else {
                        continue;
                    };
                    for &r in list {
                        let q = mesh.positions[r as usize];
                        let d2: f64 = (0..3)
                            .map(|a| (f64::from(p[a]) - f64::from(q[a])).powi(2))
                            .sum();
                        if d2 <= tol * tol && best.is_none_or(|b| r < b) {
                            best = Some(r);
                        }
                    }
                }
            }
        }
        let i = u32::try_from(i).unwrap_or(u32::MAX);
        match best {
            Some(r) => rep.push(r),
            None => {
                grid.entry(k).or_default().push(i);
                rep.push(i);
            }
        }
    }
    let merged = Mesh {
        triangles: mesh
            .triangles
            .iter()
            .map(|t| t.map(|v| rep[v as usize]))
            .collect(),
        ..mesh.clone()
    };
    let merged = filter_faces(&merged, |f| {
        let [a, b, c] = merged.triangles[f];
        a != b && b != c && a != c
    });
    remove_unreferenced_vertices(&merged)
}

/// The standard cleanup after TSDF extraction: degenerate faces, then the `keep` largest
/// components (all when `keep == 0`), then unreferenced vertices.
pub fn clean_extracted(mesh: &Mesh, keep: usize) -> Mesh {
    let m = remove_degenerate_faces(mesh, 0.0);
    if keep == 0 {
        remove_unreferenced_vertices(&m)
    } else {
        keep_largest_components(&m, keep)
    }
}

/// Edge statistics of a triangle mesh.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EdgeReport {
    /// Distinct undirected edges.
    pub edges: usize,
    /// Edges used by exactly one face.
    pub boundary_edges: usize,
    /// Edges used by more than two faces.
    pub non_manifold_edges: usize,
    /// Edges used by two faces that traverse it in the same direction (orientation flips).
    pub inconsistent_edges: usize,
}

impl EdgeReport {
    /// Closed and edge-manifold: every edge has exactly two faces.
    pub fn is_watertight(&self) -> bool {
        self.boundary_edges == 0 && self.non_manifold_edges == 0
    }

    /// No two faces disagree on the direction of a shared edge.
    pub fn is_consistently_oriented(&self) -> bool {
        self.inconsistent_edges == 0
    }
}

/// Counts boundary, non-manifold and inconsistently oriented edges.
pub fn edge_manifold_report(mesh: &Mesh) -> EdgeReport {
    // (undirected key, +1 if traversed low -> high).
    let mut directed: Vec<(u64, bool)> = Vec::with_capacity(3 * mesh.triangles.len());
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a == b {
                continue;
            }
            let (lo, hi) = (a.min(b), a.max(b));
            directed.push(((u64::from(lo) << 32) | u64::from(hi), a < b));
        }
    }
    directed.sort_unstable();
    let mut report = EdgeReport::default();
    for group in directed.chunk_by(|x, y| x.0 == y.0) {
        report.edges += 1;
        match group {
            [_] => report.boundary_edges += 1,
            [a, b] => report.inconsistent_edges += usize::from(a.1 == b.1),
            _ => report.non_manifold_edges += 1,
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unit cube as 12 outward triangles.
    fn cube(offset: [f32; 3], scale: f32) -> Mesh {
        Mesh::cuboid(offset, offset.map(|o| o + scale))
    }

    fn concat(a: &Mesh, b: &Mesh) -> Mesh {
        let n = u32::try_from(a.positions.len()).expect("small");
        let mut m = a.clone();
        m.positions.extend_from_slice(&b.positions);
        m.triangles
            .extend(b.triangles.iter().map(|t| t.map(|v| v + n)));
        m
    }

    fn signed_volume(m: &Mesh) -> f64 {
        m.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| glam::Vec3::from(m.positions[i as usize]).as_dvec3());
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn cube_is_watertight_and_outward() {
        let c = cube([0.0; 3], 1.0);
        let r = edge_manifold_report(&c);
        assert_eq!(
            r,
            EdgeReport {
                edges: 18,
                ..EdgeReport::default()
            }
        );
        assert!(r.is_watertight() && r.is_consistently_oriented());
        assert!((signed_volume(&c) - 1.0).abs() < 1e-9);
        let mut flipped = c.clone();
        flipped.triangles[0].swap(1, 2);
        let r = edge_manifold_report(&flipped);
        assert_eq!(r.inconsistent_edges, 3);
        let mut open = c;
        open.triangles.pop();
        let r = edge_manifold_report(&open);
        assert_eq!((r.boundary_edges, r.is_watertight()), (3, false));
        let mut fin = cube([0.0; 3], 1.0);
        fin.positions.push([0.5, 0.5, 2.0]);
        fin.triangles.push([0, 1, 8]);
        assert_eq!(edge_manifold_report(&fin).non_manifold_edges, 1);
    }

    #[test]
    fn components_keep_the_largest_and_renumber() {
        let big = cube([0.0; 3], 1.0);
        let mut small = cube([5.0; 3], 0.5);
        // Two adjacent sides (sharing the edge 0-1): one component of 4 faces.
        small.triangles = [0, 1, 4, 5].map(|f| small.triangles[f]).to_vec();
        let mut m = concat(&small, &big);
        m.colors = Some((0..16).map(|i| [i as f32, 0.0, 0.0]).collect());
        m.positions.push([9.0; 3]); // unreferenced
        m.colors.as_mut().expect("colours").push([99.0; 3]);
        let (labels, count) = connected_components(&m);
        assert_eq!(count, 2);
        assert_eq!(labels.iter().filter(|&&c| c == 1).count(), 12);
        let kept = keep_largest_components(&m, 1);
        assert_eq!((kept.vertex_count(), kept.face_count()), (8, 12));
        assert!(edge_manifold_report(&kept).is_watertight());
        assert!((signed_volume(&kept) - 1.0).abs() < 1e-9);
        // Colours followed their vertices (the big cube's were 8..16).
        assert!(kept
            .colors
            .expect("colours")
            .iter()
            .all(|c| (8.0..16.0).contains(&c[0])));
        assert_eq!(keep_largest_components(&m, 5).face_count(), 16);
    }

    #[test]
    fn degenerate_faces_are_dropped() {
        let mut m = cube([0.0; 3], 1.0);
        m.positions.push([2.0, 2.0, 2.0]); // collinear with 0 and 7 (1,1,1)
        m.triangles.push([0, 7, 8]);
        m.triangles.push([1, 1, 2]);
        m.corner_uvs = Some(vec![[[0.0; 2]; 3]; m.triangles.len()]);
        let c = remove_degenerate_faces(&m, 0.0);
        assert_eq!(c.face_count(), 12);
        assert_eq!(c.corner_uvs.as_ref().map(Vec::len), Some(12));
        assert_eq!(clean_extracted(&m, 1).vertex_count(), 8);
    }

    #[test]
    fn merging_welds_a_split_cube() {
        // Duplicate every vertex per face (a "soup"), jitter within 1e-5, and weld.
        let c = cube([0.0; 3], 1.0);
        let mut soup = Mesh::default();
        for (f, t) in c.triangles.iter().enumerate() {
            for (k, &v) in t.iter().enumerate() {
                let p = c.positions[v as usize];
                let j = 1e-6 * ((f * 3 + k) % 7) as f32;
                soup.positions.push([p[0] + j, p[1] - j, p[2]]);
            }
            let b = u32::try_from(3 * f).expect("small");
            soup.triangles.push([b, b + 1, b + 2]);
        }
        assert_eq!(edge_manifold_report(&soup).boundary_edges, 36);
        let welded = merge_close_vertices(&soup, 1e-4);
        assert_eq!((welded.vertex_count(), welded.face_count()), (8, 12));
        let r = edge_manifold_report(&welded);
        assert!(r.is_watertight() && r.is_consistently_oriented());
        // A tolerance below the jitter leaves some vertices apart.
        assert!(merge_close_vertices(&soup, 1e-7).vertex_count() > 8);
        // Collapsing a whole face removes it.
        let tiny = cube([0.0; 3], 1e-3);
        assert_eq!(merge_close_vertices(&tiny, 0.01).face_count(), 0);
    }
}
