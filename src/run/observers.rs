//! The outputs of a transient run as observers of the step: the series row, field snapshots,
//! checkpoints and the progress line each look at the finished step and write what they own.

use super::checkpoint::{self, RunState};
use super::tracker::Tracker;
use crate::case::{Case, Scene};
use crate::error::Result;
use crate::flow::post::NodalFields;
use crate::flow::FlowSolver;
use crate::ib::capsule::CapsuleStage;
use crate::membrane::{Membrane, Topology};
use crate::mesh::{DofLayout, StructuredMesh};
use crate::output::{FieldMesh, FieldWriter, Polyline, SeriesRow, SeriesWriter, Summary};
use crate::petsc::Petsc;
use crate::stepper::{Clock, StepRecord};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A finished step as the observers see it.
pub struct StepView<'a> {
    pub solver: &'a FlowSolver,
    pub capsule: Option<&'a CapsuleStage>,
    pub rec: &'a StepRecord,
    pub clock: &'a Clock,
    pub row: &'a SeriesRow,
    pub tracker: &'a Tracker,
    pub summary: &'a Summary,
    /// The last step of the run (t_end reached).
    pub last: bool,
}

/// Something that looks at every finished step.
pub trait StepObserver {
    fn observe(&mut self, petsc: &Petsc, v: &StepView) -> Result<()>;
}

/// `series.csv` (rank 0).
pub struct Series(pub Option<SeriesWriter>);

impl Series {
    /// A new `series.csv`, or (`resume_step` = Some(k)) the existing one without the rows
    /// after step k.
    pub fn open(petsc: &Petsc, out: &Path, resume_step: Option<usize>) -> Result<Series> {
        if petsc.rank() != 0 {
            return Ok(Series(None));
        }
        let path = out.join("series.csv");
        Ok(Series(Some(match resume_step {
            None => SeriesWriter::create(&path, SeriesRow::COLUMNS)?,
            Some(k) => SeriesWriter::resume(&path, SeriesRow::COLUMNS, k as f64)?,
        })))
    }

    pub fn write(&mut self, row: &SeriesRow) -> Result<()> {
        if let Some(w) = self.0.as_mut() {
            w.write_row(&row.values())?;
        }
        Ok(())
    }
}

impl StepObserver for Series {
    fn observe(&mut self, _: &Petsc, v: &StepView) -> Result<()> {
        self.write(v.row)
    }
}

/// Snapshot writer on rank 0 (None elsewhere), every `every` steps and at the last.
pub struct Fields {
    writer: Option<FieldWriter>,
    mesh: StructuredMesh,
    every: usize,
    /// The time of the last snapshot, known on every rank (the writes are collective).
    last_t: f64,
}

impl Fields {
    /// A new `fields.h5`, or (`resume_at` = Some(t)) the existing one with the snapshots
    /// after t removed.
    pub fn create(petsc: &Petsc, out: &Path, mesh: &StructuredMesh, every: usize, resume_at: Option<f64>) -> Result<Fields> {
        let mut f = Fields { writer: None, mesh: mesh.clone(), every, last_t: resume_at.unwrap_or(f64::NEG_INFINITY) };
        if petsc.rank() == 0 {
            let fm = FieldMesh { nodes: mesh.nodes.clone(), cells: mesh.sub_quads() };
            f.writer = Some(match resume_at {
                None => FieldWriter::create(out, &fm)?,
                Some(t) => FieldWriter::resume(out, &fm, t)?,
            });
        }
        Ok(f)
    }

    /// Gather the state to rank 0 and append a snapshot with the membrane (T1, T2 on it).
    /// Collective.
    pub fn write(&mut self, solver: &FlowSolver, capsule: Option<&CapsuleStage>, t: f64) -> Result<()> {
        let global = solver.x.gather_to_zero()?;
        if let (Some(w), Some(x)) = (self.writer.as_mut(), global) {
            let f = NodalFields::from_global(&self.mesh, &solver.problem().layout, &x);
            let (pts, t1, t2) = match capsule {
                Some(c) => {
                    let t = c.t1_t2();
                    let seg = |k: usize| t.iter().map(|v| if k == 0 { v.0 } else { v.1 }).collect::<Vec<_>>();
                    (c.membrane.points.clone(), point_values(&c.membrane, &seg(0)), point_values(&c.membrane, &seg(1)))
                }
                None => (Vec::new(), Vec::new(), Vec::new()),
            };
            let poly = capsule.map(|c| Polyline {
                points: &pts,
                closed: c.membrane.topology == Topology::Closed,
                point_data: vec![("T1", &t1[..]), ("T2", &t2[..])],
            });
            w.write_snapshot(t, &f.velocity, &f.node_pressure, &f.cell_pressure, poly.as_ref())?;
        }
        self.last_t = t;
        Ok(())
    }

    /// Whether the last snapshot is at time t or later (a run ending on a step that was
    /// just written, e.g. a spent step budget, must not write it twice).
    pub fn holds(&self, t: f64) -> bool {
        self.last_t >= t
    }
}

impl StepObserver for Fields {
    fn observe(&mut self, _: &Petsc, v: &StepView) -> Result<()> {
        if v.rec.step % self.every == 0 || v.last {
            self.write(v.solver, v.capsule, v.rec.t)?;
        }
        Ok(())
    }
}

/// Segment values averaged to the points (end points take their one segment).
fn point_values(m: &Membrane, seg: &[f64]) -> Vec<f64> {
    let n = m.n_points();
    let mut v = vec![0.0; n];
    let mut w = vec![0.0; n];
    for (e, s) in seg.iter().enumerate().take(m.n_segments()) {
        let (a, b) = m.segment(e);
        v[a] += s;
        v[b] += s;
        w[a] += 1.0;
        w[b] += 1.0;
    }
    v.iter().zip(&w).map(|(a, b)| if *b > 0.0 { a / b } else { 0.0 }).collect()
}

/// `checkpoint.h5` every `every` steps (0: never), not at the last step.
pub struct Checkpoints<'a> {
    pub out: PathBuf,
    pub every: usize,
    pub case: &'a Case,
    pub layout: DofLayout,
}

impl StepObserver for Checkpoints<'_> {
    fn observe(&mut self, petsc: &Petsc, v: &StepView) -> Result<()> {
        if self.every == 0 || v.rec.step % self.every != 0 || v.last {
            return Ok(());
        }
        let st = RunState { case: self.case, tracker: v.tracker, summary: v.summary, rec: v.rec, clock: v.clock };
        checkpoint::write(petsc, &self.out, &self.layout, v.solver, v.capsule, &st)
    }
}

/// The progress line on rank 0, every `every` steps and at the last, with the time per step
/// and the ETA.
pub struct Progress {
    pub every: usize,
    pub steps: usize,
    pub t_end: f64,
    pub scene: Scene,
    pub start_step: usize,
    pub start_t: f64,
    pub clock: Instant,
}

impl StepObserver for Progress {
    fn observe(&mut self, petsc: &Petsc, v: &StepView) -> Result<()> {
        if petsc.rank() != 0 || !(v.rec.step % self.every == 0 || v.last) {
            return Ok(());
        }
        let el = self.clock.elapsed().as_secs_f64();
        let done = (v.rec.step - self.start_step).max(1);
        let eta = el / (v.rec.t - self.start_t).max(1e-300) * (self.t_end - v.rec.t);
        let r = v.row;
        // the shear box has no pressure drop: its progress is the deformation
        let state = match self.scene {
            Scene::ShearBox => format!("D_xy = {:.5}  θ = {:.4} rad", r.d_xy, r.theta),
            _ => format!("ΔP = {:.6e} Pa  ΔP/ΔPc = {:.5}", r.dp, r.dp_over_dpc),
        };
        let capsule = match v.capsule {
            Some(c) => format!("  x_cg = {:.4e} m  ΔV/V = {:+.2e}  points {}", r.x_cg, r.volume_change, c.membrane.n_points()),
            None => String::new(),
        };
        println!(
            "step {:>7}/{}  t = {:.4e} s  {state}  newton {}  jac {}{capsule}  {:.1} ms/step  ETA {:.0} s",
            v.rec.step,
            self.steps,
            v.rec.t,
            v.rec.newton_its,
            v.rec.jacobian_assemblies,
            1e3 * el / done as f64,
            eta
        );
        Ok(())
    }
}
