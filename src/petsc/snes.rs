//! Nonlinear solvers (`SNES`) driven by a Rust [`NonlinearProblem`].

use std::ffi::{c_void, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

use mpi::raw::AsRaw;
use mpi::topology::SimpleCommunicator;

use super::error::{check, set_first_message, ERR_USER};
use super::ksp::{direct_lu, factor_state};
use super::{c_string, petsc_alive, sys, IndexSet, Matrix, Result, Vector, PETSC_DEFAULT};

/// Outcome of [`Snes::solve`]. Divergence is reported here, not as an error.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveReport {
    /// `reason > 0`.
    pub converged: bool,
    /// `SNESConvergedReason` value.
    pub reason: i32,
    /// Its name, e.g. `CONVERGED_FNORM_RELATIVE`, `DIVERGED_MAX_IT`.
    pub reason_name: String,
    /// Newton iterations.
    pub iterations: i32,
    /// Linear iterations summed over the Newton iterations.
    pub linear_iterations: i32,
    /// Final residual 2-norm.
    pub residual_norm: f64,
}

/// The user side of a SNES: one residual and one Jacobian callback.
pub trait NonlinearProblem {
    /// `f <- F(x)`. `x` and `f` are non-owning views of PETSc's vectors.
    fn residual(&mut self, x: &Vector, f: &mut Vector) -> std::result::Result<(), String>;

    /// Fill `j` (preallocated; the callee zeroes, fills and assembles it) and return
    /// `Ok(true)`, or leave it untouched and return `Ok(false)` to keep the previous
    /// Jacobian and its LU factorisation.
    ///
    /// Keeping works because `PCSetUp` skips refactoring when the matrix object state
    /// is unchanged (PETSc logs "Leaving PC with identical preconditioner since operator
    /// is unchanged" under `-info`); the factor matrix state from
    /// [`Snes::factor_state`] stays the same, and this is checked in the unit tests.
    fn jacobian(&mut self, x: &Vector, j: &mut Matrix) -> std::result::Result<bool, String>;
}

pub(super) struct Context<P> {
    pub(super) problem: P,
    pub(super) residual_evaluations: usize,
    pub(super) jacobian_evaluations: usize,
    pub(super) jacobian_assemblies: usize,
}

/// A PETSc `SNES` owning its problem, Jacobian matrix and residual work vector.
pub struct Snes<P: NonlinearProblem> {
    pub(super) raw: sys::SNES,
    /// From `Box::into_raw`: a stable address handed to PETSc as the callback context.
    pub(super) ctx: *mut Context<P>,
    pub(super) jacobian: Matrix,
    pub(super) _residual: Vector,
}

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".to_string()
    }
}

pub(super) fn callback_result<T>(
    what: &str,
    out: std::thread::Result<std::result::Result<T, String>>,
) -> std::result::Result<T, sys::PetscErrorCode> {
    match out {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(msg)) => {
            set_first_message(format!("{what} callback failed: {msg}"));
            Err(ERR_USER)
        }
        Err(p) => {
            set_first_message(format!("{what} callback panicked: {}", panic_text(p.as_ref())));
            Err(ERR_USER)
        }
    }
}

pub(super) unsafe extern "C" fn residual_callback<P: NonlinearProblem>(
    _snes: sys::SNES,
    x: sys::Vec,
    f: sys::Vec,
    ctx: *mut c_void,
) -> sys::PetscErrorCode {
    // SAFETY: `ctx` is the live `Context<P>` registered in `Snes::new`; PETSc calls
    // back only from within `SNESSolve`, while `Snes` is mutably borrowed.
    let ctx = unsafe { &mut *(ctx as *mut Context<P>) };
    ctx.residual_evaluations += 1;
    let xv = Vector::view(x);
    let mut fv = Vector::view(f);
    let out = catch_unwind(AssertUnwindSafe(|| ctx.problem.residual(&xv, &mut fv)));
    match callback_result("residual", out) {
        Ok(()) => 0,
        Err(code) => code,
    }
}

pub(super) unsafe extern "C" fn jacobian_callback<P: NonlinearProblem>(
    _snes: sys::SNES,
    x: sys::Vec,
    a: sys::Mat,
    p: sys::Mat,
    ctx: *mut c_void,
) -> sys::PetscErrorCode {
    // SAFETY: as in `residual_callback`.
    let ctx = unsafe { &mut *(ctx as *mut Context<P>) };
    ctx.jacobian_evaluations += 1;
    let xv = Vector::view(x);
    let mut pm = Matrix::view(p);
    let out = catch_unwind(AssertUnwindSafe(|| ctx.problem.jacobian(&xv, &mut pm)));
    match callback_result("jacobian", out) {
        Ok(reassembled) => {
            if reassembled {
                ctx.jacobian_assemblies += 1;
            }
            if a != p {
                // A distinct operator (e.g. -snes_mf_operator) must be assembled each time.
                let mut am = Matrix::view(a);
                if let Err(e) = am.assemble() {
                    set_first_message(e.message);
                    return e.code;
                }
            }
            0
        }
        Err(code) => code,
    }
}

impl<P: NonlinearProblem> Snes<P> {
    /// `SNESCreate`; residual work vector duplicated from `r_template`; Jacobian `j`
    /// (owned by the `Snes`) as both operator and preconditioning matrix; the KSP set
    /// up as preonly + LU + MUMPS with `KSPSetErrorIfNotConverged(true)` (so a failed
    /// linear solve is an `Err`). Call [`Snes::set_from_options`] afterwards.
    pub fn new(comm: &SimpleCommunicator, problem: P, r_template: &Vector, j: Matrix) -> Result<Snes<P>> {
        let residual = r_template.duplicate()?;
        let mut raw: sys::SNES = std::ptr::null_mut();
        // SAFETY: valid communicator and out-pointer.
        check(unsafe { sys::SNESCreate(comm.as_raw(), &mut raw) })?;
        let ctx = Box::into_raw(Box::new(Context {
            problem,
            residual_evaluations: 0,
            jacobian_evaluations: 0,
            jacobian_assemblies: 0,
        }));
        let snes = Snes {
            raw,
            ctx,
            jacobian: j,
            _residual: residual,
        };
        let mut ksp: sys::KSP = std::ptr::null_mut();
        // SAFETY: valid SNES, vector and matrix; `ctx` lives until `Drop`, after SNESDestroy.
        unsafe {
            check(sys::SNESSetFunction(
                raw,
                snes._residual.as_raw(),
                Some(residual_callback::<P>),
                ctx as *mut c_void,
            ))?;
            let jm = snes.jacobian.as_raw();
            check(sys::SNESSetJacobian(raw, jm, jm, Some(jacobian_callback::<P>), ctx as *mut c_void))?;
            check(sys::SNESGetKSP(raw, &mut ksp))?;
        }
        direct_lu(ksp)?;
        Ok(snes)
    }

    /// `SNESSetTolerances` (function evaluations limit left at PETSc's default).
    pub fn set_tolerances(&mut self, atol: f64, rtol: f64, stol: f64, max_it: i32) -> Result<()> {
        // SAFETY: valid SNES.
        check(unsafe { sys::SNESSetTolerances(self.raw, atol, rtol, stol, max_it, PETSC_DEFAULT) })
    }

    /// Change only the absolute tolerance (`SNESSetTolerances` with `PETSC_DEFAULT` for the
    /// others, which leaves them as they are).
    pub fn set_abs_tolerance(&mut self, atol: f64) -> Result<()> {
        let keep = PETSC_DEFAULT as f64;
        // SAFETY: valid SNES.
        check(unsafe { sys::SNESSetTolerances(self.raw, atol, keep, keep, PETSC_DEFAULT, PETSC_DEFAULT) })
    }

    /// `SNESSetFromOptions` (also configures the KSP/PC): options override the code.
    pub fn set_from_options(&mut self) -> Result<()> {
        // SAFETY: valid SNES.
        check(unsafe { sys::SNESSetFromOptions(self.raw) })
    }

    /// `SNESSolve(snes, NULL, x)` from the initial guess in `x`. Non-convergence is
    /// `Ok` with `converged == false`; PETSc errors and callback errors are `Err`.
    pub fn solve(&mut self, x: &mut Vector) -> Result<SolveReport> {
        let mut reason: sys::SNESConvergedReason::Type = 0;
        let mut iterations = 0;
        let mut linear_iterations = 0;
        let mut residual_norm = 0.0;
        let name;
        // SAFETY: valid SNES and vector; SNESConvergedReasons is indexable by any
        // SNESConvergedReason value (PETSc offsets the table).
        unsafe {
            check(sys::SNESSolve(self.raw, std::ptr::null_mut(), x.as_raw()))?;
            check(sys::SNESGetConvergedReason(self.raw, &mut reason))?;
            check(sys::SNESGetIterationNumber(self.raw, &mut iterations))?;
            check(sys::SNESGetLinearSolveIterations(self.raw, &mut linear_iterations))?;
            check(sys::SNESGetFunctionNorm(self.raw, &mut residual_norm))?;
            let table = sys::SNESConvergedReasons;
            let p = *table.offset(reason as isize);
            name = if p.is_null() {
                format!("reason {reason}")
            } else {
                CStr::from_ptr(p).to_string_lossy().into_owned()
            };
        }
        Ok(SolveReport {
            converged: reason > 0,
            reason,
            reason_name: name,
            iterations,
            linear_iterations,
            residual_norm,
        })
    }

    /// The user problem.
    pub fn problem(&self) -> &P {
        // SAFETY: `ctx` is valid until Drop; callbacks only run inside `solve(&mut self)`.
        unsafe { &(*self.ctx).problem }
    }

    /// The user problem, mutably.
    pub fn problem_mut(&mut self) -> &mut P {
        // SAFETY: as in `problem`, with exclusive access through `&mut self`.
        unsafe { &mut (*self.ctx).problem }
    }

    /// The Jacobian matrix (as last filled by the callback).
    pub fn jacobian(&self) -> &Matrix {
        &self.jacobian
    }

    /// Residual callback invocations so far.
    pub fn residual_evaluations(&self) -> usize {
        // SAFETY: as in `problem`.
        unsafe { (*self.ctx).residual_evaluations }
    }

    /// Jacobian callback invocations so far.
    pub fn jacobian_evaluations(&self) -> usize {
        // SAFETY: as in `problem`.
        unsafe { (*self.ctx).jacobian_evaluations }
    }

    /// Jacobian callbacks that returned `Ok(true)` (reassembled) so far.
    pub fn jacobian_assemblies(&self) -> usize {
        // SAFETY: as in `problem`.
        unsafe { (*self.ctx).jacobian_assemblies }
    }

    /// The PC of the SNES's KSP (borrowed).
    fn pc(&self) -> Result<sys::PC> {
        let mut ksp: sys::KSP = std::ptr::null_mut();
        let mut pc: sys::PC = std::ptr::null_mut();
        // SAFETY: valid SNES; KSP and PC are borrowed from it.
        unsafe {
            check(sys::SNESGetKSP(self.raw, &mut ksp))?;
            check(sys::KSPGetPC(ksp, &mut pc))?;
        }
        Ok(pc)
    }

    /// Type of the preconditioner of the linear solves (`"lu"`, `"fieldsplit"`, …; `""`
    /// while none is set), as the options database left it after
    /// [`Snes::set_from_options`].
    pub fn pc_type(&self) -> Result<String> {
        let pc = self.pc()?;
        let mut t: sys::PCType = std::ptr::null();
        // SAFETY: valid PC; the type name is owned by PETSc and copied at once.
        check(unsafe { sys::PCGetType(pc, &mut t) })?;
        if t.is_null() {
            return Ok(String::new());
        }
        // SAFETY: a NUL-terminated name owned by PETSc, read before any other PETSc call.
        Ok(unsafe { CStr::from_ptr(t) }.to_string_lossy().into_owned())
    }

    /// Hand a `PCFIELDSPLIT` its fields: `PCFieldSplitSetIS` for each `(name, is)` (the
    /// sub-solvers get the options prefix `fieldsplit_<name>_`) and, with `schur_pre`, the
    /// matrix that preconditions the Schur complement
    /// (`PCFieldSplitSetSchurPre(pc, PC_FIELDSPLIT_SCHUR_PRE_USER, schur_pre)`; the PC keeps
    /// a reference). `PCSetFromOptions` follows, so the options database still decides
    /// (e.g. `-pc_fieldsplit_schur_precondition selfp` overrides the user matrix). Call after
    /// [`Snes::set_from_options`]; returns false and does nothing for any other PC type.
    pub fn set_fieldsplit(&mut self, splits: &[(&str, &IndexSet)], schur_pre: Option<&Matrix>) -> Result<bool> {
        if self.pc_type()? != "fieldsplit" {
            return Ok(false);
        }
        let pc = self.pc()?;
        for (name, is) in splits {
            let n = c_string(name)?;
            // SAFETY: valid PC and IS; PETSc copies the name and references the IS.
            check(unsafe { sys::PCFieldSplitSetIS(pc, n.as_ptr(), is.as_raw()) })?;
        }
        if let Some(m) = schur_pre {
            let user = sys::PCFieldSplitSchurPreType::PC_FIELDSPLIT_SCHUR_PRE_USER;
            // SAFETY: valid PC and matrix; PETSc references the matrix.
            check(unsafe { sys::PCFieldSplitSetSchurPre(pc, user, m.as_raw()) })?;
        }
        // SAFETY: valid PC.
        check(unsafe { sys::PCSetFromOptions(pc) })?;
        Ok(true)
    }

    /// One linear solve `J y = b` with the KSP of the last Newton iteration, i.e. with the
    /// kept factorisation of the last assembled Jacobian (a back-solve with the default LU);
    /// returns the KSP iterations (1 for preonly).
    pub fn linear_solve(&mut self, b: &Vector, y: &mut Vector) -> Result<i32> {
        let mut ksp: sys::KSP = std::ptr::null_mut();
        let mut its = 0;
        // SAFETY: valid SNES and vectors; the KSP is borrowed from the SNES and was set up by
        // its last solve (a KSP never set up is set up here, from the current Jacobian).
        unsafe {
            check(sys::SNESGetKSP(self.raw, &mut ksp))?;
            check(sys::KSPSolve(ksp, b.as_raw(), y.as_raw()))?;
            check(sys::KSPGetIterationNumber(ksp, &mut its))?;
        }
        Ok(its.max(1))
    }

    /// State of the LU factor matrix (`None` before the first factorisation or
    /// with a non-factor PC); unchanged between solves means no refactorisation.
    pub fn factor_state(&self) -> Result<Option<i64>> {
        let mut ksp: sys::KSP = std::ptr::null_mut();
        // SAFETY: valid SNES; the KSP is borrowed from it.
        check(unsafe { sys::SNESGetKSP(self.raw, &mut ksp) })?;
        factor_state(ksp)
    }
}

impl<P: NonlinearProblem> Drop for Snes<P> {
    fn drop(&mut self) {
        if petsc_alive() {
            // SAFETY: owned handle, destroyed once; no callback can run afterwards.
            unsafe { sys::SNESDestroy(&mut self.raw) };
        }
        // SAFETY: `ctx` came from Box::into_raw and is freed once.
        drop(unsafe { Box::from_raw(self.ctx) });
    }
}
