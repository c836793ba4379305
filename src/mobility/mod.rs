//! `capflow mobility`: the mobility reduction f = ΔPc/ΔPmax of a capsule in a throat,
//! interpolated in the mobility map (`data/mobility_map.csv`, made from the parameter sweeps).
//!
//! The map is a tensor grid per (scene, law) in ā (radius ratio), α (preinflation), β
//! (constriction ratio) and Ca_s (capillary number); [`map`] reads it, [`grid`] arranges one
//! (scene, law) of it. A query (ā, α, β, Ca_s) is answered in two stages:
//!
//! 1. Along x = ln Ca_s, at each of the 2^k corners c of the (ā, α, β) cell that holds the
//!    query (k the number of axes on which the query is not on a node), the corner's column of
//!    nodes is interpolated by monotone PCHIP ([`pchip`], scipy's `PchipInterpolator` slopes):
//!    f_c(x). The column is the run of consecutive `ok` nodes that contains the two nodes
//!    bracketing the query (the whole column when every node is ok; a sealed or failed node
//!    further away ends the run, and the run's end slopes are the one-sided ones).
//! 2. Multilinear blending: f = Σ_c w_c f_c(x), w_c = Π_axes (1 − t) or t, t = (v − v_i)/(v_{i+1} − v_i).
//!
//! The same scheme gives the mean ΔP/ΔPc over the passage and h_min/h_s (PCHIP), and the error
//! estimate f_error, which is interpolated *linearly* in ln Ca_s (then multilinearly): an error
//! bar has no reason to follow a cubic. A quantity that a needed node lacks is reported as
//! unknown. At a node the answer is the node's value exactly; between two Ca_s nodes with
//! monotone data it is monotone in Ca_s.
//!
//! The query is refused (bad input, exit 2) outside [min, max] of any axis, off the single node
//! of a one-node axis, and when a node that it needs (the corners' bracketing Ca_s nodes) is
//! sealed, failed or missing from the grid. A query on an ok node needs no other node.

pub mod grid;
pub mod map;
pub mod pchip;

use crate::error::{Error, Result};
use grid::{Bracket, Grid};
use map::{Map, Row, Status};
use std::path::Path;

/// The map shipped with the source tree, read at run time.
pub const DEFAULT_MAP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/mobility_map.csv");

/// A point to interpolate at.
#[derive(Debug, Clone)]
pub struct Query {
    /// `channel`, `capillary` or the full scene name.
    pub scene: String,
    pub law: String,
    pub radius_ratio: f64,
    pub preinflation: f64,
    pub beta: f64,
    pub ca_s: f64,
}

impl Query {
    /// (ā, α, β, Ca_s).
    fn params(&self) -> [f64; 4] {
        [self.radius_ratio, self.preinflation, self.beta, self.ca_s]
    }
}

/// The interpolated quantities at a query.
#[derive(Debug, Clone)]
pub struct Answer {
    /// The query, its scene by its full name.
    pub query: Query,
    pub f: f64,
    pub f_error: Option<f64>,
    pub dp_mean_passage_ratio: Option<f64>,
    pub h_min_over_hs: Option<f64>,
}

/// Read the map at `path`, or the default map [`DEFAULT_MAP`] without one.
pub fn load(path: Option<&Path>) -> Result<Map> {
    let (p, flag) = match path {
        Some(p) => (p.to_path_buf(), format!("--map {}", p.display())),
        None => (Path::new(DEFAULT_MAP).to_path_buf(), format!("the default map {DEFAULT_MAP}")),
    };
    match std::fs::read_to_string(&p) {
        Ok(text) => map::parse(&text, &p.display().to_string()),
        Err(e) if path.is_none() && e.kind() == std::io::ErrorKind::NotFound => Err(Error::Input(format!(
            "{flag} does not exist (it is built from the parameter sweeps, README \"Mobility\"); pass --map FILE"
        ))),
        Err(e) => Err(Error::Input(format!("{flag}: {e}"))),
    }
}

/// The full scene name of `channel`, `capillary`, `constricted_channel`, `constricted_capillary`.
pub fn scene_name(s: &str) -> Option<&'static str> {
    match s {
        "channel" | "constricted_channel" => Some("constricted_channel"),
        "capillary" | "constricted_capillary" => Some("constricted_capillary"),
        _ => None,
    }
}

/// The grid of the query's (scene, law); an unknown scene or law, or a pair the map does not
/// have, is a bad-input error naming the flag and listing the map's pairs.
fn select<'a>(map: &'a Map, q: &Query) -> Result<Grid<'a>> {
    let (src, has) = (&map.source, map.pairs_text());
    let Some(scene) = scene_name(&q.scene) else {
        return Err(Error::Input(format!(
            "--scene {}: unknown scene; allowed channel, capillary (or constricted_channel, constricted_capillary); the map {src} has {has}",
            q.scene
        )));
    };
    if !map::LAWS.contains(&q.law.as_str()) {
        let allowed = map::LAWS.join(", ");
        return Err(Error::Input(format!("--law {}: unknown law; allowed {allowed}; the map {src} has {has}", q.law)));
    }
    let pairs = map.pairs();
    if !pairs.iter().any(|(s, _)| s == scene) {
        return Err(Error::Input(format!("--scene {}: the map {src} has no {scene}; it has {has}", q.scene)));
    }
    if !pairs.iter().any(|(s, l)| s == scene && *l == q.law) {
        return Err(Error::Input(format!("--law {}: the map {src} has no {scene}/{}; it has {has}", q.law, q.law)));
    }
    Grid::build(map, scene, &q.law)
}

/// Interpolate the map at `q` (see the module documentation).
pub fn interpolate(map: &Map, q: &Query) -> Result<Answer> {
    let grid = select(map, q)?;
    let v = q.params();
    let b: Vec<Bracket> = (0..4).map(|k| grid::locate(&grid, k, v[k])).collect::<Result<_>>()?;
    let corners = corners(&b[..3]);
    let ca_needed: Vec<usize> = b[3].weights().iter().map(|&(j, _)| j).collect();
    for (c, _) in &corners {
        for &j in &ca_needed {
            check_node(&grid, [c[0], c[1], c[2], j], q)?;
        }
    }
    let x: Vec<f64> = grid.axes[3].iter().map(|c| c.ln()).collect();
    let along = |get: fn(&Row) -> Option<f64>, cubic: bool| {
        blend(&corners, |c| along_ca(&column(&grid, c, get), &x, b[3], q.ca_s.ln(), cubic))
    };
    let f = along(|r| r.f, true).expect("every needed node is ok and has f");
    let mut query = q.clone();
    query.scene = grid.scene.clone();
    Ok(Answer {
        query,
        f,
        f_error: along(|r| r.f_error, false),
        dp_mean_passage_ratio: along(|r| r.dp_mean_passage_ratio, true),
        h_min_over_hs: along(|r| r.h_min_over_hs, true),
    })
}

/// The corners of the (ā, α, β) cell with their multilinear weights Π (1 − t) or t.
fn corners(b: &[Bracket]) -> Vec<([usize; 3], f64)> {
    let mut out = vec![([0usize; 3], 1.0)];
    for (k, bk) in b.iter().enumerate() {
        let mut next = Vec::new();
        for (c, w) in &out {
            for (i, wi) in bk.weights() {
                let mut c2 = *c;
                c2[k] = i;
                next.push((c2, w * wi));
            }
        }
        out = next;
    }
    out
}

/// A needed node must exist and be ok; else a bad-input error naming it and its status.
fn check_node(grid: &Grid, idx: [usize; 4], q: &Query) -> Result<()> {
    let at = format!(
        "ā = {}, α = {}, β = {}, Ca_s = {} ({}, {})",
        q.radius_ratio, q.preinflation, q.beta, q.ca_s, grid.scene, grid.law
    );
    match grid.node(idx) {
        None => Err(Error::Input(format!(
            "cannot interpolate at {at}: the map has no node {} (a hole in its grid); f is not defined there",
            grid.describe(idx)
        ))),
        Some(r) if r.status != Status::Ok => {
            let why = if r.diagnosis.is_empty() { String::new() } else { format!(": {}", r.diagnosis) };
            Err(Error::Input(format!(
                "cannot interpolate at {at}: the map's node {} (line {}) is {}{why}; f is not defined there",
                grid.describe(idx),
                r.line,
                r.status.name()
            )))
        }
        Some(_) => Ok(()),
    }
}

/// The values of `get` along Ca_s at corner `c`: `None` where the node is missing, not ok, or
/// lacks the value.
fn column(grid: &Grid, c: [usize; 3], get: fn(&Row) -> Option<f64>) -> Vec<Option<f64>> {
    (0..grid.axes[3].len())
        .map(|j| grid.node([c[0], c[1], c[2], j]).filter(|r| r.status == Status::Ok).and_then(get))
        .collect()
}

/// Interpolate a column `y` on the nodes `x` (= ln Ca_s) at `t` in bracket `b`: the node value
/// on a node; between nodes PCHIP (`cubic`) or linear over the run of consecutive known values
/// that holds both bracketing nodes; `None` if either is unknown.
fn along_ca(y: &[Option<f64>], x: &[f64], b: Bracket, t: f64, cubic: bool) -> Option<f64> {
    let j = match b {
        Bracket::Node(j) => return y[j],
        Bracket::Cell(j, _) => j,
    };
    y[j]?;
    y[j + 1]?;
    let start = (0..=j).rev().take_while(|&i| y[i].is_some()).last().unwrap_or(j);
    let end = (j + 1..y.len()).take_while(|&i| y[i].is_some()).last().unwrap_or(j + 1);
    let ys: Vec<f64> = y[start..=end].iter().map(|v| v.unwrap()).collect();
    let xs = &x[start..=end];
    Some(if cubic { pchip::Pchip::new(xs, &ys).eval(t) } else { pchip::linear(xs, &ys, t) })
}

/// Σ_c w_c v(c) over the corners; `None` if any corner's value is unknown.
fn blend(corners: &[([usize; 3], f64)], v: impl Fn([usize; 3]) -> Option<f64>) -> Option<f64> {
    corners.iter().map(|(c, w)| v(*c).map(|x| w * x)).sum()
}

/// `v` to two significant digits (0.0021, 0.012, 1.5, 23).
fn two_digits(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (1 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}

impl Answer {
    /// `f = 0.62719 ± 0.0021 (constricted_capillary, hooke, ā = 1.63, α = 0.1, β = 0.43,
    /// Ca_s = 0.06; mean ΔP/ΔPc over the passage 1.21)`.
    pub fn line(&self) -> String {
        let q = &self.query;
        let err = match self.f_error {
            Some(e) => format!(" ± {}", two_digits(e)),
            None => ", no error estimate".into(),
        };
        let dp = match self.dp_mean_passage_ratio {
            Some(d) => format!("; mean ΔP/ΔPc over the passage {d:.2}"),
            None => String::new(),
        };
        format!(
            "f = {:.5}{err} ({}, {}, ā = {}, α = {}, β = {}, Ca_s = {}{dp})",
            self.f, q.scene, q.law, q.radius_ratio, q.preinflation, q.beta, q.ca_s
        )
    }

    /// `{"f", "f_error", "dp_mean_passage_ratio", "h_min_over_hs", "query": {...}}` (unknown
    /// values `null`).
    pub fn to_json(&self) -> serde_json::Value {
        let q = &self.query;
        serde_json::json!({
            "f": self.f,
            "f_error": self.f_error,
            "dp_mean_passage_ratio": self.dp_mean_passage_ratio,
            "h_min_over_hs": self.h_min_over_hs,
            "query": {
                "scene": q.scene, "law": q.law, "radius_ratio": q.radius_ratio,
                "preinflation": q.preinflation, "beta": q.beta, "ca_s": q.ca_s,
            },
        })
    }
}

/// `capflow mobility`: load the map (`--map`, else the default), interpolate, and return the
/// line to print (the JSON object with `json`).
pub fn command(map_path: Option<&Path>, q: &Query, json: bool) -> Result<String> {
    let map = load(map_path)?;
    let a = interpolate(&map, q)?;
    Ok(if json { a.to_json().to_string() } else { a.line() })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One capillary column (ā = 1.63, α = 0.1, β = 0.43) with the given Ca_s nodes and rows
    /// `status,f`.
    fn column_map(nodes: &[(f64, &str)]) -> Map {
        let mut s = String::from("scene,law,radius_ratio,preinflation,beta,ca_s,status,f,diagnosis\n");
        for (ca, rest) in nodes {
            s += &format!("constricted_capillary,hooke,1.63,0.1,0.43,{ca},{rest},why\n");
        }
        map::parse(&s, "t.csv").unwrap()
    }

    fn at(ca_s: f64) -> Query {
        Query { scene: "capillary".into(), law: "hooke".into(), radius_ratio: 1.63, preinflation: 0.1, beta: 0.43, ca_s }
    }

    #[test]
    fn interpolation_is_pchip_in_ln_ca_s_over_the_ok_run() {
        let nodes = [(0.005, "sealed,"), (0.01, "ok,0.5"), (0.03, "ok,0.6"), (0.1, "ok,0.8"), (0.3, "ok,0.85")];
        let m = column_map(&nodes);
        let x: Vec<f64> = [0.01f64, 0.03, 0.1, 0.3].iter().map(|c| c.ln()).collect();
        let p = pchip::Pchip::new(&x, &[0.5, 0.6, 0.8, 0.85]);
        for ca in [0.012, 0.02, 0.05, 0.2, 0.29] {
            let a = interpolate(&m, &at(ca)).unwrap();
            assert!((a.f - p.eval(ca.ln())).abs() < 1e-15, "{ca}: {} vs {}", a.f, p.eval(ca.ln()));
            assert_eq!(a.f_error, None);
        }
        assert_eq!(interpolate(&m, &at(0.01)).unwrap().f, 0.5);
        let e = interpolate(&m, &at(0.007)).unwrap_err().to_string();
        assert!(e.contains("Ca_s = 0.005 (line 2) is sealed: why"), "{e}");
    }

    #[test]
    fn a_failed_node_splits_the_column() {
        let nodes = [(0.01, "ok,0.5"), (0.03, "ok,0.6"), (0.1, "failed,"), (0.3, "ok,0.85"), (1.0, "ok,0.9")];
        let m = column_map(&nodes);
        // between 0.3 and 1 only those two nodes are ok: the straight line in ln Ca_s
        let t = (0.5f64.ln() - 0.3f64.ln()) / (1.0f64.ln() - 0.3f64.ln());
        let a = interpolate(&m, &at(0.5)).unwrap();
        assert!((a.f - (0.85 + t * 0.05)).abs() < 1e-15, "{}", a.f);
        let e = interpolate(&m, &at(0.05)).unwrap_err().to_string();
        assert!(e.contains("Ca_s = 0.1 (line 4) is failed"), "{e}");
    }

    #[test]
    fn duplicate_nodes_are_refused() {
        let m = column_map(&[(0.01, "ok,0.5"), (0.01, "ok,0.6")]);
        let e = interpolate(&m, &at(0.01)).unwrap_err().to_string();
        assert!(e.contains("line 3 repeats the node of line 2"), "{e}");
    }

    #[test]
    fn two_significant_digits() {
        assert_eq!(two_digits(0.0021), "0.0021");
        assert_eq!(two_digits(0.012), "0.012");
        assert_eq!(two_digits(1.5), "1.5");
        assert_eq!(two_digits(23.4), "23");
    }
}
