//! A point's ID and the state of its run directory DIR/points/ID.
//!
//! A point's run writes `exit.json` (its exit code, wall time, ranks, runner) only when the
//! `capflow run` process has ended by itself, through a temporary file and a rename: a point
//! without it never ran, or was interrupted (SIGINT/SIGTERM, a killed SLURM task), and is
//! run again from scratch next time. `exit` 0 with a `summary.json` is a finished point;
//! anything else is a failure, recorded with its exit code and reason.

use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// The completion marker of a point directory.
pub const MARKER: &str = "exit.json";
/// The run's standard output and error.
pub const LOG: &str = "run.log";

/// The longest ID (a directory name) accepted.
pub const MAX_ID_LEN: usize = 200;

/// The ID of a point: `name-value` per axis, joined by `__` (`ca_s-0.06__law-hooke`).
/// Numbers are written as Rust prints them (shortest round-trip form), strings with every
/// character outside `[A-Za-z0-9.+-]` as `_`, so an ID is a plain file name.
pub fn make_id(names: &[String], values: &[toml::Value]) -> String {
    let parts: Vec<String> = names.iter().zip(values).map(|(n, v)| format!("{n}-{}", value_text(v))).collect();
    parts.join("__")
}

/// A value as it appears in an ID.
pub fn value_text(v: &toml::Value) -> String {
    let raw = match v {
        toml::Value::Float(x) => {
            let s = format!("{x}");
            if s.len() > 12 { format!("{x:e}") } else { s }
        }
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    raw.chars().map(|c| if c.is_ascii_alphanumeric() || ".+-".contains(c) { c } else { '_' }).collect()
}

/// DIR/points/ID.
pub fn dir(sweep_dir: &Path, id: &str) -> PathBuf {
    sweep_dir.join("points").join(id)
}

/// How a run ended, as `exit.json` records it.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Exit code; 128 + N for a process killed by signal N; 127 when it could not start.
    pub exit: i32,
    pub wall_s: f64,
    pub ranks: usize,
    /// "local" or "slurm".
    pub runner: String,
    /// The `--set` arguments given to this run besides the point's own (e.g. a retry's).
    pub sets: Vec<String>,
}

impl Marker {
    /// The marker as JSON.
    pub fn to_json(&self) -> Value {
        json!({"exit": self.exit, "wall_s": self.wall_s, "ranks": self.ranks, "runner": self.runner, "sets": self.sets})
    }

    /// Write DIR/points/ID/exit.json atomically.
    pub fn write(&self, point_dir: &Path) -> std::io::Result<()> {
        let tmp = point_dir.join(format!("{MARKER}.tmp"));
        std::fs::write(&tmp, format!("{:#}\n", self.to_json()))?;
        std::fs::rename(&tmp, point_dir.join(MARKER))
    }
}

/// Where a point stands.
#[derive(Debug, Clone, PartialEq)]
pub enum State {
    /// No run directory.
    Pending,
    /// A run directory without a marker: interrupted (or running elsewhere now).
    Incomplete,
    /// Ended with exit 0 and a summary.
    Done(Marker),
    /// Ended otherwise.
    Failed(Marker),
}

impl State {
    /// The word in sweep.csv's `status` column.
    pub fn word(&self) -> &'static str {
        match self {
            State::Pending => "pending",
            State::Incomplete => "incomplete",
            State::Done(_) => "done",
            State::Failed(_) => "failed",
        }
    }
    /// The marker of a run that ended.
    pub fn marker(&self) -> Option<&Marker> {
        match self {
            State::Done(m) | State::Failed(m) => Some(m),
            _ => None,
        }
    }
}

/// Read the state of a point directory.
pub fn state(point_dir: &Path) -> State {
    if !point_dir.is_dir() {
        return State::Pending;
    }
    let Some(m) = read_marker(point_dir) else { return State::Incomplete };
    if m.exit == 0 && read_json(&point_dir.join("summary.json")).is_some() {
        State::Done(m)
    } else {
        State::Failed(m)
    }
}

fn read_marker(point_dir: &Path) -> Option<Marker> {
    let v = read_json(&point_dir.join(MARKER))?;
    Some(Marker {
        exit: v["exit"].as_i64()? as i32,
        wall_s: v["wall_s"].as_f64().unwrap_or(f64::NAN),
        ranks: v["ranks"].as_u64().unwrap_or(1) as usize,
        runner: v["runner"].as_str().unwrap_or("").to_string(),
        sets: v["sets"].as_array().map(|a| a.iter().filter_map(|s| s.as_str().map(String::from)).collect()).unwrap_or_default(),
    })
}

/// A JSON file, if it exists and parses.
pub fn read_json(path: &Path) -> Option<Value> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// Why a run failed: the summary's `failure`, else the last error line of its log, else
/// the exit code (or the signal that killed it).
pub fn reason(point_dir: &Path, m: &Marker) -> String {
    if m.exit == 0 {
        return if read_json(&point_dir.join("summary.json")).is_none() { "no summary.json".into() } else { String::new() };
    }
    let summary = read_json(&point_dir.join("summary.json"));
    // a sealed throat is a result, stated before the failure it caused
    if let Some(d) = summary.as_ref().and_then(|s| s["diagnosis"].as_str().map(String::from)) {
        return d;
    }
    if let Some(f) = summary.and_then(|s| s["failure"].as_str().map(String::from)) {
        return f;
    }
    let log = std::fs::read_to_string(point_dir.join(LOG)).unwrap_or_default();
    let last = log.lines().rev().map(str::trim).find(|l| l.starts_with("error:") || l.starts_with("solver failure:"));
    match (last, m.exit) {
        (Some(l), _) => l.to_string(),
        (None, 127) => "could not start the run".into(),
        (None, c) if c > 128 => format!("killed by signal {}", c - 128),
        (None, c) => format!("exit {c}"),
    }
}

/// Empty the point directory for a fresh run (create it).
pub fn reset(point_dir: &Path) -> std::io::Result<()> {
    if point_dir.exists() {
        std::fs::remove_dir_all(point_dir)?;
    }
    std::fs::create_dir_all(point_dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_plain_file_names() {
        let names = ["ca_s".to_string(), "law".to_string(), "nex".to_string()];
        let v = [toml::Value::Float(0.06), toml::Value::String("neo hookean/'x'".into()), toml::Value::Integer(81)];
        assert_eq!(make_id(&names, &v), "ca_s-0.06__law-neo_hookean__x___nex-81");
        assert_eq!(value_text(&toml::Value::Float(1.0)), "1");
        assert_eq!(value_text(&toml::Value::Float(2.5e-13)), "2.5e-13");
        assert_eq!(value_text(&toml::Value::Float(f64::INFINITY)), "inf");
    }

    #[test]
    fn marker_round_trip_and_states() {
        let d = std::env::temp_dir().join(format!("capflow-point-{}", std::process::id()));
        reset(&d).unwrap();
        assert_eq!(state(&d), State::Incomplete);
        let m = Marker { exit: 3, wall_s: 1.5, ranks: 2, runner: "local".into(), sets: vec!["time.adaptive=true".into()] };
        m.write(&d).unwrap();
        assert_eq!(state(&d), State::Failed(m.clone()));
        std::fs::write(d.join(LOG), "step 1\nsolver failure: step 5: membrane left\n").unwrap();
        assert_eq!(reason(&d, &m), "solver failure: step 5: membrane left");
        let ok = Marker { exit: 0, ..m };
        ok.write(&d).unwrap();
        std::fs::write(d.join("summary.json"), "{\"converged\": true}").unwrap();
        assert_eq!(state(&d), State::Done(ok));
        std::fs::remove_dir_all(&d).unwrap();
        assert_eq!(state(&d), State::Pending);
    }
}
