//! Helpers shared by the mesh integration tests (`crate::common`).

use mesh::isosurface::IsoMesh;
use mesh::Mesh;
use std::collections::HashMap;

/// A triangle mesh as vertex positions and index triples.
pub trait Triangles {
    fn positions(&self) -> &[[f32; 3]];
    fn triangles(&self) -> &[[u32; 3]];
}

impl Triangles for Mesh {
    fn positions(&self) -> &[[f32; 3]] {
        &self.positions
    }
    fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }
}

impl Triangles for IsoMesh {
    fn positions(&self) -> &[[f32; 3]] {
        &self.positions
    }
    fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }
}

/// Asserts each directed edge appears once and its reverse once (closed, consistently oriented
/// 2-manifold edges); returns the Euler characteristic.
pub fn assert_closed_oriented(m: &impl Triangles) -> i64 {
    let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
    for t in m.triangles() {
        for e in 0..3 {
            *directed.entry((t[e], t[(e + 1) % 3])).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &directed {
        assert_eq!(n, 1, "directed edge {a}->{b} appears {n} times");
        assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}-{b} is open");
    }
    let edges = directed.len() as i64 / 2;
    m.positions().len() as i64 - edges + m.triangles().len() as i64
}

/// Volume enclosed by the mesh (positive for outward-facing triangles).
pub fn signed_volume(m: &impl Triangles) -> f64 {
    let p = m.positions();
    m.triangles()
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| p[v as usize].map(f64::from));
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        })
        .sum()
}
