//! DIR/sweep.csv: one row per point, from each point's `summary.json`, `series.csv` and
//! `exit.json`. Collecting reads only files and writes only sweep.csv (through a temporary
//! file and a rename), so it is idempotent: the same point directories give the same bytes.
//!
//! What the summary does not hold is derived from `series.csv`, whose columns are read by
//! name (L is the channel length, Hs the inlet half height or radius, V̄ the mean inlet speed;
//! `h_min_over_hs` = h_min/Hs, `u_cg_max_over_v` = u_cg_max/V̄, `inlet_half_height` = Hs):
//! - **second peak** (`dp_peak2_ratio`, `t_dp_peak2`): the highest ΔP/ΔPc after the global
//!   maximum (at the summary's `t_dp_max`) that rises at least `PEAK_PROMINENCE` (0.01 ΔPc)
//!   above the lowest value between the two; empty when ΔP only falls after its maximum.
//! - **film through the throat and after it** (`h_min_throat`, `h_min_after`): the smallest
//!   `h_min` while the capsule's rear is upstream of the throat (x_rear < L/2), and once it
//!   is past it (x_rear ≥ L/2), as in docs/results.md.
//! - **passage mean** (`dp_mean_passage_ratio`, `t_passage`, `passage_complete`): the
//!   time-weighted mean Σ (ΔP/ΔPc) Δt / Σ Δt over the steps during which the capsule overlaps
//!   the constricted half of the channel, where the wall is below its mean height
//!   (L/4 < x < 3L/4: x_front > L/4 and x_rear < 3L/4); `t_passage` is that time, and
//!   `passage_complete` says whether the rear left that half (x_rear ≥ 3L/4) before the run
//!   ended. This is the factor a pore-network model applies to a throat while a capsule
//!   passes. The shear box has none of these.

use super::point::{self, State};
use super::spec::{Point, Sweep};
use crate::case::Scene;
use crate::error::{Error, Result};
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

/// Minimum rise (in units of ΔPc) that makes a later maximum a second peak.
pub const PEAK_PROMINENCE: f64 = 0.01;

/// The columns after the axis columns, in order.
pub const COLUMNS: [&str; 29] = [
    "status", "exit", "reason", "mobility_f", "dp_peak_ratio", "t_dp_max", "dp_peak2_ratio", "t_dp_peak2",
    "dp_mean_passage_ratio", "t_passage", "passage_complete", "h_min", "h_min_over_hs", "h_min_throat",
    "h_min_after", "u_cg_max", "u_cg_max_over_v", "volume_change_max", "converged", "ended", "steps",
    "t_final", "wall_s", "ranks", "dp_c", "inlet_half_height", "runner", "extra_sets", "dir",
];

/// How many points are in each state.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct Counts {
    pub done: usize,
    pub failed: usize,
    pub pending: usize,
}

/// Write DIR/sweep.csv for `sweep`; returns the counts of done, failed and not-yet-run points.
pub fn write_csv(sweep: &Sweep, dir: &Path) -> Result<Counts> {
    let mut header = vec!["id".to_string()];
    header.extend(sweep.columns());
    header.extend(COLUMNS.iter().map(|s| s.to_string()));
    let mut text = csv_line(&header);
    let mut counts = Counts::default();
    for p in &sweep.points {
        let (row, state) = row(sweep, dir, p)?;
        match state {
            State::Done(_) => counts.done += 1,
            State::Failed(_) => counts.failed += 1,
            _ => counts.pending += 1,
        }
        text += &csv_line(&row);
    }
    let path = dir.join("sweep.csv");
    let tmp = dir.join("sweep.csv.tmp");
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, &path))
        .map_err(|e| Error::Input(format!("cannot write {}: {e}", path.display())))?;
    Ok(counts)
}

/// One CSV line, fields quoted where they hold a comma, a quote or a line break.
fn csv_line(fields: &[String]) -> String {
    let q: Vec<String> = fields
        .iter()
        .map(|f| {
            let f = f.replace(['\n', '\r'], " ");
            if f.contains([',', '"']) { format!("\"{}\"", f.replace('"', "\"\"")) } else { f }
        })
        .collect();
    q.join(",") + "\n"
}

/// A number as CSV text (shortest round-trip form, with an exponent below 1e-4); empty when
/// absent or not finite.
fn num(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() && x != 0.0 && (x.abs() < 1e-4 || x.abs() >= 1e15) => format!("{x:e}"),
        Some(x) if x.is_finite() => format!("{x}"),
        _ => String::new(),
    }
}

/// The row of one point and its state.
fn row(sweep: &Sweep, dir: &Path, p: &Point) -> Result<(Vec<String>, State)> {
    let pdir = point::dir(dir, &p.id);
    let state = point::state(&pdir);
    let mut cells: HashMap<&str, String> = HashMap::new();
    cells.insert("status", state.word().into());
    cells.insert("dir", format!("points/{}", p.id));
    if let Some(m) = state.marker() {
        cells.insert("exit", m.exit.to_string());
        cells.insert("reason", point::reason(&pdir, m));
        cells.insert("runner", m.runner.clone());
        cells.insert("extra_sets", m.sets.join(" "));
        cells.insert("wall_s", num(Some(m.wall_s)));
        cells.insert("ranks", m.ranks.to_string());
        let case = sweep.case(p)?;
        if let Some(s) = point::read_json(&pdir.join("summary.json")) {
            summary_cells(&s, &case, &mut cells);
        }
        if case.scene != Scene::ShearBox {
            if let Ok(text) = std::fs::read_to_string(pdir.join("series.csv")) {
                let t_peak = point::read_json(&pdir.join("summary.json")).and_then(|s| s["t_dp_max"].as_f64());
                series_cells(&series_metrics(&text, case.length, t_peak), &mut cells);
            }
        }
    }
    let mut row = vec![p.id.clone()];
    row.extend(p.values.iter().map(csv_value));
    row.extend(COLUMNS.iter().map(|c| cells.remove(c).unwrap_or_default()));
    Ok((row, state))
}

/// An axis value in the CSV: strings bare, numbers as TOML writes them.
fn csv_value(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => super::spec::literal(other),
    }
}

/// The columns that come from summary.json (null or absent keys stay empty).
fn summary_cells(s: &Value, case: &crate::case::Case, cells: &mut HashMap<&'static str, String>) {
    let f = |k: &str| s[k].as_f64();
    let ratio = |a: Option<f64>, b: f64| a.map(|a| a / b);
    cells.insert("mobility_f", num(f("mobility_f")));
    cells.insert("dp_c", num(f("dp_c")));
    cells.insert("dp_peak_ratio", num(f("dp_max").zip(f("dp_c")).map(|(m, c)| m / c)));
    cells.insert("t_dp_max", num(f("t_dp_max")));
    cells.insert("h_min", num(f("h_min")));
    cells.insert("h_min_over_hs", num(ratio(f("h_min"), case.half_height)));
    cells.insert("inlet_half_height", num(Some(case.half_height)));
    cells.insert("u_cg_max", num(f("u_cg_max")));
    cells.insert("u_cg_max_over_v", num(ratio(f("u_cg_max"), case.velocity_scale())));
    cells.insert("volume_change_max", num(f("volume_change_max")));
    cells.insert("converged", s["converged"].as_bool().map(|b| b.to_string()).unwrap_or_default());
    cells.insert("ended", s["ended"].as_str().unwrap_or("").to_string());
    cells.insert("steps", s["steps"].as_u64().map(|n| n.to_string()).unwrap_or_default());
    cells.insert("t_final", num(f("t_final")));
    if let Some(w) = f("wall_s") {
        cells.insert("wall_s", num(Some(w)));
    }
    if let Some(r) = s["ranks"].as_u64() {
        cells.insert("ranks", r.to_string());
    }
}

fn series_cells(m: &SeriesMetrics, cells: &mut HashMap<&'static str, String>) {
    cells.insert("dp_peak2_ratio", num(m.peak2.map(|p| p.1)));
    cells.insert("t_dp_peak2", num(m.peak2.map(|p| p.0)));
    cells.insert("dp_mean_passage_ratio", num(m.passage_mean));
    cells.insert("t_passage", num(m.passage_time));
    cells.insert("passage_complete", m.passage_complete.map(|b| b.to_string()).unwrap_or_default());
    cells.insert("h_min_throat", num(m.h_min_throat));
    cells.insert("h_min_after", num(m.h_min_after));
}

/// The quantities derived from a run's series (see the module documentation).
#[derive(Debug, Default, Clone, PartialEq)]
pub struct SeriesMetrics {
    /// (t, ΔP/ΔPc) of the second peak.
    pub peak2: Option<(f64, f64)>,
    pub passage_mean: Option<f64>,
    pub passage_time: Option<f64>,
    pub passage_complete: Option<bool>,
    pub h_min_throat: Option<f64>,
    pub h_min_after: Option<f64>,
}

/// series.csv parsed by column name; a row that does not parse (a line cut short) ends it.
struct Series {
    columns: HashMap<String, usize>,
    rows: Vec<Vec<f64>>,
}

impl Series {
    fn parse(text: &str) -> Series {
        let mut lines = text.lines();
        let columns: HashMap<String, usize> =
            lines.next().unwrap_or("").split(',').enumerate().map(|(i, c)| (c.trim().to_string(), i)).collect();
        let mut rows = Vec::new();
        for l in lines {
            let r: std::result::Result<Vec<f64>, _> = l.split(',').map(|x| x.trim().parse::<f64>()).collect();
            match r {
                Ok(r) if r.len() == columns.len() => rows.push(r),
                _ => break,
            }
        }
        Series { columns, rows }
    }

    /// A column by name (None when the series lacks it).
    fn col(&self, name: &str) -> Option<Vec<f64>> {
        let i = *self.columns.get(name)?;
        self.rows.iter().map(|r| r.get(i).copied()).collect()
    }
}

/// Derive the second peak, the throat films and the passage mean from series.csv text
/// (`length` = L; `t_peak` = the summary's t_dp_max, else the series' maximum).
pub fn series_metrics(text: &str, length: f64, t_peak: Option<f64>) -> SeriesMetrics {
    let s = Series::parse(text);
    let (Some(t), Some(r)) = (s.col("t"), s.col("dp_over_dpc")) else { return SeriesMetrics::default() };
    if t.is_empty() {
        return SeriesMetrics::default();
    }
    let dt = s.col("dt").unwrap_or_else(|| t.iter().enumerate().map(|(i, &x)| if i == 0 { x } else { x - t[i - 1] }).collect());
    let mut m = SeriesMetrics { peak2: second_peak(&t, &r, t_peak), ..Default::default() };
    let (Some(front), Some(rear)) = (s.col("x_front"), s.col("x_rear")) else { return m };
    if let Some(h) = s.col("h_min") {
        let min_where = |keep: &dyn Fn(f64) -> bool| -> Option<f64> {
            h.iter().zip(&rear).filter(|(_, &x)| keep(x)).map(|(&v, _)| v).reduce(f64::min)
        };
        m.h_min_throat = min_where(&|x| x < length / 2.0);
        m.h_min_after = min_where(&|x| x >= length / 2.0);
    }
    let (mut sum, mut time) = (0.0, 0.0);
    for i in 0..t.len() {
        if front[i] > length / 4.0 && rear[i] < 0.75 * length {
            sum += r[i] * dt[i];
            time += dt[i];
        }
    }
    if time > 0.0 {
        m.passage_mean = Some(sum / time);
        m.passage_time = Some(time);
    }
    m.passage_complete = Some(rear.iter().any(|&x| x >= 0.75 * length));
    m
}

/// (t, value) of the highest value after the peak at `t_peak` that rises at least
/// `PEAK_PROMINENCE` above the lowest value between them.
fn second_peak(t: &[f64], r: &[f64], t_peak: Option<f64>) -> Option<(f64, f64)> {
    let i0 = match t_peak {
        Some(tp) => t.iter().enumerate().min_by(|a, b| (a.1 - tp).abs().total_cmp(&(b.1 - tp).abs()))?.0,
        None => r.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?.0,
    };
    let mut low = f64::INFINITY;
    let mut best: Option<(f64, f64)> = None;
    for i in i0 + 1..r.len() {
        low = low.min(r[i]);
        if r[i] - low >= PEAK_PROMINENCE && best.is_none_or(|b| r[i] > b.1) {
            best = Some((t[i], r[i]));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic series: ΔP/ΔPc rises to 2 at t = 3, dips to 1.2 at t = 5, rises to 1.5 at
    /// t = 6, then falls; the capsule moves at 1 per unit time from x_rear = 0 (length 10,
    /// front 2 ahead of the rear); h_min = 1 + |x_rear − 5|.
    fn synthetic() -> String {
        let r = [1.0, 1.5, 1.8, 2.0, 1.6, 1.2, 1.5, 1.3, 1.1, 1.0, 1.0];
        let mut s = "step,t,dt,dp_over_dpc,x_front,x_rear,h_min,solve_s\n".to_string();
        for (i, v) in r.iter().enumerate() {
            let x = i as f64;
            s += &format!("{i},{x},1,{v},{},{x},{},0.1\n", x + 2.0, 1.0 + (x - 5.0).abs());
        }
        s + "11,11,1,1.0,13" // a line cut short by an interrupted run
    }

    #[test]
    fn second_peak_throat_films_and_passage_mean() {
        let m = series_metrics(&synthetic(), 10.0, Some(3.0));
        assert_eq!(m.peak2, Some((6.0, 1.5)));
        // rear < 5 at t = 0..4: film 6, 5, 4, 3, 2 → 2; rear ≥ 5 from t = 5: 1, 2, ... → 1.
        assert_eq!(m.h_min_throat, Some(2.0));
        assert_eq!(m.h_min_after, Some(1.0));
        // front > 2.5 and rear < 7.5: t = 1..7 (rear 1..7).
        let mean = (1.5 + 1.8 + 2.0 + 1.6 + 1.2 + 1.5 + 1.3) / 7.0;
        assert!((m.passage_mean.unwrap() - mean).abs() < 1e-15);
        assert_eq!(m.passage_time, Some(7.0));
        assert_eq!(m.passage_complete, Some(true));
    }

    #[test]
    fn no_second_peak_when_the_pressure_only_falls() {
        let text = "t,dp_over_dpc\n0,1\n1,2\n2,1.995\n3,1.5\n4,1.505\n5,1\n";
        assert_eq!(series_metrics(text, 10.0, None).peak2, None);
    }

    #[test]
    fn csv_quotes_what_needs_it() {
        let l = csv_line(&["a".into(), "b, c".into(), "say \"x\"".into(), "two\nlines".into()]);
        assert_eq!(l, "a,\"b, c\",\"say \"\"x\"\"\",two lines\n");
    }
}
