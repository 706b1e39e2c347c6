//! Point-cloud PLY (the `vertex` element only) for `toposurfel poisson` and evaluation: positions,
//! optional normals and colours, and every other scalar vertex property (such as a weight `w`)
//! as a named f32 column.

use super::ply::{colours, triple, vertex_element};
use super::{check_finite, MeshIoError};
use scene::ply::{read_ply, write_ply, Column, Format, PlyData, PlyError, Values};
use std::path::Path;

/// A point cloud read from PLY.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlyPoints {
    pub positions: Vec<[f32; 3]>,
    pub normals: Option<Vec<[f32; 3]>>,
    /// Colours in [0, 1] (uchar divided by 255).
    pub colors: Option<Vec<[f32; 3]>>,
    /// Other scalar vertex properties, in file order, converted to f32.
    pub extra: Vec<(String, Vec<f32>)>,
}

impl PlyPoints {
    /// The extra column `name`, if present.
    pub fn extra(&self, name: &str) -> Option<&[f32]> {
        self.extra
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }
}

const KNOWN: [&str; 9] = ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"];

/// Reads the `vertex` element of a PLY as points (faces, if any, are ignored). Non-finite
/// positions are rejected.
pub fn read_points_ply(path: &Path) -> Result<PlyPoints, MeshIoError> {
    let data = read_ply(path)?;
    let vertex = data.require_element("vertex")?;
    let positions =
        triple(&data, "vertex", ["x", "y", "z"])?.ok_or_else(|| PlyError::MissingProperty {
            path: path.to_path_buf(),
            element: "vertex".into(),
            property: "x, y, z".into(),
        })?;
    check_finite(path, &positions)?;
    let extra = vertex
        .properties
        .iter()
        .filter(|p| !KNOWN.contains(&p.name.as_str()))
        .filter_map(|p| match &p.column {
            Column::Scalar(v) => Some((p.name.clone(), v.to_f32())),
            Column::List { .. } => None,
        })
        .collect();
    Ok(PlyPoints {
        positions,
        normals: triple(&data, "vertex", ["nx", "ny", "nz"])?,
        colors: colours(&data, "vertex")?,
        extra,
    })
}

/// Writes points as binary little-endian PLY: float `x y z`, then float `nx ny nz`, uchar
/// `red green blue` and the float extra columns when present with matching lengths.
pub fn write_points_ply(path: &Path, points: &PlyPoints) -> Result<(), MeshIoError> {
    let n = points.positions.len();
    let mut e = vertex_element(
        &points.positions,
        points.normals.as_deref(),
        points.colors.as_deref(),
    );
    for (name, v) in points.extra.iter().filter(|(_, v)| v.len() == n) {
        e = e.with_scalar(name.clone(), Values::F32(v.clone()));
    }
    e.count = n;
    let mut data = PlyData::new();
    data.elements.push(e);
    Ok(write_ply(path, &data, Format::BinaryLittleEndian)?)
}
