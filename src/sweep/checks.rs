//! What `capflow sweep --slurm` checks before it submits: the time limit of a task when
//! `--time` is not given (derived from the points' step budgets), and warnings for a sweep
//! directory or a binary that the compute nodes may not see (node-local file systems) or
//! may not be able to run (a binary built for this machine's CPU).

use super::point;
use super::settings::{self, Settings};
use super::spec::Sweep;
use crate::error::{input, Result};
use std::path::Path;

/// The cost per time step assumed when neither `seconds-per-step` is given nor a finished
/// point in DIR measures it: about 4× the 0.11 s of a step of the thesis-resolution channel
/// (27×243, 238 points, one core; docs/performance.md).
pub const DEFAULT_SECONDS_PER_STEP: f64 = 0.5;
/// The safety factor on steps × cost per step (`time-factor`).
pub const DEFAULT_TIME_FACTOR: f64 = 2.0;
/// Added to every derived limit: start-up, setup lines, writing the outputs.
pub const ALLOWANCE_S: f64 = 600.0;

/// A task's time limit without `--time`: for each point to run, its step budget
/// (`time.max_steps`, else t_end/Δt for a fixed Δt) × the cost per step × the factor, at most
/// its `time.max_wall`, plus `ALLOWANCE_S`; the largest over the points. Returns the limit
/// and how it was found. A point without any bound (adaptive Δt and no budget) is an error.
pub fn derived_time(sweep: &Sweep, dir: &Path, what: (&[usize], usize, &[String]), s: &Settings) -> Result<(String, String)> {
    let (todo, ranks, extra) = what;
    let (sps, source) = match s.seconds_per_step {
        Some(x) => (x, "seconds-per-step".to_string()),
        None => match measured_cost(sweep, dir, ranks) {
            Some((x, n)) => (x, format!("measured: the slowest of {n} finished point(s) on {ranks} rank(s) in DIR")),
            None => (DEFAULT_SECONDS_PER_STEP, "the default; seconds-per-step sets it".to_string()),
        },
    };
    let factor = s.time_factor.unwrap_or(DEFAULT_TIME_FACTOR);
    let mut worst: Option<(f64, String)> = None;
    for &i in todo {
        let p = &sweep.points[i];
        let sets: Vec<String> = sweep.sets(p).into_iter().chain(extra.iter().cloned()).collect();
        let case = crate::case::from_str(&sweep.base_text(), &sweep.base.display().to_string(), &sets)?;
        let steps = case.max_steps.map(|k| (k as f64, "time.max_steps")).or_else(|| match case.time {
            None => Some((1.0, "a steady solve")),
            Some((dt, t_end)) if !case.adaptive() => Some(((t_end / dt * (1.0 - 1e-12)).ceil(), "t_end/dt")),
            Some(_) => None,
        });
        let loop_s = match (steps, case.max_wall) {
            (Some((n, _)), Some(w)) => (n * sps * factor).min(w),
            (Some((n, _)), None) => n * sps * factor,
            (None, Some(w)) => w,
            (None, None) => {
                return input(format!(
                    "--time is not given and point {} has no step budget (an adaptive Δt without time.max_steps or time.max_wall): give --time (or time in [slurm]), or set time.max_steps in the sweep's [overrides]",
                    sweep.describe(p)
                ))
            }
        };
        let why = match steps {
            Some((n, _)) if loop_s < n * sps * factor => format!("time.max_wall = {loop_s} s of {}", p.id),
            Some((n, what)) => format!("{n} steps ({what} of {}) × {sps} s/step ({source}) × {factor} (time-factor)", p.id),
            None => format!("time.max_wall = {loop_s} s of {}", p.id),
        };
        if worst.as_ref().is_none_or(|(w, _)| loop_s > *w) {
            worst = Some((loop_s, why));
        }
    }
    let (loop_s, why) = worst.unwrap_or((0.0, "no point".into()));
    let secs = (loop_s + ALLOWANCE_S).min(365.0 * 86400.0).ceil() as u64;
    Ok((settings::format_time(secs), format!("{why} + {} min start-up allowance", ALLOWANCE_S / 60.0)))
}

/// The largest wall time per step of the finished points in DIR that ran on `ranks` ranks,
/// and how many there are.
fn measured_cost(sweep: &Sweep, dir: &Path, ranks: usize) -> Option<(f64, usize)> {
    let mut costs = Vec::new();
    for p in &sweep.points {
        let pdir = point::dir(dir, &p.id);
        let point::State::Done(m) = point::state(&pdir) else { continue };
        let steps = point::read_json(&pdir.join("summary.json")).and_then(|s| s["steps"].as_f64());
        if let Some(n) = steps.filter(|n| *n >= 1.0 && m.ranks == ranks && m.wall_s.is_finite()) {
            costs.push(m.wall_s / n);
        }
    }
    let worst = costs.iter().copied().fold(f64::NAN, f64::max);
    (!costs.is_empty()).then_some((worst, costs.len()))
}

/// The RUSTFLAGS the binary was built with (build.rs records them).
pub const BUILD_RUSTFLAGS: &str = env!("CAPFLOW_BUILD_RUSTFLAGS");

/// A flag among `rustflags` that ties the binary to a kind of CPU (`target-cpu` other than
/// the generic x86-64, or `target-feature=+...`).
pub fn machine_specific(rustflags: &str) -> Option<String> {
    let words: Vec<&str> = rustflags.split_whitespace().collect();
    for (i, w) in words.iter().enumerate() {
        let arg = w.strip_prefix("-C").filter(|a| !a.is_empty()).or_else(|| (*w == "-C").then(|| words.get(i + 1).copied()).flatten());
        let Some(arg) = arg.or_else(|| w.strip_prefix("--codegen=")) else { continue };
        if let Some(cpu) = arg.strip_prefix("target-cpu=") {
            if !["x86-64", "generic"].contains(&cpu) {
                return Some(format!("target-cpu={cpu}"));
            }
        }
        if arg.starts_with("target-feature=") && arg.contains('+') {
            return Some(arg.to_string());
        }
    }
    None
}

/// Why `path` is likely not visible from the compute nodes, if it is not: under a
/// temporary directory, on tmpfs, or on a local disk's file system.
pub fn node_local(path: &Path) -> Option<String> {
    let abs = std::path::absolute(path).ok()?;
    let real = abs.ancestors().find_map(|a| a.canonicalize().ok()).unwrap_or(abs.clone());
    let tmp = std::env::var_os("TMPDIR").map(std::path::PathBuf::from);
    for t in ["/tmp", "/var/tmp", "/dev/shm", "/run"].map(std::path::PathBuf::from).into_iter().chain(tmp) {
        if real.starts_with(&t) && t != Path::new("/") {
            return Some(format!("it is under {}, a node-local temporary directory", t.display()));
        }
    }
    let existing = real.ancestors().find(|a| a.exists())?;
    let fs = nix::sys::statfs::statfs(existing).ok()?.filesystem_type().0 as i64;
    let name = match fs {
        0x0102_1994 => return Some("it is on tmpfs (the memory of this node)".into()),
        0x8584_58f6 => return Some("it is on ramfs (the memory of this node)".into()),
        0xEF53 => "ext2/3/4",
        0x5846_5342 => "xfs",
        0x9123_683E => "btrfs",
        0x2FC1_2FC1 => "zfs",
        0x794C_7630 => "overlayfs",
        _ => return None,
    };
    Some(format!("it is on a local disk ({name}): other nodes see it only if they mount the same disk"))
}

/// Print the warnings for DIR and the binary.
pub fn warn(dir: &Path, exe: &Path) {
    for (what, p) in [("the sweep directory", dir), ("the capflow binary", exe)] {
        if let Some(why) = node_local(p) {
            eprintln!("warning: {what} {}: {why}; the compute nodes must see it (put it on a shared file system such as /home, /project or /scratch)", p.display());
        }
    }
    if let Some(flag) = machine_specific(BUILD_RUSTFLAGS) {
        eprintln!("warning: the capflow binary was built with -C {flag} (RUSTFLAGS): on compute nodes with another CPU it may stop with SIGILL; rebuild without it, or on a node of the partition");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn machine_specific_flags_are_found() {
        assert_eq!(machine_specific("-C target-cpu=native"), Some("target-cpu=native".into()));
        assert_eq!(machine_specific("-Ctarget-cpu=skylake -g"), Some("target-cpu=skylake".into()));
        assert_eq!(machine_specific("-C target-feature=+avx2,+fma"), Some("target-feature=+avx2,+fma".into()));
        assert_eq!(machine_specific("-C target-cpu=x86-64 -C debuginfo=1"), None);
        assert_eq!(machine_specific(""), None);
    }

    #[test]
    fn temporary_directories_are_node_local() {
        assert!(node_local(Path::new("/tmp/x/y")).unwrap().contains("/tmp"));
        assert!(node_local(Path::new("/dev/shm/sweep")).is_some());
    }
}
