//! The crate's integration tests, one module per file, linked into one test binary (one
//! link of the workspace instead of one per file; `cargo test -p CRATE --test integration
//! MODULE::` runs one file's tests).

mod backend;
mod bad_input;
mod common;
mod eval_report;
mod render_outputs;
mod report;
mod texture;
