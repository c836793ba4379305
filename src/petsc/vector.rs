//! Distributed vectors (`Vec`), including ghosted ones.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};

use mpi::raw::AsRaw;
use mpi::topology::SimpleCommunicator;

use super::error::{check, err, ERR_ARG_WRONG};
use super::{petsc_alive, sys, to_int, Result, PETSC_DECIDE};

/// A PETSc `Vec`. Owned vectors are destroyed on drop; views (in callbacks) are not.
pub struct Vector {
    raw: sys::Vec,
    owned: bool,
}

/// Destroys a `VecScatter` on drop.
struct Scatter(sys::VecScatter);

impl Drop for Scatter {
    fn drop(&mut self) {
        if !self.0.is_null() && petsc_alive() {
            // SAFETY: the scatter was created by PETSc and is destroyed once.
            unsafe { sys::VecScatterDestroy(&mut self.0) };
        }
    }
}

/// Runs `f`, always running `restore` afterwards, even if `f` panics.
fn with_restore<R>(f: impl FnOnce() -> R, restore: impl FnOnce() -> Result<()>) -> Result<R> {
    let out = catch_unwind(AssertUnwindSafe(f));
    let restored = restore();
    match out {
        Ok(r) => restored.map(|_| r),
        Err(p) => resume_unwind(p),
    }
}

impl Vector {
    pub(crate) fn view(raw: sys::Vec) -> Vector {
        Vector { raw, owned: false }
    }

    fn owned(raw: sys::Vec) -> Vector {
        Vector { raw, owned: true }
    }

    /// The raw PETSc handle (still owned by `self`).
    pub fn as_raw(&self) -> sys::Vec {
        self.raw
    }

    /// A `VECMPI` with `n_local` entries on this rank.
    pub fn new_mpi(comm: &SimpleCommunicator, n_local: usize) -> Result<Vector> {
        let mut v: sys::Vec = std::ptr::null_mut();
        // SAFETY: valid communicator and out-pointer.
        check(unsafe { sys::VecCreateMPI(comm.as_raw(), to_int(n_local)?, PETSC_DECIDE, &mut v) })?;
        Ok(Vector::owned(v))
    }

    /// `VecSetBlockSize`: `bs` entries per point (e.g. the coordinates of
    /// a rigid-body null space); the local size must be a multiple of `bs`.
    pub fn set_block_size(&mut self, bs: usize) -> Result<()> {
        // SAFETY: valid vector; PETSc checks the sizes.
        check(unsafe { sys::VecSetBlockSize(self.raw, to_int(bs)?) })
    }

    /// Ghosted vector (`VecCreateGhost`): `n_local` owned entries plus `ghosts`
    /// (global indices owned by other ranks), stored after the owned ones in the local form.
    pub fn new_ghosted(comm: &SimpleCommunicator, n_local: usize, ghosts: &[i32]) -> Result<Vector> {
        let mut v: sys::Vec = std::ptr::null_mut();
        // SAFETY: `ghosts` holds `ghosts.len()` indices; PETSc copies them.
        check(unsafe {
            sys::VecCreateGhost(
                comm.as_raw(),
                to_int(n_local)?,
                PETSC_DECIDE,
                to_int(ghosts.len())?,
                ghosts.as_ptr(),
                &mut v,
            )
        })?;
        Ok(Vector::owned(v))
    }

    /// A new vector with the same layout (and ghosting); values are not copied.
    pub fn duplicate(&self) -> Result<Vector> {
        let mut v: sys::Vec = std::ptr::null_mut();
        // SAFETY: valid vector and out-pointer.
        check(unsafe { sys::VecDuplicate(self.raw, &mut v) })?;
        Ok(Vector::owned(v))
    }

    /// Number of owned entries.
    pub fn local_size(&self) -> usize {
        let mut n: sys::PetscInt = 0;
        // SAFETY: valid vector.
        unsafe { sys::VecGetLocalSize(self.raw, &mut n) };
        n.max(0) as usize
    }

    /// Global number of entries.
    pub fn global_size(&self) -> usize {
        let mut n: sys::PetscInt = 0;
        // SAFETY: valid vector.
        unsafe { sys::VecGetSize(self.raw, &mut n) };
        n.max(0) as usize
    }

    /// Global indices `[start, end)` owned by this rank.
    pub fn ownership_range(&self) -> (i32, i32) {
        let (mut lo, mut hi) = (0, 0);
        // SAFETY: valid vector.
        unsafe { sys::VecGetOwnershipRange(self.raw, &mut lo, &mut hi) };
        (lo, hi)
    }

    /// Set every entry to `value`.
    pub fn set_all(&mut self, value: f64) -> Result<()> {
        // SAFETY: valid vector.
        check(unsafe { sys::VecSet(self.raw, value) })
    }

    /// `self <- other` (owned part; `VecCopy`).
    pub fn copy_from(&mut self, other: &Vector) -> Result<()> {
        // SAFETY: valid vectors.
        check(unsafe { sys::VecCopy(other.raw, self.raw) })
    }

    /// `self <- self + alpha x`.
    pub fn axpy(&mut self, alpha: f64, x: &Vector) -> Result<()> {
        // SAFETY: valid vectors.
        check(unsafe { sys::VecAXPY(self.raw, alpha, x.raw) })
    }

    /// `self <- alpha x + y` (`VecWAXPY`).
    pub fn waxpy_into(&mut self, alpha: f64, x: &Vector, y: &Vector) -> Result<()> {
        // SAFETY: valid vectors; PETSc rejects `self` aliasing `x` or `y`.
        check(unsafe { sys::VecWAXPY(self.raw, alpha, x.raw, y.raw) })
    }

    /// `self <- alpha self`.
    pub fn scale(&mut self, alpha: f64) -> Result<()> {
        // SAFETY: valid vector.
        check(unsafe { sys::VecScale(self.raw, alpha) })
    }

    fn norm(&self, kind: sys::NormType::Type) -> Result<f64> {
        let mut r = 0.0;
        // SAFETY: valid vector and out-pointer.
        check(unsafe { sys::VecNorm(self.raw, kind, &mut r) })?;
        Ok(r)
    }

    /// Euclidean norm (collective).
    pub fn norm2(&self) -> Result<f64> {
        self.norm(sys::NormType::NORM_2)
    }

    /// Max-norm (collective).
    pub fn norm_inf(&self) -> Result<f64> {
        self.norm(sys::NormType::NORM_INFINITY)
    }

    /// Read the owned entries (`VecGetArrayRead`).
    pub fn read<R>(&self, f: impl FnOnce(&[f64]) -> R) -> Result<R> {
        read_array(self.raw, f)
    }

    /// Write the owned entries (`VecGetArray`).
    pub fn write<R>(&mut self, f: impl FnOnce(&mut [f64]) -> R) -> Result<R> {
        write_array(self.raw, f)
    }

    fn local_form(&self) -> Result<sys::Vec> {
        let mut l: sys::Vec = std::ptr::null_mut();
        // SAFETY: valid vector and out-pointer.
        check(unsafe { sys::VecGhostGetLocalForm(self.raw, &mut l) })?;
        if l.is_null() {
            return err(ERR_ARG_WRONG, "vector is not ghosted (VecGhostGetLocalForm gave NULL)");
        }
        Ok(l)
    }

    fn restore_local_form(&self, mut l: sys::Vec) -> Result<()> {
        // SAFETY: `l` came from VecGhostGetLocalForm on this vector.
        check(unsafe { sys::VecGhostRestoreLocalForm(self.raw, &mut l) })
    }

    /// Ghosted vectors only: owned entries followed by ghost entries.
    pub fn read_local_form<R>(&self, f: impl FnOnce(&[f64]) -> R) -> Result<R> {
        let l = self.local_form()?;
        let out = read_array(l, f);
        self.restore_local_form(l)?;
        out
    }

    /// Ghosted vectors only: write owned entries followed by ghost entries.
    /// Bumps the global vector's state so cached norms are invalidated.
    pub fn write_local_form<R>(&mut self, f: impl FnOnce(&mut [f64]) -> R) -> Result<R> {
        let l = self.local_form()?;
        let out = write_array(l, f);
        self.restore_local_form(l)?;
        let out = out?;
        write_array(self.raw, |_| ())?;
        Ok(out)
    }

    /// Ghost entries <- owners' values (`INSERT_VALUES`, `SCATTER_FORWARD`). Collective.
    pub fn ghost_update_forward(&mut self) -> Result<()> {
        self.ghost_update(sys::InsertMode::INSERT_VALUES, sys::ScatterMode::SCATTER_FORWARD)
    }

    /// Owners += ghost entries (`ADD_VALUES`, `SCATTER_REVERSE`). Collective.
    pub fn ghost_add_reverse(&mut self) -> Result<()> {
        self.ghost_update(sys::InsertMode::ADD_VALUES, sys::ScatterMode::SCATTER_REVERSE)
    }

    fn ghost_update(&mut self, im: sys::InsertMode::Type, sm: sys::ScatterMode::Type) -> Result<()> {
        // SAFETY: valid vector; PETSc checks that it is ghosted.
        unsafe {
            check(sys::VecGhostUpdateBegin(self.raw, im, sm))?;
            check(sys::VecGhostUpdateEnd(self.raw, im, sm))
        }
    }

    fn scatter_whole(&self, to_all: bool) -> Result<(Vector, Scatter)> {
        let mut sc: sys::VecScatter = std::ptr::null_mut();
        let mut out: sys::Vec = std::ptr::null_mut();
        // SAFETY: valid vector and out-pointers; the results are owned by the guards.
        unsafe {
            if to_all {
                check(sys::VecScatterCreateToAll(self.raw, &mut sc, &mut out))?;
            } else {
                check(sys::VecScatterCreateToZero(self.raw, &mut sc, &mut out))?;
            }
        }
        let (out, sc) = (Vector::owned(out), Scatter(sc));
        let (im, sm) = (sys::InsertMode::INSERT_VALUES, sys::ScatterMode::SCATTER_FORWARD);
        // SAFETY: the scatter was made for exactly these two vectors.
        unsafe {
            check(sys::VecScatterBegin(sc.0, self.raw, out.raw, im, sm))?;
            check(sys::VecScatterEnd(sc.0, self.raw, out.raw, im, sm))?;
        }
        Ok((out, sc))
    }

    /// Whole vector in global ordering on rank 0, `None` on other ranks. Collective.
    pub fn gather_to_zero(&self) -> Result<Option<Vec<f64>>> {
        let rank = self.comm_rank()?;
        let (out, _sc) = self.scatter_whole(false)?;
        if rank == 0 {
            Ok(Some(out.read(|a| a.to_vec())?))
        } else {
            Ok(None)
        }
    }

    /// Whole vector in global ordering on every rank. Collective.
    pub fn gather_to_all(&self) -> Result<Vec<f64>> {
        let (out, _sc) = self.scatter_whole(true)?;
        out.read(|a| a.to_vec())
    }

    fn comm_rank(&self) -> Result<i32> {
        let mut comm = sys::MPI_Comm(std::ptr::null_mut());
        let mut rank = 0;
        // SAFETY: valid object; the communicator is borrowed from it.
        unsafe {
            check(sys::PetscObjectGetComm(self.raw as sys::PetscObject, &mut comm))?;
            mpi::ffi::MPI_Comm_rank(comm, &mut rank);
        }
        Ok(rank)
    }
}

fn read_array<R>(v: sys::Vec, f: impl FnOnce(&[f64]) -> R) -> Result<R> {
    let mut n: sys::PetscInt = 0;
    let mut p: *const f64 = std::ptr::null();
    // SAFETY: valid vector; the array has `n` entries until restored.
    unsafe {
        check(sys::VecGetLocalSize(v, &mut n))?;
        check(sys::VecGetArrayRead(v, &mut p))?;
    }
    let slice: &[f64] = if n <= 0 || p.is_null() {
        &[]
    } else {
        // SAFETY: see above; the slice does not outlive the restore below.
        unsafe { std::slice::from_raw_parts(p, n as usize) }
    };
    // SAFETY: restores the array obtained above.
    with_restore(|| f(slice), || check(unsafe { sys::VecRestoreArrayRead(v, &mut p) }))
}

fn write_array<R>(v: sys::Vec, f: impl FnOnce(&mut [f64]) -> R) -> Result<R> {
    let mut n: sys::PetscInt = 0;
    let mut p: *mut f64 = std::ptr::null_mut();
    // SAFETY: valid vector; the array has `n` entries until restored.
    unsafe {
        check(sys::VecGetLocalSize(v, &mut n))?;
        check(sys::VecGetArray(v, &mut p))?;
    }
    let slice: &mut [f64] = if n <= 0 || p.is_null() {
        &mut []
    } else {
        // SAFETY: see above; exclusive access is guaranteed by `&mut Vector`.
        unsafe { std::slice::from_raw_parts_mut(p, n as usize) }
    };
    // SAFETY: restores the array obtained above.
    with_restore(|| f(slice), || check(unsafe { sys::VecRestoreArray(v, &mut p) }))
}

impl Drop for Vector {
    fn drop(&mut self) {
        if self.owned && !self.raw.is_null() && petsc_alive() {
            // SAFETY: owned handle, destroyed once.
            unsafe { sys::VecDestroy(&mut self.raw) };
        }
    }
}
