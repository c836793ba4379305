//! Near-null spaces (`MatNullSpace`) for algebraic multigrid, e.g. on a fieldsplit's velocity
//! block.

use mpi::raw::AsRaw;
use mpi::topology::SimpleCommunicator;

use super::error::check;
use super::{petsc_alive, petsc_bool, sys, to_int, Result, Vector};

/// A PETSc `MatNullSpace`, destroyed on drop (objects it was handed to keep their own
/// reference).
pub struct NullSpace {
    raw: sys::MatNullSpace,
}

impl NullSpace {
    /// `MatNullSpaceCreateRigidBody`: the rigid-body modes (2 translations and the rotation in
    /// 2-D) of the points whose coordinates `coords` holds, block size = dimension.
    pub fn rigid_body(coords: &Vector) -> Result<NullSpace> {
        let mut raw: sys::MatNullSpace = std::ptr::null_mut();
        // SAFETY: valid vector and out-pointer; PETSc builds its own vectors.
        check(unsafe { sys::MatNullSpaceCreateRigidBody(coords.as_raw(), &mut raw) })?;
        Ok(NullSpace { raw })
    }

    /// `MatNullSpaceCreate` from `vectors` (orthonormal; no constant added). PETSc references
    /// the vectors.
    pub fn from_vectors(comm: &SimpleCommunicator, vectors: &[Vector]) -> Result<NullSpace> {
        let raw_vecs: Vec<sys::Vec> = vectors.iter().map(Vector::as_raw).collect();
        let mut raw: sys::MatNullSpace = std::ptr::null_mut();
        // SAFETY: valid communicator, `raw_vecs.len()` valid vectors and an out-pointer.
        check(unsafe { sys::MatNullSpaceCreate(comm.as_raw(), petsc_bool(false), to_int(raw_vecs.len())?, raw_vecs.as_ptr(), &mut raw) })?;
        Ok(NullSpace { raw })
    }

    /// The raw PETSc handle (still owned by `self`).
    pub fn as_raw(&self) -> sys::MatNullSpace {
        self.raw
    }
}

impl Drop for NullSpace {
    fn drop(&mut self) {
        if !self.raw.is_null() && petsc_alive() {
            // SAFETY: owned handle, destroyed once.
            unsafe { sys::MatNullSpaceDestroy(&mut self.raw) };
        }
    }
}
