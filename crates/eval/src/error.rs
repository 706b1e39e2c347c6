//! The errors of the evaluation crate: every variant says which input (a file or a named argument)
//! is at fault and why, so the CLI can print it as is.

use crate::mat::MatError;
use std::path::PathBuf;

/// Why an evaluation cannot run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{what}: the mesh has no faces")]
    NoFaces { what: String },
    #[error("{what}: no points to evaluate")]
    NoPoints { what: String },
    #[error("{what}: vertex {index} is not finite ({x}, {y}, {z})")]
    NonFiniteVertex {
        what: String,
        index: usize,
        x: f64,
        y: f64,
        z: f64,
    },
    #[error("{what}: face {face} refers to vertex {index}, but there are {count} vertices")]
    BadFaceIndex {
        what: String,
        face: usize,
        index: u32,
        count: usize,
    },
    #[error("{what}: {reason}")]
    BadInput { what: String, reason: String },
    #[error(transparent)]
    Mat(#[from] MatError),
    #[error(transparent)]
    Ply(#[from] scene::ply::PlyError),
    #[error(transparent)]
    MeshIo(#[from] mesh::io::MeshIoError),
    #[error("{}: {reason}", path.display())]
    File { path: PathBuf, reason: String },
}
