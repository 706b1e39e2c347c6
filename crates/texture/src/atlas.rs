//! UV unwrapping with `uvunwrap` (pure Rust, after xatlas): the mesh is cut into charts grown
//! within a normal cone, each chart is flattened (LSCM refined by as-rigid-as-possible steps,
//! split and retried until no triangle flips or overlaps), and the charts are packed by shape into
//! one `size x size` page at the highest texel density that fits, `padding` empty texels around
//! each chart (charts are at least `2 x padding` apart), so a bilinear fetch inside a chart never
//! reads a texel of another. The result is bit-identical for any thread count.
//!
//! (The `xatlas-rs` crate was tried first: it builds, but does not link on Linux, because its
//! pre-generated bindings carry MSVC-mangled symbol names.)
//!
//! Coordinates are texel coordinates: x right, y down, texel (i, j) covers `[i, i+1] x [j, j+1]`,
//! row 0 is the first row of the PNG. The OBJ writer turns them into `vt` (v up).

use crate::TextureError;

/// How to unwrap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AtlasOptions {
    /// Texture side in texels (a power of two).
    pub size: u32,
    /// Empty texels around each chart (charts end up at least `2 x padding` apart).
    pub padding: u32,
}

impl Default for AtlasOptions {
    fn default() -> Self {
        Self {
            size: 2048,
            padding: 4,
        }
    }
}

/// A mesh's UV atlas: the unwrapper splits vertices along chart seams, so UV vertices are
/// separate from position vertices.
#[derive(Clone, Debug, PartialEq)]
pub struct Atlas {
    pub size: u32,
    /// UV vertices in texel coordinates (see the module docs).
    pub uv: Vec<[f32; 2]>,
    /// The mesh vertex each UV vertex belongs to.
    pub position_from_uv: Vec<u32>,
    /// Per face (in the mesh's order), the UV vertex of each corner.
    pub face_uv: Vec<[u32; 3]>,
    /// Number of charts.
    pub charts: usize,
}

impl Atlas {
    /// The three corner UVs of face `f` (texel coordinates).
    pub fn face_uvs(&self, f: usize) -> [[f32; 2]; 3] {
        self.face_uv[f].map(|k| self.uv[k as usize])
    }
}

/// Checks that a mesh has faces and that every index is in range.
pub fn check_mesh(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Result<(), TextureError> {
    if triangles.is_empty() {
        return Err(TextureError::NoFaces);
    }
    for (face, t) in triangles.iter().enumerate() {
        if let Some(&vertex) = t.iter().find(|&&v| v as usize >= positions.len()) {
            return Err(TextureError::BadIndex {
                face,
                vertex,
                count: positions.len(),
            });
        }
    }
    Ok(())
}

/// Unwraps a mesh into a `size x size` atlas (see the module docs).
pub fn unwrap(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    options: &AtlasOptions,
) -> Result<Atlas, TextureError> {
    crate::check_size(options.size)?;
    check_mesh(positions, triangles)?;
    let _span = tracing::trace_span!("uv_atlas").entered();
    let indices: Vec<u32> = triangles.iter().flatten().copied().collect();
    let input = uvunwrap::MeshInput::new(positions, &indices);
    let unwrap_options = uvunwrap::Options {
        density: uvunwrap::Density::Auto {
            page_size: options.size,
        },
        padding: options.padding,
        ..uvunwrap::Options::default()
    };
    let atlas =
        uvunwrap::generate(&[input], &unwrap_options).map_err(|e| TextureError::Unwrap {
            reason: e.to_string(),
        })?;
    if atlas.page_count > 1 {
        return Err(TextureError::Unwrap {
            reason: format!(
                "the {} charts need {} pages of {}x{} texels; use a larger --size",
                atlas.chart_count, atlas.page_count, options.size, options.size
            ),
        });
    }
    let Some(out) = atlas.meshes.first() else {
        return Err(TextureError::EmptyAtlas);
    };
    if atlas.chart_count == 0 || out.indices.len() != indices.len() {
        return Err(TextureError::EmptyAtlas);
    }
    // Page coordinates in [0, 1] of a `width x height` page (the height may be cropped).
    let (w, h) = (atlas.width as f32, atlas.height as f32);
    let side = options.size as f32;
    let uv = out
        .vertices
        .iter()
        .map(|v| {
            [
                (v.uv[0] * w).clamp(0.0, side),
                (v.uv[1] * h).clamp(0.0, side),
            ]
        })
        .collect();
    Ok(Atlas {
        size: options.size,
        uv,
        position_from_uv: out.vertices.iter().map(|v| v.xref).collect(),
        face_uv: out
            .indices
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
        charts: atlas.chart_count as usize,
    })
}
