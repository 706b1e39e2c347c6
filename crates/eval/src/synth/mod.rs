//! The scene synthesiser: renders a mesh with known geometry into a posed image set (Blender and
//! COLMAP layouts), so reconstruction can be scored against exact ground truth.

pub mod shapes;
