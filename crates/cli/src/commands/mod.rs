//! One module per subcommand: its flags (`Args`) and its `run`.

pub mod backend;
pub mod bench;
pub mod eval;
pub mod extract;
pub mod info;
pub mod metrics;
pub mod poisson;
pub mod render;
pub mod report;
mod run_source;
pub mod synth;
pub mod texture;
pub mod train;
