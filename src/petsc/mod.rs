//! Safe wrapper around the parts of PETSc 3.18 that capflow uses.
//!
//! This module is the only place in the crate with `unsafe` code. Every
//! `PetscErrorCode` is checked and turned into a [`PetscError`] carrying
//! PETSc's own message. All PETSc objects must be dropped before [`Petsc`].

pub mod sys;

mod error;
mod is;
mod ksp;
pub mod log;
mod matrix;
mod nullspace;
mod reduce;
mod shell;
mod snes;
mod vector;

#[cfg(test)]
mod tests;

pub use error::{PetscError, Result};
pub use is::IndexSet;
pub use ksp::Ksp;
pub use matrix::Matrix;
pub use nullspace::NullSpace;
pub use reduce::{reduce_max, reduce_sum};
pub use shell::ShellProblem;
pub use snes::{NonlinearProblem, Snes, SolveReport};
pub use vector::Vector;

use std::ffi::{c_char, CStr, CString};

use mpi::topology::{Communicator, SimpleCommunicator};

use error::{check, err};

/// `PETSC_DECIDE` / `PETSC_DETERMINE`.
const PETSC_DECIDE: sys::PetscInt = -1;
/// `PETSC_DEFAULT`.
const PETSC_DEFAULT: sys::PetscInt = -2;

/// Converts a size or count to `PetscInt`, failing on overflow.
fn to_int(n: usize) -> Result<sys::PetscInt> {
    sys::PetscInt::try_from(n)
        .or_else(|_| err(error::ERR_ARG_OUTOFRANGE, format!("{n} does not fit in a PetscInt")))
}

fn c_string(s: &str) -> Result<CString> {
    CString::new(s).or_else(|_| err(error::ERR_ARG_WRONG, format!("string contains NUL: {s:?}")))
}

fn petsc_bool(b: bool) -> sys::PetscBool::Type {
    if b {
        sys::PetscBool::PETSC_TRUE
    } else {
        sys::PetscBool::PETSC_FALSE
    }
}

/// True while PETSc is initialised and not yet finalised (guards `Drop` impls).
fn petsc_alive() -> bool {
    let mut init = sys::PetscBool::PETSC_FALSE;
    let mut fin = sys::PetscBool::PETSC_FALSE;
    // SAFETY: both calls only read global flags.
    unsafe {
        sys::PetscInitialized(&mut init);
        sys::PetscFinalized(&mut fin);
    }
    init == sys::PetscBool::PETSC_TRUE && fin == sys::PetscBool::PETSC_FALSE
}

/// MPI and PETSc for the whole run. PETSc is finalised in `Drop`, before MPI.
pub struct Petsc {
    world: SimpleCommunicator,
    _universe: mpi::environment::Universe,
}

impl Petsc {
    /// Initialise MPI (rsmpi) then PETSc on `MPI_COMM_WORLD`.
    ///
    /// `case_options` (e.g. `"-snes_rtol 1e-10 -ksp_type gmres"`) is inserted first,
    /// then `cli_options` (joined with spaces), so the command line wins. Both are
    /// inserted with `PetscOptionsInsertString` before `PetscInitialize`, so
    /// start-up options such as `-info`, `-log_view` and `-malloc_debug` work too.
    /// Installs an error handler that records PETSc's message and prints nothing.
    pub fn init(cli_options: &[String], case_options: &str) -> Result<Petsc> {
        let universe = match mpi::initialize() {
            Some(u) => u,
            None => return err(error::ERR_ORDER, "MPI is already initialised (Petsc::init called twice?)"),
        };
        let world = universe.world();
        let case = c_string(case_options)?;
        let cli = c_string(&cli_options.join(" "))?;
        // SAFETY: option strings are valid C strings; PETSc copies them. The
        // options database may be filled before PetscInitialize.
        unsafe {
            check(sys::PetscOptionsInsertString(std::ptr::null_mut(), case.as_ptr()))?;
            check(sys::PetscOptionsInsertString(std::ptr::null_mut(), cli.as_ptr()))?;
            check(sys::PetscInitialize(
                std::ptr::null_mut(),
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            ))?;
            check(sys::PetscPushErrorHandler(Some(error::record_error), std::ptr::null_mut()))?;
        }
        Ok(Petsc {
            world,
            _universe: universe,
        })
    }

    /// `MPI_COMM_WORLD`.
    pub fn world(&self) -> &SimpleCommunicator {
        &self.world
    }

    /// Rank in `MPI_COMM_WORLD`.
    pub fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    /// Number of ranks in `MPI_COMM_WORLD`.
    pub fn size(&self) -> usize {
        self.world.size() as usize
    }

    /// Options set but never queried (`PetscOptionsLeftGet`), as `"-name value"` strings.
    pub fn unused_options(&self) -> Vec<String> {
        let mut n: sys::PetscInt = 0;
        let mut names: *mut *mut c_char = std::ptr::null_mut();
        let mut values: *mut *mut c_char = std::ptr::null_mut();
        let mut out = Vec::new();
        // SAFETY: PETSc returns `n` name/value pointers (values may be NULL) and
        // owns the arrays until PetscOptionsLeftRestore.
        unsafe {
            if sys::PetscOptionsLeftGet(std::ptr::null_mut(), &mut n, &mut names, &mut values) != 0 {
                return out;
            }
            for i in 0..n.max(0) as usize {
                let name = CStr::from_ptr(*names.add(i)).to_string_lossy();
                let dash = if name.starts_with('-') { "" } else { "-" };
                let value = *values.add(i);
                if value.is_null() {
                    out.push(format!("{dash}{name}"));
                } else {
                    let value = CStr::from_ptr(value).to_string_lossy();
                    out.push(format!("{dash}{name} {value}"));
                }
            }
            sys::PetscOptionsLeftRestore(std::ptr::null_mut(), &mut n, &mut names, &mut values);
        }
        out
    }

    /// Abort every rank (`MPI_Abort` on `MPI_COMM_WORLD`) with exit code `code`.
    pub fn abort(&self, code: i32) -> ! {
        self.world.abort(code)
    }

    /// Whether option `name` (e.g. `"-snes_monitor"`) is set (`PetscOptionsHasName`).
    pub fn has_option(&self, name: &str) -> bool {
        let Ok(name) = c_string(name) else {
            return false;
        };
        let mut flg = sys::PetscBool::PETSC_FALSE;
        // SAFETY: valid C string and out-pointer.
        let rc = unsafe {
            sys::PetscOptionsHasName(std::ptr::null_mut(), std::ptr::null(), name.as_ptr(), &mut flg)
        };
        rc == 0 && flg == sys::PetscBool::PETSC_TRUE
    }

    /// Set option `name` to `value` unless it is already set; `""` sets a flag option.
    pub fn set_option_default(&self, name: &str, value: &str) -> Result<()> {
        if self.has_option(name) {
            return Ok(());
        }
        let cname = c_string(name)?;
        let cvalue = c_string(value)?;
        let vptr = if value.is_empty() { std::ptr::null() } else { cvalue.as_ptr() };
        // SAFETY: valid C strings; PETSc copies them.
        check(unsafe { sys::PetscOptionsSetValue(std::ptr::null_mut(), cname.as_ptr(), vptr) })
    }
}

impl Drop for Petsc {
    fn drop(&mut self) {
        // SAFETY: called once; every PETSc object should already be destroyed.
        unsafe {
            sys::PetscPopErrorHandler();
            sys::PetscFinalize();
        }
    }
}
