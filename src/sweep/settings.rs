//! The scheduler settings of a SLURM sweep: the sweep file's `[slurm]` section, overridden by
//! the flags of `capflow sweep --slurm` (docs/clusters.md).
//!
//! ```toml
//! [slurm]
//! account = "proj123"          # --account
//! partition = "compute"        # --partition
//! qos = "normal"               # --qos
//! time = "4:00:00"             # --time; without it the limit follows the step budgets
//! mem-per-cpu = "2G"           # --mem-per-cpu, or mem = "8G" (not both)
//! cpus-per-task = 1            # --cpus-per-task
//! constraint = "cascadelake"   # --constraint
//! ntasks = 4                   # --ntasks (default: the ranks per point)
//! array-limit = 20             # at most 20 array tasks at once (--array=...%20)
//! launcher = "srun"            # srun (default) or mpirun
//! mpi = "pmix"                 # srun --mpi=TYPE (default: the cluster's MpiDefault)
//! sbatch = ["--mail-type=END"] # more #SBATCH lines
//! setup = ["module load openmpi/4.1", ". ~/venvs/capflow/bin/activate"]  # before each task
//! seconds-per-step = 0.5       # the cost per step the derived time limit assumes
//! time-factor = 2.0            # its safety factor
//! ```
//!
//! Every value is validated (exit 2 naming the key, the value and what is allowed). The flags
//! given to a submission are recorded in DIR/sweep.json and apply again to the next one, so a
//! resubmission without flags writes the same script.

use crate::error::{input, Error, Result};
use serde::{Deserialize, Serialize};

/// The keys of `[slurm]` (and, with `--`, the flags).
pub const KEYS: [&str; 16] = [
    "account", "partition", "qos", "time", "mem", "mem-per-cpu", "cpus-per-task", "constraint", "ntasks", "array-limit",
    "launcher", "mpi", "sbatch", "setup", "seconds-per-step", "time-factor",
];

/// Options capflow writes itself, refused as `sbatch` lines.
const OWN: [&str; 4] = ["--array", "--output", "--job-name", "--ntasks"];

/// The settings; None (or empty) = not given.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", default)]
pub struct Settings {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub account: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub partition: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub qos: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mem: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mem_per_cpu: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpus_per_task: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub constraint: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ntasks: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub array_limit: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub launcher: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mpi: Option<String>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sbatch: Vec<String>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub setup: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seconds_per_step: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_factor: Option<f64>,
}

/// How a point's ranks are started inside the allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Launcher {
    Srun,
    Mpirun,
}

impl Settings {
    /// `[slurm]` of a sweep file; `origin` names the file in messages.
    pub fn from_table(t: &toml::Table, origin: &str) -> Result<Settings> {
        let mut s = Settings::default();
        for (k, v) in t {
            s.set(k, v, &|| format!("sweep file {origin}: slurm.{k} = {v}"))?;
        }
        s.check(&|k: &str| format!("sweep file {origin}: slurm.{k}"))?;
        Ok(s)
    }

    /// The `--KEY VALUE` flags (repeated for `sbatch` and `setup`).
    pub fn from_flags(flags: &[(&str, String)]) -> Result<Settings> {
        let mut s = Settings::default();
        for (k, v) in flags {
            s.set(k, &toml::Value::String(v.clone()), &|| format!("--{k} {v:?}"))?;
        }
        s.check(&|k: &str| format!("--{k}"))?;
        Ok(s)
    }

    /// Set one key from its value (a flag's value is a string); `what` is "KEY = VALUE" for
    /// the message.
    fn set(&mut self, key: &str, v: &toml::Value, what: &dyn Fn() -> String) -> Result<()> {
        let bad = |allowed: &str| Error::Input(format!("{}: {allowed}", what()));
        match key {
            "account" | "qos" => *self.text_mut(key) = Some(name(v, "_.-").ok_or_else(|| bad("a name of letters, digits, _ . -"))?),
            "partition" => self.partition = Some(name(v, "_.-,").ok_or_else(|| bad("partition names (letters, digits, _ . -; several joined by ,)"))?),
            "constraint" => self.constraint = Some(name(v, "_.-,&|[]*:()!").ok_or_else(|| bad("a SLURM constraint: features of letters, digits, _ . - joined by & | , with [ ] * ( ) ! :"))?),
            "time" => self.time = Some(text(v).filter(|t| parse_time(t).is_some()).ok_or_else(|| bad("a SLURM time limit: minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS, or unlimited (e.g. 90, 2:00:00, 1-12:00:00)"))?),
            "mem" | "mem-per-cpu" => *self.text_mut(key) = Some(text(v).filter(|m| is_memory(m)).ok_or_else(|| bad("a memory size: an integer of megabytes, or with the suffix K, M, G or T (e.g. 4000, 500M, 4G)"))?),
            "cpus-per-task" | "ntasks" | "array-limit" => {
                let n = integer(v).filter(|n| *n >= 1).ok_or_else(|| bad("an integer ≥ 1"))?;
                *match key {
                    "ntasks" => &mut self.ntasks,
                    "array-limit" => &mut self.array_limit,
                    _ => &mut self.cpus_per_task,
                } = Some(n);
            }
            "launcher" => self.launcher = Some(text(v).filter(|l| l == "srun" || l == "mpirun").ok_or_else(|| bad("srun (a job step of SLURM's, the default) or mpirun"))?),
            "mpi" => self.mpi = Some(name(v, "_").ok_or_else(|| bad("an MPI plugin type of srun --mpi (e.g. pmix, pmi2, none; `srun --mpi=list` shows the cluster's)"))?),
            "sbatch" => self.sbatch.extend(lines(v, what, sbatch_line)?),
            "setup" => self.setup.extend(lines(v, what, setup_line)?),
            "seconds-per-step" => self.seconds_per_step = Some(float(v).filter(|x| *x > 0.0 && x.is_finite()).ok_or_else(|| bad("seconds per time step, a number > 0"))?),
            "time-factor" => self.time_factor = Some(float(v).filter(|x| *x >= 1.0 && x.is_finite()).ok_or_else(|| bad("a safety factor, a number ≥ 1"))?),
            _ => return input(format!("{}: unknown key {key:?}: allowed are {}", what(), KEYS.join(", "))),
        }
        Ok(())
    }

    fn text_mut(&mut self, key: &str) -> &mut Option<String> {
        match key {
            "account" => &mut self.account,
            "qos" => &mut self.qos,
            "mem" => &mut self.mem,
            _ => &mut self.mem_per_cpu,
        }
    }

    /// Checks across keys: not both memory keys; `mpi` only with srun.
    fn check(&self, label: &dyn Fn(&str) -> String) -> Result<()> {
        if let (Some(a), Some(b)) = (&self.mem, &self.mem_per_cpu) {
            return input(format!("{} = {a:?} and {} = {b:?}: give one of mem (per node) and mem-per-cpu", label("mem"), label("mem-per-cpu")));
        }
        if let (Some("mpirun"), Some(m)) = (self.launcher.as_deref(), &self.mpi) {
            return input(format!("{} = {m:?}: srun's --mpi type, but the launcher is mpirun; remove mpi or use launcher = \"srun\"", label("mpi")));
        }
        Ok(())
    }

    /// `self` with `over`'s values where it gives them; lists: `over`'s replace ours when
    /// `append` is false, are added after ours when true.
    pub fn overlay(&self, over: &Settings, append: bool) -> Settings {
        let pick = |a: &Option<String>, b: &Option<String>| b.clone().or_else(|| a.clone());
        let list = |a: &Vec<String>, b: &Vec<String>| match (append, b.is_empty()) {
            (true, _) => [a.clone(), b.clone()].concat(),
            (false, true) => a.clone(),
            (false, false) => b.clone(),
        };
        let mut s = Settings {
            account: pick(&self.account, &over.account),
            partition: pick(&self.partition, &over.partition),
            qos: pick(&self.qos, &over.qos),
            time: pick(&self.time, &over.time),
            mem: pick(&self.mem, &over.mem),
            mem_per_cpu: pick(&self.mem_per_cpu, &over.mem_per_cpu),
            cpus_per_task: over.cpus_per_task.or(self.cpus_per_task),
            constraint: pick(&self.constraint, &over.constraint),
            ntasks: over.ntasks.or(self.ntasks),
            array_limit: over.array_limit.or(self.array_limit),
            launcher: pick(&self.launcher, &over.launcher),
            mpi: pick(&self.mpi, &over.mpi),
            sbatch: list(&self.sbatch, &over.sbatch),
            setup: list(&self.setup, &over.setup),
            seconds_per_step: over.seconds_per_step.or(self.seconds_per_step),
            time_factor: over.time_factor.or(self.time_factor),
        };
        // a memory flag replaces the other memory key of the file
        if over.mem.is_some() {
            s.mem_per_cpu = None;
        } else if over.mem_per_cpu.is_some() {
            s.mem = None;
        }
        if over.launcher.as_deref() == Some("mpirun") && over.mpi.is_none() {
            s.mpi = None;
        }
        s
    }

    /// The launcher (srun unless mpirun is asked for).
    pub fn launcher(&self) -> Launcher {
        if self.launcher.as_deref() == Some("mpirun") { Launcher::Mpirun } else { Launcher::Srun }
    }

    /// As JSON (for sweep.json).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or_default()
    }

    /// From sweep.json's record (None when it is missing or unreadable).
    pub fn from_json(v: &serde_json::Value) -> Option<Settings> {
        serde_json::from_value(v.clone()).ok()
    }
}

/// A string (or an integer, written as text).
fn text(v: &toml::Value) -> Option<String> {
    match v {
        toml::Value::String(s) => Some(s.trim().to_string()),
        toml::Value::Integer(i) => Some(i.to_string()),
        _ => None,
    }
}

/// A non-empty name of ASCII letters, digits and the characters `more`.
fn name(v: &toml::Value, more: &str) -> Option<String> {
    text(v).filter(|s| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || more.contains(c)))
}

fn integer(v: &toml::Value) -> Option<usize> {
    match v {
        toml::Value::Integer(i) => usize::try_from(*i).ok(),
        toml::Value::String(s) => s.trim().parse().ok(),
        _ => None,
    }
}

fn float(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(x) => Some(*x),
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::String(s) => s.trim().parse().ok(),
        _ => None,
    }
}

/// A list of strings (a flag gives one string), each checked by `check`.
fn lines(v: &toml::Value, what: &dyn Fn() -> String, check: fn(&str) -> std::result::Result<String, String>) -> Result<Vec<String>> {
    let items: Vec<&toml::Value> = match v {
        toml::Value::Array(a) => a.iter().collect(),
        toml::Value::String(_) => vec![v],
        _ => return input(format!("{}: a list of strings, e.g. [\"module load openmpi\"]", what())),
    };
    let mut out = Vec::new();
    for (i, item) in items.iter().enumerate() {
        let Some(s) = item.as_str() else { return input(format!("{}: item {i} = {item}: must be a string", what())) };
        out.push(check(s).or_else(|why| input(format!("{}: {s:?}: {why}", what())))?);
    }
    Ok(out)
}

/// One more `#SBATCH` line: an option (a leading `#SBATCH ` is dropped), one line, not one
/// capflow writes or that has its own key.
fn sbatch_line(s: &str) -> std::result::Result<String, String> {
    let s = s.trim();
    let s = s.strip_prefix("#SBATCH").map_or(s, str::trim_start);
    if !s.starts_with('-') || s.chars().any(|c| c.is_control()) {
        return Err("an sbatch option on one line, e.g. \"--mail-type=END\" or \"--gres=gpu:1\"".into());
    }
    let opt = s.split(['=', ' ']).next().unwrap_or(s);
    if OWN.contains(&opt) || opt == "-a" || opt == "-o" || opt == "-J" || opt == "-n" {
        return Err(format!("{opt} is written by capflow itself ({} are)", OWN.join(", ")));
    }
    if let Some(k) = KEYS.iter().find(|k| opt == format!("--{k}")) {
        return Err(format!("{opt} has its own key: {k} = ..."));
    }
    Ok(s.to_string())
}

/// One setup line: a shell command on one line.
fn setup_line(s: &str) -> std::result::Result<String, String> {
    if s.trim().is_empty() || s.chars().any(|c| c.is_control() && c != '\t') {
        return Err("a shell command on one line (one list item per line), e.g. \"module load openmpi\"".into());
    }
    Ok(s.to_string())
}

/// A memory size: digits with an optional K, M, G or T.
fn is_memory(m: &str) -> bool {
    let digits = m.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
    !digits.is_empty() && digits.len() + 1 >= m.len() && digits.chars().all(|c| c.is_ascii_digit())
}

/// A SLURM time limit in seconds (None: not a limit SLURM accepts); unlimited = u64::MAX.
pub fn parse_time(t: &str) -> Option<u64> {
    if t.eq_ignore_ascii_case("infinite") || t.eq_ignore_ascii_case("unlimited") {
        return Some(u64::MAX);
    }
    let num = |s: &str| -> Option<u64> { (!s.is_empty() && s.chars().all(|c| c.is_ascii_digit())).then(|| s.parse().ok()).flatten() };
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(num(d)?), r),
        None => (None, t),
    };
    let parts: Vec<u64> = rest.split(':').map(num).collect::<Option<_>>()?;
    let secs = match (days, parts.as_slice()) {
        (None, [m]) => m * 60,
        (None, [m, s]) => m * 60 + s,
        (None, [h, m, s]) | (Some(_), [h, m, s]) => h * 3600 + m * 60 + s,
        (Some(_), [h]) => h * 3600,
        (Some(_), [h, m]) => h * 3600 + m * 60,
        _ => return None,
    };
    Some(days.unwrap_or(0) * 86400 + secs)
}

/// Seconds as a SLURM time limit, D-HH:MM:SS (rounded up to whole minutes).
pub fn format_time(secs: u64) -> String {
    let s = secs.div_ceil(60) * 60;
    let (d, h, m) = (s / 86400, s % 86400 / 3600, s % 3600 / 60);
    if d > 0 { format!("{d}-{h:02}:{m:02}:00") } else { format!("{h}:{m:02}:00") }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> Result<Settings> {
        Settings::from_table(&toml::from_str(text).unwrap(), "s.toml")
    }

    #[test]
    fn good_settings_parse() {
        let s = table("account = \"proj-1\"\nmem-per-cpu = \"2G\"\ncpus-per-task = 2\ntime = \"1-12:00:00\"\nsetup = [\"module load x\"]\nsbatch = [\"#SBATCH --mail-type=END\"]\n").unwrap();
        assert_eq!((s.account.as_deref(), s.mem_per_cpu.as_deref(), s.cpus_per_task), (Some("proj-1"), Some("2G"), Some(2)));
        assert_eq!(s.sbatch, ["--mail-type=END"]);
        assert_eq!(s.launcher(), Launcher::Srun);
        assert_eq!(parse_time("90"), Some(5400));
        assert_eq!(parse_time("1-12"), Some(129600));
        assert_eq!(parse_time("2:00:00"), Some(7200));
        assert_eq!(parse_time("2h"), None);
        assert_eq!(format_time(3601), "1:01:00");
        assert_eq!(format_time(90000), "1-01:00:00");
    }

    #[test]
    fn bad_settings_name_the_key_the_value_and_what_is_allowed() {
        let cases = [
            ("acount = \"x\"\n", "slurm.acount = \"x\": unknown key \"acount\": allowed are account,"),
            ("mem = \"4 GB\"\n", "slurm.mem = \"4 GB\": a memory size"),
            ("mem = \"4G\"\nmem-per-cpu = \"1G\"\n", "give one of mem (per node) and mem-per-cpu"),
            ("cpus-per-task = 0\n", "slurm.cpus-per-task = 0: an integer ≥ 1"),
            ("launcher = \"mpiexec\"\n", "slurm.launcher = \"mpiexec\": srun"),
            ("time = \"2h\"\n", "slurm.time = \"2h\": a SLURM time limit"),
            ("account = \"a b\"\n", "slurm.account = \"a b\": a name"),
            ("sbatch = [\"--array=1-3\"]\n", "--array is written by capflow"),
            ("sbatch = [\"--account=x\"]\n", "--account has its own key"),
            ("setup = [\"a\\nb\"]\n", "a shell command on one line"),
            ("launcher = \"mpirun\"\nmpi = \"pmix\"\n", "the launcher is mpirun"),
            ("time-factor = 0.5\n", "slurm.time-factor = 0.5: a safety factor, a number ≥ 1"),
        ];
        for (text, want) in cases {
            let e = table(text).unwrap_err();
            assert_eq!(e.exit_code(), 2);
            assert!(e.to_string().contains(want), "{text}: {e}");
        }
        let e = Settings::from_flags(&[("mem", "4 GB".into())]).unwrap_err();
        assert!(e.to_string().contains("--mem \"4 GB\": a memory size"), "{e}");
    }

    #[test]
    fn flags_override_the_file_and_lists_add() {
        let file = table("account = \"a\"\nmem = \"4G\"\nsetup = [\"module load x\"]\n").unwrap();
        let flags = Settings::from_flags(&[("account", "b".into()), ("mem-per-cpu", "1G".into()), ("setup", "echo hi".into())]).unwrap();
        let s = file.overlay(&flags, true);
        assert_eq!((s.account.as_deref(), s.mem.as_deref(), s.mem_per_cpu.as_deref()), (Some("b"), None, Some("1G")));
        assert_eq!(s.setup, ["module load x", "echo hi"]);
        let back = Settings::from_json(&s.to_json()).unwrap();
        assert_eq!(back, s);
    }
}
