//! The single-phase references of a run: the steady flow without the capsule (ΔPc, eq. 5-4,
//! and the exact-solution check) and, for a start from rest, the start-up transient.

use super::exact::{nodal_errors, Exact};
use super::Setup;
use crate::case::{Case, Scene};
use crate::error::Result;
use crate::flow::post;
use crate::flow::StepReport;
use crate::output::Summary;
use crate::petsc::Petsc;
use crate::stepper::TimeControl;

/// ΔP = p_in − p_out of the current state (p_out = 0, the imposed value). Collective.
pub fn delta_p(petsc: &Petsc, s: &mut Setup) -> Result<f64> {
    let field = s.solver.snes.problem_mut().local_field(&s.solver.x)?;
    Ok(post::section_pressure(petsc.world(), s.solver.problem(), &s.mesh, &s.bc.inlet, &field))
}

/// The single-phase steady solve on this mesh: ΔPc, the centreline speed at the throat and,
/// where one is known, the errors against the exact solution, into the summary.
pub fn single_phase(petsc: &Petsc, case: &Case, s: &mut Setup, summary: &mut Summary) -> Result<StepReport> {
    let rep = s.solver.solve_steady()?;
    let dp_c = delta_p(petsc, s)?;
    let layout = s.solver.problem().layout.clone();
    // centreline node at x = L/2: the symmetry line (y = 0) of the channel and capillary,
    // the middle row of the shear box
    let centre_row = if case.scene == Scene::ShearBox { s.mesh.ney } else { 0 };
    let throat = post::node_velocity(petsc.world(), &layout, &s.solver.x, s.mesh.nex, centre_row)?;
    summary.dp_c = Some(dp_c);
    summary.u_centerline_throat = Some(throat[0]);
    summary.steady_newton_its = Some(rep.newton_its);
    if petsc.rank() == 0 {
        println!(
            "single-phase steady solve: ΔPc = {dp_c:.6e} Pa, centreline throat speed {:.6e} m/s ({} Newton its, {:.2} s)",
            throat[0], rep.newton_its, rep.wall_s
        );
    }
    if let Some(exact) = Exact::for_case(case) {
        exact_check(petsc, case, s, &exact, summary)?;
    }
    Ok(rep)
}

/// Errors of the steady state against an exact solution, into the summary.
fn exact_check(petsc: &Petsc, case: &Case, s: &mut Setup, exact: &Exact, summary: &mut Summary) -> Result<()> {
    let n = post::error_norms(petsc.world(), s.solver.snes.problem_mut(), &s.mesh, &s.solver.x, exact)?;
    let (l2, h1, pl2) = n.relative();
    summary.error_u_l2 = Some(l2);
    summary.error_u_h1 = Some(h1);
    summary.error_p_l2 = Some(pl2);
    if let Some(x) = s.solver.x.gather_to_zero()? {
        let (eu, ep) = nodal_errors(&s.mesh, &s.solver.problem().layout, exact, &x, case);
        summary.error_u_max = Some(eu);
        summary.error_p_max = Some(ep);
        println!("exact-solution check: nodal max error u {eu:.3e}, p {ep:.3e}; L2 u {l2:.3e}, H1 u {h1:.3e}, L2 p {pl2:.3e}");
    }
    Ok(())
}

/// The start-up of a run from rest: the single-phase flow started impulsively at the run's
/// Δt, stepped until ΔP is within `numerics.startup_tolerance` of ΔPc and stays so for the
/// rest of the decay. ΔP of the capsule run counts for ΔPmax from that time on: the impulsive
/// start's ΔP ≈ ρ V̄ L / Δt would otherwise be the peak, and f ≈ ΔPc/(ρ V̄ L/Δt).
/// Returns the time; t_end when the start-up never decays within the run.
pub fn startup_time(petsc: &Petsc, case: &Case, s: &mut Setup, dp_c: f64, ctl: &TimeControl) -> Result<f64> {
    if dp_c <= 0.0 {
        return Ok(0.0);
    }
    let tol = case.numerics.startup_tolerance;
    s.solver.reset_to_rest()?;
    let (mut t, mut t_within) = (0.0, None);
    for k in 1..=ctl.steps {
        s.solver.step(ctl.dt)?;
        t = k as f64 * ctl.dt;
        let off = (delta_p(petsc, s)? / dp_c - 1.0).abs();
        match (off < tol, t_within) {
            (true, None) => t_within = Some(t),
            (false, Some(_)) => t_within = None,
            // settled: within the tolerance for as long again as it took to get there
            (true, Some(t0)) if t >= 2.0 * t0 => break,
            _ => {}
        }
    }
    let t_startup = t_within.unwrap_or(t);
    if petsc.rank() == 0 {
        println!("start from rest: the single-phase start-up at Δt = {:e} s is within {tol:e} of ΔPc from t = {t_startup:.4e} s; ΔPmax counts from then", ctl.dt);
    }
    Ok(t_startup)
}
