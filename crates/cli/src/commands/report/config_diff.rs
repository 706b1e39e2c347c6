//! The run's `config.json` against the defaults of `train::TrainConfig` (which holds the mesh and
//! stage-2 sections), one row per setting with dotted names (`mesh.voxel_size`), the settings
//! that differ first: those are what a reader needs to reproduce or compare the run. A setting
//! the defaults do not know (a run from another version) counts as differing.

use serde_json::{Map, Value};

/// One setting of the run.
pub struct ConfigRow {
    pub key: String,
    /// Compact JSON of the run's value.
    pub value: String,
    /// Compact JSON of the default, `None` when the defaults have no such setting.
    pub default: Option<String>,
    pub differs: bool,
}

/// Rows of `config` compared with the training defaults: differing first, each group by name.
pub fn compare(config: &Value) -> anyhow::Result<Vec<ConfigRow>> {
    let defaults = serde_json::to_value(train::TrainConfig::default())?;
    let mut run = Vec::new();
    flatten(config, "", &mut run);
    let mut base = Vec::new();
    flatten(&defaults, "", &mut base);
    let base: Map<String, Value> = base.into_iter().collect();
    let mut rows: Vec<ConfigRow> = run
        .into_iter()
        .map(|(key, value)| {
            let default = base.get(&key);
            ConfigRow {
                differs: default.is_none_or(|d| !same(d, &value)),
                value: value.to_string(),
                default: default.map(Value::to_string),
                key,
            }
        })
        .collect();
    rows.sort_by(|a, b| b.differs.cmp(&a.differs).then_with(|| a.key.cmp(&b.key)));
    Ok(rows)
}

/// Leaves of `value` as (dotted path, value).
fn flatten(value: &Value, prefix: &str, out: &mut Vec<(String, Value)>) {
    match value {
        Value::Object(fields) => {
            for (k, v) in fields {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(v, &key, out);
            }
        }
        leaf => out.push((prefix.to_string(), leaf.clone())),
    }
}

/// Equal values; numbers within a relative 1e-6, since an f32 setting written as f64 and read
/// back need not print the same digits.
fn same(a: &Value, b: &Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => (x - y).abs() <= 1e-6 * x.abs().max(y.abs()),
        _ => a == b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_config_rows_put_changed_and_unknown_settings_first() {
        let mut config = serde_json::to_value(train::TrainConfig::default()).expect("json");
        config["iterations"] = serde_json::json!(30);
        config["mesh"]["voxel_divisor"] = serde_json::json!(64.0);
        config["from_the_future"] = serde_json::json!(true);
        let rows = compare(&config).expect("rows");
        let differing: Vec<&str> = rows
            .iter()
            .take_while(|r| r.differs)
            .map(|r| r.key.as_str())
            .collect();
        assert_eq!(
            differing,
            ["from_the_future", "iterations", "mesh.voxel_divisor"]
        );
        assert!(rows[0].default.is_none());
        assert_eq!(rows[1].value, "30");
        assert!(rows.iter().skip(3).all(|r| !r.differs));
        assert!(rows.iter().any(|r| r.key == "stage2.no_mesh_loop"));
    }
}
