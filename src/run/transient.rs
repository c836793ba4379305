//! The transient phase of a run: the initial state, the time loop with its observers, and the
//! end of the run (the pressure jump, the tracker's summary keys, the failed state).

use super::capsule::{build_capsule, capsule_summary, restore_capsule};
use super::checkpoint::{self, meta};
use super::observers::{Checkpoints, Fields, Progress, Series, StepObserver, StepView};
use super::tracker::Tracker;
use super::{post_capsule, Setup};
use crate::case::{Case, Scene};
use crate::error::{Error, Result};
use crate::flow::post;
use crate::ib::capsule::CapsuleStage;
use crate::output::{Checkpoint, SeriesRow, Summary};
use crate::petsc::Petsc;
use crate::stepper::{self, Clock, PhaseTimes, TimeControl};
use std::path::Path;
use std::time::Instant;

/// The time axis of a case.
fn time_control(case: &Case) -> TimeControl {
    let (dt, t_end) = case.time.unwrap_or((0.0, 0.0));
    let steps = case.steps();
    TimeControl {
        dt,
        t_end: if case.adaptive() { t_end } else { steps as f64 * dt },
        steps,
        adaptive: case.adaptive(),
        regrow_after: case.numerics.regrow_after,
        dt_min: dt * case.numerics.dt_min_fraction,
        viscosity: case.viscosity,
        error: case.error_control,
        max_steps: case.max_steps,
        max_wall: case.max_wall,
        semi_implicit_reach: case.numerics.semi_implicit_reach,
        reject_displacement: case.numerics.reject_displacement,
        passage_end_x: (case.end_after_passage && case.scene != Scene::ShearBox).then_some(0.75 * case.length),
    }
}

/// The state a transient run starts from: fresh, or a checkpoint's.
struct Initial {
    capsule: Option<CapsuleStage>,
    tracker: Tracker,
    clock: Clock,
}

/// A fresh start: the fluid at rest or in its steady single-phase state, the capsule at t = 0,
/// its summary keys, the start-up time of ΔPmax, the first snapshot.
fn fresh_start(petsc: &Petsc, case: &Case, s: &mut Setup, summary: &mut Summary, ctl: &TimeControl, fields: &mut Fields) -> Result<Initial> {
    // the shear box has no pressure drop: its ΔPc is round-off, and f undefined
    let dp_c = if case.scene == Scene::ShearBox { 0.0 } else { summary.dp_c.unwrap_or(0.0) };
    let mut tracker = Tracker::new(dp_c);
    let capsule = build_capsule(case);
    if let Some(c) = capsule.as_ref() {
        let est = c.stability_limit(case.viscosity);
        summary.dt_stability_estimate = Some(est);
        if petsc.rank() == 0 && ctl.dt > est && !c.semi_implicit {
            eprintln!(
                "warning: Δt = {:e} s exceeds the explicit-coupling estimate {est:.3e} s (c μ Δs / Σ stiffness, Δs the shortest membrane segment); the membrane may oscillate or leave the fluid: lower time.dt, set time.adaptive = true or time.membrane_update = \"semi-implicit\"",
                ctl.dt
            );
        }
    }
    summary.start = Some(if case.start_from_rest() { "rest" } else { "steady" }.into());
    if case.start_from_rest() {
        tracker.t_startup = match capsule {
            Some(_) => super::reference::startup_time(petsc, case, s, dp_c, ctl)?,
            None => 0.0,
        };
        s.solver.reset_to_rest()?;
    } else {
        s.solver.reset_history();
    }
    summary.t_startup = Some(tracker.t_startup);
    if let Some(c) = capsule.as_ref() {
        tracker.start(c);
        capsule_summary(case, c, summary);
    }
    fields.write(&s.solver, capsule.as_ref(), 0.0)?;
    Ok(Initial { capsule, tracker, clock: Clock::start_for(ctl) })
}

/// A restart: the fluid, the capsule, the tracker (its shape history from `series.csv`) and
/// the clock of a checkpoint.
fn restart(case: &Case, s: &mut Setup, out: &Path, c: &Checkpoint) -> Result<Initial> {
    let layout = s.solver.problem().layout.clone();
    checkpoint::restore_fluid(&mut s.solver, &layout, c)?;
    let mut tracker: Tracker = meta(c, "tracker")?;
    tracker.rebuild_history(super::read_shape_history(&out.join("series.csv"), c.meta["step"].as_u64().unwrap_or(0)));
    Ok(Initial { capsule: restore_capsule(case, c)?, tracker, clock: meta(c, "clock")? })
}

/// The transient phase: time loop from the initial state to t_end (or the capsule at the
/// outlet, or a failure), the series, fields, checkpoints and progress written as it goes.
pub fn run(petsc: &Petsc, case: &Case, out: &Path, s: &mut Setup, summary: &mut Summary, ckpt: Option<&Checkpoint>, outputs: &mut Outputs) -> Result<()> {
    let ctl = time_control(case);
    let resume = ckpt.map(resume_point);
    let Outputs { series, fields } = outputs;
    let mut init = match ckpt {
        Some(c) => restart(case, s, out, c)?,
        None => fresh_start(petsc, case, s, summary, &ctl, fields)?,
    };
    let (start_step, start_t) = resume.unwrap_or((0, 0.0));
    let mut checkpoints = Checkpoints { out: out.to_path_buf(), every: case.checkpoint_every, case, layout: s.solver.problem().layout.clone() };
    let mut progress = Progress {
        every: case.progress_every.unwrap_or((ctl.steps / 20).max(1)),
        steps: ctl.steps,
        t_end: ctl.t_end,
        scene: case.scene,
        start_step,
        start_t,
        clock: Instant::now(),
    };
    let mut times = PhaseTimes::default();
    let ending = {
        let mut observers: [&mut dyn StepObserver; 4] = [series, fields, &mut checkpoints, &mut progress];
        let tracker = &mut init.tracker;
        let summary_now = summary.clone();
        let mesh = s.mesh.clone();
        let bc = (s.bc.inlet.clone(), s.bc.outlet.clone());
        let static_capsule = case.capsule.is_some() && case.speed == 0.0;
        stepper::run_transient(petsc.world(), &mesh, &mut s.solver, init.capsule.as_mut(), &ctl, init.clock, &mut times, |solver, field, cap, rec, clock| {
            let p = solver.problem();
            let dp = post::section_pressure(petsc.world(), p, &mesh, &bc.0, field);
            let p_out = post::section_pressure(petsc.world(), p, &mesh, &bc.1, field);
            if !dp.is_finite() {
                return Err(Error::Solve("ΔP is not finite".into()));
            }
            let speed = if static_capsule { super::max_speed(petsc, solver)? } else { 0.0 };
            let row: SeriesRow = tracker.record(rec, dp, p_out, cap, speed, case);
            tracker.dt_ceiling = clock.ceiling;
            tracker.dt_min_used = clock.dt_min_used;
            let view = StepView { solver, capsule: cap, rec, clock, row: &row, tracker: &*tracker, summary: &summary_now, last: rec.t >= ctl.t_end * (1.0 - 1e-12) };
            observers.iter_mut().try_for_each(|o| o.observe(petsc, &view))?;
            // the quantity the error control follows: ΔP/ΔPc, or the deformation of the shear box
            Ok(if case.scene == Scene::ShearBox { row.d_xy } else { row.dp_over_dpc })
        })
    };
    finish(petsc, case, s, summary, &init, &times, &ctl, ending, fields)
}

/// The step and time a checkpoint continues from.
fn resume_point(c: &Checkpoint) -> (usize, f64) {
    (c.meta["step"].as_u64().unwrap_or(0) as usize, c.meta["t"].as_f64().unwrap_or(0.0))
}

/// `series.csv` and the field files of a run, opened before anything is solved (a run that
/// fails in its first solve still leaves them), resumed at a checkpoint's step and time.
pub struct Outputs {
    pub series: Series,
    pub fields: Fields,
}

impl Outputs {
    pub fn open(petsc: &Petsc, case: &Case, out: &Path, s: &Setup, ckpt: Option<&Checkpoint>) -> Result<Outputs> {
        let resume = ckpt.map(resume_point);
        Ok(Outputs {
            series: Series::open(petsc, out, resume.map(|r| r.0))?,
            fields: Fields::create(petsc, out, &s.mesh, case.fields_every, resume.map(|r| r.1))?,
        })
    }
}

/// The end of the transient phase: steps, how it ended, the pressure jump, the tracker's keys;
/// a failure is written as the failed state (its attempted time) and returned.
#[allow(clippy::too_many_arguments)]
fn finish(petsc: &Petsc, case: &Case, s: &mut Setup, summary: &mut Summary, init: &Initial, times: &PhaseTimes, ctl: &TimeControl, ending: stepper::Ending, fields: &mut Fields) -> Result<()> {
    let tr = &init.tracker;
    summary.steps = Some(tr.steps);
    summary.t_final = Some(tr.t_last);
    if ending.failure.is_none() && init.capsule.is_some() {
        let early = tr.t_last < ctl.t_end - 0.5 * ctl.dt;
        let passed = init.capsule.as_ref().zip(ctl.passage_end_x).is_some_and(|(c, x)| c.metrics().rear_x >= x);
        summary.ended = Some(match (early, passed) {
            (false, _) => "t_end",
            (true, true) => "capsule passed the constriction",
            (true, false) => "capsule reached the outlet",
        }.into());
    }
    if let Some(c) = init.capsule.as_ref() {
        summary.pressure_jump = Some(post_capsule::pressure_jump(petsc, s, c, case)?);
        if case.speed == 0.0 {
            summary.spurious_speed_max = Some(tr.spurious);
        }
        tr.fill_capsule(summary, c, case);
    }
    tr.fill_pressure(summary);
    super::phase_costs(summary, &s.solver, times);
    if let Some((e, dt)) = ending.failure {
        let t_failed = ending.clock.t + dt;
        summary.diagnosis = tr.sealed(case);
        // dt = 0: no step was attempted (the step budget), the state is the last finished step
        let state = if dt > 0.0 { "the failed attempt" } else { "the last finished step" };
        summary.failure = Some(format!("{e} (the last snapshot in fields.xdmf, at t = {t_failed:.6e} s, is {state})"));
        summary.failed_state_t = (dt > 0.0).then_some(t_failed);
        if !fields.holds(t_failed) {
            fields.write(&s.solver, init.capsule.as_ref(), t_failed)?;
        }
        return Err(e);
    }
    Ok(())
}
