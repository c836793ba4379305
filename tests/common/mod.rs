//! Helpers for the integration tests: run the real binary, serially or under `mpirun -n 2`.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn bin() -> PathBuf {
    std::env::var_os("CAPFLOW_BIN").map(PathBuf::from).unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_capflow")))
}

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn case(name: &str) -> String {
    root().join("cases").join(name).display().to_string()
}

/// A fresh output directory under target/test-out.
pub fn out_dir(name: &str) -> PathBuf {
    let d = root().join("target").join("test-out").join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn env(cmd: &mut Command) -> &mut Command {
    cmd.env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
}

/// Run capflow with `args` on `ranks` ranks (1 = plain process).
pub fn capflow(ranks: usize, args: &[&str]) -> Output {
    let mut cmd = if ranks == 1 {
        Command::new(bin())
    } else {
        let mut c = Command::new("mpirun");
        c.args(["-n", &ranks.to_string(), "--oversubscribe", "--bind-to", "none"]).arg(bin());
        c
    };
    let out = env(cmd.args(args)).output().expect("start capflow");
    out
}

/// Run and insist on exit 0; returns stdout.
pub fn run_ok(ranks: usize, args: &[&str]) -> String {
    let o = capflow(ranks, args);
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "capflow {args:?} on {ranks} rank(s) failed ({:?})\nstdout:\n{stdout}\nstderr:\n{stderr}", o.status.code());
    stdout
}

pub fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json parses")
}

pub fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("summary key {key} missing or not a number: {v}"))
}

/// series.csv as (header, rows).
pub fn series(dir: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(dir.join("series.csv")).expect("series.csv");
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().expect("header").split(',').map(|s| s.to_string()).collect();
    let rows = lines.map(|l| l.split(',').map(|x| x.parse::<f64>().expect("number")).collect()).collect();
    (header, rows)
}

/// The columns `(name, floor)` of two series agree to `tol` relative to the column's largest
/// magnitude (or `floor`, where the column is only noise), row by row.
pub fn assert_columns_equal(a: &Path, b: &Path, columns: &[(&str, f64)], tol: f64) {
    let (h, ra) = series(a);
    let (_, rb) = series(b);
    assert_eq!(ra.len(), rb.len(), "row counts");
    for &(name, floor) in columns {
        let c = h.iter().position(|x| x == name).unwrap_or_else(|| panic!("no column {name}"));
        let scale = ra.iter().map(|r| r[c].abs()).fold(floor, f64::max).max(1e-300);
        for (k, (x, y)) in ra.iter().zip(&rb).enumerate() {
            assert!((x[c] - y[c]).abs() <= tol * scale, "{name} step {k}: {} vs {} (scale {scale})", x[c], y[c]);
        }
    }
}

pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// Run `capflow run CASE --out target/test-out/TAG EXTRA...` and return (dir, summary).
pub fn run_case(case_name: &str, ranks: usize, tag: &str, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let out = out_dir(tag);
    let c = case(case_name);
    let o = out.display().to_string();
    let mut args = vec!["run", c.as_str(), "--out", o.as_str()];
    args.extend_from_slice(extra);
    run_ok(ranks, &args);
    let s = summary(&out);
    (out, s)
}
