//! The transient phase of a run: the initial state, the time loop with its observers, and the
//! end of the run (the pressure jump, the tracker's summary keys, the failed state).

use super::capsule::{build_capsule, capsule_summary, restore_capsule};
use super::checkpoint::{self, meta};
use super::observers::{Checkpoints, Fields, Progress, Series, StepObserver, StepView};
use super::tracker::Tracker;
use super::{post_capsule, Setup};
use crate::case::{Case, Scene};
use crate::error::{Error, FailureKind, Result};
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
        viscosity: case.membrane_viscosity(),
        error: case.error_control,
        max_steps: case.max_steps,
        max_wall: case.max_wall,
        semi_implicit_reach: case.numerics.semi_implicit_reach,
        reject_displacement: case.numerics.reject_displacement,
        passage_end_x: (case.end_after_passage && case.scene != Scene::ShearBox).then_some(0.75 * case.length),
        order: if case.time_scheme == crate::flow::solver::TimeScheme::Bdf2 { 2 } else { 1 },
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
        let est = c.stability_limit(case.membrane_viscosity());
        summary.dt_stability_estimate = Some(est);
        if petsc.rank() == 0 && ctl.dt > est && c.coupling == crate::ib::capsule::CouplingScheme::Explicit && c.is_stiff() {
            eprintln!(
                "warning: Δt = {:e} s exceeds the explicit-coupling estimate {est:.3e} s (c μ Δs / Σ stiffness, Δs the shortest membrane segment); the membrane may oscillate or leave the fluid: lower time.dt, set time.adaptive = true or time.membrane_update = \"implicit\"",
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
                return Err(Error::Failed(FailureKind::NotFinite, "ΔP is not finite".into()));
            }
            let speed = if static_capsule { super::max_speed(petsc, solver)? } else { 0.0 };
            let row: SeriesRow = tracker.record(rec, dp, p_out, cap, speed, case);
            tracker.dt_ceiling = clock.ceiling;
            tracker.dt_min_used = clock.dt_min_used;
            let unphysical = cap.and_then(|_| non_physical(case, &row));
            let last = unphysical.is_some() || rec.t >= ctl.t_end * (1.0 - 1e-12);
            let view = StepView { solver, capsule: cap, rec, clock, row: &row, tracker: &*tracker, summary: &summary_now, last };
            observers.iter_mut().try_for_each(|o| o.observe(petsc, &view))?;
            if let Some(e) = unphysical {
                return Err(e);
            }
            // the quantity the error control follows: ΔP/ΔPc, or the deformation of the shear box
            Ok(if case.scene == Scene::ShearBox { row.d_xy } else { row.dp_over_dpc })
        })
    };
    finish(petsc, case, s, summary, &init, &times, &ctl, ending, fields)
}

/// A finished step whose state no flow can have: the membrane through the wall (a negative
/// film), its front past the outlet plane, the centroid moving more than the length of its
/// element column in one step, or ΔP/ΔPc below 0 in a pressure-driven scene. Such a step is written
/// (its row and snapshot show it) and ends the run as a failure of its kind, never as a
/// normal end.
pub fn non_physical(case: &Case, row: &SeriesRow) -> Option<Error> {
    let at = format!("step {}, t = {:.6e} s", row.step, row.t);
    let element = case.element_length(row.x_cg);
    let (kind, what) = if row.h_min < 0.0 {
        (FailureKind::NegativeFilm, format!("the membrane is through the wall (film h_min = {:.3e} m)", row.h_min))
    } else if case.scene != Scene::ShearBox && row.x_front > case.length {
        (FailureKind::FrontPastOutlet, format!("the capsule front x = {:.4e} m is past the outlet (L = {:.4e} m)", row.x_front, case.length))
    } else if (row.u_cg * row.dt).abs() > element {
        (FailureKind::CentroidJump, format!("the centroid moved {:.3e} m in one step, more than an element ({element:.3e} m)", row.u_cg * row.dt))
    } else if case.scene != Scene::ShearBox && row.dp_over_dpc < 0.0 {
        (FailureKind::NegativePressure, format!("ΔP/ΔPc = {:.4} below 0", row.dp_over_dpc))
    } else {
        return None;
    };
    Some(Error::Failed(kind, format!("{at}: non-physical state: {what}")))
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
        summary.failure_kind = e.kind_name().map(String::from);
        summary.failure = Some(format!("{e} (the last snapshot in fields.xdmf, at t = {t_failed:.6e} s, is {state})"));
        summary.failed_state_t = (dt > 0.0).then_some(t_failed);
        if !fields.holds(t_failed) {
            fields.write(&s.solver, init.capsule.as_ref(), t_failed)?;
        }
        return Err(e);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coarse(name: &str) -> Case {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases").join(name);
        crate::case::load(&path, &[]).expect("the coarse case loads")
    }

    /// A row of a capsule mid-channel: film open, front inside, a small move, ΔP above ΔPc.
    fn sane(case: &Case) -> SeriesRow {
        let element = case.length / case.nex as f64;
        SeriesRow { step: 7.0, t: 0.007, dt: 1e-3, h_min: 0.2 * element, x_front: 0.6 * case.length, u_cg: 0.01 * element / 1e-3, dp_over_dpc: 1.3, ..Default::default() }
    }

    /// Each non-physical state is its own failure kind, and a sane state is none of them.
    #[test]
    fn every_non_physical_state_is_a_failure_of_its_kind() {
        let case = coarse("constricted_channel_coarse.toml");
        let element = case.length / case.nex as f64;
        assert!(non_physical(&case, &sane(&case)).is_none());
        let kind = |row: SeriesRow| match non_physical(&case, &row) {
            Some(Error::Failed(k, m)) => {
                assert!(m.contains("non-physical state") && m.contains("step 7"), "{m}");
                k
            }
            other => panic!("{other:?}"),
        };
        assert_eq!(kind(SeriesRow { h_min: -1e-6, ..sane(&case) }), FailureKind::NegativeFilm);
        assert_eq!(kind(SeriesRow { x_front: 1.001 * case.length, ..sane(&case) }), FailureKind::FrontPastOutlet);
        // forwards and backwards alike
        assert_eq!(kind(SeriesRow { u_cg: 1.5 * element / 1e-3, ..sane(&case) }), FailureKind::CentroidJump);
        assert_eq!(kind(SeriesRow { u_cg: -1.5 * element / 1e-3, ..sane(&case) }), FailureKind::CentroidJump);
        assert_eq!(kind(SeriesRow { dp_over_dpc: -0.42, ..sane(&case) }), FailureKind::NegativePressure);
        // none of them may be retried: they are found after the step was written
        for k in [FailureKind::NegativeFilm, FailureKind::FrontPastOutlet, FailureKind::CentroidJump, FailureKind::NegativePressure] {
            assert!(!k.retryable(), "{}", k.name());
        }
    }

    /// The shear box has no pressure drop and no outlet: a ΔP/ΔPc of 0 or a centroid past
    /// x = L there is not a failure; a membrane through its walls is.
    #[test]
    fn the_shear_box_checks_only_what_it_has() {
        let case = coarse("shear_flow_coarse.toml");
        let row = SeriesRow { dp_over_dpc: -1.0, x_front: 2.0 * case.length, ..sane(&case) };
        assert!(non_physical(&case, &row).is_none());
        assert!(matches!(non_physical(&case, &SeriesRow { h_min: -1e-7, ..row }), Some(Error::Failed(FailureKind::NegativeFilm, _))));
    }
}
