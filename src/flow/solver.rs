//! Steady solve and backward-Euler stepping with the linear-extrapolation predictor (eq. 4-16),
//! Newton by PETSc SNES, LU by MUMPS unless the options database says otherwise.
//!
//! With `-pc_type fieldsplit` the PC gets the velocity and pressure dofs as the splits `u`
//! (block size 2, the near-null space of [`velocity_near_null_space`] composed on it) and `p`
//! (block size 3), and the pressure mass matrix M_p/μ ([`crate::fem::mass`], 3×3 element
//! blocks) as the preconditioning matrix of the Schur complement, so e.g.
//! `-ksp_type fgmres -pc_type fieldsplit -pc_fieldsplit_type schur
//! -pc_fieldsplit_schur_fact_type upper -fieldsplit_u_ksp_type preonly -fieldsplit_u_pc_type hypre
//! -fieldsplit_u_pc_hypre_type boomeramg -fieldsplit_p_ksp_type preonly
//! -fieldsplit_p_pc_type pbjacobi` runs without MUMPS.

use super::bc::BoundaryConditions;
use super::problem::FluidProblem;
use crate::error::{Error, FailureKind, Result};
use crate::fem::geometry::Geometry;
use crate::fem::kernels::FluidParams;
use crate::mesh::{DofLayout, StructuredMesh};
use crate::fem::mass::pressure_mass;
use crate::petsc::{IndexSet, Matrix, NullSpace, Petsc, Snes, SolveReport, Vector};
use mpi::topology::SimpleCommunicator;
use std::time::Instant;

/// What one nonlinear solve did.
#[derive(Debug, Clone)]
pub struct StepReport {
    pub newton_its: i32,
    pub ksp_its: i32,
    pub jacobian_assemblies: usize,
    pub residual_norm: f64,
    pub wall_s: f64,
}

/// The fluid solver: SNES over the `FluidProblem`, the current and previous states.
pub struct FlowSolver {
    pub snes: Snes<FluidProblem>,
    /// Current state u_k (velocity and pressure).
    pub x: Vector,
    /// Linear solves (KSP iterations) over the run: back-solves with the default MUMPS LU.
    pub linear_solves: usize,
    x_prev: Vector,
    work: Vector,
    /// The right-hand side of [`FlowSolver::force_response`] (made at its first use).
    rhs: Option<Vector>,
    /// The time scheme, and the BDF2 step just begun: (α0, α1, α2) (None: backward Euler).
    scheme: TimeScheme,
    step_coefficients: Option<[f64; 3]>,
    dt_prev: Option<f64>,
    /// ‖R‖ of the impulsively started flow (Dirichlet values, zero interior): the scale of the
    /// absolute Newton tolerance.
    pub reference_norm: f64,
    /// Newton iterations after which the kept Jacobian is refreshed for the next step.
    refresh_after: usize,
    /// Absolute tolerances of steady solves and of time steps; None when `-snes_atol` was given.
    atol: Option<(f64, f64)>,
}

/// The time discretisation of a transient step (`time.scheme`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TimeScheme {
    /// Backward Euler, first order (the thesis's, section 4.3).
    #[default]
    BackwardEuler,
    /// Variable-step BDF2, second order: backward Euler for a step without history.
    Bdf2,
}

/// The coefficients (α0, α1, α2) of variable-step BDF2 for the step ratio ω = Δt_{n+1}/Δt_n:
/// y' (t_{n+1}) ≈ [α0 y_{n+1} + α1 y_n + α2 y_{n−1}] / Δt_{n+1}, exact for quadratics, with
/// α0 = (1 + 2ω)/(1 + ω), α1 = −(1 + ω), α2 = ω²/(1 + ω).
pub fn bdf2_coefficients(omega: f64) -> [f64; 3] {
    [(1.0 + 2.0 * omega) / (1.0 + omega), -(1.0 + omega), omega * omega / (1.0 + omega)]
}

/// Options for the nonlinear solver.
#[derive(Debug, Clone, Copy)]
pub struct SolverOptions {
    /// Steady Newton tolerance relative to `reference_norm`.
    pub tolerance: f64,
    /// Time-step Newton tolerance relative to `reference_norm`.
    pub step_tolerance: f64,
    pub reuse_jacobian: bool,
    pub refresh_after: usize,
    pub scheme: TimeScheme,
}

/// Owned velocity dofs of `layout`'s rank (they come first in its range) and the first
/// pressure dof of that rank in the pressure-only numbering (all ranks' pressure dofs in
/// rank order).
fn velocity_count_and_pressure_start(layout: &DofLayout) -> (usize, usize) {
    let nu = |r: usize| 2 * (layout.node_cols[r].1 - layout.node_cols[r].0) * (2 * layout.ney + 1);
    let p_start = (0..layout.rank).map(|r| layout.n_owned_by(r) - nu(r)).sum();
    (nu(layout.rank), p_start)
}

/// M_p/μ over this rank's elements (one 3×3 block each, [`pressure_mass`]), rows and
/// columns in the pressure-only numbering of the `p` split, block size 3 (an element's
/// pressure dofs), so `-fieldsplit_p_pc_type pbjacobi` applies its exact inverse.
fn pressure_mass_matrix(comm: &SimpleCommunicator, problem: &FluidProblem) -> Result<Matrix> {
    let layout = &problem.layout;
    let (nu, p_start) = velocity_count_and_pressure_start(layout);
    let np = layout.n_owned() - nu;
    let p_first = layout.offset[layout.rank] + nu;
    let mut mp = Matrix::new_aij_blocked(comm, np, 3, &vec![3; np], &vec![0; np])?;
    let inv_mu = 1.0 / problem.params.viscosity;
    for e in &problem.elements {
        let m = pressure_mass(&e.geom);
        let rows: Vec<i32> = (0..3).map(|k| (e.cols[18 + k] as usize - p_first + p_start) as i32).collect();
        let vals: Vec<f64> = m.iter().flatten().map(|v| v * inv_mu).collect();
        mp.add_values(&rows, &rows, &vals)?;
    }
    mp.assemble()?;
    Ok(mp)
}

/// The near-null space of the velocity block for AMG, over this rank's velocity dofs (node
/// by node, x then y): the rigid-body modes of the nodes (two translations and the rotation)
/// in planar scenes, the two translations in axisymmetric ones (a rotation of the (z, r)
/// half-plane is no motion of the axisymmetric fluid).
fn velocity_near_null_space(comm: &SimpleCommunicator, mesh: &StructuredMesh, problem: &FluidProblem) -> Result<NullSpace> {
    let layout = &problem.layout;
    let (nu, _) = velocity_count_and_pressure_start(layout);
    let (c0, c1) = layout.node_cols[layout.rank];
    if problem.geometry == Geometry::Planar {
        let mut coords = Vector::new_mpi(comm, nu)?;
        coords.set_block_size(2)?;
        coords.write(|a| {
            let nodes = (c0..c1).flat_map(|i| (0..mesh.nodes_per_column()).map(move |j| (i, j)));
            for (k, (i, j)) in nodes.enumerate() {
                a[2 * k..2 * k + 2].copy_from_slice(&mesh.nodes[mesh.node_index(i, j)]);
            }
        })?;
        return Ok(NullSpace::rigid_body(&coords)?);
    }
    let scale = 1.0 / ((mesh.node_columns() * mesh.nodes_per_column()) as f64).sqrt();
    let mut modes = Vec::with_capacity(2);
    for c in 0..2 {
        let mut v = Vector::new_mpi(comm, nu)?;
        v.write(|a| a.iter_mut().enumerate().for_each(|(k, x)| *x = if k % 2 == c { scale } else { 0.0 }))?;
        modes.push(v);
    }
    Ok(NullSpace::from_vectors(comm, &modes)?)
}

/// If the options database chose `-pc_type fieldsplit`: the splits `u` (velocity dofs, block
/// size 2, [`velocity_near_null_space`] composed on it) and `p` (pressure dofs, block size 3)
/// and M_p/μ as the Schur-complement preconditioning matrix (`PC_FIELDSPLIT_SCHUR_PRE_USER`;
/// the options can still choose another). Returns whether the PC is a fieldsplit.
fn configure_fieldsplit(comm: &SimpleCommunicator, mesh: &StructuredMesh, snes: &mut Snes<FluidProblem>) -> Result<bool> {
    if snes.pc_type()? != "fieldsplit" {
        return Ok(false);
    }
    let layout = &snes.problem().layout;
    let (nu, _) = velocity_count_and_pressure_start(layout);
    let first = layout.offset[layout.rank];
    let mut u = IndexSet::stride(comm, nu, first, 1)?;
    u.set_block_size(2)?;
    u.compose_near_null_space(&velocity_near_null_space(comm, mesh, snes.problem())?)?;
    let mut p = IndexSet::stride(comm, layout.n_owned() - nu, first + nu, 1)?;
    p.set_block_size(3)?;
    let mp = pressure_mass_matrix(comm, snes.problem())?;
    Ok(snes.set_fieldsplit(&[("u", &u), ("p", &p)], Some(&mp))?)
}

impl FlowSolver {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        petsc: &Petsc,
        mesh: &StructuredMesh,
        layout: DofLayout,
        geometry: Geometry,
        params: FluidParams,
        bc: &BoundaryConditions,
        body_force: Option<&dyn Fn([f64; 2]) -> [f64; 2]>,
        opts: SolverOptions,
    ) -> Result<FlowSolver> {
        let comm = petsc.world();
        let mut problem = FluidProblem::new(comm, mesh, layout, geometry, params, bc, body_force)?;
        problem.jacobian.reuse = opts.reuse_jacobian;
        problem.jacobian.refresh_after = opts.refresh_after;
        let (d_nnz, o_nnz) = problem.preallocation(mesh, bc);
        let n = problem.layout.n_owned();
        let jac = Matrix::new_aij(comm, n, &d_nnz, &o_nnz)?;
        let mut x = Vector::new_mpi(comm, n)?;
        x.set_all(0.0)?;
        problem.apply_dirichlet(&mut x)?;
        let mut f = x.duplicate()?;
        use crate::petsc::NonlinearProblem;
        problem.residual(&x, &mut f).map_err(Error::Solve)?;
        let reference_norm = f.norm2()?;
        let mut snes = Snes::new(comm, problem, &x, jac)?;
        let floor = 1e-300;
        let atol_steady = (opts.tolerance * reference_norm).max(floor);
        let atol_step = (opts.step_tolerance * reference_norm).max(floor);
        snes.set_tolerances(atol_steady, 1e-12, 1e-10, 50)?;
        snes.set_from_options()?;
        configure_fieldsplit(comm, mesh, &mut snes)?;
        let atol = if petsc.has_option("-snes_atol") { None } else { Some((atol_steady, atol_step)) };
        let x_prev = x.duplicate()?;
        let work = x.duplicate()?;
        Ok(FlowSolver { snes, x, linear_solves: 0, x_prev, work, rhs: None, scheme: opts.scheme, step_coefficients: None, dt_prev: None, reference_norm, refresh_after: opts.refresh_after, atol })
    }

    pub fn problem(&self) -> &FluidProblem {
        self.snes.problem()
    }

    fn solve_from(&mut self, what: &str) -> Result<(SolveReport, StepReport)> {
        let t = Instant::now();
        let before = self.snes.problem().stats.jacobians;
        self.snes.problem_mut().jacobian.calls_since_refresh = 0;
        let rep = self.snes.solve(&mut self.x)?;
        self.linear_solves += rep.linear_iterations.max(0) as usize;
        let step = StepReport {
            newton_its: rep.iterations,
            ksp_its: rep.linear_iterations,
            jacobian_assemblies: self.snes.problem().stats.jacobians - before,
            residual_norm: rep.residual_norm,
            wall_s: t.elapsed().as_secs_f64(),
        };
        let _ = what;
        Ok((rep, step))
    }

    /// Solve the steady problem by full Newton from the current state.
    pub fn solve_steady(&mut self) -> Result<StepReport> {
        {
            let p = self.snes.problem_mut();
            p.inv_dt = None;
            p.jacobian.valid = false;
        }
        if let Some((a, _)) = self.atol {
            self.snes.set_abs_tolerance(a)?;
        }
        let reuse = self.snes.problem().jacobian.reuse;
        self.snes.problem_mut().jacobian.reuse = false;
        let out = self.solve_from("steady");
        self.snes.problem_mut().jacobian.reuse = reuse;
        self.snes.problem_mut().jacobian.valid = false;
        let (rep, step) = out?;
        if !rep.converged {
            return Err(Error::Failed(FailureKind::NewtonDiverged, format!(
                "steady Newton solve did not converge: {} after {} iterations, ‖R‖ = {:.3e}",
                rep.reason_name, rep.iterations, rep.residual_norm
            )));
        }
        Ok(step)
    }

    /// y = A⁻¹ S g: the fluid's response to the extra point forces `list` through the kept
    /// Jacobian A of the last Newton iteration (one back-solve with the default LU); the
    /// velocity of the state changes by −y when the forces are added.
    pub fn force_response(&mut self, list: &[(usize, [f64; 9], [f64; 2])], y: &mut Vector) -> Result<()> {
        let mut b = std::mem::replace(&mut self.rhs, None).map_or_else(|| self.x.duplicate(), Ok)?;
        self.snes.problem_mut().spread(list, &mut b)?;
        let its = self.snes.linear_solve(&b, y);
        self.rhs = Some(b);
        self.linear_solves += its? as usize;
        Ok(())
    }

    /// Solve the current step again from the current state (set by the caller, e.g. u⁰
    /// corrected for changed point forces) with the current point forces, keeping the step's
    /// old state and the predictor history; on failure the state is left at u_k.
    pub fn resolve_step(&mut self) -> Result<StepReport> {
        let (rep, step) = self.solve_from("resolve")?;
        self.finish_step_solve(&rep, step, "the fluid solve with the implicit update's forces")
    }

    /// The end of a step's Newton solve: on failure the state back at u_k and a
    /// `newton_diverged` error naming `what`; else the kept Jacobian marked for refreshing when
    /// Newton needed `refresh_after` iterations.
    fn finish_step_solve(&mut self, rep: &SolveReport, step: StepReport, what: &str) -> Result<StepReport> {
        if !rep.converged {
            self.x.copy_from(&self.x_prev)?;
            return Err(Error::Failed(FailureKind::NewtonDiverged, format!(
                "{what} did not converge: {} after {} iterations, ‖R‖ = {:.3e}",
                rep.reason_name, rep.iterations, rep.residual_norm
            )));
        }
        if step.newton_its as usize >= self.refresh_after {
            self.snes.problem_mut().jacobian.valid = false;
        }
        Ok(step)
    }

    /// The time term of the step from u_k (= `x`) with size `dt`: backward Euler
    /// ρ (u − u_k)/Δt, or BDF2 (with a previous step) ρ [α0 u + α1 u_k + α2 u_{k−1}]/Δt written
    /// as ρ (α0/Δt) (u − u*) with u* = −(α1 u_k + α2 u_{k−1})/α0, so the element kernels are
    /// those of backward Euler. Sets u* as the problem's old state; returns the factor of the
    /// time term (1/Δt or α0/Δt).
    fn set_time_term(&mut self, dt: f64) -> Result<f64> {
        self.step_coefficients = match (self.scheme, self.dt_prev) {
            (TimeScheme::Bdf2, Some(d)) => Some(bdf2_coefficients(dt / d)),
            _ => None,
        };
        let Some([a0, a1, a2]) = self.step_coefficients else {
            self.snes.problem_mut().set_old_state(&self.x)?;
            return Ok(1.0 / dt);
        };
        self.work.copy_from(&self.x)?;
        self.work.scale(-a1 / a0)?;
        self.work.axpy(-a2 / a0, &self.x_prev)?;
        self.snes.problem_mut().set_old_state(&self.work)?;
        Ok(a0 / dt)
    }

    /// The BDF2 coefficients (α0, α1, α2) of the step just taken; None for a backward-Euler
    /// step (the scheme, or a BDF2 run's first step and the step after a retry or restart).
    pub fn step_coefficients(&self) -> Option<[f64; 3]> {
        self.step_coefficients
    }

    /// The time scheme of the steps.
    pub fn scheme(&self) -> TimeScheme {
        self.scheme
    }

    /// Δt of the last step, None when the next step has no history (the first, after a retry
    /// or a restart of the history).
    pub fn last_step(&self) -> Option<f64> {
        self.dt_prev
    }

    /// Forget the previous state (the next step's predictor is u_k itself).
    pub fn reset_history(&mut self) {
        self.dt_prev = None;
    }

    /// Take back the last step: u_k again, with no predictor history (adaptive Δt retries).
    pub fn undo_step(&mut self) -> Result<()> {
        self.x.copy_from(&self.x_prev)?;
        self.dt_prev = None;
        Ok(())
    }

    /// The previous state u_{k−1} and step Δt_k of the predictor.
    pub fn history(&self) -> (&Vector, Option<f64>) {
        (&self.x_prev, self.dt_prev)
    }

    /// Restore a checkpointed state: u_k, u_{k−1}, Δt_k (owned entries), and, when the
    /// interrupted run kept a Jacobian, the state it was assembled at and 1/Δt it was built
    /// for (reassembled at the first Newton iteration).
    pub fn restore(&mut self, x: &[f64], x_prev: &[f64], dt_prev: Option<f64>, jacobian: Option<(&[f64], f64)>) -> Result<()> {
        self.x.write(|a| a.copy_from_slice(x))?;
        self.x_prev.write(|a| a.copy_from_slice(x_prev))?;
        self.dt_prev = dt_prev;
        let p = self.snes.problem_mut();
        p.jacobian.valid = false;
        p.pending_jacobian = None;
        if let Some((xj, inv_dt)) = jacobian {
            let mut v = self.x.duplicate()?;
            v.write(|a| a.copy_from_slice(xj))?;
            p.pending_jacobian = Some(v);
            p.inv_dt = Some(inv_dt);
            p.jacobian.valid = true;
        }
        Ok(())
    }

    /// The fluid at rest with the boundary values switched on (the start of a transient run).
    pub fn reset_to_rest(&mut self) -> Result<()> {
        self.x.set_all(0.0)?;
        self.snes.problem().apply_dirichlet(&mut self.x)?;
        self.x_prev.copy_from(&self.x)?;
        self.dt_prev = None;
        Ok(())
    }

    /// One backward-Euler step of size `dt` from the current state (section 4.3): predictor by
    /// linear extrapolation (eq. 4-16), then Newton. A step that fails with a kept Jacobian is
    /// retried once with a fresh one; on final failure the state is left at u_k.
    pub fn step(&mut self, dt: f64) -> Result<StepReport> {
        let inv_dt = self.set_time_term(dt)?;
        if let Some((_, a)) = self.atol {
            self.snes.set_abs_tolerance(a)?;
        }
        {
            let p = self.snes.problem_mut();
            if p.inv_dt != Some(inv_dt) {
                p.inv_dt = Some(inv_dt);
                p.jacobian.valid = false;
            }
        }
        // work = u_k − u_{k−1}; x_prev = u_k; x = u_k + (Δt_{k+1}/Δt_k) work.
        let ratio = self.dt_prev.map(|d| dt / d);
        self.work.copy_from(&self.x)?;
        self.work.axpy(-1.0, &self.x_prev)?;
        self.x_prev.copy_from(&self.x)?;
        if let Some(r) = ratio {
            self.x.axpy(r, &self.work)?;
        }
        // keep the predictor for a retry
        self.work.copy_from(&self.x)?;
        let (mut rep, mut step) = self.solve_from("step")?;
        if !rep.converged && step.jacobian_assemblies == 0 {
            self.snes.problem_mut().jacobian.valid = false;
            self.x.copy_from(&self.work)?;
            let (r2, s2) = self.solve_from("retry")?;
            step.newton_its += s2.newton_its;
            step.ksp_its += s2.ksp_its;
            step.jacobian_assemblies += s2.jacobian_assemblies;
            step.wall_s += s2.wall_s;
            step.residual_norm = s2.residual_norm;
            rep = r2;
        }
        let step = self.finish_step_solve(&rep, step, "Newton")?;
        self.dt_prev = Some(dt);
        Ok(step)
    }
}
