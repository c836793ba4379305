//! Index sets (`IS`), e.g. the fields of a `PCFIELDSPLIT`.

use mpi::raw::AsRaw;
use mpi::topology::SimpleCommunicator;

use super::error::check;
use super::{petsc_alive, sys, to_int, Result};

/// A PETSc `IS`, destroyed on drop (objects it was handed to keep their own reference).
pub struct IndexSet {
    raw: sys::IS,
}

impl IndexSet {
    /// `ISCreateStride`: this rank's `n_local` indices first, first + step, … (global
    /// numbering).
    pub fn stride(comm: &SimpleCommunicator, n_local: usize, first: usize, step: usize) -> Result<IndexSet> {
        let mut raw: sys::IS = std::ptr::null_mut();
        // SAFETY: valid communicator and out-pointer.
        check(unsafe { sys::ISCreateStride(comm.as_raw(), to_int(n_local)?, to_int(first)?, to_int(step)?, &mut raw) })?;
        Ok(IndexSet { raw })
    }

    /// The raw PETSc handle (still owned by `self`).
    pub fn as_raw(&self) -> sys::IS {
        self.raw
    }
}

impl Drop for IndexSet {
    fn drop(&mut self) {
        if !self.raw.is_null() && petsc_alive() {
            // SAFETY: owned handle, destroyed once.
            unsafe { sys::ISDestroy(&mut self.raw) };
        }
    }
}
