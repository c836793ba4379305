//! Running a sweep's points on this machine: one `capflow run` process per point (under
//! `mpirun -n K` for K > 1), N at once, each in its own process group with its output in
//! DIR/points/ID/run.log.
//!
//! A hard kill of the sweep (SIGKILL, an OOM kill) takes its runs with it: each run starts
//! with PR_SET_PDEATHSIG = SIGKILL (so does `mpirun`, and every rank under it sets it for
//! itself at start, `tie_to_sweep`), so none survives its parent. Each running point holds
//! DIR/locks/ID.lock (flock, the descriptor inherited by the run): a sweep started while
//! another process still runs that point waits for it instead of starting it a second time.
//!
//! SIGINT, SIGTERM and SIGHUP are caught and arrive as events in the main loop: it sends
//! SIGTERM to the process group of every running point (mpirun passes it on to its ranks),
//! starts nothing more, waits for them (SIGKILL after `GRACE`, or at a second signal),
//! writes sweep.csv and returns `Ended::Interrupted`. A stopped point gets no `exit.json`, so it runs again
//! next time; finished points are never touched.

use super::collect::{self, Counts};
use super::point::{self, Marker};
use super::spec::Sweep;
use crate::error::{Error, Result};
use nix::sys::signal::{killpg, Signal};
use nix::unistd::Pid;
use nix::fcntl::{Flock, FlockArg};
use std::collections::{BTreeMap, HashSet, VecDeque};
use std::fs::File;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

/// How long stopped points get to exit after SIGTERM before SIGKILL.
pub const GRACE: Duration = Duration::from_secs(10);
/// How often a point whose lock another process holds is tried again.
pub const LOCK_POLL: Duration = Duration::from_secs(1);
/// The variable that tells a point's run the sweep's process ID (`tie_to_sweep`).
pub const SWEEP_PID_VAR: &str = "CAPFLOW_SWEEP_PID";

/// How a local sweep ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ended {
    /// Every point it was to run has ended.
    Completed(Counts),
    /// Stopped by this signal; the points that were running run again next time.
    Interrupted(Signal, Counts),
}

/// What happened, as the main loop sees it.
enum Event {
    /// The run of point `usize` ended (or could not start: the message).
    Exited(usize, std::result::Result<ExitStatus, String>),
    Signal(Signal),
}

/// A point whose process runs.
struct Running {
    /// Its process group (None: it could not start).
    pid: Option<Pid>,
    start: Instant,
    /// SIGTERM sent by the sweep: the run ends without a marker.
    stopped: bool,
    /// DIR/locks/ID.lock, held while the run lives (released when it is dropped).
    _lock: Option<Flock<File>>,
}

/// What starting a point gave.
enum Start {
    Running(Running),
    /// Another process holds the point's lock.
    Busy,
    /// The point finished (elsewhere) while this sweep waited for its lock.
    Finished,
}

/// The points still to start: queued, or waiting for a lock that another process holds.
struct Queue {
    todo: VecDeque<usize>,
    waiting: Vec<usize>,
    told: HashSet<usize>,
}

impl Queue {
    /// Start queued points while fewer than `jobs` run; a point whose lock is held waits.
    fn fill(&mut self, running: &mut BTreeMap<usize, Running>, jobs: usize, start: &mut dyn FnMut(usize) -> Result<Start>, tell: &dyn Fn(usize, bool)) -> Result<()> {
        while running.len() < jobs {
            let Some(i) = self.todo.pop_front() else { break };
            match start(i)? {
                Start::Running(r) => {
                    running.insert(i, r);
                }
                Start::Busy => {
                    if self.told.insert(i) {
                        tell(i, false);
                    }
                    self.waiting.push(i);
                }
                Start::Finished => tell(i, true),
            }
        }
        Ok(())
    }

    /// Queue the waiting points again.
    fn retry(&mut self) {
        self.todo.extend(self.waiting.drain(..));
    }
}

/// Run the points `todo` (indices into `sweep.points`) with `jobs` at once on `ranks` ranks.
/// `extra` are `--set` arguments added to every run (after the point's own).
pub fn run(sweep: &Sweep, dir: &Path, todo: &[usize], jobs: usize, ranks: usize, extra: &[String]) -> Result<Ended> {
    let exe = std::env::current_exe().map_err(|e| Error::Input(format!("cannot find the capflow executable: {e}")))?;
    let (tx, rx) = mpsc::channel();
    watch_signals(tx.clone())?;
    let mut queue = Queue { todo: todo.iter().copied().collect(), waiting: Vec::new(), told: HashSet::new() };
    let mut running: BTreeMap<usize, Running> = BTreeMap::new();
    let mut progress = Progress { total: todo.len(), finished: 0, failed: 0, start: Instant::now() };
    let mut stop: Option<(Signal, Instant)> = None;
    let tell = |i: usize, finished: bool| {
        let id = &sweep.points[i].id;
        if finished {
            println!("skipped: {id} was finished by the process that held its lock");
        } else {
            println!("waiting: {id} is still being run by another process ({} is locked); it starts when that ends", lock_path(dir, id).display());
        }
    };
    loop {
        if stop.is_none() {
            queue.fill(&mut running, jobs, &mut |i| launch(sweep, dir, &exe, (i, ranks, extra), &tx), &tell)?;
        }
        if running.is_empty() && (stop.is_some() || queue.todo.is_empty() && queue.waiting.is_empty()) {
            break;
        }
        let event = if stop.is_none() && !queue.waiting.is_empty() {
            match rx.recv_timeout(LOCK_POLL) {
                Ok(e) => Some(e),
                Err(_) => {
                    queue.retry();
                    continue;
                }
            }
        } else {
            next_event(&rx, stop.map(|s| s.1))
        };
        match event {
            Some(Event::Exited(i, status)) => {
                let Some(r) = running.remove(&i) else { continue };
                let id = &sweep.points[i].id;
                if r.stopped {
                    println!("stopped: {id} (runs again next time)");
                    continue;
                }
                let wall_s = r.start.elapsed().as_secs_f64();
                let m = Marker { exit: exit_code(&status), wall_s, ranks, runner: "local".into(), sets: extra.to_vec() };
                let pdir = point::dir(dir, id);
                if let Err(e) = m.write(&pdir) {
                    eprintln!("warning: {}: cannot write {}: {e}; the point runs again next time", pdir.display(), point::MARKER);
                }
                progress.report(id, &pdir, &m, queue.todo.len() + queue.waiting.len() + running.len());
            }
            Some(Event::Signal(sig)) if stop.is_none() => {
                eprintln!(
                    "{sig}: stopping {} running point(s); they run again next time, finished points are kept",
                    running.len()
                );
                signal_all(&mut running, Signal::SIGTERM);
                stop = Some((sig, Instant::now()));
            }
            _ => signal_all(&mut running, Signal::SIGKILL),
        }
    }
    let counts = collect::write_csv(sweep, dir)?;
    Ok(match stop {
        Some((sig, _)) => Ended::Interrupted(sig, counts),
        None => Ended::Completed(counts),
    })
}

/// Take SIGINT, SIGTERM and SIGHUP (signal-hook's handler and a thread that passes each on
/// as an event). A handler, unlike a blocked mask, is not inherited: the runs start with the
/// default dispositions.
fn watch_signals(tx: Sender<Event>) -> Result<()> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP])
        .map_err(|e| Error::Input(format!("cannot install the signal handlers: {e}")))?;
    std::thread::spawn(move || {
        for sig in signals.forever() {
            let sig = Signal::try_from(sig).unwrap_or(Signal::SIGTERM);
            if tx.send(Event::Signal(sig)).is_err() {
                break;
            }
        }
    });
    Ok(())
}

/// The next event; while stopping, None once `GRACE` has passed since the stop.
fn next_event(rx: &Receiver<Event>, stopping_since: Option<Instant>) -> Option<Event> {
    match stopping_since {
        None => rx.recv().ok(),
        Some(t0) => match rx.recv_timeout(GRACE.saturating_sub(t0.elapsed())) {
            Ok(e) => Some(e),
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => None,
        },
    }
}

/// Send `sig` to the process group of every running point and mark them stopped.
fn signal_all(running: &mut BTreeMap<usize, Running>, sig: Signal) {
    for r in running.values_mut() {
        r.stopped = true;
        if let Some(pid) = r.pid {
            let _ = killpg(pid, sig);
        }
    }
}

/// The exit code a marker records: the process's, 128 + N for signal N, 127 if it never ran.
fn exit_code(status: &std::result::Result<ExitStatus, String>) -> i32 {
    match status {
        Ok(s) => s.code().unwrap_or_else(|| 128 + s.signal().unwrap_or(0)),
        Err(_) => 127,
    }
}

/// Start point `i` in a fresh directory, in its own process group, holding its lock; a
/// waiter thread reports its end. `Busy` when another process holds the point's lock,
/// `Finished` when the point has finished meanwhile. A run that cannot start is reported at
/// once (exit 127, the reason in run.log).
fn launch(sweep: &Sweep, dir: &Path, exe: &Path, what: (usize, usize, &[String]), tx: &Sender<Event>) -> Result<Start> {
    let (i, ranks, extra) = what;
    let Some(lock) = lock_point(dir, &sweep.points[i].id)? else { return Ok(Start::Busy) };
    let pdir = point::dir(dir, &sweep.points[i].id);
    if matches!(point::state(&pdir), point::State::Done(_)) {
        return Ok(Start::Finished);
    }
    let io_err = |e: std::io::Error| Error::Input(format!("{}: {e}", pdir.display()));
    point::reset(&pdir).map_err(io_err)?;
    let log = std::fs::File::create(pdir.join(point::LOG)).map_err(io_err)?;
    let mut cmd = command(exe, dir, sweep, (i, ranks, extra));
    cmd.stdin(Stdio::null()).stdout(log.try_clone().map_err(io_err)?).stderr(log).process_group(0);
    tie_to_driver(&mut cmd, std::os::fd::AsRawFd::as_raw_fd(&*lock));
    let start = Instant::now();
    match cmd.spawn() {
        Ok(mut child) => {
            let pid = Pid::from_raw(child.id() as i32);
            let tx = tx.clone();
            std::thread::spawn(move || {
                let status = child.wait().map_err(|e| e.to_string());
                let _ = tx.send(Event::Exited(i, status));
            });
            Ok(Start::Running(Running { pid: Some(pid), start, stopped: false, _lock: Some(lock) }))
        }
        Err(e) => {
            let msg = format!("error: could not start {:?}: {e}", cmd.get_program());
            let _ = std::fs::write(pdir.join(point::LOG), format!("{msg}\n"));
            let _ = tx.send(Event::Exited(i, Err(msg)));
            Ok(Start::Running(Running { pid: None, start, stopped: false, _lock: None }))
        }
    }
}

/// DIR/locks/ID.lock.
pub fn lock_path(dir: &Path, id: &str) -> PathBuf {
    dir.join("locks").join(format!("{id}.lock"))
}

/// Take point `id`'s lock (flock, exclusive, without waiting); None when another process
/// holds it.
fn lock_point(dir: &Path, id: &str) -> Result<Option<Flock<File>>> {
    let path = lock_path(dir, id);
    let io_err = |e: std::io::Error| Error::Input(format!("{}: {e}", path.display()));
    std::fs::create_dir_all(dir.join("locks")).map_err(io_err)?;
    let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&path).map_err(io_err)?;
    match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
        Ok(l) => Ok(Some(l)),
        Err((_, nix::errno::Errno::EWOULDBLOCK)) => Ok(None),
        Err((_, e)) => Err(Error::Input(format!("{}: cannot lock: {e}", path.display()))),
    }
}

/// In the child, before exec: keep the lock's descriptor `fd` open in the run (it holds the
/// lock as long as it lives), and die with this process (PR_SET_PDEATHSIG = SIGKILL; a
/// sweep that has already gone makes the start fail).
fn tie_to_driver(cmd: &mut Command, fd: std::os::fd::RawFd) {
    let me = nix::unistd::getpid();
    cmd.env(SWEEP_PID_VAR, me.to_string());
    let hook = move || -> std::io::Result<()> {
        nix::fcntl::fcntl(fd, nix::fcntl::FcntlArg::F_SETFD(nix::fcntl::FdFlag::empty()))?;
        nix::sys::prctl::set_pdeathsig(Signal::SIGKILL)?;
        if nix::unistd::getppid() != me {
            return Err(std::io::Error::other("the sweep has ended"));
        }
        Ok(())
    };
    // SAFETY: the hook makes only async-signal-safe system calls (fcntl, prctl, getppid) and
    // allocates nothing on its success path.
    unsafe {
        cmd.pre_exec(hook);
    }
}

/// In a point's run (`capflow run` started by a local sweep, directly or as a rank under
/// `mpirun`): die with the parent process (PR_SET_PDEATHSIG = SIGKILL), and end at once if
/// the sweep or the parent has already gone. Does nothing outside a sweep.
pub fn tie_to_sweep() {
    let Some(sweep) = std::env::var(SWEEP_PID_VAR).ok().and_then(|v| v.parse::<i32>().ok()) else { return };
    let parent = nix::unistd::getppid();
    if nix::sys::prctl::set_pdeathsig(Signal::SIGKILL).is_err() {
        return;
    }
    let sweep_alive = nix::sys::signal::kill(Pid::from_raw(sweep), None).is_ok();
    if !sweep_alive || parent.as_raw() == 1 || nix::unistd::getppid() != parent {
        eprintln!("error: the capflow sweep (process {sweep}) that started this run has ended; not running");
        std::process::exit(137);
    }
}

/// `[mpirun -n K ...] capflow run DIR/base.toml --out DIR/points/ID --set ...` (the point's
/// values, then `extra`) with the environment of scripts/env.sh.
fn command(exe: &Path, dir: &Path, sweep: &Sweep, what: (usize, usize, &[String])) -> Command {
    let (i, ranks, extra) = what;
    let launcher = super::launcher(ranks);
    let mut cmd = match launcher.split_first() {
        Some((prog, args)) => {
            let mut c = Command::new(prog);
            c.args(args).arg(exe);
            c
        }
        None => Command::new(exe),
    };
    let p = &sweep.points[i];
    cmd.arg("run").arg(dir.join(super::BASE)).arg("--out").arg(point::dir(dir, &p.id));
    for s in sweep.sets(p).iter().chain(extra) {
        cmd.arg("--set").arg(s);
    }
    for (k, v) in super::run_env() {
        cmd.env(k, v);
    }
    cmd
}

/// Progress lines: one per finished point, with the count and an estimate of the time left.
struct Progress {
    total: usize,
    finished: usize,
    failed: usize,
    start: Instant,
}

impl Progress {
    /// Print the line of a point that has ended; `left` points are queued or running.
    fn report(&mut self, id: &str, pdir: &Path, m: &Marker, left: usize) {
        self.finished += 1;
        let what = if point::state(pdir) == point::State::Done(m.clone()) {
            let f = point::read_json(&pdir.join("summary.json")).and_then(|s| s["mobility_f"].as_f64());
            format!("done, f = {}", f.map_or("–".into(), |f| format!("{f:.6}")))
        } else {
            self.failed += 1;
            format!("FAILED, exit {} ({})", m.exit, point::reason(pdir, m))
        };
        let eta = self.start.elapsed().as_secs_f64() / self.finished as f64 * left as f64;
        println!(
            "[{}/{}] {id}: {what}, {:.1} s | {} failed, {left} left, ETA {}",
            self.finished,
            self.total,
            m.wall_s,
            self.failed,
            duration(eta)
        );
    }
}

/// Seconds as "42 s", "3 min 10 s" or "2 h 05 min".
pub fn duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{} min {} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, s % 3600 / 60),
    }
}

/// Whether `prog` is an executable on PATH.
pub fn on_path(prog: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join(prog)).find(|p| p.is_file())
}
