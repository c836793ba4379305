//! The tensor grid of one (scene, law) of the map: the distinct values of ā, α, β and Ca_s,
//! and the row at each node (if any), and where a query lies on each axis.

use super::map::{Map, Row};
use crate::error::{Error, Result};

/// Relative tolerance within which two parameter values are the same node (and a query lies
/// on a node).
pub const REL_TOL: f64 = 1e-9;

/// One interpolation axis: its command-line flag and its symbol.
#[derive(Debug, Clone, Copy)]
pub struct Axis {
    pub flag: &'static str,
    pub symbol: &'static str,
}

/// ā, α, β, Ca_s, in the order of [`Row::params`].
pub const AXES: [Axis; 4] = [
    Axis { flag: "--radius-ratio", symbol: "ā" },
    Axis { flag: "--preinflation", symbol: "α" },
    Axis { flag: "--beta", symbol: "β" },
    Axis { flag: "--ca-s", symbol: "Ca_s" },
];

/// Whether `a` and `b` are one node: |a − b| ≤ 1e-9 max(|a|, |b|) (or both within 1e-15 of 0).
pub fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= REL_TOL * a.abs().max(b.abs()) || (a - b).abs() <= 1e-15
}

/// The grid of one (scene, law).
pub struct Grid<'a> {
    pub scene: String,
    pub law: String,
    /// The sorted distinct node values of ā, α, β, Ca_s.
    pub axes: [Vec<f64>; 4],
    /// The row at each node, flat with Ca_s fastest (`None`: a hole in the grid).
    slots: Vec<Option<&'a Row>>,
}

impl<'a> Grid<'a> {
    /// The grid of the map's rows of `scene` and `law` (at least one row); two rows on one node
    /// are an error naming both lines.
    pub fn build(map: &'a Map, scene: &str, law: &str) -> Result<Grid<'a>> {
        let rows: Vec<&Row> = map.rows.iter().filter(|r| r.scene == scene && r.law == law).collect();
        let axes: [Vec<f64>; 4] = std::array::from_fn(|k| distinct(rows.iter().map(|r| r.params[k]).collect()));
        let size = axes.iter().map(Vec::len).product();
        let mut grid = Grid { scene: scene.into(), law: law.into(), axes, slots: vec![None; size] };
        for r in rows {
            let idx: [usize; 4] = std::array::from_fn(|k| grid.axes[k].iter().position(|&v| same(v, r.params[k])).unwrap());
            let slot = grid.flat(idx);
            if let Some(prev) = grid.slots[slot] {
                return Err(Error::Input(format!(
                    "{}: line {} repeats the node of line {} ({})",
                    map.source,
                    r.line,
                    prev.line,
                    grid.describe(idx)
                )));
            }
            grid.slots[slot] = Some(r);
        }
        Ok(grid)
    }

    fn flat(&self, idx: [usize; 4]) -> usize {
        idx.iter().zip(&self.axes).fold(0, |acc, (&i, ax)| acc * ax.len() + i)
    }

    /// The row at node `idx` (indices into [`Grid::axes`]), `None` for a hole.
    pub fn node(&self, idx: [usize; 4]) -> Option<&'a Row> {
        self.slots[self.flat(idx)]
    }

    /// `ā = 2.33, α = 0.1, β = 0.3, Ca_s = 0.005`.
    pub fn describe(&self, idx: [usize; 4]) -> String {
        let parts: Vec<String> = (0..4).map(|k| format!("{} = {}", AXES[k].symbol, self.axes[k][idx[k]])).collect();
        parts.join(", ")
    }
}

/// Sort and merge values that are one node (see [`same`]).
fn distinct(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v.dedup_by(|b, a| same(*a, *b));
    v
}

/// Where a query value lies on one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bracket {
    /// On node i (within [`REL_TOL`]).
    Node(usize),
    /// Between nodes i and i + 1; the weight of node i + 1, (v − x_i)/(x_{i+1} − x_i).
    Cell(usize, f64),
}

impl Bracket {
    /// The node indices with their multilinear weights: one node (weight 1) or two.
    pub fn weights(self) -> Vec<(usize, f64)> {
        match self {
            Bracket::Node(i) => vec![(i, 1.0)],
            Bracket::Cell(i, w) => vec![(i, 1.0 - w), (i + 1, w)],
        }
    }
}

/// Locate `v` on the nodes of axis `k` of `grid`: outside [min, max], or off the one node of a
/// single-node axis, is a bad-input error naming the flag, the value and what is allowed.
pub fn locate(grid: &Grid, k: usize, v: f64) -> Result<Bracket> {
    let (nodes, axis) = (&grid.axes[k], AXES[k]);
    let pair = format!("{}, {}", grid.scene, grid.law);
    if !v.is_finite() {
        return Err(Error::Input(format!("{} {v}: must be a finite number", axis.flag)));
    }
    if let Some(i) = nodes.iter().position(|&x| same(x, v)) {
        return Ok(Bracket::Node(i));
    }
    let (lo, hi) = (nodes[0], nodes[nodes.len() - 1]);
    if nodes.len() == 1 {
        return Err(Error::Input(format!(
            "{} {v}: the map ({pair}) has only {} = {lo}: allowed exactly {lo}",
            axis.flag, axis.symbol
        )));
    }
    if v < lo || v > hi {
        return Err(Error::Input(format!(
            "{} {v}: {} outside the map ({pair}): allowed [{lo}, {hi}]",
            axis.flag, axis.symbol
        )));
    }
    let i = nodes.partition_point(|&x| x <= v) - 1;
    Ok(Bracket::Cell(i, (v - nodes[i]) / (nodes[i + 1] - nodes[i])))
}
