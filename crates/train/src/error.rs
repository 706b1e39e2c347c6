//! `TrainError`: everything that stops training, each naming what failed and where.

use std::path::PathBuf;

/// Why training (or a checkpoint, or the final mesh) failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("iteration {iteration}: {tensor} is not finite (value {value}){view}")]
    NonFinite {
        iteration: usize,
        tensor: String,
        value: f64,
        /// ", view 'NAME'" when known, else empty.
        view: String,
    },
    #[error("render failed: {0}")]
    Render(#[from] splat::render::RenderError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a usable checkpoint: {what}")]
    Checkpoint { path: PathBuf, what: String },
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("the scene cannot be trained: {0}")]
    Scene(String),
    #[error("mesh extraction failed: {0}")]
    Mesh(String),
    #[error("device backend: {0}")]
    Device(String),
}

impl TrainError {
    /// Wraps an I/O error with its file.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// A non-finite `value` of `tensor` at `iteration`, in training view `view`.
    pub fn non_finite(iteration: usize, tensor: &str, value: f64, view: &str) -> Self {
        Self::NonFinite {
            iteration,
            tensor: tensor.to_string(),
            value,
            view: format!(", view '{view}'"),
        }
    }
}
