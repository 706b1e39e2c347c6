//! The triangle mesh type shared by TSDF fusion, the proxy mesh, evaluation and the synthesiser.

/// Triangle mesh with optional per-vertex normals and colours and per-corner UVs.
///
/// Faces are counter-clockwise seen from outside (right-hand rule gives the outward normal).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// Per-vertex normals, if known.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Per-vertex colours in [0, 1], if known.
    pub colors: Option<Vec<[f32; 3]>>,
    /// Per-corner texture coordinates, `corner_uvs[face][corner]`, if the source had UVs.
    pub corner_uvs: Option<Vec<[[f32; 2]; 3]>>,
    /// Texture image referenced by the source (OBJ `mtllib` -> `map_Kd`), resolved to a path.
    pub texture: Option<std::path::PathBuf>,
}

impl Mesh {
    /// The axis-aligned box from corner `lo` to corner `hi`: 8 shared vertices, 12 outward
    /// (counter-clockwise) triangles.
    pub fn cuboid(lo: [f32; 3], hi: [f32; 3]) -> Self {
        let positions = (0..8u8)
            .map(|i| [0, 1, 2].map(|a| if i & (1 << a) != 0 { hi[a] } else { lo[a] }))
            .collect();
        let quads: [[u32; 4]; 6] = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        Mesh {
            positions,
            triangles: quads
                .iter()
                .flat_map(|&[a, b, c, d]| [[a, b, c], [a, c, d]])
                .collect(),
            ..Mesh::default()
        }
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    pub fn face_count(&self) -> usize {
        self.triangles.len()
    }

    /// Area-weighted face normal (un-normalised: length = 2 x area) of face `f`.
    pub fn face_normal_scaled(&self, f: usize) -> [f32; 3] {
        let [a, b, c] = self.triangles[f].map(|i| self.positions[i as usize]);
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ]
    }

    /// Axis-aligned bounding box (min, max); `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let first = *self.positions.first()?;
        Some(self.positions.iter().fold((first, first), |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])],
                [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])],
            )
        }))
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|f| {
                let n = self.face_normal_scaled(f);
                0.5 * f64::from(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
            })
            .sum()
    }
}
