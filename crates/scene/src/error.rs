//! `SceneError`: everything that can go wrong while reading a scene folder. Every variant names
//! the file (or folder) and the problem, so the CLI can print it as one paragraph and exit 1.

use crate::camera::CameraError;
use std::path::PathBuf;

/// Why a scene (or one of its files) cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{path}: scene folder does not exist or is not a folder")]
    MissingFolder { path: PathBuf },

    #[error(
        "{path}: not a recognised scene layout (expected a COLMAP model in sparse/0 or sparse/, \
         transforms_train.json (Blender) or transforms.json (instant-ngp))"
    )]
    UnknownLayout { path: PathBuf },

    #[error("{path}: {what} is missing")]
    MissingFile { path: PathBuf, what: &'static str },

    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error(
        "{path}: truncated: reading {what} needs {needed} bytes at offset {offset}, \
         but the file ends after {len} bytes"
    )]
    Truncated {
        path: PathBuf,
        what: String,
        offset: usize,
        needed: usize,
        len: usize,
    },

    #[error("{path}: corrupt data: {what}")]
    Corrupt { path: PathBuf, what: String },

    #[error("{path}:{line}: {what}")]
    Parse {
        path: PathBuf,
        line: usize,
        what: String,
    },

    #[error("{path}: malformed JSON at line {line}, column {column}: {message}")]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },

    #[error(
        "{path}: camera model {model} is not supported (supported: SIMPLE_PINHOLE, PINHOLE, \
         SIMPLE_RADIAL, RADIAL, OPENCV)"
    )]
    UnsupportedCameraModel { path: PathBuf, model: String },

    #[error("{path}: image '{name}' is listed but {image} does not exist")]
    MissingImage {
        path: PathBuf,
        name: String,
        image: PathBuf,
    },

    #[error("{path}: cannot decode image: {message}")]
    Decode { path: PathBuf, message: String },

    #[error(
        "{path}: image is {found_width}x{found_height} but {what} says \
         {expected_width}x{expected_height}"
    )]
    InconsistentSize {
        path: PathBuf,
        what: String,
        expected_width: u32,
        expected_height: u32,
        found_width: u32,
        found_height: u32,
    },

    #[error("{path}: invalid camera: {source}")]
    Camera {
        path: PathBuf,
        #[source]
        source: CameraError,
    },

    #[error("{path}: the scene has no training images")]
    NoImages { path: PathBuf },

    #[error("invalid load option: {0}")]
    Option(String),
}

impl SceneError {
    /// Wraps an I/O error with the file it happened on.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// A corrupt-data error.
    pub fn corrupt(path: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        Self::Corrupt {
            path: path.into(),
            what: what.into(),
        }
    }

    /// Wraps a serde_json error with its line and column.
    pub fn json(path: impl Into<PathBuf>, e: &serde_json::Error) -> Self {
        Self::Json {
            path: path.into(),
            line: e.line(),
            column: e.column(),
            // serde's Display appends " at line L column C": keep only the reason.
            message: e
                .to_string()
                .split(" at line ")
                .next()
                .unwrap_or_default()
                .to_string(),
        }
    }
}
