//! Scene loading for toposurfel: the camera type and its conventions, dataset readers (COLMAP,
//! NeRF-synthetic/Blender, instant-ngp, DTU), image loading and downscaling, masks, train/test
//! splits, neighbour-view selection, and the generic PLY reader/writer the other crates share.

pub mod camera;
pub mod colmap;
mod colmap_scene;
pub mod dataset;
mod decode;
pub mod distortion;
pub mod error;
pub mod focus;
pub mod images;
pub mod load;
pub mod neighbours;
pub mod options;
pub mod ply;
pub mod resample;
pub mod rng;
pub mod simd;
pub mod summary;
pub mod test_data;
mod transforms;

pub use camera::{Camera, CameraError};
pub use dataset::{camera_extent, ImageGray, ImageRgb, PointCloud, Scene, SceneFormat, View};
pub use distortion::{Distortion, LensModel};
pub use error::SceneError;
pub use focus::camera_focus;
pub use load::{detect_format, load_cameras, load_scene, SceneCameras, ViewSource};
pub use neighbours::{neighbours, NeighbourParams};
pub use options::LoadOptions;
pub use summary::SceneSummary;
