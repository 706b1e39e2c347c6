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
mod run_config;
mod run_source;
pub mod synth;
pub mod texture;
pub mod train;

/// A `--bg r,g,b` colour: three finite numbers.
fn parse_rgb(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>().map_err(|e| format!("'{p}': {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [r, g, b] if v.iter().all(|c| c.is_finite()) => Ok([*r, *g, *b]),
        _ => Err(format!("expected three numbers r,g,b, got '{s}'")),
    }
}
