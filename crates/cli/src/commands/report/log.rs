//! A run's `log.jsonl` as numeric series on one iteration axis, for the report's plots and its
//! timing table.
//!
//! Warm-up lines count iterations from 1 and stage-2 lines (`"stage": 2`) count from 1 again,
//! so stage-2 iterations are shifted by the warm-up's length to put both stages on one axis.
//! Every numeric field becomes a series named after it; nested objects of numbers (`seconds`,
//! `proxy_seconds`) become `seconds.render` and so on. Lines without an `iteration` (events such
//! as the stage transition) carry no samples. `null` (how serde_json writes a non-finite number)
//! leaves a gap rather than failing the report.

use anyhow::Context;
use serde_json::Value;
use std::path::Path;

/// Fields that are indices or labels, not measurements.
const NOT_SERIES: [&str; 3] = ["iteration", "view", "stage"];

/// One named series of `(iteration, value)` samples, in log order.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// Everything plotted from a log.
pub struct TrainLog {
    /// In the order their names first appear.
    series: Vec<Series>,
    /// The iteration on the common axis where stage 2 starts, when the log reaches stage 2.
    pub stage2_start: Option<f64>,
    /// Last iteration logged, on the common axis.
    pub last_iteration: f64,
}

impl TrainLog {
    /// Reads `path`; stage-2 iterations are shifted by `warmup_iterations`.
    pub fn read(path: &Path, warmup_iterations: usize) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read the run's log", path.display()))?;
        let mut log = Self {
            series: Vec::new(),
            stage2_start: None,
            last_iteration: 0.0,
        };
        let offset = warmup_iterations as f64;
        for (n, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let value: Value = serde_json::from_str(line)
                .with_context(|| format!("{} line {}: malformed JSON", path.display(), n + 1))?;
            let stage2 = value["stage"].as_u64() == Some(2);
            if stage2 && log.stage2_start.is_none() {
                log.stage2_start = Some(offset);
            }
            let Some(iteration) = value["iteration"].as_f64() else {
                continue;
            };
            let x = if stage2 {
                iteration + offset
            } else {
                iteration
            };
            log.last_iteration = log.last_iteration.max(x);
            log.add_fields(x, &value, "");
        }
        Ok(log)
    }

    fn add_fields(&mut self, x: f64, value: &Value, prefix: &str) {
        let Value::Object(fields) = value else {
            return;
        };
        for (key, v) in fields {
            if prefix.is_empty() && NOT_SERIES.contains(&key.as_str()) {
                continue;
            }
            let name = if prefix.is_empty() {
                key.clone()
            } else {
                format!("{prefix}.{key}")
            };
            match v {
                Value::Number(num) => {
                    if let Some(y) = num.as_f64() {
                        self.push(&name, x, y);
                    }
                }
                // One level deep: the timing groups. Deeper nesting is not a measurement.
                Value::Object(_) if prefix.is_empty() => self.add_fields(x, v, &name),
                _ => {}
            }
        }
    }

    fn push(&mut self, name: &str, x: f64, y: f64) {
        if let Some(s) = self.series.iter_mut().find(|s| s.name == name) {
            s.points.push((x, y));
        } else {
            self.series.push(Series {
                name: name.to_string(),
                points: vec![(x, y)],
            });
        }
    }

    /// The series called `name`, if the log has it.
    pub fn series(&self, name: &str) -> Option<&Series> {
        self.series.iter().find(|s| s.name == name)
    }

    /// Every series whose name starts with `prefix`.
    pub fn series_with_prefix<'a>(&'a self, prefix: &'a str) -> impl Iterator<Item = &'a Series> {
        self.series
            .iter()
            .filter(move |s| s.name.starts_with(prefix))
    }

    /// Mean of `name` over the warm-up (`stage2 = false`) or stage 2; `None` without samples.
    pub fn stage_mean(&self, name: &str, stage2: bool) -> Option<f64> {
        let start = self.stage2_start.unwrap_or(f64::INFINITY);
        let values: Vec<f64> = self
            .series(name)?
            .points
            .iter()
            .filter(|(x, _)| (*x > start) == stage2)
            .map(|(_, y)| *y)
            .collect();
        (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_two_is_shifted_past_the_warm_up_and_nested_timings_are_flattened() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("log.jsonl");
        let lines = [
            r#"{"iteration":10,"loss":2.0,"psnr":null,"view":3,"seconds":{"render":0.5}}"#,
            r#"{"iteration":20,"loss":1.0,"psnr":12.0,"view":4,"seconds":{"render":0.3}}"#,
            r#"{"stage":2,"event":"transition","surfels":7}"#,
            r#"{"stage":2,"iteration":10,"loss":0.5,"seconds":{"render":0.1}}"#,
        ];
        std::fs::write(&path, lines.join("\n")).expect("write log");
        let log = TrainLog::read(&path, 20).expect("log");
        assert_eq!(log.stage2_start, Some(20.0));
        assert_eq!(log.last_iteration, 30.0);
        let loss = &log.series("loss").expect("loss").points;
        assert_eq!(loss, &[(10.0, 2.0), (20.0, 1.0), (30.0, 0.5)]);
        assert_eq!(log.series("psnr").expect("psnr").points, [(20.0, 12.0)]);
        assert!(log.series("view").is_none());
        assert!(
            log.series("surfels").is_none(),
            "event lines carry no samples"
        );
        assert_eq!(log.stage_mean("seconds.render", false), Some(0.4));
        assert_eq!(log.stage_mean("seconds.render", true), Some(0.1));
    }

    #[test]
    fn a_malformed_line_is_reported_with_its_number() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("log.jsonl");
        std::fs::write(&path, "{\"iteration\":1}\n{oops\n").expect("write log");
        let err = TrainLog::read(&path, 0).err().expect("an error");
        assert!(format!("{err:#}").contains("line 2"), "{err:#}");
    }
}
