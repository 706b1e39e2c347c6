//! Which scene a `train` output folder was made from: `train` records the scene folder in
//! `OUT/source.json`, so `train --resume OUT`, `extract -m OUT` and `render -m OUT` need no `-s`
//! (an explicit `-s` still wins, e.g. when the scene has moved).

use anyhow::Context;
use std::path::{Path, PathBuf};

const FILE: &str = "source.json";

/// Records `source` (made absolute) in `out/source.json`.
pub fn record(out: &Path, source: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let source = std::fs::canonicalize(source).unwrap_or_else(|_| source.to_path_buf());
    let path = out.join(FILE);
    let text = serde_json::to_string_pretty(&serde_json::json!({ "source": source }))?;
    std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

/// The scene folder to use for run `out`: `explicit` if given, else the recorded one.
pub fn resolve(out: &Path, explicit: Option<&Path>) -> anyhow::Result<PathBuf> {
    if let Some(s) = explicit {
        return Ok(s.to_path_buf());
    }
    let path = out.join(FILE);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "{}: cannot read the run's scene folder; pass -s SCENE",
            path.display()
        )
    })?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: malformed JSON", path.display()))?;
    let source = value["source"]
        .as_str()
        .with_context(|| format!("{}: no 'source' string; pass -s SCENE", path.display()))?;
    Ok(PathBuf::from(source))
}
