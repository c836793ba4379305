//! Parameter sweeps (SPEC §9): `capflow sweep SWEEP.toml`.
//!
//! A sweep file (`spec`) names a base case, axes over dotted case keys (cartesian product),
//! excluded or explicit points and overrides for the whole sweep. Every point is validated
//! through the case validation before anything runs, then runs as its own `capflow run`
//! process — on this machine N at once (`local`), or as one task of a SLURM job array
//! (`slurm`). The sweep directory DIR holds:
//! - `sweep.json`: capflow's version, the sweep file (path and text), the base case, the
//!   axes and the points, and (`slurm`) the scheduler flags and settings of the last
//!   submission. It is the sweep's identity: a later run into DIR must have the same
//!   axes and the same resolved base case (axis values may be added or removed);
//! - `base.toml`: the base case with the overrides applied, which every point runs;
//! - `points/ID/`: a normal run directory, plus `run.log` and `exit.json` (`point`);
//! - `sweep.csv`: one row per point (`collect`); `sweep.sbatch` and `slurm_jobs.txt` (SLURM);
//! - `sweep.lock` while a local sweep runs points there (a second one is refused, as is a
//!   local run while a SLURM job of the sweep is queued); `locks/ID.lock`, held (flock) by a
//!   local point's run while it runs.
//!
//! Exit codes: 0 when every point has finished, 3 when some failed (the others still ran),
//! 128 + N when signal N stopped the sweep, 2 for bad input (nothing runs).

pub mod checks;
pub mod collect;
pub mod local;
pub mod point;
pub mod settings;
pub mod slurm;
pub mod spec;

pub use spec::{Point, Sweep};

use crate::error::{input, Error, Result};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// The resolved base case every point runs, in DIR.
pub const BASE: &str = "base.toml";
/// The sweep's definition and identity, in DIR.
pub const SWEEP_JSON: &str = "sweep.json";

/// What `capflow sweep` was asked to do.
#[derive(Debug, Clone, Default)]
pub struct Request {
    /// The sweep file (not needed with `collect`).
    pub sweep: Option<PathBuf>,
    /// Points at once (default: cores / ranks).
    pub jobs: Option<usize>,
    /// MPI ranks per point.
    pub ranks: usize,
    /// The sweep directory (default out/sweeps/NAME).
    pub out: Option<PathBuf>,
    /// Rerun the points that failed.
    pub retry_failed: bool,
    /// `--set KEY=VALUE` for the points run now (not an axis key), e.g. time.adaptive=true
    /// for a retry; recorded in each point's exit.json and sweep.csv's `extra_sets`.
    pub sets: Vec<String>,
    /// Only rebuild DIR/sweep.csv.
    pub collect: Option<PathBuf>,
    /// Submit to SLURM instead of running here.
    pub slurm: Option<slurm::Options>,
}

/// Carry out a request; returns the exit code (see the module documentation).
pub fn command(req: &Request) -> Result<i32> {
    if let Some(dir) = &req.collect {
        return collect_dir(dir);
    }
    let Some(file) = &req.sweep else { return input("capflow sweep: give a sweep file, or --collect DIR") };
    if req.ranks == 0 {
        return input("--ranks 0: need at least 1 rank per point");
    }
    if req.jobs == Some(0) {
        return input("--jobs 0: need at least 1 point at a time");
    }
    let sweep = Sweep::load(file)?;
    let dir = req.out.clone().unwrap_or_else(|| PathBuf::from("out/sweeps").join(&sweep.name));
    let dir = std::path::absolute(&dir).map_err(|e| Error::Input(format!("--out {}: {e}", dir.display())))?;
    if req.ranks > 1 && req.slurm.is_none() && local::on_path("mpirun").is_none() {
        return input(format!("--ranks {}: mpirun is not on PATH (apt-get install openmpi-bin)", req.ranks));
    }
    check_extra_sets(&sweep, &req.sets)?;
    prepare(&sweep, &dir)?;
    let plan = Plan::new(&sweep, &dir, req.retry_failed);
    println!(
        "sweep {}: {} points ({} done, {} failed{}), {} to run, in {}",
        sweep.name,
        sweep.points.len(),
        plan.done,
        plan.failed,
        if plan.failed > 0 && !req.retry_failed { ": --retry-failed reruns them" } else { "" },
        plan.todo.len(),
        dir.display()
    );
    match &req.slurm {
        Some(o) => slurm::submit(&sweep, &dir, (&plan.todo, req.ranks, &req.sets), o),
        None => run_here(&sweep, &dir, &plan, req),
    }
}

/// Run the planned points on this machine and report how the sweep stands.
fn run_here(sweep: &Sweep, dir: &Path, plan: &Plan, req: &Request) -> Result<i32> {
    let _lock = Lock::take(dir)?;
    slurm::refuse_if_queued(dir)?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = req.jobs.unwrap_or((cores / req.ranks).max(1));
    if !plan.todo.is_empty() {
        println!("running {} point(s), {} at a time, {} rank(s) each", plan.todo.len(), jobs.min(plan.todo.len()), req.ranks);
    }
    let ended = local::run(sweep, dir, &plan.todo, jobs, req.ranks, &req.sets)?;
    let (counts, code) = match ended {
        local::Ended::Completed(c) => (c, if c.failed > 0 { 3 } else { 0 }),
        local::Ended::Interrupted(sig, c) => (c, 128 + sig as i32),
    };
    report(dir, &counts);
    Ok(code)
}

/// `--set` for the points run now: never an axis key, and every point must still be a valid
/// case with it.
fn check_extra_sets(sweep: &Sweep, sets: &[String]) -> Result<()> {
    if sets.is_empty() {
        return Ok(());
    }
    for s in sets {
        let key = s.split_once('=').map_or(s.as_str(), |(k, _)| k.trim());
        if sweep.axes.iter().any(|a| a == key) {
            return input(format!("--set {s}: {key} is an axis of this sweep; change the sweep file instead"));
        }
    }
    for p in &sweep.points {
        let all: Vec<String> = sweep.sets(p).into_iter().chain(sets.iter().cloned()).collect();
        crate::case::from_str(&sweep.base_text(), &sweep.base.display().to_string(), &all)
            .map_err(|e| Error::Input(format!("point {} with --set {}: {}", sweep.describe(p), sets.join(" --set "), e.to_string().trim_start_matches("error: "))))?;
    }
    Ok(())
}

/// The closing line: how many points are in each state, and where the table is.
pub(crate) fn report(dir: &Path, c: &collect::Counts) {
    println!(
        "sweep: {} done, {} failed, {} not run; {}",
        c.done,
        c.failed,
        c.pending,
        dir.join("sweep.csv").display()
    );
}

/// `capflow sweep --collect DIR`: rebuild DIR/sweep.csv from the point directories.
pub fn collect_dir(dir: &Path) -> Result<i32> {
    let sweep = saved(dir)?;
    let counts = collect::write_csv(&sweep, dir)?;
    report(dir, &counts);
    Ok(0)
}

/// DIR/sweep.lock holds the process ID of the `capflow sweep` that runs points in DIR; a
/// second one is refused while that process lives. Removed on drop.
struct Lock(PathBuf);

impl Lock {
    fn take(dir: &Path) -> Result<Lock> {
        let path = dir.join("sweep.lock");
        let me = std::process::id();
        if let Some(pid) = std::fs::read_to_string(&path).ok().and_then(|t| t.trim().parse::<i32>().ok()) {
            let alive = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), None).is_ok();
            if alive && pid as u32 != me {
                return input(format!(
                    "--out {}: another capflow sweep (process {pid}) runs points there; wait for it, or remove {} if that process is not a sweep",
                    dir.display(),
                    path.display()
                ));
            }
        }
        std::fs::write(&path, format!("{me}\n")).map_err(|e| Error::Input(format!("cannot write {}: {e}", path.display())))?;
        Ok(Lock(path))
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Which points run: those that have not finished, and the failed ones with --retry-failed.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Indices into `Sweep::points`.
    pub todo: Vec<usize>,
    pub done: usize,
    pub failed: usize,
}

impl Plan {
    /// The plan for `sweep` in `dir`.
    pub fn new(sweep: &Sweep, dir: &Path, retry_failed: bool) -> Plan {
        let mut plan = Plan { todo: Vec::new(), done: 0, failed: 0 };
        for (i, p) in sweep.points.iter().enumerate() {
            match point::state(&point::dir(dir, &p.id)) {
                point::State::Done(_) => plan.done += 1,
                point::State::Failed(_) => {
                    plan.failed += 1;
                    if retry_failed {
                        plan.todo.push(i);
                    }
                }
                _ => plan.todo.push(i),
            }
        }
        plan
    }
}

/// `mpirun -n K ...` for K > 1 (nothing for one rank): how a point is launched, here and in
/// a SLURM allocation.
pub fn launcher(ranks: usize) -> Vec<String> {
    if ranks <= 1 {
        return Vec::new();
    }
    ["mpirun", "-n", &ranks.to_string(), "--oversubscribe", "--bind-to", "none"].map(String::from).to_vec()
}

/// The environment of scripts/env.sh for a point's run: one BLAS thread per rank, no HDF5
/// file locking (both unless set), and mpirun allowed to run as root when we are root.
pub fn run_env() -> Vec<(&'static str, String)> {
    let mut env = Vec::new();
    for (k, v) in [("OMP_NUM_THREADS", "1"), ("OPENBLAS_NUM_THREADS", "1"), ("HDF5_USE_FILE_LOCKING", "FALSE")] {
        if std::env::var_os(k).is_none() {
            env.push((k, v.to_string()));
        }
    }
    if nix::unistd::geteuid().is_root() {
        env.push(("OMPI_ALLOW_RUN_AS_ROOT", "1".into()));
        env.push(("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1".into()));
    }
    env
}

/// Create DIR for `sweep`, or check that it holds the same sweep; write sweep.json and
/// base.toml.
fn prepare(sweep: &Sweep, dir: &Path) -> Result<()> {
    let json_path = dir.join(SWEEP_JSON);
    let io = |e: std::io::Error| Error::Input(format!("--out {}: {e}", dir.display()));
    if json_path.exists() {
        same_sweep(sweep, &saved(dir)?, dir)?;
    } else if dir.is_dir() && std::fs::read_dir(dir).map_err(io)?.next().is_some() {
        return input(format!(
            "--out {}: the directory is not empty and holds no {SWEEP_JSON}: give a new or empty directory",
            dir.display()
        ));
    }
    std::fs::create_dir_all(dir.join("points")).map_err(io)?;
    let tmp = dir.join(format!("{BASE}.tmp"));
    std::fs::write(&tmp, sweep.base_text()).and_then(|_| std::fs::rename(&tmp, dir.join(BASE))).map_err(io)?;
    let mut json = to_json(sweep);
    // the scheduler flags of earlier submissions apply to the next one (slurm::submit)
    if let Some(kept) = point::read_json(&json_path).map(|v| v["slurm"].clone()).filter(|v| !v.is_null()) {
        json["slurm"] = kept;
    }
    crate::output::write_json_atomic(&json_path, &json)
        .map_err(|e| Error::Input(format!("cannot write {}: {}", json_path.display(), e.0)))
}

/// sweep.json's content.
fn to_json(sweep: &Sweep) -> Value {
    let points: Vec<Value> = sweep
        .points
        .iter()
        .map(|p| {
            let values: serde_json::Map<String, Value> =
                sweep.axes.iter().zip(&p.values).map(|(k, v)| (k.clone(), json!(spec::literal(v)))).collect();
            json!({"id": p.id, "values": values})
        })
        .collect();
    json!({
        "capflow_version": env!("CARGO_PKG_VERSION"),
        "name": sweep.name,
        "sweep_file": sweep.file,
        "sweep_text": sweep.text,
        "base_case": sweep.base,
        "base_resolved": sweep.base_text(),
        "axes": sweep.axes,
        "columns": sweep.columns(),
        "points": points,
    })
}

/// The sweep stored in DIR/sweep.json.
pub fn saved(dir: &Path) -> Result<Sweep> {
    let path = dir.join(SWEEP_JSON);
    let bad = |what: &str| Error::Input(format!("{}: {what}: not a capflow sweep directory", path.display()));
    let v = point::read_json(&path).ok_or_else(|| bad("missing or not JSON"))?;
    let s = |k: &str| v[k].as_str().map(String::from).ok_or_else(|| bad(&format!("no {k:?}")));
    let resolved: toml::Value = toml::from_str(&s("base_resolved")?).map_err(|_| bad("base_resolved is not TOML"))?;
    let axes: Vec<String> = v["axes"].as_array().ok_or_else(|| bad("no \"axes\""))?.iter().filter_map(|a| a.as_str().map(String::from)).collect();
    let mut points = Vec::new();
    for p in v["points"].as_array().ok_or_else(|| bad("no \"points\""))? {
        let id = p["id"].as_str().ok_or_else(|| bad("a point without \"id\""))?.to_string();
        let values: Option<Vec<toml::Value>> = axes.iter().map(|k| p["values"][k].as_str().and_then(parse_literal)).collect();
        points.push(Point { id, values: values.ok_or_else(|| bad("a point without its axis values"))? });
    }
    Ok(Sweep {
        file: PathBuf::from(s("sweep_file")?),
        text: s("sweep_text")?,
        name: s("name")?,
        base: PathBuf::from(s("base_case")?),
        resolved,
        axes,
        points,
        slurm: slurm_of(&s("sweep_text")?),
    })
}

/// The `[slurm]` section of a sweep file's text (empty if it does not parse).
fn slurm_of(text: &str) -> settings::Settings {
    let root: toml::Table = toml::from_str(text).unwrap_or_default();
    spec::slurm_section(&root, "").unwrap_or_default()
}

/// A TOML value from its literal text (as `spec::literal` writes it).
fn parse_literal(text: &str) -> Option<toml::Value> {
    toml::from_str::<toml::Table>(&format!("v = {text}")).ok()?.remove("v")
}

/// Whether `old` (DIR's sweep) is the same sweep as `new`: the same axes and the same
/// resolved base case. The error names the first key whose value differs.
fn same_sweep(new: &Sweep, old: &Sweep, dir: &Path) -> Result<()> {
    let differ = |what: String| {
        input(format!(
            "--out {} holds a different sweep ({}): {what}; give another --out, or remove that directory",
            dir.display(),
            old.file.display()
        ))
    };
    if new.axes != old.axes {
        return differ(format!("axes {} there, {} here", old.axes.join(", "), new.axes.join(", ")));
    }
    let flat = |v: &toml::Value| -> Vec<(String, String)> {
        let t = v.as_table().cloned().unwrap_or_default();
        spec::flatten(&t, "").into_iter().map(|(k, v)| (k, spec::literal(&v))).collect()
    };
    let (a, b) = (flat(&old.resolved), flat(&new.resolved));
    let get = |m: &[(String, String)], k: &str| m.iter().find(|(x, _)| x == k).map(|(_, v)| v.clone());
    for (k, _) in a.iter().chain(&b) {
        let (there, here) = (get(&a, k), get(&b, k));
        if there != here {
            let show = |v: Option<String>| v.unwrap_or_else(|| "absent".into());
            return differ(format!("{k} = {} there, {} here (base case with overrides)", show(there), show(here)));
        }
    }
    Ok(())
}
