//! Mesh and point-cloud files: PLY (any encoding, via `scene::ply`) and Wavefront OBJ.
//!
//! [`read_mesh`] picks the reader by extension. Polygons are fan-triangulated on read, indices are
//! range-checked, and non-finite vertex positions are rejected (an error naming the vertex), so
//! every `Mesh` that leaves this module is safe for spatial queries and rasterisation.
//! [`write_mesh_ply`] writes binary little-endian PLY with the property names MeshLab, Blender,
//! Open3D and trimesh expect; [`write_mesh_obj`] writes OBJ (plus an MTL when the mesh has a
//! texture).

mod obj;
mod ply;
mod points;

pub use obj::{read_mesh_obj, write_mesh_obj};
pub use ply::{mesh_from_ply, read_mesh_ply, write_mesh_ply};
pub use points::{read_points_ply, write_points_ply, PlyPoints};

use crate::Mesh;
use std::path::{Path, PathBuf};

/// Why a mesh or point file cannot be read or written. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshIoError {
    #[error(transparent)]
    Ply(#[from] scene::ply::PlyError),
    #[error("{}: cannot access file: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: unknown mesh extension (expected .ply or .obj)", path.display())]
    UnknownExtension { path: PathBuf },
    #[error("{}: line {line}: {reason}", path.display())]
    Obj {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    #[error("{}: face {face}: {reason}", path.display())]
    BadFace {
        path: PathBuf,
        face: usize,
        reason: String,
    },
    #[error("{}: vertex {vertex} has a non-finite position", path.display())]
    NonFinite { path: PathBuf, vertex: usize },
}

/// Reads a mesh from `.ply` or `.obj` (extension case-insensitive).
pub fn read_mesh(path: &Path) -> Result<Mesh, MeshIoError> {
    match extension(path).as_deref() {
        Some("ply") => read_mesh_ply(path),
        Some("obj") => read_mesh_obj(path),
        _ => Err(MeshIoError::UnknownExtension {
            path: path.to_path_buf(),
        }),
    }
}

/// Writes a mesh as `.ply` (binary little-endian) or `.obj` by extension.
pub fn write_mesh(path: &Path, mesh: &Mesh) -> Result<(), MeshIoError> {
    match extension(path).as_deref() {
        Some("ply") => write_mesh_ply(path, mesh),
        Some("obj") => write_mesh_obj(path, mesh),
        _ => Err(MeshIoError::UnknownExtension {
            path: path.to_path_buf(),
        }),
    }
}

fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

/// Checks that every position is finite.
fn check_finite(path: &Path, positions: &[[f32; 3]]) -> Result<(), MeshIoError> {
    match positions
        .iter()
        .position(|p| !p.iter().all(|x| x.is_finite()))
    {
        Some(vertex) => Err(MeshIoError::NonFinite {
            path: path.to_path_buf(),
            vertex,
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests;
