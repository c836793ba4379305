//! `scripts/capsule_network.py`: capsules injected into an OpenPNM pore network in time, each
//! throat answered by the mobility map. Checks: capsules are conserved to the count at every
//! step (hold and refuse rules); passive tracers (Gs = 0) leave K/K0 = 1 within 1e-6; a network
//! of one throat reproduces the map's f and passage mean (against `capflow mobility --json`);
//! stiffer capsules lower the permeability more; the Python interpolation equals
//! `capflow mobility --json` at 50 random points to 1e-12; a network written and imported
//! through openpnm.io (CSV, and a .mat in PoreSpy's layout) gives the generated network's numbers; bad input exits 2 naming the key,
//! the value and what is allowed. Needs the project's `.venv` (scripts/setup.sh --test).

mod common;

use common::{capflow, root, session_command, venv_python, Guarded};
use serde_json::Value;
use std::io::Write;
use std::process::{Output, Stdio};


/// Run the module with `args` (and `stdin`); the output, whatever the exit status.
fn module(args: &[&str], stdin: Option<&str>) -> Output {
    let mut cmd = session_command(venv_python());
    cmd.arg(root().join("scripts").join("capsule_network.py"))
        .args(args)
        .env("MPLBACKEND", "Agg")
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    match stdin {
        None => Guarded::spawn(&mut cmd).wait_with_output(),
        Some(text) => {
            // Guarded::spawn gives the child /dev/null as stdin: feed a file instead
            let dir = common::out_dir("capsule_network_stdin");
            std::fs::create_dir_all(&dir).expect("dir");
            let path = dir.join("queries.txt");
            std::fs::File::create(&path).and_then(|mut f| f.write_all(text.as_bytes())).expect("write queries");
            let mut sh = session_command("sh");
            sh.arg("-c")
                .arg("exec \"$0\" \"$@\" < \"$QUERIES\"")
                .arg(venv_python())
                .arg(root().join("scripts").join("capsule_network.py"))
                .args(args)
                .env("QUERIES", &path)
                .env("OMP_NUM_THREADS", "1")
                .stdout(Stdio::piped())
                .stderr(Stdio::piped());
            Guarded::spawn(&mut sh).wait_with_output()
        }
    }
}

/// `run ARGS --json`, insisting on exit 0: the parsed output.
fn run(args: &[&str]) -> Value {
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    all.push("--json");
    let o = module(&all, None);
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "capsule_network.py {all:?} failed ({:?})\nstderr:\n{stderr}", o.status.code());
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("no JSON ({e}):\n{stdout}"))
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} missing or not a number in {v}"))
}

fn int(v: &Value, k: &str) -> i64 {
    v[k].as_i64().unwrap_or_else(|| panic!("{k} missing or not an integer in {v}"))
}

const SMALL: [&str; 12] = [
    "--shape", "8", "4", "4", "--low-throat-radius", "7e-6", "--capsule-sigma", "0.1", "--inject-pv", "1", "--flush-pv", "1",
];

fn check_conservation(v: &Value, total: i64) {
    let hist = v["history"].as_array().expect("history");
    assert!(hist.len() >= 100, "too few steps: {}", hist.len());
    for (n, r) in hist.iter().enumerate() {
        let (i, p, h, t) = (int(r, "injected"), int(r, "produced"), int(r, "held"), int(r, "in_transit"));
        assert_eq!(i, p + h + t, "step {n}: injected {i} != produced {p} + held {h} + in transit {t}");
        assert_eq!(h, int(r, "held_in_throats") + int(r, "held_in_pores"), "step {n}: {r}");
        assert!(p >= 0 && h >= 0 && t >= 0);
    }
    let s = &v["summary"];
    assert_eq!(int(s, "injected"), total, "{s}");
    assert!(int(s, "produced") > 0, "nothing produced: {s}");
    assert_eq!(s["conserved"], Value::Bool(true));
}

#[test]
fn capsules_are_conserved_to_the_count() {
    let hold = run(&[&SMALL[..], &["--capsules", "150", "--modulus", "1e-4"]].concat());
    check_conservation(&hold, 150);
    let s = &hold["summary"];
    assert!(int(&s["rules_capsules"], "hold") > 0, "no capsule met the hold rule: {s}");
    assert!(int(s, "held_in_throats") > 0, "{s}");
    let refuse = run(&[&SMALL[..], &["--capsules", "150", "--modulus", "1e-4", "--outside", "refuse", "--drive", "pressure"]].concat());
    check_conservation(&refuse, 150);
    let s = &refuse["summary"];
    assert!(int(&s["rules_capsules"], "refuse") > 0, "no capsule met the refuse rule: {s}");
    assert_eq!(int(&s["rules_capsules"], "hold"), 0, "{s}");
}

#[test]
fn passive_tracers_leave_the_permeability() {
    let v = run(&[&SMALL[..], &["--capsules", "200", "--modulus", "0"]].concat());
    check_conservation(&v, 200);
    for r in v["history"].as_array().expect("history") {
        let k = num(r, "k_over_k0");
        assert!((k - 1.0).abs() <= 1e-6, "tracers changed K/K0 to {k}: {r}");
        assert_eq!(int(r, "held"), 0, "{r}");
    }
    let s = &v["summary"];
    let rules = &s["rules_capsules"];
    assert!(int(rules, "tracer") > 200, "{rules}");
    for r in ["map", "hold", "refuse", "ramp", "soft_tail"] {
        assert_eq!(int(rules, r), 0, "a tracer met rule {r}: {rules}");
    }
    assert!(num(s, "produced") > 0.5 * 200.0, "{s}");
}

/// Two pores, one throat (r_t = 10 µm, its pores r_t/0.43), one capsule with ā = 1.7,
/// α = 0.05, Ca_s = 0.08 at the imposed rate: the throat's resistance history gives the passage
/// mean and the peak of ΔP/ΔPc (ΔPc = Q R_map, the map's capillary at the throat's size).
#[test]
fn one_throat_reproduces_the_map() {
    let (mu, r_t, q, ca, beta) = (1e-3f64, 10e-6f64, 2e-12f64, 0.08f64, 0.43f64);
    let rs = r_t / beta;
    let gs = mu * q / (std::f64::consts::PI * rs * rs) / ca;
    for law in ["hooke", "skalak"] {
        let gs_s = format!("{gs:e}");
        let q_s = format!("{q:e}");
        let v = run(&[
            "--shape", "2", "1", "1", "--throat-radius", "10e-6", "--throat-sigma", "0", "--capsule-radius", "17e-6",
            "--preinflation", "0.05", "--law", law, "--modulus", gs_s.as_str(), "--rate", q_s.as_str(), "--capsules", "1",
            "--inject-pv", "0.2", "--flush-pv", "1", "--dt-pv", "0.002",
        ]);
        let th = &v["throats"][0];
        let (g0, r_map, rs_m) = (num(th, "g0"), num(th, "r_map"), num(th, "rs"));
        assert!((num(th, "beta_own") - beta).abs() < 1e-12, "{th}");
        let t_hat = num(&v["map"], "t_hat");
        let t_pass = t_hat * rs_m / (q / (std::f64::consts::PI * rs_m * rs_m));
        let hist = v["history"].as_array().expect("history");
        let (mut peak, mut integral, mut t_prev) = (0.0f64, 0.0f64, 0.0f64);
        for r in hist {
            let (t, dp, qq) = (num(r, "t"), num(r, "dp"), num(r, "q"));
            assert!((qq - q).abs() <= 1e-12 * q, "rate not held: {r}");
            let excess = (dp / qq - 1.0 / g0) / r_map;
            assert!(excess >= -1e-9, "{r}");
            peak = peak.max(excess);
            integral += excess * (t - t_prev);
            t_prev = t;
        }
        let (m_net, f_net) = (1.0 + integral / t_pass, 1.0 / (1.0 + peak));
        let s = &v["summary"];
        assert_eq!(int(s, "produced"), 1, "{s}");
        assert_eq!(int(&s["rules_capsules"], "map"), 1, "{s}");
        let o = capflow(1, &["mobility", "--scene", "capillary", "--law", law, "--radius-ratio", "1.7", "--preinflation", "0.05", "--beta", "0.43", "--ca-s", "0.08", "--json"]);
        assert!(o.status.success(), "capflow mobility: {}", String::from_utf8_lossy(&o.stderr));
        let m: Value = serde_json::from_slice(&o.stdout).expect("capflow mobility JSON");
        let (f_map, m_map) = (num(&m, "f"), num(&m, "dp_mean_passage_ratio"));
        assert!((m_net - m_map).abs() <= 1e-9, "{law}: passage mean {m_net} from the network, {m_map} from the map");
        // the peak is sampled at the step's mean of the profile: within 0.2% of the map's f
        assert!((f_net - f_map).abs() <= 2e-3 * f_map, "{law}: f {f_net} from the network, {f_map} from the map");
        assert!(f_net >= f_map, "{law}: the step mean cannot exceed the peak: {f_net} < {f_map}");
    }
}

#[test]
fn stiffer_capsules_lower_the_permeability_more() {
    let mut k = Vec::new();
    for gs in ["1e-5", "1e-4", "1e-3"] {
        let v = run(&[&SMALL[..], &["--capsules", "150", "--modulus", gs]].concat());
        let s = v["summary"].clone();
        k.push((gs, num(&s, "k_over_k0_end_injection"), s));
    }
    for w in k.windows(2) {
        assert!(w[1].1 < w[0].1, "K/K0 at the end of injection does not fall from Gs {} to {}: {} -> {}", w[0].0, w[1].0, w[0].1, w[1].1);
    }
    assert!(k[0].1 < 1.0 && k[2].1 > 0.0, "{:?}", k.iter().map(|x| x.1).collect::<Vec<_>>());
}

/// A small deterministic generator for the random queries.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn python_map_equals_capflow_mobility() {
    let mut rng = Lcg(20261221);
    for law in ["hooke", "skalak"] {
        let mut queries = Vec::new();
        for _ in 0..25 {
            let a = 1.63 + (1.86 - 1.63) * rng.next();
            let alpha = 0.025 + (0.1 - 0.025) * rng.next();
            let ca = (0.005f64.ln() + (1.0f64.ln() - 0.005f64.ln()) * rng.next()).exp();
            queries.push((a, alpha, ca));
        }
        let text: String = queries.iter().map(|(a, al, c)| format!("{a:e} {al:e} 0.43 {c:e}\n")).collect();
        let o = module(&["query", "--law", law], Some(&text));
        let stdout = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(o.status.success(), "query: {}", String::from_utf8_lossy(&o.stderr));
        let answers: Vec<Value> = stdout.lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect();
        assert_eq!(answers.len(), queries.len());
        for ((a, al, c), py) in queries.iter().zip(&answers) {
            let (a_s, al_s, c_s) = (format!("{a:e}"), format!("{al:e}"), format!("{c:e}"));
            let o = capflow(1, &["mobility", "--scene", "capillary", "--law", law, "--radius-ratio", a_s.as_str(), "--preinflation", al_s.as_str(), "--beta", "0.43", "--ca-s", c_s.as_str(), "--json"]);
            assert!(o.status.success(), "capflow mobility {a_s} {al_s} {c_s}: {}", String::from_utf8_lossy(&o.stderr));
            let rs: Value = serde_json::from_slice(&o.stdout).expect("JSON");
            for k in ["f", "f_error", "dp_mean_passage_ratio"] {
                if rs[k].is_null() && k == "dp_mean_passage_ratio" {
                    continue; // a needed node has no passage mean (a run that failed after its peak)
                }
                let (x, y) = (num(py, k), num(&rs, k));
                assert!((x - y).abs() <= 1e-12, "{law} ā {a_s} α {al_s} Ca_s {c_s}: {k} {x} (Python) vs {y} (capflow)");
            }
        }
    }
}

#[test]
fn an_imported_network_gives_the_generated_ones_numbers() {
    let dir = common::out_dir("capsule_network_import");
    std::fs::create_dir_all(&dir).expect("dir");
    let file = dir.join("layered.csv");
    let f = file.display().to_string();
    let args = ["--capsules", "100", "--modulus", "1e-4", "--flush-pv", "0.5"];
    let generated = run(&[&SMALL[..], &args[..], &["--save-network", f.as_str()]].concat());
    assert!(file.exists(), "--save-network wrote no {f}");
    let imported = run(&[&args[..], &["--network", f.as_str(), "--inject-pv", "1", "--capsule-sigma", "0.1"]].concat());
    let (a, b) = (&generated["summary"], &imported["summary"]);
    for k in ["k_over_k0_end_injection", "k_over_k0_end", "pore_volume", "flow_low_initial"] {
        assert!((num(a, k) - num(b, k)).abs() <= 1e-9 * num(a, k).abs(), "{k}: generated {} imported {}", num(a, k), num(b, k));
    }
    for k in ["produced", "held", "in_transit"] {
        assert_eq!(int(a, k), int(b, k), "{k}");
    }
    // the same through a .mat in the layout of a PoreSpy extraction (openpnm.io.network_from_porespy;
    // inlet and outlet found from the coordinates)
    let mat = dir.join("layered.mat");
    let m = mat.display().to_string();
    let generated = run(&[&SMALL[..], &args[..], &["--save-network", m.as_str()]].concat());
    let imported = run(&[&args[..], &["--network", m.as_str(), "--inject-pv", "1", "--capsule-sigma", "0.1"]].concat());
    let (a, b) = (&generated["summary"], &imported["summary"]);
    for k in ["k_over_k0_end_injection", "k_over_k0_end", "pore_volume", "flow_low_initial"] {
        assert!((num(a, k) - num(b, k)).abs() <= 1e-9 * num(a, k).abs(), ".mat {k}: generated {} imported {}", num(a, k), num(b, k));
    }
    for k in ["produced", "held", "in_transit"] {
        assert_eq!(int(a, k), int(b, k), ".mat {k}");
    }
    // the plain output names the fractions outside the map
    let o = module(&["run", "--network", f.as_str(), "--capsules", "50", "--flush-pv", "0.2", "--inject-pv", "0.2"], None);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("throats outside the map") && text.contains("entries by rule") && text.contains("held fraction"), "{text}");
}

#[test]
fn bad_input_exits_2_naming_the_key() {
    let dir = common::out_dir("capsule_network_bad");
    std::fs::create_dir_all(&dir).expect("dir");
    let map = dir.join("no_f.csv");
    std::fs::write(&map, "scene,law,radius_ratio,preinflation,beta,ca_s,status,dp_mean_passage_ratio\nconstricted_capillary,hooke,1.63,0.05,0.43,0.1,ok,1.2\n").expect("map");
    let m = map.display().to_string();
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (vec!["run", "--capsule-radius", "-1e-6"], vec!["--capsule-radius -1e-06", "allowed > 0"]),
        (vec!["run", "--shape", "2", "-1", "1"], vec!["--shape 2 -1 1", "allowed at least 2"]),
        (vec!["run", "--throat-radius", "-2e-6"], vec!["--throat-radius -2e-06", "allowed > 0"]),
        (vec!["run", "--law", "rubber"], vec!["--law rubber", "allowed hooke, skalak"]),
        (vec!["run", "--map", m.as_str()], vec!["missing column(s) f", "required:"]),
        (vec!["run", "--preinflation", "0.5"], vec!["--preinflation 0.5", "allowed [0.025, 0.1]"]),
        (vec!["run", "--network", "/nonexistent/net.csv"], vec!["--network /nonexistent/net.csv", "no such file"]),
        (vec!["run", "--routing", "random"], vec!["--routing", "random", "choose from"]),
        (vec!["run", "--capsules", "10", "--concentration", "1e12"], vec!["--concentration", "not allowed with"]),
    ];
    for (args, needles) in cases {
        let o = module(&args, None);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: exit {:?}, stderr:\n{stderr}", o.status.code());
        assert!(!stderr.contains("Traceback"), "{args:?}: a traceback:\n{stderr}");
        for n in needles {
            assert!(stderr.contains(n), "{args:?}: stderr does not name {n:?}:\n{stderr}");
        }
    }
}
