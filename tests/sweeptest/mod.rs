//! Helpers of the sweep and SLURM tests: processes that are stopped on drop, sweep files
//! for the tests, sweep.csv as rows.
#![allow(dead_code)]

use nix::sys::signal::{kill, killpg, Signal};
use nix::unistd::Pid;
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How a process ended and what it printed.
#[derive(Debug)]
pub struct Output {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

/// A process in its own process group whose output is collected (stdout also line by line).
/// Dropped while it runs (a failing test), it gets SIGTERM — a sweep then stops its runs and
/// exits — and, if it is still there after `STOP_GRACE`, SIGKILL for its whole group.
pub struct Proc {
    child: Child,
    lines: Receiver<String>,
    stdout: Arc<Mutex<String>>,
    stderr: Arc<Mutex<String>>,
    readers: Vec<JoinHandle<()>>,
}

/// How long a dropped process gets between SIGTERM and SIGKILL (cleanup only).
pub const STOP_GRACE: Duration = Duration::from_secs(30);

impl Proc {
    /// Start `prog args...` with the MPI-as-root and one-thread-BLAS environment.
    pub fn start(prog: &Path, args: &[&str]) -> Proc {
        Proc::start_env(prog, args, &[])
    }

    /// `start` with more environment variables.
    pub fn start_env(prog: &Path, args: &[&str], env: &[(&str, &Path)]) -> Proc {
        let mut cmd = Command::new(prog);
        cmd.envs(env.iter().map(|(k, v)| (*k, *v)));
        cmd.args(args)
            .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
            .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
            .env("OMP_NUM_THREADS", "1")
            .env("OPENBLAS_NUM_THREADS", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0);
        let mut child = cmd.spawn().unwrap_or_else(|e| panic!("start {}: {e}", prog.display()));
        let (tx, lines) = mpsc::channel();
        let stdout = Arc::new(Mutex::new(String::new()));
        let stderr = Arc::new(Mutex::new(String::new()));
        let out = child.stdout.take().unwrap();
        let err = child.stderr.take().unwrap();
        let (so, se) = (stdout.clone(), stderr.clone());
        let readers = vec![
            std::thread::spawn(move || {
                for l in BufReader::new(out).lines().map_while(|l| l.ok()) {
                    so.lock().unwrap().push_str(&format!("{l}\n"));
                    let _ = tx.send(l);
                }
            }),
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = BufReader::new(err).read_to_string(&mut s);
                se.lock().unwrap().push_str(&s);
            }),
        ];
        Proc { child, lines, stdout, stderr, readers }
    }

    /// The process (and process group) ID.
    pub fn pid(&self) -> Pid {
        Pid::from_raw(self.child.id() as i32)
    }

    /// Block until a stdout line satisfies `pred`; panics if the process ends first.
    pub fn wait_for_line(&mut self, pred: impl Fn(&str) -> bool) -> String {
        loop {
            match self.lines.recv() {
                Ok(l) if pred(&l) => return l,
                Ok(_) => {}
                Err(_) => panic!("the process ended without the line:\n{}", self.stdout.lock().unwrap()),
            }
        }
    }

    /// Send a signal to the process (not its group).
    pub fn signal(&self, sig: Signal) {
        kill(self.pid(), sig).expect("signal the process");
    }

    /// Wait for the exit; the exit code (128 + N for signal N) and the output.
    pub fn finish(mut self) -> Output {
        let status = self.child.wait().expect("wait");
        for r in self.readers.drain(..) {
            let _ = r.join();
        }
        use std::os::unix::process::ExitStatusExt;
        let code = status.code().unwrap_or_else(|| 128 + status.signal().unwrap_or(0));
        Output { code, stdout: self.stdout.lock().unwrap().clone(), stderr: self.stderr.lock().unwrap().clone() }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if !matches!(self.child.try_wait(), Ok(None)) {
            return;
        }
        let _ = kill(self.pid(), Signal::SIGTERM);
        let t0 = Instant::now();
        while matches!(self.child.try_wait(), Ok(None)) && t0.elapsed() < STOP_GRACE {
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = killpg(self.pid(), Signal::SIGKILL);
        let _ = self.child.wait();
    }
}

/// `capflow sweep ARGS...` to its end.
pub fn capflow_sweep(args: &[&str]) -> Output {
    Proc::start(&super::common::bin(), &[&["sweep"], args].concat()).finish()
}

/// A fresh directory under target/test-out.
pub fn out_dir(name: &str) -> PathBuf {
    super::common::out_dir(name)
}

/// The overrides of sweeps/channel_quick.toml, one `"key" = value` line each.
const QUICK: [(&str, &str); 7] = [
    ("mesh.nex", "54"),
    ("mesh.ney", "6"),
    ("capsule.points", "54"),
    ("time.dt", "2.0e-3"),
    ("time.t_end", "2.0"),
    ("output.fields_every", "1000"),
    ("output.checkpoint_every", "0"),
];

/// Write a sweep file at `path` over the coarse channel with the quick sweep's overrides
/// (`overrides` lines replace those keys) and the `[axes]` lines `axes`.
pub fn write_sweep(path: &Path, axes: &str, overrides: &str) -> PathBuf {
    let base = super::common::root().join("cases/constricted_channel_coarse.toml");
    let mut text = format!("base = {:?}\n[overrides]\n{overrides}", base.to_str().unwrap());
    for (k, v) in QUICK {
        if !overrides.contains(&format!("\"{k}\"")) {
            text += &format!("\"{k}\" = {v}\n");
        }
    }
    text += &format!("[axes]\n{axes}");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
    path.to_path_buf()
}

/// A JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A CSV file (RFC 4180 quoting) as rows of column -> text.
pub fn csv_rows(path: &Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines().map(split_csv);
    let header = lines.next().expect("header");
    lines.map(|f| header.iter().cloned().zip(f).collect()).collect()
}

fn split_csv(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            (c, _) => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// The Python that has matplotlib: the project's .venv when present, else python3.
pub fn python() -> PathBuf {
    let venv = super::common::root().join(".venv/bin/python");
    if venv.exists() { venv } else { PathBuf::from("python3") }
}

/// `scripts/plot_sweep.py DIR` to its end.
pub fn plot(dir: &Path) -> Output {
    let script = super::common::root().join("scripts/plot_sweep.py");
    Proc::start(&python(), &[script.to_str().unwrap(), dir.to_str().unwrap()]).finish()
}

/// The live (not zombie) processes, other than this one, whose command line names `dir`
/// (a sweep's point runs: `capflow run ... --out DIR/points/ID`, mpirun and its ranks).
pub fn processes_naming(dir: &Path) -> Vec<(u32, String)> {
    let needle = dir.to_str().expect("a UTF-8 path");
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else { return found };
    for e in entries.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        if pid == std::process::id() {
            continue;
        }
        let Ok(cmdline) = std::fs::read(format!("/proc/{pid}/cmdline")) else { continue };
        let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let state = stat.rfind(')').and_then(|i| stat[i + 1..].split_whitespace().next().map(String::from)).unwrap_or_default();
        if cmdline.contains(needle) && state != "Z" && state != "X" {
            found.push((pid, cmdline));
        }
    }
    found
}

/// Wait (up to `limit`) until `f` holds; whether it did.
pub fn wait_until(limit: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    f()
}

/// On drop (the test passed or panicked), SIGKILL for every process whose command line names
/// the directory: what a failing test would otherwise leave running.
pub struct KillNaming(pub PathBuf);

impl Drop for KillNaming {
    fn drop(&mut self) {
        for (pid, _) in processes_naming(&self.0) {
            let _ = kill(Pid::from_raw(pid as i32), Signal::SIGKILL);
        }
    }
}
