//! Running a sweep on SLURM: DIR/sweep.sbatch is a job array with one task per point still
//! to run (the task index is the point's index in the sweep). Each task empties its point
//! directory, runs `mpirun -n K capflow run DIR/base.toml --out DIR/points/ID --set ...`
//! inside its allocation and writes `exit.json` when the run has ended, as a local sweep
//! does; `capflow sweep --collect DIR` gathers the results. DIR must be visible from the
//! compute nodes (a shared file system) and so must the capflow executable.
//!
//! Every path and value reaches the script as a single-quoted shell word, so directories
//! with spaces and quotes work. The SLURM logs go to DIR/slurm-JOB_TASK.out (sbatch runs in
//! DIR; to submit the script by hand: `cd DIR && sbatch sweep.sbatch`). A resubmission
//! skips finished points and is refused while an earlier job of the sweep is still queued.

use super::spec::Sweep;
use super::{collect, local, point};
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
    pub partition: Option<String>,
    /// Time limit per task, in a SLURM time format (e.g. 2:00:00, 1-00:00:00).
    pub time: Option<String>,
    /// Tasks per allocation (default: the ranks per point).
    pub ntasks: Option<usize>,
    /// Only write the script.
    pub dry_run: bool,
    /// Wait for the job to end (`sbatch --wait`), then collect.
    pub wait: bool,
}

/// Write DIR/sweep.sbatch for the points `todo` and submit it (unless a dry run).
/// `what` = (the points' indices, ranks per point, extra `--set` arguments for them).
pub fn submit(sweep: &Sweep, dir: &Path, what: (&[usize], usize, &[String]), o: &Options) -> Result<i32> {
    let (todo, ranks, extra) = what;
    let ntasks = check_options(o, ranks)?;
    if todo.is_empty() {
        println!("nothing to submit: every point has finished or failed");
        super::collect_dir(dir)?;
        return Ok(0);
    }
    let exe = std::env::current_exe().map_err(|e| Error::Input(format!("cannot find the capflow executable: {e}")))?;
    let text = script(sweep, dir, (todo, ranks, extra), (ntasks, o), &exe)?;
    let path = dir.join(SCRIPT);
    std::fs::write(&path, text).map_err(|e| Error::Input(format!("cannot write {}: {e}", path.display())))?;
    if o.dry_run {
        println!("wrote {} ({} array task(s)); submit it with: cd {} && sbatch {SCRIPT}", path.display(), todo.len(), quote(&dir.display().to_string()));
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

/// Check --partition, --time and --ntasks (they become #SBATCH lines); returns ntasks.
fn check_options(o: &Options, ranks: usize) -> Result<usize> {
    if let Some(p) = &o.partition {
        if p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || "_.-,".contains(c)) {
            return input(format!("--partition {p:?}: a partition name (letters, digits, _ . - and , between names)"));
        }
    }
    if let Some(t) = &o.time {
        let ok = t.eq_ignore_ascii_case("infinite") || t.eq_ignore_ascii_case("unlimited");
        if !ok && (t.is_empty() || !t.chars().all(|c| c.is_ascii_digit() || c == ':' || c == '-')) {
            return input(format!("--time {t:?}: a SLURM time limit, e.g. 90, 2:00:00 or 1-12:00:00"));
        }
    }
    let ntasks = o.ntasks.unwrap_or(ranks);
    if ntasks < ranks {
        return input(format!("--ntasks {ntasks}: fewer tasks than the {ranks} ranks per point (--ranks)"));
    }
    Ok(ntasks)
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

/// The job script (see the module documentation).
fn script(sweep: &Sweep, dir: &Path, what: (&[usize], usize, &[String]), slurm: (usize, &Options), exe: &Path) -> Result<String> {
    let ((todo, ranks, extra), (ntasks, o)) = (what, slurm);
    let name: String = sweep.name.chars().map(|c| if c.is_ascii_alphanumeric() || "_.-".contains(c) { c } else { '_' }).collect();
    let mut s = format!(
        "#!/bin/bash\n# capflow sweep {name} (capflow {}): one array task per point still to run.\n\
         # Written by `capflow sweep --slurm`; by hand: cd DIR && sbatch {SCRIPT}\n\
         #SBATCH --job-name=capflow-{name}\n#SBATCH --array={}\n#SBATCH --ntasks={ntasks}\n\
         #SBATCH --output=slurm-%A_%a.out\n",
        env!("CARGO_PKG_VERSION"),
        array_spec(todo)
    );
    if let Some(p) = &o.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(t) = &o.time {
        s += &format!("#SBATCH --time={t}\n");
    }
    s += &format!("set -u\nexport LC_ALL=C\nsweep_dir={}\ncapflow={}\nranks={ranks}\n", quote_path(dir)?, quote_path(exe)?);
    let launch: Vec<String> = super::launcher(ranks).iter().map(|a| quote(a)).collect();
    s += &format!("launch=({})\n", launch.join(" "));
    let extra_args: Vec<String> = extra.iter().map(|a| format!("--set {}", quote(a))).collect();
    s += &format!("extra=({})\nextra_json={}\n", extra_args.join(" "), quote(&serde_json::json!(extra).to_string()));
    s += "case \"${SLURM_ARRAY_TASK_ID:-}\" in\n";
    for &i in todo {
        let p = &sweep.points[i];
        let sets: Vec<String> = sweep.sets(p).iter().map(|a| format!("--set {}", quote(a))).collect();
        s += &format!("    {i}) point_id={}; sets=({}) ;;\n", quote(&p.id), sets.join(" "));
    }
    s += "    *) echo \"sweep.sbatch: no point for array task '${SLURM_ARRAY_TASK_ID:-}'\" >&2; exit 2 ;;\nesac\n";
    s += &task_body();
    Ok(s)
}

/// The part of the script that runs one point and writes its marker.
fn task_body() -> String {
    format!(
        r#"point="$sweep_dir/points/$point_id"
rm -rf -- "$point" && mkdir -p -- "$point" || exit 2
export OMP_NUM_THREADS="${{OMP_NUM_THREADS:-1}}" OPENBLAS_NUM_THREADS="${{OPENBLAS_NUM_THREADS:-1}}"
export HDF5_USE_FILE_LOCKING="${{HDF5_USE_FILE_LOCKING:-FALSE}}"
if [ "$(id -u)" = 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
start=$EPOCHREALTIME
"${{launch[@]}}" "$capflow" run "$sweep_dir/{base}" --out "$point" "${{sets[@]}}" "${{extra[@]}}" >"$point/{log}" 2>&1
code=$?
wall=$(awk -v a="$start" -v b="$EPOCHREALTIME" 'BEGIN {{ printf "%.3f", b - a }}')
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
    fn options_become_safe_sbatch_lines() {
        let bad = Options { partition: Some("debug\n#SBATCH --x".into()), ..Default::default() };
        assert!(check_options(&bad, 1).unwrap_err().to_string().contains("--partition"));
        let bad = Options { time: Some("2 h".into()), ..Default::default() };
        assert!(check_options(&bad, 1).unwrap_err().to_string().contains("--time \"2 h\""));
        let bad = Options { ntasks: Some(1), ..Default::default() };
        assert!(check_options(&bad, 2).is_err());
        let ok = Options { partition: Some("debug".into()), time: Some("1-00:00:00".into()), ..Default::default() };
        assert_eq!(check_options(&ok, 2).unwrap(), 2);
    }
}
