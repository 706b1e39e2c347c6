//! Mesh PLY: `vertex` with `x y z` (any scalar type), optional `nx ny nz` and `red green blue`
//! (integers scaled by their type's maximum, floats taken as [0, 1]); `face` with a
//! `vertex_indices` (or `vertex_index`) list of any count/index types, fan-triangulated, and an
//! optional MeshLab-style `texcoord` list (2 floats per corner) for per-corner UVs.

use super::{check_finite, MeshIoError};
use crate::Mesh;
use scene::ply::{read_ply, write_ply, Element, Format, PlyData, ScalarType, Values};
use std::path::Path;

/// Reads a mesh PLY; a file without a `face` element gives a mesh without triangles.
pub fn read_mesh_ply(path: &Path) -> Result<Mesh, MeshIoError> {
    mesh_from_ply(&read_ply(path)?)
}

/// Three scalar columns as `[f32; 3]` rows, if all present.
pub(super) fn triple(
    data: &PlyData,
    element: &str,
    names: [&str; 3],
) -> Result<Option<Vec<[f32; 3]>>, MeshIoError> {
    let Some(e) = data.element(element) else {
        return Ok(None);
    };
    if !names.iter().all(|n| e.has(n)) {
        return Ok(None);
    }
    let [a, b, c] = [
        data.column_f32(element, names[0])?,
        data.column_f32(element, names[1])?,
        data.column_f32(element, names[2])?,
    ];
    Ok(Some(
        a.iter()
            .zip(&b)
            .zip(&c)
            .map(|((&x, &y), &z)| [x, y, z])
            .collect(),
    ))
}

/// `red green blue` in [0, 1]: integer types are divided by their maximum (255 for uchar).
pub(super) fn colours(data: &PlyData, element: &str) -> Result<Option<Vec<[f32; 3]>>, MeshIoError> {
    let Some(raw) = triple(data, element, ["red", "green", "blue"])? else {
        return Ok(None);
    };
    let max = match data.column_values(element, "red")?.scalar_type() {
        ScalarType::F32 | ScalarType::F64 => 1.0,
        ScalarType::U16 | ScalarType::I16 => 65535.0,
        ScalarType::U32 | ScalarType::I32 => 4_294_967_295.0,
        ScalarType::U8 | ScalarType::I8 => 255.0,
    };
    Ok(Some(raw.into_iter().map(|c| c.map(|x| x / max)).collect()))
}

/// Converts decoded PLY data to a mesh (see the module docs for the properties used).
pub fn mesh_from_ply(data: &PlyData) -> Result<Mesh, MeshIoError> {
    let path = data.source.as_path();
    data.require_element("vertex")?;
    let positions = triple(data, "vertex", ["x", "y", "z"])?.ok_or_else(|| {
        scene::ply::PlyError::MissingProperty {
            path: path.to_path_buf(),
            element: "vertex".into(),
            property: "x, y, z".into(),
        }
    })?;
    check_finite(path, &positions)?;
    let normals = triple(data, "vertex", ["nx", "ny", "nz"])?;
    let colors = colours(data, "vertex")?;

    let mut triangles = Vec::new();
    let mut corner_uvs = None;
    if let Some(face) = data.element("face") {
        let name = if face.has("vertex_indices") {
            "vertex_indices"
        } else {
            "vertex_index"
        };
        let (offsets, indices) = data.list_i64("face", name)?;
        let uvs = match face.column("texcoord") {
            Some(_) => Some(data.list_f32("face", "texcoord")?),
            None => None,
        };
        let nv = positions.len();
        let mut uv_out = Vec::new();
        triangles.reserve(face.count);
        for (f, w) in offsets.windows(2).enumerate() {
            let poly = indices.get(w[0]..w[1]).unwrap_or(&[]);
            let bad = |reason: String| MeshIoError::BadFace {
                path: path.to_path_buf(),
                face: f,
                reason,
            };
            if poly.len() < 3 {
                return Err(bad(format!("{} vertices (at least 3 needed)", poly.len())));
            }
            let mut idx = Vec::with_capacity(poly.len());
            for &i in poly {
                match u32::try_from(i) {
                    Ok(u) if (u as usize) < nv => idx.push(u),
                    _ => return Err(bad(format!("vertex index {i} out of range (0..{nv})"))),
                }
            }
            let face_uv = uvs.as_ref().and_then(|(uo, uv)| {
                let (a, b) = (*uo.get(f)?, *uo.get(f + 1)?);
                (b - a == 2 * poly.len()).then(|| uv.get(a..b)).flatten()
            });
            for k in 1..idx.len() - 1 {
                triangles.push([idx[0], idx[k], idx[k + 1]]);
                if uvs.is_some() {
                    let corner =
                        |c: usize| face_uv.map_or([0.0, 0.0], |u| [u[2 * c], u[2 * c + 1]]);
                    uv_out.push([corner(0), corner(k), corner(k + 1)]);
                }
            }
        }
        if uvs.is_some() {
            corner_uvs = Some(uv_out);
        }
    }
    Ok(Mesh {
        positions,
        triangles,
        normals,
        colors,
        corner_uvs,
        texture: None,
    })
}

/// The `vertex` element: float `x y z`, then float `nx ny nz` and uchar `red green blue` (from
/// colours in [0, 1]) when present with one per position.
pub(super) fn vertex_element(
    positions: &[[f32; 3]],
    normals: Option<&[[f32; 3]]>,
    colors: Option<&[[f32; 3]]>,
) -> Element {
    let n = positions.len();
    let axis = |v: &[[f32; 3]], a: usize| Values::F32(v.iter().map(|p| p[a]).collect());
    let mut vertex = Element::new("vertex")
        .with_scalar("x", axis(positions, 0))
        .with_scalar("y", axis(positions, 1))
        .with_scalar("z", axis(positions, 2));
    if let Some(nr) = normals.filter(|v| v.len() == n) {
        vertex = vertex
            .with_scalar("nx", axis(nr, 0))
            .with_scalar("ny", axis(nr, 1))
            .with_scalar("nz", axis(nr, 2));
    }
    if let Some(c) = colors.filter(|v| v.len() == n) {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let byte = |a: usize| {
            Values::U8(
                c.iter()
                    .map(|p| (p[a].clamp(0.0, 1.0) * 255.0).round() as u8)
                    .collect(),
            )
        };
        vertex = vertex
            .with_scalar("red", byte(0))
            .with_scalar("green", byte(1))
            .with_scalar("blue", byte(2));
    }
    vertex
}

/// Builds the PLY data written by [`write_mesh_ply`].
pub(super) fn mesh_to_ply(mesh: &Mesh) -> PlyData {
    let vertex = vertex_element(
        &mesh.positions,
        mesh.normals.as_deref(),
        mesh.colors.as_deref(),
    );
    let faces = mesh.triangles.len();
    let offsets: Vec<usize> = (0..=faces).map(|f| 3 * f).collect();
    #[allow(clippy::cast_possible_wrap)]
    let indices = Values::I32(mesh.triangles.iter().flatten().map(|&i| i as i32).collect());
    let mut face =
        Element::new("face").with_list("vertex_indices", ScalarType::U8, offsets, indices);
    if let Some(uv) = mesh.corner_uvs.as_ref().filter(|u| u.len() == faces) {
        let offsets = (0..=faces).map(|f| 6 * f).collect();
        let values = Values::F32(uv.iter().flatten().flatten().copied().collect());
        face = face.with_list("texcoord", ScalarType::U8, offsets, values);
    }
    let mut data = PlyData::new();
    data.elements = vec![vertex, face];
    data
}

/// Writes binary little-endian PLY: float `x y z`, optional float `nx ny nz`, optional uchar
/// `red green blue`, `face` with `list uchar int vertex_indices` and, with UVs, `list uchar float
/// texcoord`. Optional attributes whose length does not match are left out.
pub fn write_mesh_ply(path: &Path, mesh: &Mesh) -> Result<(), MeshIoError> {
    Ok(write_ply(
        path,
        &mesh_to_ply(mesh),
        Format::BinaryLittleEndian,
    )?)
}
