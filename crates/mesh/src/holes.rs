//! Closing small holes of an extracted mesh (the optional repair of the initial mesh,
//! ALGORITHM.md section 4). A hole is a loop of boundary edges (directed edges whose reverse no
//! face uses); a loop of at most `max_edges` edges is closed by a fan around a new vertex at the
//! loop's centroid, each fan triangle using the reverse of its boundary edge, so the closed mesh
//! keeps the surrounding orientation. Loops through a vertex with several boundary edges out of
//! it (non-manifold pinches) are left open: tracing them is ambiguous.

use crate::Mesh;
use std::collections::{HashMap, HashSet};

/// What [`close_small_holes`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HoleReport {
    /// Boundary loops found (traceable ones).
    pub loops: usize,
    /// Loops closed (at most `max_edges` edges).
    pub closed: usize,
    /// Boundary edges left open (longer loops, pinched or untraceable boundaries).
    pub open_edges: usize,
}

/// Boundary loops of `mesh` as vertex sequences `v0 -> v1 -> ... -> v0` following the faces'
/// directed boundary edges, plus the number of boundary edges not on a traceable loop.
pub fn boundary_loops(mesh: &Mesh) -> (Vec<Vec<u32>>, usize) {
    let mut directed: HashSet<(u32, u32)> = HashSet::with_capacity(3 * mesh.triangles.len());
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a != b {
                directed.insert((a, b));
            }
        }
    }
    // Boundary edge a -> b: no face walks b -> a.
    let mut next: HashMap<u32, Vec<u32>> = HashMap::new();
    let mut boundary: Vec<(u32, u32)> = directed
        .iter()
        .filter(|&&(a, b)| !directed.contains(&(b, a)))
        .copied()
        .collect();
    // Deterministic loop order whatever the hash order.
    boundary.sort_unstable();
    for &(a, b) in &boundary {
        next.entry(a).or_default().push(b);
    }
    let mut used: HashSet<(u32, u32)> = HashSet::with_capacity(boundary.len());
    let mut loops = Vec::new();
    let mut stray = 0;
    for &(start, first) in &boundary {
        if used.contains(&(start, first)) {
            continue;
        }
        let mut seq = vec![start];
        let mut edges = vec![(start, first)];
        let (mut at, mut ok) = (first, true);
        while at != start {
            match next.get(&at).map(Vec::as_slice) {
                Some(&[b]) if !used.contains(&(at, b)) && edges.len() <= boundary.len() => {
                    seq.push(at);
                    edges.push((at, b));
                    at = b;
                }
                _ => {
                    ok = false;
                    break;
                }
            }
        }
        let pinched = next.get(&start).is_some_and(|v| v.len() > 1);
        for e in &edges {
            used.insert(*e);
        }
        if ok && !pinched {
            loops.push(seq);
        } else {
            stray += edges.len();
        }
    }
    (loops, stray)
}

/// Closes every boundary loop of 3 to `max_edges` edges by a centroid fan. The new vertices get
/// the mean colour and normal of their loop when the mesh has those; new faces are appended.
/// Corner UVs cannot be made up for the new faces, so a mesh that had them comes back without
/// them when a hole was closed.
pub fn close_small_holes(mesh: &Mesh, max_edges: usize) -> (Mesh, HoleReport) {
    let (loops, stray) = boundary_loops(mesh);
    let mut out = mesh.clone();
    let mut report = HoleReport {
        loops: loops.len(),
        open_edges: stray,
        ..HoleReport::default()
    };
    for seq in &loops {
        if seq.len() > max_edges || seq.len() < 3 {
            report.open_edges += seq.len();
            continue;
        }
        let centre = mean_of(seq.iter().map(|&v| out.positions[v as usize]));
        let c = out.positions.len() as u32;
        out.positions.push(centre);
        if let Some(colors) = out.colors.as_mut() {
            let m = mean_of(seq.iter().map(|&v| colors[v as usize]));
            colors.push(m);
        }
        if let Some(normals) = out.normals.as_mut() {
            let m = mean_of(seq.iter().map(|&v| normals[v as usize]));
            let l = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
            normals.push(if l > 0.0 { m.map(|x| x / l) } else { m });
        }
        for k in 0..seq.len() {
            let (a, b) = (seq[k], seq[(k + 1) % seq.len()]);
            out.triangles.push([b, a, c]);
        }
        report.closed += 1;
    }
    if report.closed > 0 {
        out.corner_uvs = None;
    }
    (out, report)
}

fn mean_of(values: impl Iterator<Item = [f32; 3]>) -> [f32; 3] {
    let (mut s, mut n) = ([0.0f64; 3], 0usize);
    for v in values {
        for k in 0..3 {
            s[k] += f64::from(v[k]);
        }
        n += 1;
    }
    s.map(|x| (x / n.max(1) as f64) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cleanup::edge_manifold_report;

    /// A UV sphere (closed, outward), `rings` x `segments`.
    fn sphere(rings: u32, segments: u32) -> Mesh {
        let mut positions = vec![[0.0, 0.0, 1.0]];
        for r in 1..rings {
            let th = std::f32::consts::PI * r as f32 / rings as f32;
            for s in 0..segments {
                let ph = 2.0 * std::f32::consts::PI * s as f32 / segments as f32;
                positions.push([th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()]);
            }
        }
        positions.push([0.0, 0.0, -1.0]);
        let south = positions.len() as u32 - 1;
        let ring = |r: u32, s: u32| 1 + (r - 1) * segments + s % segments;
        let mut triangles = Vec::new();
        for s in 0..segments {
            triangles.push([0, ring(1, s), ring(1, s + 1)]);
            triangles.push([south, ring(rings - 1, s + 1), ring(rings - 1, s)]);
        }
        for r in 1..rings - 1 {
            for s in 0..segments {
                let (a, b, c, d) = (
                    ring(r, s),
                    ring(r, s + 1),
                    ring(r + 1, s),
                    ring(r + 1, s + 1),
                );
                triangles.push([a, c, d]);
                triangles.push([a, d, b]);
            }
        }
        Mesh {
            positions,
            triangles,
            ..Mesh::default()
        }
    }

    fn outward(m: &Mesh) -> bool {
        m.triangles.iter().all(|t| {
            let p = t.map(|i| glam::Vec3::from(m.positions[i as usize]));
            let n = (p[1] - p[0]).cross(p[2] - p[0]);
            n.dot(p[0] + p[1] + p[2]) > 0.0
        })
    }

    #[test]
    fn the_sphere_starts_closed_and_outward() {
        let m = sphere(12, 16);
        assert!(edge_manifold_report(&m).is_watertight());
        assert!(outward(&m));
        assert_eq!(boundary_loops(&m), (Vec::new(), 0));
    }

    #[test]
    fn small_holes_close_watertight_and_outward_large_ones_stay() {
        let full = sphere(12, 16);
        // A small hole: the two faces of one quad (a 4-edge loop) ...
        let quad = 2 * 16 + 5 * 16 * 2 + 2 * 3;
        // ... and a large one: the whole north cap (16 faces, a 16-edge loop).
        let holed = Mesh {
            triangles: full
                .triangles
                .iter()
                .enumerate()
                .filter(|&(f, t)| f != quad && f != quad + 1 && t[0] != 0)
                .map(|(_, t)| *t)
                .collect(),
            ..full.clone()
        };
        let (loops, stray) = boundary_loops(&holed);
        let mut sizes: Vec<usize> = loops.iter().map(Vec::len).collect();
        sizes.sort_unstable();
        assert_eq!((sizes, stray), (vec![4, 16], 0));
        let (closed, report) = close_small_holes(&holed, 8);
        assert_eq!(
            report,
            HoleReport {
                loops: 2,
                closed: 1,
                open_edges: 16
            }
        );
        assert_eq!(edge_manifold_report(&closed).boundary_edges, 16);
        assert!(edge_manifold_report(&closed).is_consistently_oriented());
        let (all, report) = close_small_holes(&holed, 16);
        assert_eq!(report.closed, 2);
        let r = edge_manifold_report(&all);
        assert!(r.is_watertight() && r.is_consistently_oriented(), "{r:?}");
        assert!(outward(&all));
        assert_eq!(all.positions.len(), full.positions.len() + 2);
    }
}
