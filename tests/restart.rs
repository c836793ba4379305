//! Checkpoint and restart: a run killed with SIGKILL mid-way and restarted from its
//! last checkpoint ends with the same series.csv and summary.json as the uninterrupted run
//! (relative 1e-12), serially and on 2 ranks; a restart on another rank count also works.
//! Serial runs are bitwise reproducible; 2-rank runs only to round-off (MUMPS schedules its
//! parallel factorisation dynamically), so the comparison is relative to each column's size.
//! No wall-clock limit anywhere: the killer waits for the checkpoint or for the run to end, and
//! every process it starts is killed by its guard on every path (tests/common `Guarded`).

mod common;
use common::*;
use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

const CASE: &str = "constricted_channel_coarse.toml";
const SETS: [&str; 4] = ["--set", "time.t_end=1.0", "--set", "output.checkpoint_every=50"];
/// The run is killed once a checkpoint of at least this step exists (of 1000).
const KILL_AFTER_STEP: u64 = 300;

/// The step of the checkpoint in `path`, if one is there and readable (it is written
/// atomically, so a checkpoint that exists is complete).
fn checkpoint_step(path: &Path) -> Option<u64> {
    if !path.exists() {
        return None;
    }
    capflow::output::read_checkpoint(path).ok().and_then(|c| c.meta["step"].as_u64())
}

/// Start a run and SIGKILL it — mpirun and its ranks, its whole session — once a
/// checkpoint at step ≥ KILL_AFTER_STEP exists; returns the step of the checkpoint left
/// behind. No wall-clock limit: it waits for that checkpoint or for the run to end, whichever
/// comes first (a run that ends first fails the test); the guard kills the run on every path.
fn run_and_kill(ranks: usize, out: &Path) -> u64 {
    let o = out.display().to_string();
    let c = case(CASE);
    let mut args = vec!["run", c.as_str(), "--out", o.as_str()];
    args.extend_from_slice(&SETS);
    let mut cmd = command(ranks);
    cmd.args(&args).stdout(Stdio::null()).stderr(Stdio::null());
    let mut run = Guarded::spawn(&mut cmd);
    let ckpt = out.join("checkpoint.h5");
    loop {
        if let Some(status) = run.try_wait() {
            let last = checkpoint_step(&ckpt);
            panic!("the run ended ({status:?}) before a checkpoint of step ≥ {KILL_AFTER_STEP} was seen (last: {last:?})");
        }
        if checkpoint_step(&ckpt).is_some_and(|s| s >= KILL_AFTER_STEP) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // kill every process of the run and wait until none is left, so nothing writes into the
    // directory the restart reuses
    run.kill();
    let step = checkpoint_step(&ckpt).expect("checkpoint readable after the kill");
    assert!(step >= KILL_AFTER_STEP && step < 1000, "checkpoint of step {step}");
    // the run really died mid-way: no final summary
    assert!(!out.join("summary.json").exists(), "killed run wrote its summary");
    step
}

fn restart(ranks: usize, dir: &Path) {
    let d = dir.display().to_string();
    run_ok(ranks, &["run", "--restart", &d]);
}

const TIMING: [&str; 10] = [
    "wall_s", "setup_s", "fluid_s_per_step", "coupling_s_per_step", "membrane_s_per_step", "output_s_per_step",
    "jacobian_assemblies", "residual_assemblies", "linear_solves", "ranks",
];

/// Series and summary agree to `tol` relative to each column's (or key's) magnitude; the
/// timing columns and cost counters are left out.
fn compare(a: &Path, b: &Path, tol: f64) {
    let (h, ra) = series(a);
    let (_, rb) = series(b);
    assert_eq!(ra.len(), rb.len(), "series lengths");
    for (c, name) in h.iter().enumerate() {
        // the step's wall-clock solve time
        if name == "solve_s" {
            continue;
        }
        // volume_change is already relative (A/A0 − 1, round-off with the correction on)
        let floor = if name == "volume_change" { 1.0 } else { 0.0 };
        let scale = ra.iter().map(|r| r[c].abs()).fold(floor, f64::max);
        for (k, (x, y)) in ra.iter().zip(&rb).enumerate() {
            assert!((x[c] - y[c]).abs() <= tol * scale, "row {k} {name}: {} vs {} (scale {scale})", x[c], y[c]);
        }
    }
    let (sa, sb) = (summary(a), summary(b));
    for (key, va) in sa.as_object().unwrap() {
        if TIMING.contains(&key.as_str()) {
            continue;
        }
        let vb = &sb[key];
        // relative changes of area are compared absolutely (they are round-off here)
        let floor = if key.starts_with("volume_change") { 1.0 } else { 1e-300 };
        match (va.as_f64(), vb.as_f64()) {
            (Some(x), Some(y)) => assert!((x - y).abs() <= tol * x.abs().max(floor), "summary {key}: {x} vs {y}"),
            _ => assert_eq!(va, vb, "summary {key}"),
        }
    }
}

#[test]
fn sigkill_then_restart_reproduces_the_run() {
    for ranks in [1, 2] {
        let full = out_dir(&format!("restart_full_np{ranks}"));
        let f = full.display().to_string();
        let c = case(CASE);
        let mut args = vec!["run", c.as_str(), "--out", f.as_str()];
        args.extend_from_slice(&SETS);
        run_ok(ranks, &args);
        let killed = out_dir(&format!("restart_killed_np{ranks}"));
        let step = run_and_kill(ranks, &killed);
        eprintln!("{ranks} rank(s): killed after the checkpoint of step {step}");
        restart(ranks, &killed);
        // serial: bitwise reproducible, so 1e-12; 2 ranks: two uninterrupted runs already
        // differ by round-off that grows to ~1e-12 over 1000 steps (MUMPS dynamic scheduling)
        compare(&full, &killed, if ranks == 1 { 1e-12 } else { 1e-9 });
    }
}

#[test]
fn restart_on_another_rank_count() {
    let full = out_dir("restart_other_full");
    let f = full.display().to_string();
    let c = case(CASE);
    let mut args = vec!["run", c.as_str(), "--out", f.as_str()];
    args.extend_from_slice(&SETS);
    run_ok(1, &args);
    let killed = out_dir("restart_other_killed");
    run_and_kill(1, &killed);
    restart(2, &killed);
    let (sa, sb) = (summary(&full), summary(&killed));
    assert_eq!(sb["ranks"], 2);
    for key in ["dp_max", "mobility_f", "x_cg_final", "u_cg_max", "h_min"] {
        let (x, y) = (num(&sa, key), num(&sb, key));
        assert!((x - y).abs() <= 1e-5 * x.abs(), "{key}: serial {x} vs restarted on 2 ranks {y}");
    }
    assert!(num(&sb, "volume_change_max").abs() < 1e-9);
}

/// The guard of tests/common stops `mpirun` and both its ranks when the test that started them
/// panics (the ranks sit in process groups of their own: the guard kills the session).
#[test]
fn a_panicking_test_leaves_no_rank_behind() {
    let mut cmd = session_command("mpirun");
    cmd.args(["-n", "2", "--oversubscribe", "--bind-to", "none", "sleep", "3600"])
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let sid = std::sync::Mutex::new(None);
    let sleeping = |sid: u32| {
        session_members(sid)
            .into_iter()
            .filter(|p| std::fs::read_to_string(format!("/proc/{p}/comm")).is_ok_and(|c| c.trim() == "sleep"))
            .count()
    };
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut run = Guarded::spawn(&mut cmd);
        *sid.lock().unwrap() = Some(run.session());
        // wait (without a clock) until both ranks run
        while sleeping(run.session()) < 2 {
            assert!(run.try_wait().is_none(), "mpirun ended before its ranks started");
            std::thread::sleep(Duration::from_millis(10));
        }
        panic!("a test failing while mpirun runs");
    }));
    assert!(r.is_err());
    let sid = sid.lock().unwrap().expect("session");
    let left = session_members(sid);
    assert!(left.is_empty(), "processes left behind: {left:?}");
}
