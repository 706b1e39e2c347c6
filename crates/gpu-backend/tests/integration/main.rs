//! The crate's integration tests, one module per file, linked into one test binary (one
//! link of the workspace instead of one per file; `cargo test -p CRATE --test integration
//! MODULE::` runs one file's tests).

mod depth_normal;
mod losses;
mod multiview;
mod orientation;
mod proxy;
mod surfel_terms;
mod whole_run;
