//! The settings a `train` output folder's `config.json` records that decide how its views are
//! loaded and drawn, read once for `render -m`, `report` and `texture -m`.

use anyhow::Context;
use std::path::Path;

/// What a run's `config.json` says about its views.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunConfig {
    /// The `-r` the run trained at.
    pub resolution: i32,
    pub eval: bool,
    pub white_background: bool,
    /// The run's `screen_dilation` (runs from before it existed used 3DGS's 0.3).
    pub dilation: f32,
    /// The run's `opacity_compensation` (off in runs from before it existed).
    pub opacity_compensation: bool,
}

impl RunConfig {
    /// How to load the run's scene as the run saw it (resolution, split, background).
    pub fn load_options(&self) -> scene::LoadOptions {
        scene::LoadOptions {
            resolution: self.resolution,
            eval: self.eval,
            background: if self.white_background {
                [1.0; 3]
            } else {
                [0.0; 3]
            },
            ..scene::LoadOptions::default()
        }
    }
}

/// Reads `model/config.json`; a missing file means the folder is not a run.
pub fn read(model: &Path) -> anyhow::Result<RunConfig> {
    let path = model.join("config.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("{}: not a train output folder", path.display()))?;
    let config: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: malformed JSON", path.display()))?;
    let resolution = config["resolution"]
        .as_i64()
        .and_then(|r| i32::try_from(r).ok())
        .with_context(|| format!("{}: no integer 'resolution'", path.display()))?;
    Ok(RunConfig {
        resolution,
        eval: config["eval"].as_bool().unwrap_or(false),
        white_background: config["white_background"].as_bool().unwrap_or(false),
        dilation: config["screen_dilation"]
            .as_f64()
            .map_or(splat::DILATION_3DGS, |d| d as f32),
        opacity_compensation: config["opacity_compensation"].as_bool().unwrap_or(false),
    })
}
