//! `checkpoint.h5`: what a run needs to continue (SPEC §5, `capflow run --restart DIR`).

use super::tracker::Tracker;
use crate::case::Case;
use crate::error::{Error, Result};
use crate::flow::FlowSolver;
use crate::ib::capsule::CapsuleStage;
use crate::mesh::DofLayout;
use crate::output::{Checkpoint, Summary};
use crate::petsc::Petsc;
use crate::stepper::{Clock, StepRecord};
use serde_json::{json, Value};
use std::path::Path;

/// What a checkpoint holds besides the fluid and the membrane.
pub struct RunState<'a> {
    pub case: &'a Case,
    pub tracker: &'a Tracker,
    pub summary: &'a Summary,
    pub rec: &'a StepRecord,
    pub clock: &'a Clock,
}

/// Write `checkpoint.h5` (atomically, by rank 0): the fluid state, the predictor's previous
/// state, the state of the kept Jacobian, the membrane with its reference state, the step,
/// time, Δt, the summary known at the start, the tracker and the resolved case. Its size does
/// not grow with the run (the shape history is rebuilt from `series.csv`). Collective.
pub fn write(petsc: &Petsc, out: &Path, layout: &DofLayout, solver: &FlowSolver, cap: Option<&CapsuleStage>, st: &RunState) -> Result<()> {
    let x = solver.x.gather_to_zero()?;
    let (x_prev, dt_prev) = solver.history();
    let xp = x_prev.gather_to_zero()?;
    let p = solver.problem();
    let xj = p.x_jac.gather_to_zero()?;
    let jac_valid = p.jacobian.valid && p.inv_dt.is_some();
    if let (Some(x), Some(xp), Some(xj)) = (x, xp, xj) {
        let mut arrays = vec![
            ("x".to_string(), layout.to_natural(&x)),
            ("x_prev".to_string(), layout.to_natural(&xp)),
            ("x_jac".to_string(), layout.to_natural(&xj)),
        ];
        let mut meta = json!({
            "version": 2,
            "step": st.rec.step,
            "t": st.rec.t,
            "dt": st.rec.dt,
            "dt_prev": dt_prev,
            "jacobian_valid": jac_valid,
            "inv_dt": p.inv_dt,
            "ranks": petsc.size(),
            "case": toml::to_string(&st.case.file).unwrap_or_default(),
            "summary": serde_json::to_value(st.summary).unwrap_or(Value::Null),
            "tracker": serde_json::to_value(st.tracker).unwrap_or(Value::Null),
            "clock": serde_json::to_value(st.clock).unwrap_or(Value::Null),
        });
        if let Some(c) = cap {
            let m = &c.membrane;
            arrays.push(("membrane_points".into(), m.points.iter().flat_map(|p| [p[0], p[1]]).collect()));
            arrays.push(("membrane_ref_length".into(), m.ref_length.clone()));
            arrays.push(("membrane_ref_radius".into(), m.ref_radius.clone()));
            if let Some(h) = &c.history {
                arrays.push(("membrane_history".into(), h.iter().flat_map(|p| [p[0], p[1]]).collect()));
            }
            meta["capsule_target"] = json!(c.target);
        }
        crate::output::write_checkpoint(&out.join("checkpoint.h5"), &Checkpoint { meta, arrays })?;
    }
    use mpi::traits::*;
    petsc.world().barrier();
    Ok(())
}

/// Restore the fluid and the Jacobian state of a checkpoint (any rank count).
pub fn restore_fluid(solver: &mut FlowSolver, layout: &DofLayout, c: &Checkpoint) -> Result<()> {
    let get = |name: &str| -> Result<Vec<f64>> {
        let a = c.array(name).ok_or_else(|| Error::Input(format!("--restart: checkpoint has no array {name:?}")))?;
        if a.len() != layout.n_global() {
            return Err(Error::Input(format!(
                "--restart: checkpoint array {name:?} has {} values, this mesh needs {} (was the mesh changed?)",
                a.len(),
                layout.n_global()
            )));
        }
        Ok(layout.owned_from_natural(a))
    };
    let x = get("x")?;
    let xp = get("x_prev")?;
    let xj = get("x_jac")?;
    let dt_prev = c.meta["dt_prev"].as_f64();
    let jac = match (c.meta["jacobian_valid"].as_bool(), c.meta["inv_dt"].as_f64()) {
        (Some(true), Some(inv)) => Some((&xj[..], inv)),
        _ => None,
    };
    solver.restore(&x, &xp, dt_prev, jac)
}

/// A JSON part of a checkpoint's metadata.
pub fn meta<T: serde::de::DeserializeOwned>(c: &Checkpoint, key: &str) -> Result<T> {
    serde_json::from_value(c.meta[key].clone())
        .map_err(|e| Error::Input(format!("--restart: checkpoint {key} unreadable: {e}")))
}
