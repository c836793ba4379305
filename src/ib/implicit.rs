//! The implicit fluid–membrane coupling (`time.membrane_update = "implicit"`): each step solves
//! for the new membrane positions X with the fluid velocity that their own forces drive,
//!
//!   F(X) = X − X̂ − τ [J(X) u⁰ − 𝓜 (G(X) − G(X_n))] = 0,   𝓜 = J_n A⁻¹ S_n,
//!
//! where u⁰ is the fluid step solved with the forces G(X_n), A its kept Jacobian, S_n the
//! spreading of point forces (eq. 4-8) and J_n the velocity interpolation (eq. 3-22), both
//! frozen at X_n within the step, and J(X) u⁰ the velocity of u⁰ at the new points. The fluid
//! is linear in the force to first order, u(G(X)) = u⁰ − A⁻¹ S_n [G(X) − G(X_n)], so F = 0 is
//! X = X̂ + τ u(G(X)) at X: backward Euler (X̂ = X_n, τ = Δt) or variable-step BDF2
//! (X̂ = −(α1 X_n + α2 X_{n−1})/α0, τ = Δt/α0, [`crate::flow::solver::bdf2_coefficients`]) in
//! the membrane, implicit in its force. With S and J frozen the linearised scheme is
//! unconditionally stable for Stokes flow (Newren, Fogelson, Guy & Kirby, J. Comput. Phys. 222
//! (2007) 702), so Δt is bounded by accuracy only.
//!
//! **Solver.** PETSc SNES (Newton, line search) over the 2N membrane unknowns, replicated on
//! every rank (`PETSC_COMM_SELF`, options prefix `membrane_`); the Jacobian I + τ 𝓜 K,
//! K = ∂G/∂X (the O(τ ∇u⁰) term of the advection left out: Newton then contracts by about
//! τ |∇u⁰| per iteration past its quadratic phase), is a shell: each product is one fluid
//! back-solve on the kept factorisation (spread K v, solve, interpolate). GMRES is
//! preconditioned by the banded (I + τ M K)⁻¹ of the semi-implicit update, M the
//! one-wavenumber model mobility ([`crate::membrane::stiffness::grid_mobility`]). Each residual
//! is one back-solve too; the fluid correction A⁻¹ S_n [G(X) − G(X_n)] of the accepted X is
//! kept and subtracted from u⁰, from where the stepper solves the fluid once more with the
//! forces G(X_{n+1}) spread at X_{n+1}, so ΔP belongs to X_{n+1}.

use super::coupling::{point_force_list, velocities, velocities_at};
use super::{Location, Locator};
use crate::flow::problem::LocalField;
use crate::error::{Error, FailureKind, Result};
use crate::flow::FlowSolver;
use crate::membrane::banded::{assemble_membrane_system, BlockBanded};
use crate::membrane::forces::MembraneForces;
use crate::membrane::stiffness::{grid_mobility, stiffness, StiffnessBlock};
use crate::membrane::metrics::Measure;
use crate::membrane::{Membrane, Topology};
use crate::petsc::{NonlinearProblem, ShellProblem, Snes, Vector};
use mpi::topology::SimpleCommunicator;

/// The solver settings of the implicit coupling (`[numerics]` of the case file).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ImplicitSettings {
    /// `numerics.implicit_tolerance`: Newton stops when the RMS of F(X) is below this fraction
    /// of the mean membrane segment length.
    pub tolerance: f64,
    /// `numerics.implicit_max_iterations`: Newton iterations before the step counts as failed.
    pub max_iterations: usize,
    /// `numerics.implicit_krylov_rtol`: relative tolerance of each GMRES solve (inexact Newton).
    pub krylov_rtol: f64,
}

impl Default for ImplicitSettings {
    fn default() -> Self {
        ImplicitSettings { tolerance: 1e-4, max_iterations: 20, krylov_rtol: 1e-3 }
    }
}

/// What one implicit update did.
#[derive(Clone, Copy, Debug, Default)]
pub struct ImplicitReport {
    /// Fluid back-solves of the update (residuals and Jacobian products).
    pub back_solves: usize,
}

/// The membrane equation F(X) = 0 of one step, seen by the SNES.
struct MembraneStep<'a> {
    comm: &'a SimpleCommunicator,
    fluid: &'a mut FlowSolver,
    locator: &'a Locator<'a>,
    /// u⁰, the fluid step with the forces G(X_n).
    field: &'a LocalField,
    locs: &'a [Location],
    forces: &'a MembraneForces,
    template: Membrane,
    /// X̂ and τ of the step (backward Euler: X_n and Δt).
    x_hat: Vec<[f64; 2]>,
    g_old: &'a [[f64; 2]],
    tau: f64,
    pinned: Vec<bool>,
    /// The model mobility M at X* (the preconditioner's).
    model_mobility: Vec<f64>,
    /// K at the last linearisation point and the factored preconditioner built from it.
    stiffness: Vec<StiffnessBlock>,
    preconditioner: Option<BlockBanded>,
    /// The fluid response A⁻¹ S ΔG of the last residual and the X it was computed at.
    response: Vector,
    last: Option<Vec<f64>>,
    back_solves: usize,
}

impl MembraneStep<'_> {
    fn membrane_at(&self, x: &[f64]) -> Membrane {
        let mut m = self.template.clone();
        for (p, q) in m.points.iter_mut().enumerate() {
            *q = [x[2 * p], x[2 * p + 1]];
        }
        m
    }

    /// 𝓜 g = J A⁻¹ S g at the frozen locations (one back-solve); A⁻¹ S g stays in `response`.
    fn mobility(&mut self, g: &[[f64; 2]]) -> Result<Vec<[f64; 2]>> {
        let list = point_force_list(self.fluid.problem(), self.locs, g);
        self.fluid.force_response(&list, &mut self.response)?;
        self.back_solves += 1;
        let field = self.fluid.snes.problem_mut().local_field(&self.response)?;
        velocities(self.comm, self.fluid.problem(), &field, self.locs)
    }

    fn residual_of(&mut self, x: &[f64]) -> Result<Vec<f64>> {
        let m = self.membrane_at(x);
        let g = self.forces.forces(&m);
        let dg: Vec<[f64; 2]> = g.iter().zip(self.g_old).map(|(a, b)| [a[0] - b[0], a[1] - b[1]]).collect();
        let half = m.topology == Topology::OpenHalf;
        let u = velocities_at(self.comm, self.locator, (self.fluid.problem(), self.field), &m.points, half)?;
        let v = self.mobility(&dg)?;
        self.last = Some(x.to_vec());
        Ok((0..x.len())
            .map(|d| {
                let (p, c) = (d / 2, d % 2);
                let moved = x[d] - self.x_hat[p][c];
                if self.pinned[d] { moved } else { moved - self.tau * (u[p][c] - v[p][c]) }
            })
            .collect())
    }

    fn jacobian_product(&mut self, v: &[f64]) -> Result<Vec<f64>> {
        let mut kv = vec![[0.0; 2]; v.len() / 2];
        for b in &self.stiffness {
            for a in 0..2 {
                kv[b.row][a] += b.block[a][0] * v[2 * b.col] + b.block[a][1] * v[2 * b.col + 1];
            }
        }
        let m = self.mobility(&kv)?;
        Ok((0..v.len()).map(|d| if self.pinned[d] { v[d] } else { v[d] + self.tau * m[d / 2][d % 2] }).collect())
    }

    fn linearise(&mut self, x: &[f64]) {
        let m = self.membrane_at(x);
        let reach = self.forces.reach();
        self.stiffness = stiffness(&m, reach, |m| self.forces.forces(m));
        let n = m.n_points();
        let closed = m.topology == Topology::Closed;
        let pinned: Vec<usize> = (0..2 * n).filter(|&d| self.pinned[d]).collect();
        self.preconditioner = Some(assemble_membrane_system(n, reach, closed, &self.stiffness, self.tau, &self.model_mobility, &pinned));
    }
}

fn petsc_text(e: Error) -> String {
    e.to_string()
}

impl NonlinearProblem for MembraneStep<'_> {
    fn residual(&mut self, x: &Vector, f: &mut Vector) -> std::result::Result<(), String> {
        let xs = x.read(|a| a.to_vec()).map_err(|e| e.to_string())?;
        let r = self.residual_of(&xs).map_err(petsc_text)?;
        f.write(|a| a.copy_from_slice(&r)).map_err(|e| e.to_string())
    }

    fn jacobian(&mut self, x: &Vector, _j: &mut crate::petsc::Matrix) -> std::result::Result<bool, String> {
        let xs = x.read(|a| a.to_vec()).map_err(|e| e.to_string())?;
        self.linearise(&xs);
        Ok(true)
    }
}

impl ShellProblem for MembraneStep<'_> {
    fn apply_jacobian(&mut self, x: &Vector, y: &mut Vector) -> std::result::Result<(), String> {
        let v = x.read(|a| a.to_vec()).map_err(|e| e.to_string())?;
        let jv = self.jacobian_product(&v).map_err(petsc_text)?;
        y.write(|a| a.copy_from_slice(&jv)).map_err(|e| e.to_string())
    }

    fn apply_preconditioner(&mut self, x: &Vector, y: &mut Vector) -> std::result::Result<(), String> {
        let mut z = x.read(|a| a.to_vec()).map_err(|e| e.to_string())?;
        let pc = self.preconditioner.as_mut().ok_or("the preconditioner is applied before the first linearisation")?;
        pc.solve(&mut z).map_err(|e| format!("implicit coupling preconditioner: {e}"))?;
        y.write(|a| a.copy_from_slice(&z)).map_err(|e| e.to_string())
    }
}

/// The pinned unknowns: y of an open membrane's end points (they stay on the symmetry line).
fn pinned_unknowns(m: &Membrane) -> Vec<bool> {
    let n = m.n_points();
    let mut pinned = vec![false; 2 * n];
    if m.topology == Topology::OpenHalf {
        pinned[1] = true;
        pinned[2 * n - 1] = true;
    }
    pinned
}

/// What the implicit update of one step starts from: the fluid step u⁰ (its state in the
/// solver, its local view `field`), X_n located at `locs` with its forces `g_old` = G(X_n),
/// and the membrane's previous positions X_{n−1} for BDF2 (`history`, used when the fluid step
/// was BDF2 and the points are the same).
pub struct StepStart<'a> {
    pub locator: &'a Locator<'a>,
    pub field: &'a LocalField,
    pub locs: &'a [Location],
    pub g_old: &'a [[f64; 2]],
    pub history: Option<&'a [[f64; 2]]>,
}

/// X̂ and τ of the step (module documentation): BDF2 where the fluid step was and X_{n−1} is
/// on the same points, backward Euler otherwise.
fn step_form(x_n: &[[f64; 2]], history: Option<&[[f64; 2]]>, bdf2: Option<[f64; 3]>, dt: f64) -> (Vec<[f64; 2]>, f64) {
    match (bdf2, history.filter(|h| h.len() == x_n.len())) {
        (Some([a0, a1, a2]), Some(prev)) => {
            let hat = x_n.iter().zip(prev).map(|(x, p)| [-(a1 * x[0] + a2 * p[0]) / a0, -(a1 * x[1] + a2 * p[1]) / a0]).collect();
            (hat, dt / a0)
        }
        _ => (x_n.to_vec(), dt),
    }
}

/// The implicit update of one step from `start`. On entry `membrane` holds X_n; on success it
/// holds X_{n+1} and the fluid state is u⁰ − A⁻¹ S_n [G(X_{n+1}) − G(X_n)] (the caller solves
/// the fluid again from there with the forces G(X_{n+1})).
#[allow(clippy::too_many_arguments)]
pub fn implicit_update(
    comm: &SimpleCommunicator,
    fluid: &mut FlowSolver,
    (membrane, forces, measure): (&mut Membrane, &MembraneForces, Measure),
    start: &StepStart,
    dt: f64,
    viscosity: f64,
    settings: &ImplicitSettings,
) -> Result<ImplicitReport> {
    let n = membrane.n_points();
    let (x_hat, tau) = step_form(&membrane.points, start.history, fluid.step_coefficients(), dt);
    // the first guess: X̂ + τ u⁰(X_n)
    let u_n = velocities(comm, fluid.problem(), start.field, start.locs)?;
    let guess: Vec<f64> = x_hat.iter().zip(&u_n).flat_map(|(x, u)| [x[0] + tau * u[0], x[1] + tau * u[1]]).collect();
    let spacing = membrane.lengths().iter().sum::<f64>() / membrane.n_segments().max(1) as f64;
    let response = fluid.x.duplicate()?;
    let problem = MembraneStep {
        comm,
        fluid,
        locator: start.locator,
        field: start.field,
        locs: start.locs,
        forces,
        template: membrane.clone(),
        model_mobility: grid_mobility(membrane, measure, viscosity),
        pinned: pinned_unknowns(membrane),
        x_hat,
        g_old: start.g_old,
        tau,
        stiffness: Vec::new(),
        preconditioner: None,
        response,
        last: None,
        back_solves: 0,
    };
    let self_comm = SimpleCommunicator::self_comm();
    let mut snes = Snes::new_shell(&self_comm, problem, 2 * n, "membrane_")?;
    let atol = settings.tolerance * spacing * ((2 * n) as f64).sqrt();
    snes.set_tolerances(atol, 1e-12, 1e-14, settings.max_iterations as i32)?;
    // a Krylov solve need not go below what Newton's own test asks of F
    snes.set_linear_tolerances(settings.krylov_rtol, 0.5 * atol, 200)?;
    snes.set_from_options()?;
    let mut x = Vector::new_mpi(&self_comm, 2 * n)?;
    x.write(|a| a.copy_from_slice(&guess))?;
    let rep = snes.solve(&mut x)?;
    let xs = x.read(|a| a.to_vec())?;
    if !rep.converged {
        return Err(Error::Failed(FailureKind::CouplingDiverged, format!(
            "implicit coupling: the membrane Newton solve did not converge: {} after {} iterations, ‖F‖ = {:.3e} m (tolerance {atol:.3e} m)",
            rep.reason_name, rep.iterations, rep.residual_norm
        )));
    }
    if xs.iter().any(|v| !v.is_finite()) {
        return Err(Error::Failed(FailureKind::NotFinite, "implicit coupling: a membrane point is not finite after the update".into()));
    }
    let step = snes.problem_mut();
    if step.last.as_deref() != Some(&xs[..]) {
        step.residual_of(&xs)?;
    }
    let report = ImplicitReport { back_solves: step.back_solves };
    step.fluid.x.axpy(-1.0, &step.response)?;
    for (p, q) in membrane.points.iter_mut().enumerate() {
        *q = [xs[2 * p], xs[2 * p + 1]];
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// BDF2's X̂ and τ reproduce a quadratic path exactly: X_{n+1} = X̂ + τ X'(t_{n+1}) for
    /// X(t) = a + b t + c t², whatever the step ratio; without history (or on other points)
    /// the step is backward Euler.
    #[test]
    fn the_bdf2_form_is_exact_for_quadratic_paths() {
        let path = |t: f64| [1.0 + 2.0 * t - 3.0 * t * t, -0.5 + 0.25 * t + 4.0 * t * t];
        let speed = |t: f64| [2.0 - 6.0 * t, 0.25 + 8.0 * t];
        for (h_prev, h) in [(0.1, 0.1), (0.1, 0.2), (0.2, 0.1), (0.05, 0.13)] {
            let (t0, t1) = (0.3, 0.3 + h_prev);
            let t2 = t1 + h;
            let coeffs = crate::flow::solver::bdf2_coefficients(h / h_prev);
            let (hat, tau) = step_form(&[path(t1)], Some(&[path(t0)]), Some(coeffs), h);
            for c in 0..2 {
                let predicted = hat[0][c] + tau * speed(t2)[c];
                assert!((predicted - path(t2)[c]).abs() < 1e-13, "h_prev {h_prev}, h {h}: {predicted} vs {}", path(t2)[c]);
            }
        }
        let (hat, tau) = step_form(&[path(0.4)], Some(&[path(0.3), path(0.2)]), Some([1.5, -2.0, 0.5]), 0.1);
        assert_eq!((hat[0], tau), (path(0.4), 0.1));
        let (hat, tau) = step_form(&[path(0.4)], None, Some([1.5, -2.0, 0.5]), 0.1);
        assert_eq!((hat[0], tau), (path(0.4), 0.1));
    }
}
