//! Helpers for the integration tests: run the real binary, serially or under `mpirun -n 2`,
//! each child in a session of its own that is killed when its guard drops ([`Guarded`]).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};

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
        .env("HDF5_USE_FILE_LOCKING", "FALSE")
}

/// A command that runs `program` in a session of its own (`setsid PROGRAM ...`; the child is no
/// process-group leader, so setsid execs in place and the session id is the child's pid).
/// A session, not just a process group: `mpirun` puts every rank into a process group of its
/// own, but they stay in its session. Start it with [`Guarded::spawn`].
pub fn session_command(program: impl AsRef<std::ffi::OsStr>) -> Command {
    let mut cmd = Command::new("setsid");
    // --wait only matters if setsid had to fork (it does not here): the exit status stays the
    // program's
    cmd.arg("--wait").arg(program);
    cmd
}

/// The command that runs capflow on `ranks` ranks (1 = plain process, else `mpirun -n`), with
/// the environment the tests need (MPI as root, one BLAS thread per rank), in a session of its
/// own. Start it with [`Guarded::spawn`].
pub fn command(ranks: usize) -> Command {
    let mut cmd = if ranks == 1 {
        session_command(bin())
    } else {
        let mut c = session_command("mpirun");
        c.args(["-n", &ranks.to_string(), "--oversubscribe", "--bind-to", "none"]).arg(bin());
        c
    };
    env(&mut cmd);
    cmd
}

/// Run capflow with `args` on `ranks` ranks (1 = plain process).
pub fn capflow(ranks: usize, args: &[&str]) -> Output {
    let mut cmd = command(ranks);
    cmd.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
    Guarded::spawn(&mut cmd).wait_with_output()
}

/// A child process started in a session of its own (see [`session_command`]), and everything
/// it starts there (`mpirun`'s ranks, `xvfb-run`'s X server): when the guard drops — the test
/// returned, or panicked, or the child is no longer wanted — every process left in the
/// session is sent SIGKILL and the child is reaped. Standard input is /dev/null.
pub struct Guarded {
    child: Option<Child>,
    sid: u32,
    status: Option<ExitStatus>,
}

impl Guarded {
    /// Spawn `cmd`, made by [`session_command`] or [`command`] (panics otherwise, or when it
    /// cannot start).
    pub fn spawn(cmd: &mut Command) -> Guarded {
        assert_eq!(cmd.get_program(), "setsid", "make the command with session_command()");
        cmd.stdin(Stdio::null());
        let child = cmd.spawn().unwrap_or_else(|e| panic!("cannot start {:?}: {e}", cmd.get_args().next()));
        let sid = child.id();
        Guarded { child: Some(child), sid, status: None }
    }

    /// The session id (= the child's pid).
    pub fn session(&self) -> u32 {
        self.sid
    }

    /// The child's exit status once it has exited, without blocking.
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Some(c) = self.child.as_mut() {
                self.status = c.try_wait().expect("try_wait");
            }
        }
        self.status
    }

    /// Wait for the child to exit and collect its output (of the pipes the command set up);
    /// whatever it left running in its session is killed.
    pub fn wait_with_output(mut self) -> Output {
        let child = self.child.take().expect("child");
        let out = child.wait_with_output().expect("wait for the child");
        self.status = Some(out.status);
        self.kill();
        out
    }

    /// SIGKILL every process of the session, reap the child, and wait until no process of the
    /// session is left (SIGKILL acts at once; the wait is a formality, given up with a warning
    /// after 30 s rather than hanging the suite).
    pub fn kill(&mut self) {
        for _ in 0..3000 {
            let live = session_members(self.sid);
            if live.is_empty() {
                break;
            }
            let mut kill = Command::new("kill");
            kill.arg("-KILL").arg("--").args(live.iter().map(|p| p.to_string()));
            let _ = kill.stderr(Stdio::null()).status();
            if let Some(c) = self.child.as_mut() {
                if let Ok(Some(s)) = c.try_wait() {
                    self.status.get_or_insert(s);
                    self.child = None;
                }
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        if let Some(mut c) = self.child.take() {
            if let Ok(s) = c.wait() {
                self.status.get_or_insert(s);
            }
        }
        let left = session_members(self.sid);
        if !left.is_empty() {
            eprintln!("warning: processes of session {} still alive after SIGKILL: {left:?}", self.sid);
        }
    }
}

impl Drop for Guarded {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The live (not zombie) processes of session `sid`, from /proc.
pub fn session_members(sid: u32) -> Vec<u32> {
    let mut found = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else { return found };
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // pid (comm) state ppid pgrp session ...: comm may hold spaces and parentheses
        let Some(after) = stat.rfind(')').map(|i| &stat[i + 1..]) else { continue };
        let fields: Vec<&str> = after.split_whitespace().collect();
        if fields.len() > 3 && fields[0] != "Z" && fields[0] != "X" && fields[3] == sid.to_string() {
            found.push(pid);
        }
    }
    found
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

/// The project's Python (`.venv`, made by `scripts/setup.sh --test` with numpy, scipy,
/// matplotlib, openpnm).
pub fn venv_python() -> PathBuf {
    let py = root().join(".venv").join("bin").join("python");
    assert!(py.exists(), "{} not found: run scripts/setup.sh --test (makes the venv with numpy, scipy, matplotlib, openpnm)", py.display());
    py
}

/// Run `capflow run CASE --out target/test-out/TAG ARGS...` serially, insist that it fails as
/// a solver failure (exit 3) with `converged = false`; its summary and stderr.
pub fn run_failing(case_name: &str, tag: &str, args: &[&str]) -> (serde_json::Value, String) {
    let out = out_dir(tag);
    let (c, o) = (case(case_name), out.display().to_string());
    let mut all = vec!["run", c.as_str(), "--out", o.as_str()];
    all.extend_from_slice(args);
    let r = capflow(1, &all);
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert_eq!(r.status.code(), Some(3), "{all:?}: {err}");
    let s = summary(&out);
    assert_eq!(s["converged"], false);
    (s, err)
}
