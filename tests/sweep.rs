//! `capflow sweep` on this machine: the quick sweep with --jobs 2, a rerun that
//! skips everything, a sweep stopped by SIGTERM and resumed, a failing point, 2 ranks
//! against serial, a sweep killed by SIGKILL (no run outlives it) and rerun, bad sweep files, paths with spaces and quotes, and the plots.
//!
//! Every process is started through `sweeptest::Proc`, which stops it on drop (panics
//! included). Nothing waits for a time budget: the tests wait for exits and output lines.

mod common;
mod sweeptest;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use sweeptest::{capflow_sweep, csv_rows, out_dir, write_sweep, Proc};

/// The uninterrupted quick sweep (run once per test process, shared by the tests).
fn reference() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = out_dir("sweep_reference");
        let sweep = common::root().join("sweeps/channel_quick.toml");
        let r = capflow_sweep(&[sweep.to_str().unwrap(), "--jobs", "2", "--out", dir.to_str().unwrap()]);
        assert_eq!(r.code, 0, "quick sweep failed:\n{}\n{}", r.stdout, r.stderr);
        dir
    })
}

/// sweep.csv rows keyed by point ID.
fn by_id(dir: &Path) -> HashMap<String, HashMap<String, String>> {
    csv_rows(&dir.join("sweep.csv")).into_iter().map(|r| (r["id"].clone(), r)).collect()
}

fn f64_of(row: &HashMap<String, String>, col: &str) -> f64 {
    row[col].parse().unwrap_or_else(|_| panic!("{col} = {:?} is not a number in {row:?}", row[col]))
}

#[test]
fn quick_sweep_completes_with_the_expected_physics() {
    let dir = reference();
    let rows = by_id(dir);
    assert_eq!(rows.len(), 4);
    for (id, r) in &rows {
        assert_eq!((r["status"].as_str(), r["exit"].as_str()), ("done", "0"), "{id}");
        let summary = common::summary(&dir.join(&r["dir"]));
        let f = f64_of(r, "mobility_f");
        assert_eq!(f, common::num(&summary, "mobility_f"), "{id}: f in sweep.csv is the summary's");
        assert!((0.6..0.9).contains(&f), "{id}: f = {f}");
        assert!((f * f64_of(r, "dp_peak_ratio") - 1.0).abs() < 1e-12, "{id}: f = ΔPc/ΔPmax");
        assert_eq!(r["passage_complete"], "true", "{id}");
        let mean = f64_of(r, "dp_mean_passage_ratio");
        assert!(mean > 1.0 && mean < f64_of(r, "dp_peak_ratio"), "{id}: passage mean {mean}");
        let (throat, after) = (f64_of(r, "h_min_throat"), f64_of(r, "h_min_after"));
        assert_eq!(f64_of(r, "h_min"), throat.min(after), "{id}: the two windows cover the run");
        assert!((f64_of(r, "h_min_over_hs") - f64_of(r, "h_min") / 0.5e-3).abs() < 1e-12);
        assert!(f64_of(r, "u_cg_max_over_v") > 2.0, "{id}: the capsule speeds up in the throat");
    }
    for alpha in ["0.05", "0.1"] {
        let stiff = f64_of(&rows[&format!("ca_s-0.06__preinflation-{alpha}")], "mobility_f");
        let soft = f64_of(&rows[&format!("ca_s-0.3__preinflation-{alpha}")], "mobility_f");
        assert!(stiff < soft - 0.05, "α = {alpha}: a stiffer capsule blocks more (f {stiff} vs {soft})");
        let film = |ca: &str| f64_of(&rows[&format!("ca_s-{ca}__preinflation-{alpha}")], "h_min_throat");
        assert!(film("0.06") < film("0.3"), "α = {alpha}: the film thickens with Ca_s");
    }
    let json = sweeptest::json(&dir.join("sweep.json"));
    assert_eq!(json["capflow_version"], env!("CARGO_PKG_VERSION"));
    assert!(json["sweep_text"].as_str().unwrap().contains("[axes]"));
}

#[test]
fn rerun_skips_every_finished_point_and_collect_is_idempotent() {
    let dir = reference();
    let stamp = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).unwrap();
    let markers: Vec<PathBuf> = by_id(dir).values().map(|r| dir.join(&r["dir"]).join("exit.json")).collect();
    let before: Vec<_> = markers.iter().map(|m| stamp(m)).collect();
    let csv = std::fs::read(dir.join("sweep.csv")).unwrap();
    let sweep = common::root().join("sweeps/channel_quick.toml");
    let r = capflow_sweep(&[sweep.to_str().unwrap(), "--jobs", "2", "--out", dir.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("(4 done, 0 failed), 0 to run"), "{}", r.stdout);
    assert!(!r.stdout.contains("[1/"), "no point may run again:\n{}", r.stdout);
    assert_eq!(markers.iter().map(|m| stamp(m)).collect::<Vec<_>>(), before);
    for _ in 0..2 {
        let c = capflow_sweep(&["--collect", dir.to_str().unwrap()]);
        assert_eq!(c.code, 0, "{}", c.stderr);
        assert_eq!(std::fs::read(dir.join("sweep.csv")).unwrap(), csv, "--collect rebuilds the same sweep.csv");
    }
}

#[test]
fn sigterm_mid_sweep_then_rerun_equals_the_uninterrupted_sweep() {
    let dir = out_dir("sweep_interrupted");
    let sweep = common::root().join("sweeps/channel_quick.toml");
    let args = [sweep.to_str().unwrap(), "--jobs", "2", "--out", dir.to_str().unwrap()];
    let mut p = Proc::start(&common::bin(), &[&["sweep"], &args[..]].concat());
    p.wait_for_line(|l| l.starts_with("[1/4]"));
    let second = capflow_sweep(&args);
    assert_eq!(second.code, 2, "a second sweep into a directory in use is refused:\n{}", second.stderr);
    assert!(second.stderr.contains("another capflow sweep"), "{}", second.stderr);
    p.signal(nix::sys::signal::Signal::SIGTERM);
    let r = p.finish();
    assert_eq!(r.code, 128 + 15, "a SIGTERMed sweep exits 143:\n{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("stopped: "), "the running points are stopped:\n{}", r.stdout);
    let rows = by_id(&dir);
    let done = rows.values().filter(|r| r["status"] == "done").count();
    let stopped = rows.values().filter(|r| r["status"] == "incomplete").count();
    assert!(done >= 1 && stopped >= 1 && done + stopped <= 4, "{rows:?}");
    for r in rows.values().filter(|r| r["status"] == "incomplete") {
        assert!(!dir.join(&r["dir"]).join("exit.json").exists());
    }
    let again = capflow_sweep(&args);
    assert_eq!(again.code, 0, "{}{}", again.stdout, again.stderr);
    assert!(again.stdout.contains(&format!("{} to run", 4 - done)), "{}", again.stdout);
    let (a, b) = (by_id(&dir), by_id(reference()));
    for (id, ra) in &a {
        for col in ["status", "mobility_f", "dp_peak_ratio", "t_dp_max", "dp_peak2_ratio", "dp_mean_passage_ratio", "h_min_throat", "h_min_after", "u_cg_max", "steps"] {
            assert_eq!(ra[col], b[id][col], "{id}: {col} differs from the uninterrupted sweep");
        }
        common::assert_columns_equal(&dir.join(&ra["dir"]), &reference().join(&b[id]["dir"]), &[("dp", 0.0), ("x_cg", 0.0), ("h_min", 0.0)], 0.0);
    }
}

#[test]
fn a_failing_point_is_recorded_while_the_others_finish_and_retry_reruns_it() {
    let dir = out_dir("sweep_failing");
    // the explicit update at 16× the stiff capsule's explicit-coupling limit fails within steps
    let file = write_sweep(
        &dir.with_extension("toml"),
        "\"capsule.ca_s\" = [0.005, 0.3]\n\"capsule.preinflation\" = [0.1]\n",
        "\"time.t_end\" = 0.3\n\"time.membrane_update\" = \"explicit\"\n",
    );
    let args = [file.to_str().unwrap(), "--jobs", "2", "--out", dir.to_str().unwrap()];
    let r = capflow_sweep(&args);
    assert_eq!(r.code, 3, "a sweep with a failed point exits 3:\n{}{}", r.stdout, r.stderr);
    let rows = by_id(&dir);
    let bad = &rows["ca_s-0.005__preinflation-0.1"];
    assert_eq!((bad["status"].as_str(), bad["exit"].as_str()), ("failed", "3"));
    assert!(bad["reason"].starts_with("solver failure: step"), "{:?}", bad["reason"]);
    assert!(r.stdout.contains("ca_s-0.005__preinflation-0.1: FAILED, exit 3 (solver failure"), "{}", r.stdout);
    let good = &rows["ca_s-0.3__preinflation-0.1"];
    assert_eq!(good["status"], "done");
    assert!(f64_of(good, "mobility_f") > 0.9, "ΔP has not peaked by t = 0.3 s: {good:?}");
    let skip = capflow_sweep(&args);
    assert_eq!(skip.code, 3);
    assert!(skip.stdout.contains("0 to run"), "{}", skip.stdout);
    let retry = capflow_sweep(&[&args[..], &["--retry-failed", "--set", "time.adaptive=true", "--set", "time.t_end=0.02"]].concat());
    assert_eq!(retry.code, 0, "{}{}", retry.stdout, retry.stderr);
    assert!(retry.stdout.contains("[1/1] ca_s-0.005__preinflation-0.1: done"), "only the failed point reruns:\n{}", retry.stdout);
    let rows = by_id(&dir);
    assert_eq!(rows["ca_s-0.005__preinflation-0.1"]["extra_sets"], "time.adaptive=true time.t_end=0.02");
    assert_eq!(rows["ca_s-0.3__preinflation-0.1"]["mobility_f"], good["mobility_f"]);
}

/// The 2-point sweep up to t = 0.3 s (before the peak: f = ΔPc / the largest ΔP so far) and
/// its uninterrupted run on 2 ranks (run once per test process, shared by the tests).
fn ranks2() -> &'static (PathBuf, PathBuf) {
    static ONCE: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    ONCE.get_or_init(|| {
        let dir = out_dir("sweep_ranks2");
        let file = write_sweep(&dir.with_extension("toml"), "\"capsule.ca_s\" = [0.06, 0.3]\n\"capsule.preinflation\" = [0.1]\n", "\"time.t_end\" = 0.3\n");
        let r = capflow_sweep(&[file.to_str().unwrap(), "--ranks", "2", "--jobs", "1", "--out", dir.to_str().unwrap()]);
        assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
        (file, dir)
    })
}

#[test]
fn two_ranks_give_the_serial_mobility_factor() {
    let (file, dir) = ranks2();
    let serial = out_dir("sweep_ranks1");
    let r = capflow_sweep(&[file.to_str().unwrap(), "--jobs", "2", "--out", serial.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    let (par, ser) = (by_id(dir), by_id(&serial));
    assert_eq!(par.len(), 2);
    for (id, row) in &par {
        assert_eq!((row["ranks"].as_str(), ser[id]["ranks"].as_str()), ("2", "1"));
        let (a, b) = (f64_of(row, "mobility_f"), f64_of(&ser[id], "mobility_f"));
        assert!(((a - b) / b).abs() < 1e-6, "{id}: f = {a} on 2 ranks, {b} serial");
    }
}

/// SIGKILL of the sweep while a point runs under `mpirun -n 2`: mpirun and both ranks die
/// with it (no orphan run); a rerun waits while another process holds the point's lock,
/// then runs it from scratch, and the results are the uninterrupted sweep's.
#[test]
fn sigkill_of_the_sweep_leaves_no_run_behind_and_the_rerun_equals_the_uninterrupted_sweep() {
    let (file, reference) = ranks2();
    let dir = out_dir("sweep_killed");
    let _orphans = sweeptest::KillNaming(dir.clone());
    let args = [file.to_str().unwrap(), "--ranks", "2", "--jobs", "1", "--out", dir.to_str().unwrap()];
    let mut p = Proc::start(&common::bin(), &[&["sweep"], &args[..]].concat());
    p.wait_for_line(|l| l.starts_with("[1/2] ca_s-0.06__preinflation-0.1: done"));
    let second = "ca_s-0.3__preinflation-0.1";
    let series = dir.join("points").join(second).join("series.csv");
    let stepping = || std::fs::read_to_string(&series).map_or(0, |t| t.lines().count()) >= 20;
    assert!(sweeptest::wait_until(std::time::Duration::from_secs(300), stepping), "the second point never took 20 steps");
    let runs = sweeptest::processes_naming(&dir);
    assert!(runs.len() >= 3, "mpirun and its 2 ranks run the point: {runs:?}");
    p.signal(nix::sys::signal::Signal::SIGKILL);
    assert_eq!(p.finish().code, 128 + 9);
    let gone = sweeptest::wait_until(std::time::Duration::from_secs(10), || sweeptest::processes_naming(&dir).is_empty());
    assert!(gone, "runs outlived the killed sweep: {:?}", sweeptest::processes_naming(&dir));
    assert!(!dir.join("points").join(second).join("exit.json").exists());
    // another process holds the point's lock: the rerun waits and leaves the point alone
    let lock = std::fs::File::open(dir.join("locks").join(format!("{second}.lock"))).unwrap();
    let held = nix::fcntl::Flock::lock(lock, nix::fcntl::FlockArg::LockExclusiveNonblock).map_err(|(_, e)| e).unwrap();
    let mut again = Proc::start(&common::bin(), &[&["sweep"], &args[..]].concat());
    again.wait_for_line(|l| l.starts_with(&format!("waiting: {second} is still being run by another process")));
    std::thread::sleep(std::time::Duration::from_millis(1500));
    assert!(stepping(), "a locked point is not reset");
    drop(held);
    let r = again.finish();
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    assert!(r.stdout.contains(&format!("[1/1] {second}: done")), "only the killed point runs again:\n{}", r.stdout);
    let (a, b) = (by_id(&dir), by_id(reference));
    for (id, ra) in &a {
        assert_eq!((ra["status"].as_str(), ra["ranks"].as_str()), ("done", "2"), "{id}");
        assert_eq!(ra["steps"], b[id]["steps"], "{id}");
        for col in ["mobility_f", "dp_peak_ratio", "t_dp_max", "h_min", "u_cg_max", "t_final"] {
            let (x, y) = (f64_of(ra, col), f64_of(&b[id], col));
            assert!((x - y).abs() <= 1e-9 * y.abs(), "{id}: {col} = {x} after the kill, {y} uninterrupted");
        }
    }
}

#[test]
fn bad_sweeps_exit_2_naming_the_key_and_value_before_anything_runs() {
    let dir = out_dir("sweep_bad");
    let cases = [
        ("misspelled", "\"capsule.ca_ss\" = [0.06]\n", "capsule.ca_ss"),
        ("empty", "\"capsule.ca_s\" = []\n", "axes.capsule.ca_s = []"),
        ("wrong_type", "\"capsule.ca_s\" = [\"stiff\"]\n", "capsule.ca_s = \"stiff\""),
        ("out_of_range", "\"capsule.ca_s\" = [0.06, -1.0]\n", "capsule.ca_s = -1"),
        ("beta_range", "\"geometry.beta\" = [1.5]\n", "geometry.beta = 1.5"),
        ("duplicate", "\"capsule.ca_s\" = [0.06, 0.06]\n", "value 0.06 appears twice"),
        ("not_a_list", "\"capsule.ca_s\" = 0.06\n", "axes.capsule.ca_s = 0.06"),
    ];
    for (name, axes, want) in cases {
        let file = write_sweep(&dir.join(format!("{name}.toml")), axes, "");
        let out = dir.join(name);
        let r = capflow_sweep(&[file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(r.code, 2, "{name}: {}{}", r.stdout, r.stderr);
        assert!(r.stderr.contains(want), "{name}: the message names {want:?}:\n{}", r.stderr);
        assert!(!out.exists(), "{name}: nothing may run or be written");
    }
    let good = write_sweep(&dir.join("good.toml"), "\"capsule.ca_s\" = [0.06]\n", "\"time.t_end\" = 0.004\n");
    let other = write_sweep(&dir.join("other.toml"), "\"capsule.ca_s\" = [0.06]\n", "\"time.t_end\" = 0.006\n");
    let out = dir.join("taken");
    assert_eq!(capflow_sweep(&[good.to_str().unwrap(), "--out", out.to_str().unwrap()]).code, 0);
    let r = capflow_sweep(&[other.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("holds a different sweep") && r.stderr.contains("time.t_end = 0.004 there, 0.006 here"), "{}", r.stderr);
    let r = capflow_sweep(&[good.to_str().unwrap(), "--out", dir.join("taken/points").to_str().unwrap()]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("not empty and holds no sweep.json"), "{}", r.stderr);
    let r = capflow_sweep(&[good.to_str().unwrap(), "--out", out.to_str().unwrap(), "--set", "capsule.ca_s=0.1"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("--set capsule.ca_s=0.1: capsule.ca_s is an axis"), "{}", r.stderr);
    let r = capflow_sweep(&[good.to_str().unwrap(), "--ranks", "0"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("--ranks 0"), "{}", r.stderr);
}

#[test]
fn paths_with_spaces_and_quotes_work() {
    let root = out_dir("sweep paths");
    let dir = root.join("it's a \"sweep\" dir");
    std::fs::create_dir_all(&dir).unwrap();
    let base = dir.join("base 'case'.toml");
    std::fs::copy(common::root().join("cases/constricted_channel_coarse.toml"), &base).unwrap();
    let text = format!(
        "base = {:?}\n[overrides]\n\"time.t_end\" = 0.01\n[axes]\n\"capsule.law\" = [\"hooke\", \"skalak\"]\n",
        "base 'case'.toml"
    );
    std::fs::write(dir.join("my sweep.toml"), text).unwrap();
    let out = dir.join("out $HOME; 'q' \"dq\"");
    let r = capflow_sweep(&[dir.join("my sweep.toml").to_str().unwrap(), "--jobs", "2", "--out", out.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    let rows = by_id(&out);
    assert_eq!(rows.len(), 2);
    assert!(rows.values().all(|r| r["status"] == "done" && f64_of(r, "t_final") == 0.01), "{rows:?}");
    let dry = capflow_sweep(&[dir.join("my sweep.toml").to_str().unwrap(), "--out", dir.join("slurm 'dry' run").to_str().unwrap(), "--slurm", "--dry-run", "--ranks", "2"]);
    assert_eq!(dry.code, 0, "{}", dry.stderr);
    let script = dir.join("slurm 'dry' run/sweep.sbatch");
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(text.contains("#SBATCH --array=0-1\n") && text.contains("#SBATCH --ntasks=2\n"), "{text}");
    let check = std::process::Command::new("bash").arg("-n").arg(&script).status().unwrap();
    assert!(check.success(), "the script must parse");
}

#[test]
fn plots_from_the_quick_sweep() {
    let dir = reference();
    let r = sweeptest::plot(dir);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    for png in ["f_vs_ca_s.png", "h_min_vs_ca_s.png", "u_cg_max_vs_ca_s.png"] {
        let bytes = std::fs::read(dir.join("plots").join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(bytes.len() > 5000 && bytes.starts_with(b"\x89PNG"), "{png}");
    }
    let histories = std::fs::read_dir(dir.join("plots")).unwrap().filter(|e| {
        e.as_ref().unwrap().file_name().to_string_lossy().starts_with("dp_history")
    });
    assert_eq!(histories.count(), 2, "one ΔP/ΔPc history plot per family (α = 0.05, 0.1)");
    let fits: Vec<&str> = r.stdout.lines().filter(|l| l.contains("h_min/Hs =")).collect();
    assert_eq!(fits.len(), 2, "{}", r.stdout);
    for l in fits {
        let n: f64 = l.split("Ca_s^").nth(1).and_then(|s| s.split_whitespace().next()).and_then(|s| s.parse().ok()).unwrap_or_else(|| panic!("{l}"));
        assert!(n > 0.0 && n < 1.0, "the film grows with Ca_s: {l}");
    }
}
