//! A Newton–Krylov SNES whose Jacobian is known only by its action (a `MATSHELL`) and whose
//! preconditioner is user code (a `PCSHELL`): for small nonlinear systems in which each
//! Jacobian product costs a solve of another, larger system (the implicit membrane update:
//! one fluid back-solve per product). Everything else — the Krylov method, its tolerances,
//! the line search, monitors — comes from the options database under the SNES's prefix.

use std::ffi::c_void;

use mpi::raw::AsRaw;
use mpi::topology::SimpleCommunicator;

use super::error::check;
use super::snes::{callback_result, jacobian_callback, residual_callback, Context};
use super::{c_string, sys, to_int, Matrix, NonlinearProblem, Result, Snes, Vector};

/// A [`NonlinearProblem`] whose Jacobian is applied, never assembled: `jacobian` is called
/// once per Newton iteration to take the new linearisation point (and rebuild whatever the
/// preconditioner needs); the matrix it receives is the shell and is left alone.
pub trait ShellProblem: NonlinearProblem {
    /// `y <- J x`, J the Jacobian at the point of the last `jacobian` call.
    fn apply_jacobian(&mut self, x: &Vector, y: &mut Vector) -> std::result::Result<(), String>;
    /// `y <- P⁻¹ x`, the (right) preconditioner of the Krylov solves.
    fn apply_preconditioner(&mut self, x: &Vector, y: &mut Vector) -> std::result::Result<(), String>;
}

/// Run `f` on the problem behind `ctx` with views of `x` and `y`, catching a panic; the
/// PETSc error code of the callback (`what` names it in the message).
fn shell_call<P: ShellProblem>(
    ctx: *mut c_void,
    (x, y): (sys::Vec, sys::Vec),
    what: &str,
    f: impl FnOnce(&mut P, &Vector, &mut Vector) -> std::result::Result<(), String>,
) -> sys::PetscErrorCode {
    // SAFETY: `ctx` is the live `Context<P>` registered in `Snes::new_shell`; PETSc calls the
    // shell's operations only from within `SNESSolve`, one at a time.
    let ctx = unsafe { &mut *(ctx as *mut Context<P>) };
    let xv = Vector::view(x);
    let mut yv = Vector::view(y);
    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(&mut ctx.problem, &xv, &mut yv)));
    match callback_result(what, out) {
        Ok(()) => 0,
        Err(code) => code,
    }
}

unsafe extern "C" fn shell_mult<P: ShellProblem>(a: sys::Mat, x: sys::Vec, y: sys::Vec) -> sys::PetscErrorCode {
    let mut ctx: *mut c_void = std::ptr::null_mut();
    // SAFETY: `a` is the shell made in `Snes::new_shell`, its context the `Context<P>`.
    let code = unsafe { sys::MatShellGetContext(a, &mut ctx as *mut *mut c_void as *mut c_void) };
    if code != 0 {
        return code;
    }
    shell_call::<P>(ctx, (x, y), "Jacobian product", |p, x, y| p.apply_jacobian(x, y))
}

unsafe extern "C" fn shell_apply<P: ShellProblem>(pc: sys::PC, x: sys::Vec, y: sys::Vec) -> sys::PetscErrorCode {
    let mut ctx: *mut c_void = std::ptr::null_mut();
    // SAFETY: `pc` is the shell PC set up in `Snes::new_shell` with the `Context<P>`.
    let code = unsafe { sys::PCShellGetContext(pc, &mut ctx as *mut *mut c_void as *mut c_void) };
    if code != 0 {
        return code;
    }
    shell_call::<P>(ctx, (x, y), "preconditioner", |p, x, y| p.apply_preconditioner(x, y))
}

impl<P: ShellProblem> Snes<P> {
    /// A SNES of `n` unknowns per rank on `comm` (usually `PETSC_COMM_SELF`: a problem
    /// replicated on every rank), Jacobian a `MATSHELL` applying
    /// [`ShellProblem::apply_jacobian`], KSP GMRES with a `PCSHELL` applying
    /// [`ShellProblem::apply_preconditioner`], options prefix `prefix` (e.g. `membrane_`:
    /// `-membrane_snes_monitor`, `-membrane_ksp_type`). Call [`Snes::set_from_options`]
    /// afterwards.
    pub fn new_shell(comm: &SimpleCommunicator, problem: P, n: usize, prefix: &str) -> Result<Snes<P>> {
        let residual = Vector::new_mpi(comm, n)?;
        let mut raw: sys::SNES = std::ptr::null_mut();
        // SAFETY: valid communicator and out-pointer.
        check(unsafe { sys::SNESCreate(comm.as_raw(), &mut raw) })?;
        let ctx = Box::into_raw(Box::new(Context { problem, residual_evaluations: 0, jacobian_evaluations: 0, jacobian_assemblies: 0 }));
        let nn = to_int(n)?;
        let mut shell: sys::Mat = std::ptr::null_mut();
        // SAFETY: valid communicator; the shell's context lives until `Drop`, after SNESDestroy.
        let made = check(unsafe { sys::MatCreateShell(comm.as_raw(), nn, nn, super::PETSC_DECIDE, super::PETSC_DECIDE, ctx as *mut c_void, &mut shell) });
        let snes = Snes { raw, ctx, jacobian: Matrix::owned(shell), _residual: residual };
        made?;
        let pre = c_string(prefix)?;
        let mut ksp: sys::KSP = std::ptr::null_mut();
        let mut pc: sys::PC = std::ptr::null_mut();
        // SAFETY: valid SNES, shell, vector; the callbacks match PETSc's signatures (MatMult
        // of a shell: (Mat, Vec, Vec); PCShell apply: (PC, Vec, Vec)); `ctx` as above.
        unsafe {
            let mult: unsafe extern "C" fn(sys::Mat, sys::Vec, sys::Vec) -> sys::PetscErrorCode = shell_mult::<P>;
            let generic: unsafe extern "C" fn() = std::mem::transmute(mult as *const ());
            check(sys::MatShellSetOperation(shell, sys::MatOperation::MATOP_MULT, Some(generic)))?;
            check(sys::SNESSetFunction(raw, snes._residual.as_raw(), Some(residual_callback::<P>), ctx as *mut c_void))?;
            check(sys::SNESSetJacobian(raw, shell, shell, Some(jacobian_callback::<P>), ctx as *mut c_void))?;
            check(sys::SNESGetKSP(raw, &mut ksp))?;
            check(sys::KSPSetType(ksp, c"gmres".as_ptr()))?;
            // right preconditioning: GMRES measures the true linear residual, the one Newton's
            // own test (and the Krylov absolute tolerance) speaks of
            check(sys::KSPSetPCSide(ksp, sys::PCSide::PC_RIGHT))?;
            check(sys::KSPGetPC(ksp, &mut pc))?;
            check(sys::PCSetType(pc, c"shell".as_ptr()))?;
            check(sys::PCShellSetApply(pc, Some(shell_apply::<P>)))?;
            check(sys::PCShellSetContext(pc, ctx as *mut c_void))?;
            check(sys::SNESSetOptionsPrefix(raw, pre.as_ptr()))?;
        }
        Ok(snes)
    }

    /// `KSPSetTolerances(rtol, atol, PETSC_DEFAULT, max_it)` of the Krylov solves.
    pub fn set_linear_tolerances(&mut self, rtol: f64, atol: f64, max_it: usize) -> Result<()> {
        let mut ksp: sys::KSP = std::ptr::null_mut();
        let keep = super::PETSC_DEFAULT as f64;
        // SAFETY: valid SNES; the KSP is borrowed from it.
        unsafe {
            check(sys::SNESGetKSP(self.raw, &mut ksp))?;
            check(sys::KSPSetTolerances(ksp, rtol, atol, keep, to_int(max_it)?))
        }
    }
}
