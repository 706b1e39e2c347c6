//! The crate's integration tests, one module per file, linked into one test binary (one
//! link of the workspace instead of one per file; `cargo test -p CRATE --test integration
//! MODULE::` runs one file's tests).

mod bad_input;
mod common;
mod fuzz_colmap;
mod real_blender_fox;
mod real_colmap_beer;
mod synthetic_layouts;
