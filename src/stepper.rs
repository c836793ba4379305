//! The time loop (section 4.6). Each step:
//! a. spread the membrane forces of X_k into the momentum residual (held fixed, eq. 4-8);
//! b. solve the fluid at t_{k+1} (backward Euler, predictor eq. 4-16, Newton);
//! c. advance the membrane by RK4 in the new, frozen velocity field (eq. 3-22);
//! d. remesh the membrane grid, cut grid-scale folds, restore the enclosed area or volume;
//! e. hand the finished step to the run's observers (series, fields, checkpoint, progress).

use crate::error::{Error, FailureKind, Result};
use crate::flow::problem::LocalField;
use crate::flow::{FlowSolver, StepReport};
use crate::ib::capsule::{CapsuleStage, CouplingScheme, MembraneReport};
use crate::ib::implicit::{implicit_update, StepStart};
use crate::ib::{coupling, Locator};
use crate::membrane::Topology;
use crate::mesh::StructuredMesh;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::time::Instant;

/// What the loop reports after each step.
pub struct StepRecord {
    pub step: usize,
    pub t: f64,
    pub dt: f64,
    pub newton_its: i32,
    pub ksp_its: i32,
    pub jacobian_assemblies: usize,
    pub solve_s: f64,
    /// What the membrane stages did (zero without a capsule).
    pub membrane: MembraneReport,
}

/// Per-phase wall time of a run (printed at the end of every run).
#[derive(Debug, Default, Clone)]
pub struct PhaseTimes {
    pub fluid_s: f64,
    pub coupling_s: f64,
    pub membrane_s: f64,
    pub output_s: f64,
    pub steps: usize,
}

impl PhaseTimes {
    pub fn report(&self) -> String {
        let n = self.steps.max(1) as f64;
        let ms = |s: f64| 1e3 * s / n;
        format!(
            "per-step cost over {} steps: fluid solve {:.2} ms, coupling {:.2} ms, membrane {:.2} ms, output {:.2} ms",
            self.steps,
            ms(self.fluid_s),
            ms(self.coupling_s),
            ms(self.membrane_s),
            ms(self.output_s)
        )
    }
}

/// The time axis of a transient run.
#[derive(Debug, Clone, Copy)]
pub struct TimeControl {
    /// Nominal Δt (s), also the largest an adaptive run uses.
    pub dt: f64,
    pub t_end: f64,
    /// Number of nominal steps (fixed-step runs stop there).
    pub steps: usize,
    /// Halve Δt on a failed step (Newton failure, a membrane point leaving the fluid, the
    /// membrane crossing itself) and retry; double it again after `regrow_after` good steps.
    pub adaptive: bool,
    pub regrow_after: usize,
    /// Smallest Δt an adaptive run tries before giving up (exit 3).
    pub dt_min: f64,
    /// Fluid viscosity μ (Pa s), for the explicit-coupling limit.
    pub viscosity: f64,
    /// Error-controlled Δt (`time.tolerance`); None: Δt fixed or cut for stability only.
    pub error: Option<crate::case::ErrorControl>,
    /// The step budget (`time.max_steps`): step attempts, retries included; None = unlimited.
    pub max_steps: Option<usize>,
    /// The wall-time budget of the loop (`time.max_wall`, s); None = unlimited.
    pub max_wall: Option<f64>,
    /// The semi-implicit update's bound on adaptive Δt, in explicit-coupling estimates
    /// (`numerics.semi_implicit_reach`).
    pub semi_implicit_reach: f64,
    /// An adaptive step in which a membrane point moved farther than this many element sizes
    /// is retried at half the Δt (`numerics.reject_displacement`).
    pub reject_displacement: f64,
    /// `time.end_after_passage`: the x the capsule's rear passes to end the run (3L/4).
    pub passage_end_x: Option<f64>,
    /// The order of the time scheme (1 backward Euler, 2 BDF2): which local error estimate
    /// the error control takes and how far below τ it must be before Δt doubles.
    pub order: usize,
}

impl TimeControl {
    /// The largest Δt of the run: `time.dt_max` with error control, else the nominal Δt.
    pub fn dt_largest(&self) -> f64 {
        self.error.map_or(self.dt, |e| e.dt_max)
    }
}

/// Where the run stands: last finished step, its time, the current Δt, the good steps since
/// the last change of Δt, and (adaptive runs) the ceiling: half the smallest Δt that failed,
/// which Δt does not grow past again while the conditions of that failure last, so a run does
/// not return to a step size known to fail. The conditions are measured by the
/// explicit-coupling limit at the failure (`limit_at_failure`): once the current limit has
/// grown to twice that value (the capsule has left the throat, its tension has relaxed) the
/// ceiling is lifted back to the nominal Δt.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct Clock {
    pub step: usize,
    pub t: f64,
    pub dt: f64,
    pub good: usize,
    pub ceiling: f64,
    pub dt_min_used: f64,
    #[serde(default)]
    pub limit_at_failure: f64,
    /// The monitored quantity (ΔP/ΔPc, or D_xy in the shear box) at the last three steps,
    /// (t, value) each, oldest first, for the error estimate; the last `monitored` are set.
    #[serde(default)]
    pub monitor: [[f64; 2]; 3],
    #[serde(default)]
    pub monitored: usize,
}

impl Clock {
    /// The clock of a fresh run of `ctl`: Δt = time.dt, capped by the run's largest Δt.
    pub fn start_for(ctl: &TimeControl) -> Clock {
        Clock { ceiling: ctl.dt_largest(), ..Clock::start(ctl.dt) }
    }

    /// The clock of a fresh run with nominal step `dt`.
    pub fn start(dt: f64) -> Clock {
        Clock { step: 0, t: 0.0, dt, good: 0, ceiling: dt, dt_min_used: dt, limit_at_failure: 0.0, monitor: [[0.0; 2]; 3], monitored: 0 }
    }
}

/// Where the run ends: t_end, or (fixed steps) the step count, or a capsule at the outlet, or
/// (`time.end_after_passage`) a capsule whose rear has passed the constricted half.
fn finished(comm: &SimpleCommunicator, ctl: &TimeControl, clock: &Clock, capsule: Option<&CapsuleStage>, outlet_x: f64) -> bool {
    let done = if ctl.adaptive { clock.t >= ctl.t_end * (1.0 - 1e-12) } else { clock.step >= ctl.steps };
    if done {
        return true;
    }
    let Some(c) = capsule.filter(|c| c.membrane.topology == Topology::OpenHalf) else { return false };
    let m = c.metrics();
    // a capsule reaching the outlet has passed the throat: the run ends there
    let why = if m.front_x >= outlet_x {
        format!("the capsule front reached the outlet region (x ≥ {outlet_x:.4e} m)")
    } else if let Some(x) = ctl.passage_end_x.filter(|&x| m.rear_x >= x) {
        format!("the capsule rear passed the constricted half (x ≥ {x:.4e} m; time.end_after_passage)")
    } else {
        return false;
    };
    if comm.rank() == 0 {
        eprintln!("{why} at t = {:.6e} s: the run ends here", clock.t);
    }
    true
}

/// The explicit-coupling limit of the current membrane: it bounds Δt of the explicit update;
/// for both updates it measures how stiff the membrane is now (for lifting the adaptive
/// ceiling).
fn stiffness_limit(capsule: Option<&CapsuleStage>, ctl: &TimeControl) -> f64 {
    match capsule {
        Some(c) if c.is_stiff() && (ctl.adaptive || c.coupling == CouplingScheme::Explicit) => c.stability_limit(ctl.viscosity),
        _ => f64::MAX,
    }
}

/// Δt and t of the next step: fixed runs t = step · Δt exactly (so a restart reproduces
/// them bit for bit); adaptive runs the largest Δt_nominal / 2^k within `limit`.
fn next_step(ctl: &TimeControl, clock: &Clock, limit: f64) -> (f64, f64) {
    if !ctl.adaptive {
        return (ctl.dt, (clock.step + 1) as f64 * ctl.dt);
    }
    let mut dt = clock.dt;
    while dt > limit && 0.5 * dt >= ctl.dt_min {
        dt *= 0.5;
    }
    let dt = dt.min(ctl.t_end - clock.t);
    (dt, clock.t + dt)
}

/// Adaptive runs after a good step: lift the ceiling once the explicit-coupling limit is
/// twice its value at the last failure, and double Δt after `regrow_after` good steps.
fn after_good_step(comm: &SimpleCommunicator, ctl: &TimeControl, clock: &mut Clock, limit: f64) {
    let largest = ctl.dt_largest();
    if clock.ceiling < largest && limit >= 2.0 * clock.limit_at_failure {
        if comm.rank() == 0 {
            eprintln!(
                "adaptive Δt: t = {:.4e} s: the explicit-coupling limit {limit:.3e} s is twice its value at the last failure; Δt may grow back to {largest:.3e} s",
                clock.t
            );
        }
        clock.ceiling = largest;
    }
    if ctl.error.is_none() && clock.good >= ctl.regrow_after && clock.dt < clock.ceiling {
        clock.dt = (2.0 * clock.dt).min(clock.ceiling);
        clock.good = 0;
    }
}

/// The local error of backward Euler over the step from t_n to t_{n+1} = t_n + h, estimated
/// from the linear-extrapolation predictor (eq. 4-16) of the monitored value r:
/// r_pred = r_n + (h/h_prev)(r_n − r_{n−1}) errs by (r''/2) h (h + h_prev), backward Euler by
/// (r''/2) h², so LTE ≈ |r_{n+1} − r_pred| / (1 + h_prev/h). Points are (t, r).
pub fn local_error(prev: [f64; 2], cur: [f64; 2], new: [f64; 2]) -> f64 {
    let (h_prev, h) = (cur[0] - prev[0], new[0] - cur[0]);
    if !(h_prev > 0.0 && h > 0.0) {
        return 0.0;
    }
    let predicted = cur[1] + h / h_prev * (cur[1] - prev[1]);
    (new[1] - predicted).abs() / (1.0 + h_prev / h)
}

/// The local error of variable-step BDF2 over the step from t_n to t_{n+1}, from the quadratic
/// extrapolation r_pred of the monitored value through the three previous points `prev`
/// (oldest first): r_{n+1} − r_pred = (r‴/6)(t_{n+1} − t_{n−2})(t_{n+1} − t_{n−1})(t_{n+1} − t_n),
/// and BDF2 errs by c r‴, c its defect on t³/6 for this pair of steps (−2h³/9 for equal
/// steps), so LTE ≈ 6 |c| |r_{n+1} − r_pred| / Π(t_{n+1} − t_i). Points are (t, r).
pub fn local_error_bdf2(prev: [[f64; 2]; 3], new: [f64; 2]) -> f64 {
    let [a, b, c] = prev;
    let (h_prev, h) = (c[0] - b[0], new[0] - c[0]);
    if !(b[0] - a[0] > 0.0 && h_prev > 0.0 && h > 0.0) {
        return 0.0;
    }
    let t = new[0];
    let lagrange = |ti: f64, tj: f64, tk: f64| (t - tj) * (t - tk) / ((ti - tj) * (ti - tk));
    let predicted = a[1] * lagrange(a[0], b[0], c[0]) + b[1] * lagrange(b[0], a[0], c[0]) + c[1] * lagrange(c[0], a[0], b[0]);
    let [a0, a1, a2] = crate::flow::solver::bdf2_coefficients(h / h_prev);
    // the defect of BDF2 on y = s³/6 with s = t − t_{n+1} (y(0) = y'(0) = 0, y''' = 1)
    let y = |s: f64| s * s * s / 6.0;
    let defect = (a1 * y(-h) + a2 * y(-h - h_prev)) / a0;
    let span = (t - a[0]) * (t - b[0]) * (t - c[0]);
    (6.0 * defect / span).abs() * (new[1] - predicted).abs()
}

/// Error control after an accepted step (Δt only doubles or halves, so the kept Jacobian is
/// refactored only then): halve Δt when the local error exceeds τ (down to
/// `numerics.error_dt_floor` × time.dt) or the membrane moved more than `max_displacement`
/// element sizes; double it (up to the ceiling) when, `grow_after` steps
/// after the last change (each change refactors the kept Jacobian: Δt should not chatter), the error is known and below τ/8 (doubling a first-order step
/// quadruples it) and the displacement below half its limit.
fn control_error(comm: &SimpleCommunicator, ctl: &TimeControl, ec: &crate::case::ErrorControl, clock: &mut Clock, point: [f64; 2], membrane: &MembraneReport) {
    // the estimate needs three points at the current Δt on one membrane grid: across a change
    // of Δt it would also see the jump of the O(Δt) coupling error, across a remeshing the
    // jump of ΔP a new grid makes; neither is a local truncation error
    let regridded = membrane.remesh.split + membrane.remesh.merged + membrane.folds > 0;
    if regridded {
        clock.monitored = 0;
    }
    let m = clock.monitor;
    let err = match ctl.order {
        1 => (clock.monitored >= 2 && clock.good >= 2).then(|| local_error(m[1], m[2], point)),
        _ => (clock.monitored >= 3 && clock.good >= 3).then(|| local_error_bdf2(m, point)),
    };
    clock.monitor = [m[1], m[2], point];
    clock.monitored = (clock.monitored + 1).min(3);
    // doubling Δt multiplies a local error of order p by 2^(p+1): it must be that far below τ,
    // and half as far again
    let grow_below = ec.tolerance / 2f64.powi(ctl.order as i32 + 2);
    let dt_used = clock.dt;
    let moved = membrane.displacement;
    // the error halves Δt down to its floor only: below it the estimate sees the ΔP jitter of
    // a stiff membrane, which does not shrink with Δt; the displacement may go further
    let error_halves = err.is_some_and(|e| e > ec.tolerance) && 0.5 * clock.dt >= ec.dt_floor;
    if (error_halves || moved > ec.max_displacement) && 0.5 * clock.dt >= ctl.dt_min {
        clock.dt *= 0.5;
        clock.good = 0;
    } else if err.is_some_and(|e| e < grow_below) && moved < 0.5 * ec.max_displacement && clock.good >= ec.grow_after {
        clock.dt = (2.0 * clock.dt).min(clock.ceiling).min(ec.dt_max);
        clock.good = 0;
    }
    if clock.dt != dt_used && comm.rank() == 0 {
        let e = err.map_or("–".to_string(), |e| format!("{e:.2e}"));
        eprintln!("error control: t = {:.4e} s: local error {e} (τ {:.1e}), displacement {moved:.2} elements: Δt {dt_used:.3e} → {:.3e} s", clock.t, ec.tolerance, clock.dt);
    }
}

/// An adaptive run's step in which a membrane point jumped farther than
/// `numerics.reject_displacement` element sizes is a failed attempt: the interpolation of the
/// immersed boundary (eqs. 3-21, 3-22) assumes the points move within their elements' reach.
fn reject_jump<T>(ctl: &TimeControl, step: (StepReport, MembraneReport, T)) -> Result<(StepReport, MembraneReport, T)> {
    let moved = step.1.displacement;
    if ctl.adaptive && moved > ctl.reject_displacement {
        return Err(Error::Failed(FailureKind::Jump, format!(
            "a membrane point moved {moved:.2} element sizes in one step (numerics.reject_displacement = {})",
            ctl.reject_displacement
        )));
    }
    Ok(step)
}

/// What a run has spent of `time.max_steps` and `time.max_wall`.
struct Budget {
    attempts: usize,
    started: Instant,
}

impl Budget {
    /// Count the next attempt; the message ending the run when a budget is spent. The wall
    /// time is rank 0's, broadcast, so every rank stops at the same step.
    fn spent(&mut self, comm: &SimpleCommunicator, ctl: &TimeControl, clock: &Clock) -> Option<String> {
        let at = format!("at t = {:.6e} s of t_end = {:.6e} s (Δt {:.3e} s)", clock.t, ctl.t_end, clock.dt);
        if let Some(b) = ctl.max_steps.filter(|&b| self.attempts >= b) {
            return Some(format!("step budget exhausted: time.max_steps = {b} attempts reached {at}"));
        }
        self.attempts += 1;
        let wall = ctl.max_wall?;
        let mut elapsed = self.started.elapsed().as_secs_f64();
        comm.process_at_rank(0).broadcast_into(&mut elapsed);
        (elapsed > wall).then(|| format!("wall-time budget exhausted: time.max_wall = {wall} s reached {at}"))
    }
}

/// How a transient run ended: the clock of the last finished step, and the failure (with
/// the Δt of the failed attempt, 0 when none was attempted) if it did not reach its end.
pub struct Ending {
    pub clock: Clock,
    pub failure: Option<(Error, f64)>,
}

/// Advance from `clock` to the end of the run; `after_step` records each finished step.
#[allow(clippy::too_many_arguments)]
pub fn run_transient(
    comm: &SimpleCommunicator,
    mesh: &StructuredMesh,
    solver: &mut FlowSolver,
    mut capsule: Option<&mut CapsuleStage>,
    ctl: &TimeControl,
    mut clock: Clock,
    times: &mut PhaseTimes,
    mut after_step: impl FnMut(&mut FlowSolver, &LocalField, Option<&CapsuleStage>, &StepRecord, &Clock) -> Result<f64>,
) -> Ending {
    let locator = Locator::new(mesh);
    // one element short of the outlet plane
    let outlet_x = mesh.nodes[mesh.node_index(mesh.node_columns() - 3, 0)][0];
    let mut warner = LimitWarning::new(capsule.as_deref(), ctl);
    let mut budget = Budget { attempts: 0, started: Instant::now() };
    while !finished(comm, ctl, &clock, capsule.as_deref(), outlet_x) {
        let step = clock.step + 1;
        if let Some(m) = budget.spent(comm, ctl, &clock) {
            return Ending { clock, failure: Some((Error::Failed(FailureKind::Budget, m), 0.0)) };
        }
        let limit = stiffness_limit(capsule.as_deref(), ctl);
        let explicit_limit = match capsule.as_deref().map(|c| c.coupling) {
            Some(CouplingScheme::Explicit) => limit,
            Some(CouplingScheme::SemiImplicit) => ctl.semi_implicit_reach * limit,
            Some(CouplingScheme::Implicit) | None => f64::MAX,
        };
        let (dt, t) = next_step(ctl, &clock, explicit_limit);
        warner.check(comm, step, clock.t, dt, explicit_limit);
        let at = |e: Error| e.within(&format!("step {step}, t = {t:.6e} s, Δt = {dt:.3e} s"));
        let backup = if ctl.adaptive { capsule.as_deref().map(|c| (c.membrane.clone(), c.history.clone())) } else { None };
        let attempt = advance(comm, mesh, &locator, solver, capsule.as_deref_mut(), dt, ctl.viscosity, times);
        let (rep, membrane, field) = match attempt.and_then(|v| reject_jump(ctl, v)) {
            Ok(v) => v,
            Err(e) if e.retryable() && ctl.adaptive && dt * 0.5 >= ctl.dt_min => {
                let m = e.message().to_string();
                if let (Some(c), Some((m, h))) = (capsule.as_deref_mut(), backup) {
                    c.membrane = m;
                    c.history = h;
                }
                if let Err(e) = solver.undo_step() {
                    return Ending { clock, failure: Some((e, dt)) };
                }
                if comm.rank() == 0 {
                    eprintln!("adaptive Δt: step {step} failed at Δt = {dt:.3e} s ({m}); retrying with {:.3e} s", 0.5 * dt);
                }
                clock.retry_after_failure(dt, limit);
                continue;
            }
            Err(e) => return Ending { clock, failure: Some((at(e), dt)) },
        };
        clock.advance(step, t, dt);
        if ctl.adaptive {
            after_good_step(comm, ctl, &mut clock, limit);
        }
        times.steps += 1;
        let rec = StepRecord::new(step, t, dt, &rep, membrane);
        let t_out = Instant::now();
        let output_stage = crate::petsc::log::stage("capflow: output");
        let monitored = match after_step(solver, &field, capsule.as_deref(), &rec, &clock) {
            Ok(v) => v,
            Err(e) => return Ending { clock, failure: Some((at(e), dt)) },
        };
        drop(output_stage);
        if let Some(ec) = &ctl.error {
            control_error(comm, ctl, ec, &mut clock, [t, monitored], &rec.membrane);
        }
        times.output_s += t_out.elapsed().as_secs_f64();
    }
    Ending { clock, failure: None }
}

impl StepRecord {
    fn new(step: usize, t: f64, dt: f64, rep: &StepReport, membrane: MembraneReport) -> StepRecord {
        StepRecord {
            step,
            t,
            dt,
            newton_its: rep.newton_its,
            ksp_its: rep.ksp_its,
            jacobian_assemblies: rep.jacobian_assemblies,
            solve_s: rep.wall_s,
            membrane,
        }
    }
}

impl Clock {
    /// A finished step.
    fn advance(&mut self, step: usize, t: f64, dt: f64) {
        self.step = step;
        self.t = t;
        self.good += 1;
        self.dt_min_used = self.dt_min_used.min(dt);
    }

    /// A failed attempt at `dt` (adaptive runs): halve Δt and cap it there while the
    /// conditions of the failure (measured by the explicit-coupling limit) last.
    fn retry_after_failure(&mut self, dt: f64, limit: f64) {
        self.dt = 0.5 * dt;
        self.ceiling = self.ceiling.min(0.5 * dt);
        self.limit_at_failure = limit;
        self.good = 0;
    }
}

/// The run-time warning of a fixed-Δt explicit run whose Δt the tightening explicit-coupling
/// limit has overtaken (a Δt beyond the initial limit has been warned about before the run).
struct LimitWarning {
    warned: bool,
    adaptive: bool,
}

impl LimitWarning {
    fn new(capsule: Option<&CapsuleStage>, ctl: &TimeControl) -> LimitWarning {
        let warned = match capsule {
            Some(c) if c.is_stiff() && c.coupling == CouplingScheme::Explicit => ctl.dt > c.stability_limit(ctl.viscosity),
            _ => true,
        };
        LimitWarning { warned, adaptive: ctl.adaptive }
    }

    fn check(&mut self, comm: &SimpleCommunicator, step: usize, t: f64, dt: f64, limit: f64) {
        if !self.adaptive && !self.warned && dt > limit {
            if comm.rank() == 0 {
                eprintln!(
                    "warning: step {step}, t = {t:.4e} s: Δt = {dt:.3e} s exceeds the current explicit-coupling limit {limit:.3e} s (membrane tension has grown); set time.adaptive = true to follow it or time.membrane_update = \"semi-implicit\""
                );
            }
            self.warned = true;
        }
    }
}

/// The configuration a BDF2 step of the implicit coupling freezes its spreading and
/// interpolation at, and the forces there: X̃ = X_n + ω (X_n − X_{n−1}), ω = Δt/Δt_prev, the
/// linear extrapolation of the points, O(Δt²) from X_{n+1} (at X_n, as backward Euler freezes
/// them, the lag of the force's location would make the step first order). None (freeze at
/// X_n) for the other schemes, without history, or where X̃ leaves the fluid.
fn extrapolated_configuration(locator: &Locator, solver: &FlowSolver, c: &CapsuleStage, dt: f64) -> Option<(Vec<crate::ib::Location>, Vec<[f64; 2]>)> {
    if c.coupling != CouplingScheme::Implicit || solver.scheme() != crate::flow::solver::TimeScheme::Bdf2 {
        return None;
    }
    let (prev, dt_prev) = (c.history.as_ref()?, solver.last_step()?);
    let omega = dt / dt_prev;
    let mut m = c.membrane.clone();
    for (x, p) in m.points.iter_mut().zip(prev) {
        *x = [x[0] + omega * (x[0] - p[0]), x[1] + omega * (x[1] - p[1])];
    }
    let locs = coupling::locate_all(locator, &m.points).ok()?;
    Some((locs, c.forces.forces(&m)))
}

/// One step of section 4.6 (a–d) with step size `dt`.
#[allow(clippy::too_many_arguments)]
fn advance(
    comm: &SimpleCommunicator,
    mesh: &StructuredMesh,
    locator: &Locator,
    solver: &mut FlowSolver,
    capsule: Option<&mut CapsuleStage>,
    dt: f64,
    viscosity: f64,
    times: &mut PhaseTimes,
) -> Result<(StepReport, MembraneReport, LocalField)> {
    let tc = Instant::now();
    let coupling_stage = crate::petsc::log::stage("capflow: coupling");
    let mut locs = Vec::new();
    let mut g_old = Vec::new();
    if let Some(c) = capsule.as_deref() {
        locs = coupling::locate_all(locator, &c.membrane.points)?;
        c.set_fluid_viscosity(solver.snes.problem_mut());
        if c.is_stiff() {
            g_old = c.point_forces();
            if let Some((l, g)) = extrapolated_configuration(locator, solver, c, dt) {
                (locs, g_old) = (l, g);
            }
            coupling::set_point_forces(solver.snes.problem_mut(), &locs, &g_old);
        }
    }
    times.coupling_s += tc.elapsed().as_secs_f64();
    drop(coupling_stage);
    let rep = {
        let _stage = crate::petsc::log::stage("capflow: fluid step");
        solver.step(dt)?
    };
    times.fluid_s += rep.wall_s;
    // the rank's view of the new state, made once: the advection reads it, so do the observers
    let field = solver.snes.problem_mut().local_field(&solver.x)?;
    let Some(c) = capsule else { return Ok((rep, MembraneReport::default(), field)) };
    let _stage = crate::petsc::log::stage("capflow: membrane");
    let tm = Instant::now();
    let out = if c.coupling == CouplingScheme::Implicit && c.is_stiff() {
        implicit_membrane_step(comm, (mesh, locator), solver, c, (dt, viscosity), (&locs, &g_old), (rep, field))
    } else {
        let report = c.after_fluid_step(comm, mesh, locator, (solver.problem(), &field), dt, viscosity, (&locs, &g_old))?;
        Ok((rep, report, field))
    };
    times.membrane_s += tm.elapsed().as_secs_f64();
    out
}

/// The membrane stages of an implicit step (c–d with [`implicit_update`]): the implicit solve
/// for X_{n+1} (backward Euler, or BDF2 after a BDF2 fluid step on unchanged points), the fluid
/// solved again with the forces G(X_{n+1}) spread at X_{n+1} (from the linearised state, so ΔP
/// belongs to X_{n+1}), then the correction, remeshing and fold repair as in the other schemes.
fn implicit_membrane_step(
    comm: &SimpleCommunicator,
    (mesh, locator): (&StructuredMesh, &Locator),
    solver: &mut FlowSolver,
    c: &mut CapsuleStage,
    (dt, viscosity): (f64, f64),
    (locs, g_old): (&[crate::ib::Location], &[[f64; 2]]),
    (mut rep, field): (StepReport, LocalField),
) -> Result<(StepReport, MembraneReport, LocalField)> {
    let before = c.membrane.points.clone();
    let start = StepStart { locator, field: &field, locs, g_old, history: c.history.as_deref() };
    let implicit = implicit_update(comm, solver, (&mut c.membrane, &c.forces, c.measure), &start, dt, viscosity, &c.implicit)?;
    let new_locs = coupling::locate_all(locator, &c.membrane.points)?;
    coupling::set_point_forces(solver.snes.problem_mut(), &new_locs, &c.point_forces());
    let again = solver.resolve_step()?;
    rep.newton_its += again.newton_its;
    rep.ksp_its += again.ksp_its + implicit.back_solves as i32;
    rep.jacobian_assemblies += again.jacobian_assemblies;
    rep.wall_s += again.wall_s;
    let field = solver.snes.problem_mut().local_field(&solver.x)?;
    let report = c.finish_step(mesh, locator, &before, locs)?;
    let regridded = report.remesh.split + report.remesh.merged + report.folds > 0;
    c.history = (!regridded).then_some(before);
    Ok((rep, report, field))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On r = a t² backward Euler's local error is (r''/2) h² = a h², whatever the steps.
    #[test]
    fn local_error_is_the_backward_euler_truncation_error_of_a_parabola() {
        let a = 3.0;
        let r = |t: f64| a * t * t;
        for (h_prev, h) in [(0.1, 0.1), (0.05, 0.1), (0.2, 0.1)] {
            let (t0, t1) = (1.0, 1.0 + h_prev);
            let e = local_error([t0, r(t0)], [t1, r(t1)], [t1 + h, r(t1 + h)]);
            assert!((e - a * h * h).abs() < 1e-12, "h_prev {h_prev}, h {h}: {e} vs {}", a * h * h);
        }
        // a straight line has none
        assert!(local_error([0.0, 1.0], [0.1, 1.2], [0.3, 1.6]).abs() < 1e-15);
    }

    /// On a cubic the BDF2 estimate is BDF2's own local error, |α0 r_{n+1} + α1 r_n +
    /// α2 r_{n−1} − h r'_{n+1}| / α0, for equal and unequal steps (2 a h³ · 6/9 for equal steps
    /// of r = a t³ + …); on a quadratic it is zero.
    #[test]
    fn local_error_bdf2_is_the_bdf2_truncation_error_of_a_cubic() {
        let a = 2.5;
        let r = |t: f64| a * t * t * t - 0.7 * t * t + 0.3 * t + 1.0;
        let dr = |t: f64| 3.0 * a * t * t - 1.4 * t + 0.3;
        for (h2, h1, h) in [(0.1, 0.1, 0.1), (0.1, 0.05, 0.1), (0.2, 0.1, 0.05), (0.05, 0.1, 0.2)] {
            let t0 = 1.0;
            let (t1, t2) = (t0 + h2, t0 + h2 + h1);
            let t3 = t2 + h;
            let est = local_error_bdf2([[t0, r(t0)], [t1, r(t1)], [t2, r(t2)]], [t3, r(t3)]);
            let [a0, a1, a2] = crate::flow::solver::bdf2_coefficients(h / h1);
            let defect = ((a0 * r(t3) + a1 * r(t2) + a2 * r(t1) - h * dr(t3)) / a0).abs();
            assert!((est - defect).abs() < 1e-9 * defect, "steps {h2} {h1} {h}: {est} vs {defect}");
        }
        let equal = local_error_bdf2([[0.0, r(0.0)], [0.1, r(0.1)], [0.2, r(0.2)]], [0.3, r(0.3)]);
        assert!((equal - 2.0 / 9.0 * 6.0 * a * 1e-3).abs() < 1e-12, "{equal}");
        let q = |t: f64| 3.0 * t * t - t;
        assert!(local_error_bdf2([[0.0, q(0.0)], [0.1, q(0.1)], [0.3, q(0.3)]], [0.4, q(0.4)]) < 1e-14);
    }
}
