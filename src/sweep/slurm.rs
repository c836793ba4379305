//! Running a sweep on SLURM: DIR/sweep.sbatch is a job array with one task per point still
//! to run (the task index is the point's index in the sweep). Each task runs the `setup`
//! lines of `[slurm]`, empties its point directory, runs `capflow run DIR/base.toml --out
//! DIR/points/ID --set ...` — under `srun` (a job step; `--mpi=TYPE` where the cluster needs
//! it) or `mpirun -n K` for K > 1 ranks, binding left to SLURM — and writes `exit.json` when
//! the run has ended, as a local sweep does; `capflow sweep --collect DIR` gathers the
//! results. DIR must be visible from the compute nodes (a shared file system) and so must the
//! capflow executable (`checks` warns when they look node-local).
//!
//! The script is POSIX sh (no arrays, no bash-only variables such as EPOCHREALTIME; `set -u`
//! throughout, the setup lines excepted): it runs under dash and under bash ≥ 3.2, also in
//! POSIX mode (the test runs it with dash, `bash --posix` and BASH_COMPAT=3.2). Its first line
//! is `#!/bin/bash` so that the centre's `module` function (a bash function) works in setup.
//!
//! Every path and value reaches the script as a single-quoted shell word, so directories
//! with spaces and quotes work. The SLURM logs go to DIR/slurm-JOB_TASK.out (sbatch runs in
//! DIR; to submit the script by hand: `cd DIR && sbatch sweep.sbatch`). A resubmission
//! skips finished points, is refused while an earlier job of the sweep is still queued, and
//! applies the flags of the earlier submissions again (recorded in sweep.json).

use super::settings::{Launcher, Settings};
use super::spec::Sweep;
use super::{checks, collect, local, point};
use crate::error::{input, Error, Result};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

/// The job script, in DIR.
pub const SCRIPT: &str = "sweep.sbatch";
/// The job IDs submitted for this sweep, one per line, in DIR.
pub const JOBS: &str = "slurm_jobs.txt";

/// The SLURM options of `capflow sweep --slurm`.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// The scheduler settings given as flags (they override the sweep file's `[slurm]`).
    pub flags: Settings,
    /// Only write and print the script.
    pub dry_run: bool,
    /// Wait for the job to end (`sbatch --wait`), then collect.
    pub wait: bool,
}

/// Write DIR/sweep.sbatch for the points `todo` and submit it (unless a dry run).
/// `what` = (the points' indices, ranks per point, extra `--set` arguments for them).
pub fn submit(sweep: &Sweep, dir: &Path, what: (&[usize], usize, &[String]), o: &Options) -> Result<i32> {
    let (todo, ranks, _) = what;
    let flags = recorded_flags(dir).overlay(&o.flags, false);
    let mut s = sweep.slurm.overlay(&flags, true);
    let ntasks = s.ntasks.unwrap_or(ranks);
    if ntasks < ranks {
        return input(format!("--ntasks {ntasks}: fewer tasks than the {ranks} ranks per point (--ranks)"));
    }
    if todo.is_empty() {
        println!("nothing to submit: every point has finished or failed");
        super::collect_dir(dir)?;
        return Ok(0);
    }
    if s.time.is_none() {
        let (limit, why) = checks::derived_time(sweep, dir, what, &s)?;
        println!("time limit per task {limit} (no --time): {why}");
        s.time = Some(limit);
    }
    let exe = std::env::current_exe().map_err(|e| Error::Input(format!("cannot find the capflow executable: {e}")))?;
    checks::warn(dir, &exe);
    let text = script(sweep, dir, what, (ntasks, &s), &exe)?;
    let path = dir.join(SCRIPT);
    std::fs::write(&path, &text).map_err(|e| Error::Input(format!("cannot write {}: {e}", path.display())))?;
    check_syntax(&path, &s)?;
    record(dir, &flags, &s)?;
    let by_hand = format!("cd {} && sbatch {SCRIPT}", quote(&dir.display().to_string()));
    if o.dry_run {
        println!("--- {}\n{text}---", path.display());
        println!("would submit {} array task(s) of {ntasks} task(s) each: {by_hand}", todo.len());
        return Ok(0);
    }
    if local::on_path("sbatch").is_none() {
        return input("--slurm: sbatch is not on PATH (is this a SLURM submit host?); --dry-run only writes the script");
    }
    refuse_if_queued(dir)?;
    let job = run_sbatch(dir, o.wait, todo.len())?;
    if !o.wait {
        println!("submitted job {job}: {} array task(s); `capflow sweep --collect {}` gathers the results", todo.len(), quote(&dir.display().to_string()));
        return Ok(0);
    }
    let counts = collect::write_csv(sweep, dir)?;
    super::report(dir, &counts);
    Ok(if counts.failed > 0 { 3 } else { 0 })
}

/// The flags of the earlier submissions, from DIR/sweep.json.
fn recorded_flags(dir: &Path) -> Settings {
    let v = point::read_json(&dir.join(super::SWEEP_JSON)).unwrap_or_default();
    Settings::from_json(&v["slurm"]["flags"]).unwrap_or_default()
}

/// Record the flags and the settings of this submission in DIR/sweep.json.
fn record(dir: &Path, flags: &Settings, s: &Settings) -> Result<()> {
    let path = dir.join(super::SWEEP_JSON);
    let mut v = point::read_json(&path).unwrap_or_default();
    v["slurm"] = serde_json::json!({"flags": flags.to_json(), "settings": s.to_json()});
    crate::output::write_json_atomic(&path, &v).map_err(|e| Error::Input(format!("cannot write {}: {}", path.display(), e.0)))
}

/// `bash -n` on the script (`sh -n` without bash): a setup line that breaks the script's
/// syntax is an input error.
fn check_syntax(path: &Path, s: &Settings) -> Result<()> {
    let shell = if local::on_path("bash").is_some() { "bash" } else { "sh" };
    let Ok(out) = Command::new(shell).arg("-n").arg(path).stdin(Stdio::null()).output() else { return Ok(()) };
    if out.status.success() {
        return Ok(());
    }
    input(format!(
        "{}: the job script does not parse ({}); check the setup lines {:?} and sbatch lines {:?}",
        path.display(),
        String::from_utf8_lossy(&out.stderr).trim(),
        s.setup,
        s.sbatch
    ))
}

/// A shell word that stands for `s` exactly: single quotes, each ' written as '\''.
pub fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// A path as a quoted shell word (paths that are not UTF-8 are refused).
fn quote_path(p: &Path) -> Result<String> {
    p.to_str().map(quote).ok_or_else(|| Error::Input(format!("{}: the path is not UTF-8 text", p.display())))
}

/// Indices as a SLURM array spec, runs compressed: [0, 1, 2, 5] → "0-2,5".
pub fn array_spec(todo: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < todo.len() {
        let mut j = i;
        while j + 1 < todo.len() && todo[j + 1] == todo[j] + 1 {
            j += 1;
        }
        parts.push(if j > i { format!("{}-{}", todo[i], todo[j]) } else { todo[i].to_string() });
        i = j + 1;
    }
    parts.join(",")
}

/// The `#SBATCH` lines.
fn sbatch_lines(name: &str, todo: &[usize], ntasks: usize, s: &Settings) -> String {
    let limit = s.array_limit.map_or(String::new(), |n| format!("%{n}"));
    let mut out = format!(
        "#SBATCH --job-name=capflow-{name}\n#SBATCH --array={}{limit}\n#SBATCH --ntasks={ntasks}\n#SBATCH --output=slurm-%A_%a.out\n",
        array_spec(todo)
    );
    let keyed = [
        ("account", &s.account),
        ("partition", &s.partition),
        ("qos", &s.qos),
        ("time", &s.time),
        ("mem", &s.mem),
        ("mem-per-cpu", &s.mem_per_cpu),
        ("cpus-per-task", &s.cpus_per_task.map(|n| n.to_string())),
        ("constraint", &s.constraint),
    ];
    for (k, v) in keyed {
        if let Some(v) = v {
            out += &format!("#SBATCH --{k}={v}\n");
        }
    }
    for l in &s.sbatch {
        out += &format!("#SBATCH {l}\n");
    }
    out
}

/// How the ranks start: nothing for one rank, else srun (a job step) or mpirun.
fn launch_words(ranks: usize, s: &Settings) -> String {
    if ranks <= 1 {
        return String::new();
    }
    match s.launcher() {
        Launcher::Mpirun => format!("mpirun -n {ranks} "),
        Launcher::Srun => {
            let mpi = s.mpi.as_ref().map_or(String::new(), |m| format!(" --mpi={m}"));
            let cpus = s.cpus_per_task.map_or(String::new(), |c| format!(" --cpus-per-task={c}"));
            format!("srun{mpi} --ntasks={ranks}{cpus} ")
        }
    }
}

/// The setup lines, each run in the task's shell (`set +u`: module and venv scripts use
/// unset variables); a line that fails ends the task before its point starts (no marker: the
/// point runs again at the next submission).
fn setup_block(setup: &[String]) -> String {
    if setup.is_empty() {
        return String::new();
    }
    let mut out = String::from("# setup ([slurm] setup), before the point's run\nset +u\n");
    for (i, l) in setup.iter().enumerate() {
        let msg = quote(&format!("sweep.sbatch: setup line {} failed: {l}", i + 1));
        out += &format!("{{\n{l}\n}} || {{ echo {msg} >&2; exit 2; }}\n");
    }
    out + "set -u\n"
}

/// The job script (see the module documentation).
fn script(sweep: &Sweep, dir: &Path, what: (&[usize], usize, &[String]), slurm: (usize, &Settings), exe: &Path) -> Result<String> {
    let ((todo, ranks, extra), (ntasks, s)) = (what, slurm);
    let name: String = sweep.name.chars().map(|c| if c.is_ascii_alphanumeric() || "_.-".contains(c) { c } else { '_' }).collect();
    let mut out = format!(
        "#!/bin/bash\n# capflow sweep {name} (capflow {}): one array task per point still to run.\n\
         # Written by `capflow sweep --slurm`; by hand: cd DIR && sbatch {SCRIPT}\n\
         # POSIX sh (dash, bash >= 3.2 also with --posix); bash for the setup lines' module function.\n",
        env!("CARGO_PKG_VERSION"),
    );
    out += &sbatch_lines(&name, todo, ntasks, s);
    out += &format!("set -u\nexport LC_ALL=C\nsweep_dir={}\ncapflow={}\nranks={ranks}\n", quote_path(dir)?, quote_path(exe)?);
    out += &format!("extra_json={}\n", quote(&serde_json::json!(extra).to_string()));
    out += &setup_block(&s.setup);
    out += "case \"${SLURM_ARRAY_TASK_ID:-}\" in\n";
    for &i in todo {
        let p = &sweep.points[i];
        let sets: Vec<String> = sweep.sets(p).iter().chain(extra).map(|a| format!("--set {}", quote(a))).collect();
        out += &format!("    {i}) point_id={}; set -- {} ;;\n", quote(&p.id), sets.join(" "));
    }
    out += "    *) echo \"sweep.sbatch: no point for array task '${SLURM_ARRAY_TASK_ID:-}'\" >&2; exit 2 ;;\nesac\n";
    out += &task_body(&launch_words(ranks, s));
    Ok(out)
}

/// The part of the script that runs one point and writes its marker; `launch` precedes the
/// capflow executable. Time in seconds: `date +%s.%N` where date knows %N, else `date +%s`.
fn task_body(launch: &str) -> String {
    format!(
        r#"point="$sweep_dir/points/$point_id"
rm -rf -- "$point" && mkdir -p -- "$point" || exit 2
export OMP_NUM_THREADS="${{OMP_NUM_THREADS:-1}}" OPENBLAS_NUM_THREADS="${{OPENBLAS_NUM_THREADS:-1}}"
export HDF5_USE_FILE_LOCKING="${{HDF5_USE_FILE_LOCKING:-FALSE}}"
if [ "$(id -u)" = 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
now() {{
    t=$(date +%s.%N 2>/dev/null)
    case "$t" in ''|*[!0-9.]*) t=$(date +%s) ;; esac
    echo "$t"
}}
start=$(now)
{launch}"$capflow" run "$sweep_dir/{base}" --out "$point" "$@" >"$point/{log}" 2>&1
code=$?
wall=$(awk -v a="$start" -v b="$(now)" 'BEGIN {{ printf "%.3f", b - a }}')
printf '{{"exit": %d, "wall_s": %s, "ranks": %d, "runner": "slurm", "sets": %s, "job": "%s_%s"}}\n' \
    "$code" "$wall" "$ranks" "$extra_json" "${{SLURM_ARRAY_JOB_ID:-}}" "${{SLURM_ARRAY_TASK_ID:-}}" >"$point/{marker}.tmp" &&
    mv -f -- "$point/{marker}.tmp" "$point/{marker}"
exit "$code"
"#,
        base = super::BASE,
        log = point::LOG,
        marker = point::MARKER
    )
}

/// Refuse to submit while a job recorded in DIR/slurm_jobs.txt is still in `squeue`.
pub(crate) fn refuse_if_queued(dir: &Path) -> Result<()> {
    let ours = std::fs::read_to_string(dir.join(JOBS)).unwrap_or_default();
    let ours: Vec<&str> = ours.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    if ours.is_empty() {
        return Ok(());
    }
    let out = Command::new("squeue").args(["-h", "-o", "%F"]).output();
    let Ok(out) = out else { return Ok(()) };
    let queued = String::from_utf8_lossy(&out.stdout).to_string();
    if let Some(job) = ours.iter().find(|j| queued.lines().any(|q| q.trim() == **j)) {
        return input(format!(
            "{}: SLURM job {job} of this sweep is still queued or running (squeue); wait for it to end or `scancel {job}`, then run the sweep again",
            dir.display()
        ));
    }
    Ok(())
}

/// `sbatch --parsable [--wait] sweep.sbatch` in DIR; records and returns the job ID.
fn run_sbatch(dir: &Path, wait: bool, tasks: usize) -> Result<String> {
    let mut cmd = Command::new("sbatch");
    cmd.arg("--parsable");
    if wait {
        cmd.arg("--wait");
    }
    let mut child = cmd
        .arg(SCRIPT)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| Error::Input(format!("--slurm: cannot run sbatch: {e}")))?;
    let mut line = String::new();
    if let Some(out) = child.stdout.take() {
        let _ = BufReader::new(out).read_line(&mut line);
    }
    let job = line.trim().split(';').next().unwrap_or("").to_string();
    if !job.is_empty() {
        let mut jobs = std::fs::read_to_string(dir.join(JOBS)).unwrap_or_default();
        jobs += &format!("{job}\n");
        let _ = std::fs::write(dir.join(JOBS), jobs);
        if wait {
            println!("submitted job {job}: {tasks} array task(s); waiting for it to end");
        }
    }
    let status = child.wait().map_err(|e| Error::Input(format!("--slurm: sbatch: {e}")))?;
    if job.is_empty() {
        return input(format!("--slurm: sbatch did not submit the job ({status}); see its message above"));
    }
    Ok(job)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_and_array_specs() {
        assert_eq!(quote("a b"), "'a b'");
        assert_eq!(quote("it's \"x\" $HOME"), "'it'\\''s \"x\" $HOME'");
        assert_eq!(array_spec(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(array_spec(&[3]), "3");
    }

    #[test]
    fn launchers() {
        let mut s = Settings { mpi: Some("pmix".into()), cpus_per_task: Some(2), ..Default::default() };
        assert_eq!(launch_words(1, &s), "");
        assert_eq!(launch_words(4, &s), "srun --mpi=pmix --ntasks=4 --cpus-per-task=2 ");
        s.launcher = Some("mpirun".into());
        assert_eq!(launch_words(2, &s), "mpirun -n 2 ");
        let lines = sbatch_lines("x", &[0, 1], 2, &Settings { account: Some("p1".into()), array_limit: Some(1), sbatch: vec!["--mail-type=END".into()], ..Default::default() });
        assert!(lines.contains("#SBATCH --array=0-1%1\n") && lines.contains("#SBATCH --account=p1\n") && lines.ends_with("#SBATCH --mail-type=END\n"), "{lines}");
    }
}
