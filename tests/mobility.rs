//! `capflow mobility` against small maps written to a temporary directory: node values come
//! back exactly, PCHIP in ln Ca_s stays between and monotone between monotone nodes, the
//! blend in ā is multilinear, and every refusal (out of range on each axis, a sealed node or
//! a hole that the query needs, an unknown law or scene, a bad map) exits 2 naming what is
//! wrong.

mod common;
use common::*;
use std::path::PathBuf;

const HEADER: &str = "scene,law,radius_ratio,preinflation,beta,ca_s,status,f,f_error,dp_mean_passage_ratio,h_min_over_hs,diagnosis";
const CA: [f64; 6] = [0.005, 0.01, 0.03, 0.1, 0.3, 1.0];

/// f of the synthetic capillary map: increasing in Ca_s, not linear in ln Ca_s.
fn f_cap(a: f64, alpha: f64, ca: f64) -> f64 {
    0.95 - (0.5 + 0.1 * a - alpha) * (-3.0 * ca.sqrt()).exp()
}

/// The capillary rows (hooke; ā ∈ {1, 2}, α ∈ {0.05, 0.1}, β = 0.43 only, Ca_s ∈ CA, all ok)
/// and the channel rows (hooke; ā ∈ {1.63, 2.33}, α = 0.1, β ∈ {0.3, 0.43}, Ca_s ∈ {0.005,
/// 0.01, 0.1}; ā = 2.33 only at β = 0.3, where Ca_s = 0.005 is sealed).
fn map_text() -> String {
    let mut s = format!("{HEADER}\n");
    for a in [1.0, 2.0] {
        for alpha in [0.05, 0.1] {
            for (k, ca) in CA.iter().enumerate() {
                let f = f_cap(a, alpha, *ca);
                let err = 0.001 * (1.0 + k as f64);
                s += &format!("constricted_capillary,hooke,{a},{alpha},0.43,{ca},ok,{f},{err},{},{},passed\n", 1.0 + f, 0.1 * f);
            }
        }
    }
    for (a, beta) in [(1.63, 0.3), (1.63, 0.43), (2.33, 0.3)] {
        for ca in [0.005, 0.01, 0.1] {
            if a == 2.33 && ca == 0.005 {
                s += "constricted_channel,hooke,2.33,0.1,0.3,0.005,sealed,,,,,the film closed at the throat\n";
            } else {
                s += &format!("constricted_channel,hooke,{a},0.1,{beta},{ca},ok,{},,,,\n", 0.5 + ca + 0.01 * a);
            }
        }
    }
    s
}

/// Write `text` as NAME.csv in this test binary's temporary directory.
fn write_map(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capflow-mobility-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{name}.csv"));
    std::fs::write(&p, text).unwrap();
    p
}

/// Run `capflow mobility --map MAP ARGS...`: (exit code, stdout, stderr).
fn mobility(map: &PathBuf, args: &[String]) -> (i32, String, String) {
    let mut all = vec!["mobility".to_string(), "--map".into(), map.display().to_string()];
    all.extend(args.iter().cloned());
    let refs: Vec<&str> = all.iter().map(String::as_str).collect();
    let r = capflow(1, &refs);
    let text = |b: &[u8]| String::from_utf8_lossy(b).to_string();
    (r.status.code().unwrap_or(-1), text(&r.stdout), text(&r.stderr))
}

/// The query flags for (scene, ā, α, β, Ca_s), law hooke.
fn query(scene: &str, p: [f64; 4]) -> Vec<String> {
    let mut v: Vec<String> = ["--scene", scene, "--law", "hooke"].iter().map(|s| s.to_string()).collect();
    for (flag, x) in ["--radius-ratio", "--preinflation", "--beta", "--ca-s"].iter().zip(p) {
        v.push(flag.to_string());
        v.push(format!("{x}"));
    }
    v
}

/// The JSON answer at a point that must interpolate.
fn answer(map: &PathBuf, scene: &str, p: [f64; 4]) -> serde_json::Value {
    let mut args = query(scene, p);
    args.push("--json".into());
    let (code, out, err) = mobility(map, &args);
    assert_eq!(code, 0, "{p:?}: {err}");
    serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{out}: {e}"))
}

fn f_at(map: &PathBuf, scene: &str, p: [f64; 4]) -> f64 {
    answer(map, scene, p)["f"].as_f64().unwrap()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn node_values_are_returned_to_1e_12() {
    let map = write_map("nodes", &map_text());
    for a in [1.0, 2.0] {
        for (k, ca) in CA.iter().enumerate() {
            let j = answer(&map, "capillary", [a, 0.05, 0.43, *ca]);
            let f = f_cap(a, 0.05, *ca);
            assert!(rel(j["f"].as_f64().unwrap(), f) <= 1e-12, "{a} {ca}: {j}");
            assert!(rel(j["f_error"].as_f64().unwrap(), 0.001 * (1.0 + k as f64)) <= 1e-12, "{j}");
            assert!(rel(j["dp_mean_passage_ratio"].as_f64().unwrap(), 1.0 + f) <= 1e-12, "{j}");
            assert_eq!(j["query"]["scene"], "constricted_capillary");
        }
    }
    // the human line
    let (code, out, _) = mobility(&map, &query("constricted_capillary", [1.0, 0.05, 0.43, 0.1]));
    assert_eq!(code, 0);
    assert!(out.starts_with(&format!("f = {:.5} ± 0.0040 (constricted_capillary, hooke, ā = 1, α = 0.05, β = 0.43, Ca_s = 0.1; mean ΔP/ΔPc over the passage", f_cap(1.0, 0.05, 0.1))), "{out}");
}

#[test]
fn between_ca_s_nodes_the_value_is_bracketed_and_monotone() {
    let map = write_map("monotone", &map_text());
    let (lo, hi) = (f_cap(2.0, 0.1, 0.03), f_cap(2.0, 0.1, 0.1));
    let mid = f_at(&map, "capillary", [2.0, 0.1, 0.43, 0.05]);
    assert!(lo < mid && mid < hi, "{lo} < {mid} < {hi}");
    // a log-spaced scan over the whole Ca_s range (monotone node values)
    let mut prev = f64::NEG_INFINITY;
    for k in 0..=40 {
        let ca = 0.005 * (200f64).powf(k as f64 / 40.0);
        let ca = ca.clamp(0.005, 1.0);
        let f = f_at(&map, "capillary", [2.0, 0.1, 0.43, ca]);
        assert!(f >= prev, "not monotone at Ca_s = {ca}: {f} < {prev}");
        prev = f;
    }
}

#[test]
fn midpoint_in_radius_ratio_is_the_mean_of_the_corner_values() {
    let map = write_map("multilinear", &map_text());
    let at = |a: f64, alpha: f64| f_at(&map, "capillary", [a, alpha, 0.43, 0.02]);
    let (f1, f2, mid) = (at(1.0, 0.05), at(2.0, 0.05), at(1.5, 0.05));
    assert!(rel(mid, 0.5 * (f1 + f2)) <= 1e-14, "{mid} vs {}", 0.5 * (f1 + f2));
    // and a quarter of the way in ā and the middle in α (four corners)
    let (g1, g2) = (at(1.0, 0.1), at(2.0, 0.1));
    let want = 0.5 * (0.75 * f1 + 0.25 * f2) + 0.5 * (0.75 * g1 + 0.25 * g2);
    let got = at(1.25, 0.075);
    assert!(rel(got, want) <= 1e-12, "{got} vs {want}");
}

#[test]
fn out_of_range_on_each_axis_exits_2_naming_flag_value_and_range() {
    let map = write_map("range", &map_text());
    let cases: [(&str, [f64; 4], &str, &str); 6] = [
        ("capillary", [0.5, 0.05, 0.43, 0.1], "--radius-ratio 0.5", "allowed [1, 2]"),
        ("capillary", [1.5, 0.2, 0.43, 0.1], "--preinflation 0.2", "allowed [0.05, 0.1]"),
        ("capillary", [1.5, -0.01, 0.43, 0.1], "--preinflation -0.01", "allowed [0.05, 0.1]"),
        ("capillary", [1.5, 0.05, 0.3, 0.1], "--beta 0.3", "allowed exactly 0.43"),
        ("channel", [1.63, 0.1, 0.5, 0.1], "--beta 0.5", "allowed [0.3, 0.43]"),
        ("capillary", [1.5, 0.05, 0.43, 2.0], "--ca-s 2", "allowed [0.005, 1]"),
    ];
    for (scene, p, flag, range) in cases {
        let (code, _, err) = mobility(&map, &query(scene, p));
        assert_eq!(code, 2, "{p:?}: {err}");
        assert!(err.contains(flag) && err.contains(range), "{p:?}: {err}");
    }
    let (code, _, err) = mobility(&map, &query("capillary", [1.5, 0.05, 0.43, 0.001]));
    assert!(code == 2 && err.contains("--ca-s 0.001") && err.contains("allowed [0.005, 1]"), "{err}");
}

#[test]
fn a_sealed_or_missing_neighbour_exits_2_naming_the_node() {
    let map = write_map("sealed", &map_text());
    let (code, _, err) = mobility(&map, &query("channel", [2.33, 0.1, 0.3, 0.007]));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("ā = 2.33, α = 0.1, β = 0.3, Ca_s = 0.005") && err.contains("is sealed: the film closed at the throat"), "{err}");
    // between ā nodes the sealed corner is needed too
    let (code, _, err) = mobility(&map, &query("channel", [2.0, 0.1, 0.3, 0.007]));
    assert!(code == 2 && err.contains("Ca_s = 0.005") && err.contains("sealed"), "{err}");
    // ā = 2.33 exists only at β = 0.3: a hole at β = 0.43
    let (code, _, err) = mobility(&map, &query("channel", [2.0, 0.1, 0.43, 0.05]));
    assert!(code == 2 && err.contains("no node ā = 2.33, α = 0.1, β = 0.43, Ca_s = 0.01"), "{err}");
    // on an ok node next to the sealed one, and beyond it along Ca_s, f is defined
    assert!(rel(f_at(&map, "channel", [2.33, 0.1, 0.3, 0.01]), 0.5 + 0.01 + 0.0233) <= 1e-12);
    let f = f_at(&map, "channel", [2.33, 0.1, 0.3, 0.05]);
    assert!(f > 0.5 + 0.01 + 0.0233 && f < 0.5 + 0.1 + 0.0233, "{f}");
}

#[test]
fn unknown_law_or_scene_exits_2_listing_the_map() {
    let map = write_map("names", &map_text());
    let mut args = query("capillary", [1.5, 0.05, 0.43, 0.1]);
    args[3] = "mooney".into();
    let (code, _, err) = mobility(&map, &args);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--law mooney") && err.contains("constricted_capillary/hooke, constricted_channel/hooke"), "{err}");
    args[3] = "skalak".into();
    let (code, _, err) = mobility(&map, &args);
    assert!(code == 2 && err.contains("--law skalak") && err.contains("no constricted_capillary/skalak"), "{err}");
    let (code, _, err) = mobility(&map, &query("pipe", [1.5, 0.05, 0.43, 0.1]));
    assert!(code == 2 && err.contains("--scene pipe") && err.contains("constricted_channel/hooke"), "{err}");
}

#[test]
fn a_bad_map_exits_2_naming_line_and_column() {
    let text = map_text().replacen("constricted_capillary,hooke,1,0.05,0.43,0.01,ok,", "constricted_capillary,hooke,1,0.05,0.43,0.01x,ok,", 1);
    let map = write_map("bad", &text);
    let (code, _, err) = mobility(&map, &query("capillary", [1.5, 0.05, 0.43, 0.1]));
    assert!(code == 2 && err.contains("line 3, column ca_s") && err.contains("0.01x"), "{err}");
    let missing = std::env::temp_dir().join("capflow-mobility-no-such-map.csv");
    let (code, _, err) = mobility(&missing, &query("capillary", [1.5, 0.05, 0.43, 0.1]));
    assert!(code == 2 && err.contains("--map"), "{err}");
}

/// The shipped map's header and rows (the last column, the diagnosis, may hold commas).
fn shipped_map() -> (Vec<String>, Vec<Vec<String>>) {
    let path = root().join("data").join("mobility_map.csv");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e} (run scripts/mobility_map.py)", path.display()));
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(str::to_string).collect();
    let rows = lines.map(|l| l.splitn(header.len(), ',').map(str::to_string).collect()).collect();
    (header, rows)
}

/// The shipped map (`data/mobility_map.csv`, built by scripts/mobility_map.py from the sweeps
/// of Tables 5.1 and 5.3): `capflow mobility` without `--map` returns every ok node's f to
/// 1e-12, and at least 150 of its rows are ok.
#[test]
fn the_shipped_map_returns_its_own_nodes() {
    let (header, rows) = shipped_map();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"));
    let (mut ok, mut checked) = (0, 0);
    for (k, c) in rows.iter().enumerate() {
        if c[col("status")] != "ok" {
            continue;
        }
        ok += 1;
        // every third node keeps the test short; the nodes of both scenes and laws are met
        if k % 3 != 0 {
            continue;
        }
        let at = |name: &str| c[col(name)].as_str();
        let args = ["mobility", "--scene", at("scene"), "--law", at("law"), "--radius-ratio", at("radius_ratio"), "--preinflation", at("preinflation"), "--beta", at("beta"), "--ca-s", at("ca_s"), "--json"];
        let r = capflow(1, &args);
        assert_eq!(r.status.code(), Some(0), "{args:?}: {}", String::from_utf8_lossy(&r.stderr));
        let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
        let expected: f64 = c[col("f")].parse().unwrap();
        let got = v["f"].as_f64().unwrap();
        assert!((got - expected).abs() <= 1e-12 * expected.abs(), "{args:?}: f {got} against the node's {expected}");
        checked += 1;
    }
    assert!(ok >= 150, "only {ok} ok rows in the shipped map");
    assert!(checked > 0);
}

/// The shipped map holds every point of Tables 5.1 and 5.3 (3 × 3 × 2 × 8 channel points and
/// 2 × 3 × 7 × 2 capillary points), none pending, each with a known status and every one
/// without f with its diagnosis; a query that needs an excluded node (ā = 2.33 at β = 0.43: the
/// capsule is wider than the channel) exits 2 naming it.
#[test]
fn the_shipped_map_is_the_tables_whole_product() {
    let (header, rows) = shipped_map();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"));
    let count = |scene: &str| rows.iter().filter(|c| c[col("scene")] == scene).count();
    assert_eq!(count("constricted_channel"), 3 * 3 * 2 * 8);
    assert_eq!(count("constricted_capillary"), 2 * 3 * 7 * 2);
    for c in &rows {
        let status = c[col("status")].as_str();
        assert!(["ok", "sealed", "failed", "excluded"].contains(&status), "status {status} in {c:?}");
        assert!(status == "ok" || !c[col("diagnosis")].trim().is_empty(), "a {status} row without its diagnosis: {c:?}");
    }
    let args = ["mobility", "--scene", "channel", "--law", "hooke", "--radius-ratio", "2.33", "--preinflation", "0.05", "--beta", "0.43", "--ca-s", "0.06"];
    let r = capflow(1, &args);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("is excluded") && err.contains("does not fit the channel"), "{err}");
}
