//! `capflow sweep --slurm` on a real SLURM (issue 13): scripts/slurm_cluster.sh starts a
//! one-node cluster (munged, slurmctld, slurmd on 127.0.0.1, all state under
//! target/test-out/slurm_cluster) and the `Cluster` guard stops it on every path. The
//! 2-point capillary quick sweep (Hooke, Skalak; to t = 0.4 s, ΔP still rising), from a
//! directory whose name has spaces and quotes, runs locally (serial) and as a SLURM job array (`mpirun -n 2` in each task's
//! allocation); the collected tables agree. A resubmission submits nothing; a dry run after
//! one point lost its marker writes an array of that point alone.
//!
//! Needs `slurm-wlm` and `munge` (`scripts/setup.sh --test` installs them).

mod common;
mod sweeptest;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use sweeptest::{capflow_sweep, csv_rows, out_dir, Proc};

/// A running one-node cluster; dropped, its jobs are cancelled and its daemons stopped.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

impl Cluster {
    fn start(dir: PathBuf) -> Cluster {
        for prog in ["slurmctld", "slurmd", "munged", "sbatch"] {
            let found = Command::new("sh").arg("-c").arg(format!("command -v {prog} || test -x /usr/sbin/{prog}")).output().unwrap();
            assert!(found.status.success(), "{prog} not found: install slurm-wlm and munge (scripts/setup.sh --test)");
        }
        let cluster = Cluster { conf: dir.join("slurm.conf"), dir };
        let out = Command::new(common::root().join("scripts/slurm_cluster.sh")).arg("start").arg(&cluster.dir).output().unwrap();
        assert!(out.status.success(), "the cluster did not start:\n{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        cluster
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        for f in ["log/slurmctld.log", "log/slurmd.log"] {
            let text = std::fs::read_to_string(self.dir.join(f)).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(15).collect();
            s += &format!("--- {f}\n{}\n", tail.into_iter().rev().collect::<Vec<_>>().join("\n"));
        }
        s
    }
}

/// Why jobs wait that never passes on this cluster: `squeue`'s reason for a job that can
/// never start.
const STUCK: [&str; 9] = [
    "PartitionConfig", "PartitionNodeLimit", "PartitionTimeLimit", "ReqNodeNotAvail", "BadConstraints",
    "JobHeldAdmin", "JobHeldUser", "DependencyNeverSatisfied", "NodeDown",
];

/// What makes the cluster unable to run the sweep, if anything: a node down or drained, or a
/// job that waits for a reason that never passes.
fn trouble(conf: &Path) -> Option<String> {
    let state = node_state(conf);
    if ["down", "drain", "fail"].iter().any(|s| state.contains(s)) {
        return Some(format!("node {state}"));
    }
    let out = Command::new("squeue").args(["-h", "-o", "%i %r"]).env("SLURM_CONF", conf).output().ok()?;
    let queue = String::from_utf8_lossy(&out.stdout).to_string();
    queue.lines().find(|l| STUCK.iter().any(|r| l.contains(r))).map(|l| format!("job waits forever: {l}"))
}

/// `sinfo`'s node state on the cluster of `conf`.
fn node_state(conf: &Path) -> String {
    let out = Command::new("sinfo").args(["-h", "-o", "%T"]).env("SLURM_CONF", conf).output();
    out.map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string()).unwrap_or_default()
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new(common::root().join("scripts/slurm_cluster.sh")).arg("stop").arg(&self.dir).output();
    }
}

/// Run `capflow sweep ARGS` against the cluster while a watchdog checks it: `trouble` ends
/// the sweep (its process group, sbatch included) with the reason recorded.
fn sweep_on(cluster: &Cluster, args: &[&str]) -> (sweeptest::Output, Option<String>) {
    let p = Proc::start_env(&common::bin(), &[&["sweep"], args].concat(), &[("SLURM_CONF", cluster.conf.as_path())]);
    let (done, bad) = (Arc::new(AtomicBool::new(false)), Arc::new(Mutex::new(None)));
    let (d, b, pid, conf) = (done.clone(), bad.clone(), p.pid(), cluster.conf.clone());
    let watchdog = std::thread::spawn(move || {
        while !d.load(Ordering::SeqCst) {
            if let Some(t) = trouble(&conf) {
                *b.lock().unwrap() = Some(t);
                let _ = nix::sys::signal::killpg(pid, nix::sys::signal::Signal::SIGKILL);
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(500));
        }
    });
    let out = p.finish();
    done.store(true, Ordering::SeqCst);
    let _ = watchdog.join();
    let bad = bad.lock().unwrap().clone();
    (out, bad)
}

/// The quick capillary sweep, with its base case, in `dir` (a name with spaces and quotes).
fn weird_sweep(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::copy(common::root().join("cases/constricted_capillary_coarse.toml"), dir.join("base 'cap'.toml")).unwrap();
    let text = std::fs::read_to_string(common::root().join("sweeps/capillary_quick.toml")).unwrap();
    let text = text.replace("base = \"../cases/constricted_capillary_coarse.toml\"", "base = \"base 'cap'.toml\"");
    let text = text.replace("\"time.t_end\" = 1.0", "\"time.t_end\" = 0.4");
    assert!(text.contains("base 'cap'.toml") && text.contains("= 0.4\n"), "{text}");
    std::fs::write(dir.join("quick sweep.toml"), text).unwrap();
    dir.join("quick sweep.toml")
}

fn rows(dir: &Path) -> std::collections::HashMap<String, std::collections::HashMap<String, String>> {
    csv_rows(&dir.join("sweep.csv")).into_iter().map(|r| (r["id"].clone(), r)).collect()
}

#[test]
fn a_sweep_on_slurm_equals_the_local_sweep() {
    let cluster = Cluster::start(out_dir("slurm_cluster"));
    let root = out_dir("slurm sweep").join("it's \"here\"");
    let sweep = weird_sweep(&root);
    let local = root.join("local run");
    let on_slurm = root.join("on slurm 'x' \"y\"");
    let s = sweep.to_str().unwrap();
    let l = capflow_sweep(&[s, "--jobs", "2", "--out", local.to_str().unwrap()]);
    assert_eq!(l.code, 0, "{}{}", l.stdout, l.stderr);
    let (r, bad) = sweep_on(&cluster, &[s, "--out", on_slurm.to_str().unwrap(), "--slurm", "--ranks", "2", "--wait"]);
    assert!(bad.is_none(), "the cluster cannot run the sweep: {bad:?}\n{}", cluster.logs());
    assert_eq!(r.code, 0, "{}{}\n{}", r.stdout, r.stderr, cluster.logs());
    let script = std::fs::read_to_string(on_slurm.join("sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-1\n") && script.contains("#SBATCH --ntasks=2\n"), "{script}");
    let c = capflow_sweep(&["--collect", on_slurm.to_str().unwrap()]);
    assert_eq!(c.code, 0, "{}", c.stderr);
    let (a, b) = (rows(&on_slurm), rows(&local));
    assert_eq!(a.len(), 2);
    for (id, row) in &a {
        assert_eq!((row["status"].as_str(), row["runner"].as_str(), row["ranks"].as_str()), ("done", "slurm", "2"), "{id}: {row:?}");
        for col in ["mobility_f", "dp_peak_ratio", "t_dp_max", "h_min", "u_cg_max", "t_final"] {
            let (x, y): (f64, f64) = (row[col].parse().unwrap(), b[id][col].parse().unwrap());
            assert!(((x - y) / y).abs() < 1e-6, "{id}: {col} = {x} on SLURM (2 ranks), {y} locally");
        }
        assert_eq!(row["steps"], b[id]["steps"]);
    }
    let f = |id: &str| -> f64 { a[id]["mobility_f"].parse().unwrap() };
    assert!(f("law-skalak") < f("law-hooke") - 0.01, "Skalak blocks more than Hooke at equal Ca_s");
    let jobs = || std::fs::read_to_string(on_slurm.join("slurm_jobs.txt")).unwrap().lines().count();
    assert_eq!(jobs(), 1);
    let (again, _) = sweep_on(&cluster, &[s, "--out", on_slurm.to_str().unwrap(), "--slurm", "--ranks", "2"]);
    assert_eq!(again.code, 0, "{}", again.stderr);
    assert!(again.stdout.contains("nothing to submit"), "{}", again.stdout);
    assert_eq!(jobs(), 1, "a resubmission of a finished sweep submits nothing");
    std::fs::remove_file(on_slurm.join("points/law-skalak/exit.json")).unwrap();
    let (dry, _) = sweep_on(&cluster, &[s, "--out", on_slurm.to_str().unwrap(), "--slurm", "--ranks", "2", "--dry-run"]);
    assert_eq!(dry.code, 0, "{}", dry.stderr);
    let script = std::fs::read_to_string(on_slurm.join("sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=1\n"), "only the point without its marker:\n{script}");
    assert_eq!(jobs(), 1);
}
