//! Index sets (`IS`), e.g. the fields of a `PCFIELDSPLIT`.

use mpi::raw::AsRaw;
use mpi::topology::SimpleCommunicator;

use super::error::check;
use super::{petsc_alive, sys, to_int, NullSpace, Result};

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

    /// `ISSetBlockSize`: `bs` consecutive indices per point (e.g. the two velocity components
    /// of a node); this rank's count must be a multiple of `bs`. A `PCFIELDSPLIT` split gives
    /// its sub-matrix this block size.
    pub fn set_block_size(&mut self, bs: usize) -> Result<()> {
        // SAFETY: valid IS; PETSc checks the sizes.
        check(unsafe { sys::ISSetBlockSize(self.raw, to_int(bs)?) })
    }

    /// Compose `nsp` on the IS as `"nearnullspace"`: a `PCFIELDSPLIT` split built from this
    /// IS hands it to its sub-matrix (`MatSetNearNullSpace`), where AMG reads it. The IS
    /// keeps a reference.
    pub fn compose_near_null_space(&mut self, nsp: &NullSpace) -> Result<()> {
        // SAFETY: valid IS and null space, both PETSc objects; PETSc copies the name and
        // references the null space.
        check(unsafe { sys::PetscObjectCompose(self.raw as sys::PetscObject, c"nearnullspace".as_ptr(), nsp.as_raw() as sys::PetscObject) })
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
