//! Scene loading for toposurfel: the camera type and its conventions, dataset readers (COLMAP,
//! NeRF-synthetic/Blender, instant-ngp, DTU), image loading and downscaling, masks, train/test
//! splits, neighbour-view selection, and the generic PLY reader/writer the other crates share.

pub mod camera;
pub mod dataset;
pub mod test_data;

pub use camera::{Camera, CameraError};
pub use dataset::{camera_extent, ImageGray, ImageRgb, PointCloud, Scene, SceneFormat, View};
