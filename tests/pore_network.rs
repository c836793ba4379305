//! `examples/pore_network.py`: the permeability reduction K/K0 of a small
//! pore network (4 x 4 x 4, OpenPNM) by capsules, from a mobility map, keeps the model's
//! limits: very soft capsules (every throat's Ca_s at least 1e6 x the map's largest) leave
//! K/K0 = 1 within 1e-6; K/K0 falls strictly as the surface modulus Gs rises through the mapped
//! range; with occupancy 0, K/K0 = 1 to 1e-12. Checked on a synthetic map that the test writes
//! (with a failed and a sealed node) and on the shipped `data/mobility_map.csv`. Needs the
//! project's `.venv` (scripts/setup.sh --test: numpy, scipy, matplotlib, openpnm).

mod common;

use common::{root, session_command, venv_python, Guarded};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

const SHAPE: [&str; 3] = ["4", "4", "4"];


/// Run the example with `args` (plus the small shape); insist on exit 0; stdout.
fn example_text(map: &Path, args: &[&str]) -> String {
    let mut cmd = session_command(venv_python());
    cmd.arg(root().join("examples").join("pore_network.py"))
        .arg("--map")
        .arg(map)
        .arg("--shape")
        .args(SHAPE)
        .args(args)
        .env("MPLBACKEND", "Agg")
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let o = Guarded::spawn(&mut cmd).wait_with_output();
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "pore_network.py {args:?} failed ({:?})\nstdout:\n{stdout}\nstderr:\n{stderr}", o.status.code());
    stdout
}

/// Run the example with `--json`; the parsed output.
fn example(map: &Path, args: &[&str]) -> Value {
    let mut all = args.to_vec();
    all.push("--json");
    let text = example_text(map, &all);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("pore_network.py printed no JSON ({e}):\n{text}"))
}

/// The run at Gs = 1 N/m with `args`, once per map and arguments: its network's
/// modulus-independent scales (mu V_t of the throats) and the map's Ca_s range.
fn reference(map: &Path, args: &[&str]) -> Value {
    static RUNS: OnceLock<Mutex<HashMap<String, Value>>> = OnceLock::new();
    let key = format!("{} {args:?}", map.display());
    let runs = RUNS.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(v) = runs.lock().expect("reference runs").get(&key) {
        return v.clone();
    }
    let v = example(map, &[args, &["--modulus", "1"]].concat());
    runs.lock().expect("reference runs").insert(key, v.clone());
    v
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_f64().unwrap_or_else(|| panic!("{path:?} missing or not a number in {v}"))
}

/// (Gs, K/K0, the result) per modulus, in the order given.
fn results(v: &Value) -> Vec<(f64, f64, Value)> {
    v["results"].as_array().expect("results").iter().map(|r| (num(r, &["modulus"]), num(r, &["k_over_k0"]), r.clone())).collect()
}

fn list(values: &[f64]) -> Vec<String> {
    values.iter().map(|x| format!("{x:e}")).collect()
}

/// The synthetic map: constricted capillary, Hooke and Skalak, ā ∈ {1.63, 1.86},
/// α ∈ {0.025, 0.05, 0.1}, β = 0.43, Ca_s ∈ {0.005 .. 1}: f rises from ~0.3 to ~0.9 and
/// m = dp_mean_passage_ratio falls from ~1.6 to ~1.05 with Ca_s; one failed and one sealed node;
/// a row of another scene.
fn synthetic_map() -> PathBuf {
    static MAP: OnceLock<PathBuf> = OnceLock::new();
    MAP.get_or_init(|| {
        let dir = common::out_dir("pore_network");
        std::fs::create_dir_all(&dir).expect("test dir");
        let mut text = String::from(
            "scene,law,radius_ratio,preinflation,beta,ca_s,status,f,f_error,dp_mean_passage_ratio,h_min_over_hs,diagnosis\n",
        );
        for law in ["hooke", "skalak"] {
            for a in [1.63, 1.86] {
                for alpha in [0.025, 0.05, 0.1] {
                    for ca in [0.005, 0.02, 0.05, 0.06, 0.1, 0.3, 1.0] {
                        let t = (ca / 0.005f64).ln() / 200f64.ln();
                        let d = (a - 1.63) + (alpha - 0.05) + if law == "skalak" { 0.05 } else { 0.0 };
                        let (f, m) = (0.3 + 0.6 * t - 0.2 * d, 1.6 - 0.55 * t + 0.3 * d);
                        let status = match (law, a, alpha, ca) {
                            ("hooke", 1.86, 0.05, 0.06) => "failed",
                            ("hooke", 1.86, 0.1, 0.005) => "sealed",
                            _ => "ok",
                        };
                        if status == "ok" {
                            text += &format!("constricted_capillary,{law},{a},{alpha},0.43,{ca},ok,{f:.5},0.002,{m:.5},0.01,synthetic\n");
                        } else {
                            text += &format!("constricted_capillary,{law},{a},{alpha},0.43,{ca},{status},,,,,synthetic {status}\n");
                        }
                    }
                }
            }
        }
        text += "constricted_channel,hooke,1.63,0.05,0.5,0.06,ok,0.7,,1.2,,another scene\n";
        let path = dir.join("mobility_map.csv");
        std::fs::write(&path, text).expect("write the synthetic map");
        path
    })
    .clone()
}

fn shipped_map() -> PathBuf {
    let path = root().join("data").join("mobility_map.csv");
    assert!(
        path.exists(),
        "{} is missing: it is built from the parameter sweeps by scripts/mobility_map.py",
        path.display()
    );
    path
}

/// Very soft capsules: Gs such that every throat with flow has Ca_s >= 1e6 x the map's largest.
fn check_soft_limit(map: &Path, args: &[&str]) {
    let reference = reference(map, args);
    let ca_max = reference["map"]["ca_s"][1].as_f64().expect("the map's Ca_s range");
    let mu_v_min = num(&reference, &["network", "mu_v_min"]);
    assert!(mu_v_min > 0.0, "no throat carries flow: {reference}");
    let soft = [mu_v_min / (1e6 * ca_max) / 2.0, mu_v_min / (1e6 * ca_max) / 1e3];
    let soft_s = list(&soft);
    let mut a: Vec<&str> = args.to_vec();
    a.push("--modulus");
    a.extend(soft_s.iter().map(|s| s.as_str()));
    let v = example(map, &a);
    for (gs, k, r) in results(&v) {
        assert!(num(&r, &["ca_s_min"]) >= 1e6 * ca_max, "Gs = {gs}: not every throat is far above the map: {r}");
        assert!((k - 1.0).abs() <= 1e-6, "Gs = {gs}: very soft capsules give K/K0 = {k}, not 1 within 1e-6: {r}");
        assert_eq!(num(&r, &["fraction_sealed"]), 0.0, "Gs = {gs}: a very soft capsule sealed a throat: {r}");
    }
}

/// Gs from soft to stiff over the mapped range (median throat Ca_s from near the map's largest
/// to near its smallest): K/K0 < 1 and strictly falling.
fn check_monotone(map: &Path, args: &[&str], plot: Option<&Path>) {
    let reference = reference(map, args);
    let (lo, hi) = (
        reference["map"]["ca_s"][0].as_f64().expect("map ca_s range"),
        reference["map"]["ca_s"][1].as_f64().expect("map ca_s range"),
    );
    let mu_v = num(&reference, &["network", "mu_v_median"]);
    // median Ca_s at 5 points spread evenly in ln Ca_s over [2 lo, hi / 2]
    let n = 5;
    let (l0, l1) = ((2.0 * lo).ln(), (hi / 2.0).ln());
    let gs: Vec<f64> = (0..n).map(|i| mu_v / (l1 + (l0 - l1) * i as f64 / (n - 1) as f64).exp()).collect();
    let gs_s = list(&gs);
    let mut a: Vec<&str> = args.to_vec();
    a.push("--modulus");
    a.extend(gs_s.iter().map(|s| s.as_str()));
    let plot_s = plot.map(|p| p.display().to_string());
    if let Some(p) = &plot_s {
        a.extend(["--plot", p.as_str()]);
    }
    let v = example(map, &a);
    let r = results(&v);
    assert_eq!(r.len(), n);
    for (gs, k, row) in &r {
        let med = num(row, &["ca_s_median"]);
        assert!(med >= lo && med <= hi, "Gs = {gs}: median Ca_s {med} outside the map's [{lo}, {hi}]");
        assert!(*k < 1.0 && *k > 0.0, "Gs = {gs}: K/K0 = {k} not in (0, 1): {row}");
    }
    for w in r.windows(2) {
        assert!(w[1].0 > w[0].0);
        assert!(w[1].1 < w[0].1, "K/K0 does not fall as Gs rises: Gs {} -> {}: K/K0 {} -> {}", w[0].0, w[1].0, w[0].1, w[1].1);
    }
}

/// No capsule in any throat: K/K0 = 1 to 1e-12 at any modulus.
fn check_zero_occupancy(map: &Path, args: &[&str]) {
    let v = example(map, &[args, &["--occupancy", "0", "--modulus", "1e-6", "1e-4", "1e-2", "1"]].concat());
    for (gs, k, r) in results(&v) {
        assert!((k - 1.0).abs() <= 1e-12, "Gs = {gs}: occupancy 0 gives K/K0 = {k}, not 1 to 1e-12: {r}");
        assert_eq!(num(&r, &["fraction_blocking"]), 0.0, "Gs = {gs}: {r}");
    }
}

#[test]
fn synthetic_map_soft_capsules_leave_the_permeability() {
    let map = synthetic_map();
    check_soft_limit(&map, &[]);
    check_soft_limit(&map, &["--law", "skalak", "--preinflation", "0.04", "--below-map", "free"]);
}

#[test]
fn synthetic_map_permeability_falls_as_the_modulus_rises() {
    let map = synthetic_map();
    let png = map.with_file_name("k_over_k0.png");
    let _ = std::fs::remove_file(&png);
    check_monotone(&map, &[], Some(&png));
    let head = std::fs::read(&png).expect("--plot wrote no PNG");
    assert!(head.starts_with(b"\x89PNG"), "{} is not a PNG", png.display());
    check_monotone(&map, &["--law", "skalak", "--preinflation", "0.04", "--concentration", "1e12"], None);
}

#[test]
fn synthetic_map_zero_occupancy_leaves_the_permeability() {
    check_zero_occupancy(&synthetic_map(), &[]);
}

#[test]
fn synthetic_map_table_and_bad_input() {
    let map = synthetic_map();
    let text = example_text(&map, &["--modulus", "1e-4", "1e-3"]);
    assert!(text.contains("Gs [N/m]") && text.contains("K/K0") && text.lines().count() >= 5, "no table:\n{text}");
    // a preinflation outside the map is refused (exit 2), not extrapolated
    let mut cmd = session_command(venv_python());
    cmd.arg(root().join("examples").join("pore_network.py"))
        .arg("--map")
        .arg(&map)
        .args(["--shape", "2", "2", "2", "--preinflation", "0.5", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let o = Guarded::spawn(&mut cmd).wait_with_output();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "stderr:\n{stderr}");
    assert!(stderr.contains("--preinflation 0.5"), "stderr:\n{stderr}");
}

/// The shipped map (data/mobility_map.csv, from the sweeps) keeps the same limits.
#[test]
fn shipped_map_keeps_the_limits() {
    let map = shipped_map();
    check_soft_limit(&map, &[]);
    check_monotone(&map, &[], None);
    check_zero_occupancy(&map, &[]);
}
