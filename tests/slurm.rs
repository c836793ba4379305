//! `capflow sweep --slurm` on a real SLURM: scripts/slurm_cluster.sh starts a one-node
//! cluster (munged, slurmctld, slurmd on 127.0.0.1, all state under
//! target/test-out/slurm_cluster) and the `Cluster` guard stops it on every path. The
//! 2-point capillary quick sweep (Hooke, Skalak; to t = 0.4 s, ΔP still rising), from a
//! directory whose name has spaces and quotes, with a `[slurm]` section (an account, srun's
//! `--mpi=pmix`, a setup line), runs locally (serial) and as a SLURM job array (each point a
//! 2-rank `srun` job step); the collected tables agree. A resubmission submits nothing; a dry
//! run after one point lost its marker writes an array of that point alone, with a time limit
//! from the measured cost per step, and a dry run without the flags of the one before writes
//! the same script.
//!
//! Without the cluster: the job script is POSIX sh (it runs a point under dash, `bash
//! --posix` and BASH_COMPAT=3.2), and bad `[slurm]` keys and flags exit 2 before anything
//! is written.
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
    let text = text + SLURM_SECTION;
    std::fs::write(dir.join("quick sweep.toml"), text).unwrap();
    dir.join("quick sweep.toml")
}

/// The `[slurm]` section of the cluster test: the account reaches the job (SLURM_JOB_ACCOUNT),
/// the setup line runs in each task, srun starts Open MPI's ranks through PMIx.
const SLURM_SECTION: &str = r#"
[slurm]
account = "capflow-test"
mpi = "pmix"
setup = ['echo "task $SLURM_ARRAY_TASK_ID account $SLURM_JOB_ACCOUNT" >>"$SLURM_SUBMIT_DIR/setup.txt"']
"#;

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
    for want in ["#SBATCH --array=0-1\n", "#SBATCH --ntasks=2\n", "#SBATCH --account=capflow-test\n", "#SBATCH --time=0:17:00\n", "\nsrun --mpi=pmix --ntasks=2 \"$capflow\" run "] {
        assert!(script.contains(want), "{want:?} in:\n{script}");
    }
    assert!(r.stdout.contains("time limit per task 0:17:00 (no --time): 400 steps (t_end/dt of law-hooke) × 0.5 s/step"), "{}", r.stdout);
    let mut setup: Vec<String> = std::fs::read_to_string(on_slurm.join("setup.txt")).unwrap().lines().map(String::from).collect();
    setup.sort();
    assert_eq!(setup, ["task 0 account capflow-test", "task 1 account capflow-test"], "the setup line ran in each task, in the account's job");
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
    resubmissions(&cluster, s, &on_slurm);
}

/// After one point lost its marker: a dry run with more flags writes an array of that point,
/// its time limit from the measured cost per step, and prints the script; one without the
/// flags writes the same script (they are recorded); nothing is submitted.
fn resubmissions(cluster: &Cluster, s: &str, on_slurm: &Path) {
    let jobs = || std::fs::read_to_string(on_slurm.join("slurm_jobs.txt")).unwrap().lines().count();
    std::fs::remove_file(on_slurm.join("points/law-skalak/exit.json")).unwrap();
    let dry_args = [s, "--out", on_slurm.to_str().unwrap(), "--slurm", "--ranks", "2", "--dry-run"];
    let (dry, _) = sweep_on(cluster, &[&dry_args[..], &["--qos", "normal", "--sbatch=--comment=capflow"]].concat());
    assert_eq!(dry.code, 0, "{}", dry.stderr);
    let script = std::fs::read_to_string(on_slurm.join("sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=1\n"), "only the point without its marker:\n{script}");
    assert!(script.contains("#SBATCH --qos=normal\n") && script.contains("#SBATCH --comment=capflow\n"), "{script}");
    assert!(dry.stdout.contains("s/step (measured: the slowest of 1 finished point(s) on 2 rank(s) in DIR)"), "{}", dry.stdout);
    assert!(dry.stdout.contains(&script) && dry.stdout.contains("would submit 1 array task(s) of 2 task(s) each"), "the dry run prints the script:\n{}", dry.stdout);
    let (dry, _) = sweep_on(cluster, &dry_args);
    assert_eq!(dry.code, 0, "{}", dry.stderr);
    assert_eq!(std::fs::read_to_string(on_slurm.join("sweep.sbatch")).unwrap(), script, "the recorded flags apply again");
    assert_eq!(jobs(), 1);
}

/// A sweep of one short point (coarse channel to t = 0.01 s) with setup lines, its job
/// script written by a dry run.
fn tiny_sweep(root: &Path, slurm: &str) -> PathBuf {
    std::fs::create_dir_all(root).unwrap();
    let base = common::root().join("cases/constricted_channel_coarse.toml");
    let text = format!("base = {:?}\n[overrides]\n\"time.t_end\" = 0.01\n[axes]\n\"capsule.ca_s\" = [0.1]\n{slurm}", base.to_str().unwrap());
    std::fs::write(root.join("tiny.toml"), text).unwrap();
    root.join("tiny.toml")
}

/// The script is POSIX sh: under dash, `bash --posix` and bash emulating 3.2 (no EPOCHREALTIME,
/// no arrays) it runs its point (one rank: no launcher), `set -u` and all, with setup lines
/// that use unset variables, and writes a marker with the wall time.
#[test]
fn the_job_script_runs_under_dash_and_old_bash() {
    let root = out_dir("slurm posix");
    let setup = "[slurm]\nsetup = ['export SETUP_MARK=\"set up $UNSET_IN_SETUP\"', 'echo \"$SETUP_MARK\" >\"$sweep_dir/setup.txt\"']\n";
    let file = tiny_sweep(&root, setup);
    let dir = root.join("sweep 'dir'");
    let dry = capflow_sweep(&[file.to_str().unwrap(), "--out", dir.to_str().unwrap(), "--slurm", "--dry-run", "--time", "10"]);
    assert_eq!(dry.code, 0, "{}{}", dry.stdout, dry.stderr);
    let script = dir.join("sweep.sbatch");
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(text.contains("#SBATCH --time=10\n") && !text.contains("EPOCHREALTIME") && !text.contains("[@]"), "{text}");
    let marker = dir.join("points/ca_s-0.1/exit.json");
    for shell in [&["dash"][..], &["bash", "--posix"], &["env", "BASH_COMPAT=3.2", "bash", "--posix"]] {
        let _ = std::fs::remove_file(&marker);
        let mut cmd = common::session_command(shell[0]);
        cmd.args(&shell[1..]).arg(&script).env("SLURM_ARRAY_TASK_ID", "0").env_remove("EPOCHREALTIME");
        let out = common::Guarded::spawn(cmd.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped())).wait_with_output();
        assert!(out.status.success(), "{shell:?}: {:?}\n{}", out.status, String::from_utf8_lossy(&out.stderr));
        let m = sweeptest::json(&marker);
        assert_eq!((m["exit"].as_i64(), m["runner"].as_str(), m["ranks"].as_i64()), (Some(0), Some("slurm"), Some(1)), "{shell:?}: {m}");
        let wall = m["wall_s"].as_f64().unwrap();
        assert!(wall > 0.0 && wall < 300.0, "{shell:?}: wall_s = {wall}");
        assert_eq!(common::num(&common::summary(&dir.join("points/ca_s-0.1")), "t_final"), 0.01, "{shell:?}");
        assert_eq!(std::fs::read_to_string(dir.join("setup.txt")).unwrap(), "set up \n", "{shell:?}: the setup lines ran");
    }
}

/// Bad `[slurm]` keys and flags exit 2 naming the key, the value and what is allowed, locally
/// too, before anything is written; so does a sweep whose time limit cannot be derived.
#[test]
fn bad_slurm_settings_exit_2_before_anything_is_written() {
    let root = out_dir("slurm bad");
    let cases = [
        ("acount = \"p1\"\n", "slurm.acount = \"p1\": unknown key \"acount\": allowed are account, partition"),
        ("mem = \"4 GB\"\n", "slurm.mem = \"4 GB\": a memory size"),
        ("mem = \"4G\"\nmem-per-cpu = \"1G\"\n", "give one of mem (per node) and mem-per-cpu"),
        ("cpus-per-task = 0\n", "slurm.cpus-per-task = 0: an integer ≥ 1"),
        ("launcher = \"mpiexec\"\n", "slurm.launcher = \"mpiexec\": srun"),
        ("time = \"2h\"\n", "slurm.time = \"2h\": a SLURM time limit"),
        ("sbatch = [\"--array=0-9\"]\n", "\"--array=0-9\": --array is written by capflow itself"),
        ("setup = [\"module load x\\nmodule load y\"]\n", "a shell command on one line"),
    ];
    for (i, (body, want)) in cases.iter().enumerate() {
        let file = tiny_sweep(&root.join(i.to_string()), &format!("[slurm]\n{body}"));
        let out = root.join(i.to_string()).join("out");
        for extra in [&["--slurm", "--dry-run"][..], &[]] {
            let r = capflow_sweep(&[&[file.to_str().unwrap(), "--out", out.to_str().unwrap()][..], extra].concat());
            assert_eq!(r.code, 2, "{body} {extra:?}: {}{}", r.stdout, r.stderr);
            assert!(r.stderr.contains(want), "{body}: the message names {want:?}:\n{}", r.stderr);
            assert!(!out.exists(), "{body}: nothing may be written");
        }
    }
    let file = tiny_sweep(&root.join("flags"), "");
    let out = root.join("flags/out");
    let flags: [(&[&str], &str); 5] = [
        (&["--mem", "4 GB"], "--mem \"4 GB\": a memory size"),
        (&["--cpus-per-task", "zero"], "--cpus-per-task \"zero\": an integer ≥ 1"),
        (&["--launcher", "mpiexec"], "--launcher \"mpiexec\": srun"),
        (&["--sbatch=--account=x"], "--account has its own key: account = ..."),
        (&["--time-factor", "0.5"], "--time-factor \"0.5\": a safety factor, a number ≥ 1"),
    ];
    for (args, want) in flags {
        let r = capflow_sweep(&[&[file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--slurm", "--dry-run"][..], args].concat());
        assert_eq!(r.code, 2, "{args:?}: {}{}", r.stdout, r.stderr);
        assert!(r.stderr.contains(want), "{args:?}: {want:?}:\n{}", r.stderr);
        assert!(!out.exists(), "{args:?}: nothing may be written");
    }
    let adaptive = tiny_sweep(&root.join("adaptive"), "");
    let text = std::fs::read_to_string(&adaptive).unwrap().replace("[overrides]\n", "[overrides]\n\"time.adaptive\" = true\n");
    std::fs::write(&adaptive, text).unwrap();
    let r = capflow_sweep(&[adaptive.to_str().unwrap(), "--out", root.join("adaptive/out").to_str().unwrap(), "--slurm", "--dry-run"]);
    assert_eq!(r.code, 2, "{}{}", r.stdout, r.stderr);
    assert!(r.stderr.contains("--time is not given and point ca_s-0.1 (capsule.ca_s = 0.1) has no step budget"), "{}", r.stderr);
    let broken = tiny_sweep(&root.join("broken"), "[slurm]\nsetup = [\"if true; then echo x\"]\n");
    let r = capflow_sweep(&[broken.to_str().unwrap(), "--out", root.join("broken/out").to_str().unwrap(), "--slurm", "--dry-run"]);
    assert_eq!(r.code, 2, "{}{}", r.stdout, r.stderr);
    assert!(r.stderr.contains("the job script does not parse") && r.stderr.contains("if true; then echo x"), "{}", r.stderr);
}

/// A sweep directory on tmpfs is named in a warning before the script is written.
#[test]
fn a_node_local_sweep_directory_is_warned_about() {
    let root = out_dir("slurm local");
    let file = tiny_sweep(&root, "");
    let shm = PathBuf::from("/dev/shm").join(format!("capflow-test-{}", std::process::id()));
    let r = capflow_sweep(&[file.to_str().unwrap(), "--out", shm.to_str().unwrap(), "--slurm", "--dry-run", "--seconds-per-step", "2"]);
    let _ = std::fs::remove_dir_all(&shm);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    assert!(r.stderr.contains(&format!("warning: the sweep directory {}: it is under /dev/shm, a node-local temporary directory", shm.display())), "{}", r.stderr);
    // 10 steps (t_end/Δt) × 2 s × 2 + 10 min
    assert!(r.stdout.contains("time limit per task 0:11:00 (no --time): 10 steps (t_end/dt of ca_s-0.1) × 2 s/step (seconds-per-step) × 2 (time-factor)"), "{}", r.stdout);
}

/// docs/clusters.md cannot drift: its `[slurm]` table has a row for every key and none other,
/// its complete example is sweeps/table_5_3_cluster.toml, and that example's dry run writes
/// the documented lines.
#[test]
fn the_cluster_docs_match_the_keys_and_the_example() {
    let doc = std::fs::read_to_string(common::root().join("docs/clusters.md")).unwrap();
    let section = doc.split("## The `[slurm]` section").nth(1).unwrap().split("\n## ").next().unwrap();
    let documented: std::collections::BTreeSet<&str> =
        section.lines().filter_map(|l| l.strip_prefix("| `")).filter_map(|l| l.split('`').next()).collect();
    let keys: std::collections::BTreeSet<&str> = capflow::sweep::settings::KEYS.into_iter().collect();
    assert_eq!(documented, keys, "docs/clusters.md's [slurm] table against settings::KEYS");
    let file = common::root().join("sweeps/table_5_3_cluster.toml");
    let example = std::fs::read_to_string(&file).unwrap();
    assert!(doc.contains(&format!("```toml\n{example}```")), "docs/clusters.md shows sweeps/table_5_3_cluster.toml as it is");
    let out = out_dir("slurm example");
    let r = capflow_sweep(&[file.to_str().unwrap(), "--slurm", "--ranks", "4", "--dry-run", "--out", out.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
    let script = std::fs::read_to_string(out.join("sweep.sbatch")).unwrap();
    let lines: Vec<&str> = script.lines().filter(|l| l.starts_with("#SBATCH") || l.starts_with("srun ") || l.starts_with("module ")).collect();
    for l in &lines {
        assert!(doc.contains(&format!("\n{l}\n")), "the documented script has {l:?}");
    }
    assert_eq!(lines.len(), 16, "{lines:?}");
    assert!(doc.contains(r.stdout.lines().nth(1).unwrap()), "the documented time line: {}", r.stdout);
}
