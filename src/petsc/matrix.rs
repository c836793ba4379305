//! Sparse AIJ matrices (`Mat`).

use mpi::raw::AsRaw;
use mpi::topology::SimpleCommunicator;

use super::error::{check, err, ERR_ARG_SIZ};
use super::{petsc_alive, petsc_bool, sys, to_int, Result, Vector, PETSC_DECIDE};

/// A PETSc `Mat`. Owned matrices are destroyed on drop; views (in callbacks) are not.
pub struct Matrix {
    raw: sys::Mat,
    owned: bool,
}

impl Matrix {
    pub(crate) fn view(raw: sys::Mat) -> Matrix {
        Matrix { raw, owned: false }
    }

    /// Take ownership of `raw` (destroyed on drop).
    pub(crate) fn owned(raw: sys::Mat) -> Matrix {
        Matrix { raw, owned: true }
    }

    /// The raw PETSc handle (still owned by `self`).
    pub fn as_raw(&self) -> sys::Mat {
        self.raw
    }

    /// Square `MATAIJ` (MPIAIJ on >1 rank, SeqAIJ on 1) with `n_local` owned rows and
    /// columns and exact preallocation: `d_nnz[i]` entries in the diagonal block and
    /// `o_nnz[i]` in the off-diagonal block of owned row `i`. Any entry outside the
    /// preallocation is an error (`MAT_NEW_NONZERO_ALLOCATION_ERR`).
    pub fn new_aij(comm: &SimpleCommunicator, n_local: usize, d_nnz: &[i32], o_nnz: &[i32]) -> Result<Matrix> {
        Matrix::new_aij_blocked(comm, n_local, 1, d_nnz, o_nnz)
    }

    /// As [`Matrix::new_aij`], with block size `bs` (`MatSetBlockSize`: `n_local` and this
    /// rank's first row are multiples of `bs`), so that point-block preconditioners
    /// (`PCPBJACOBI`) and AMG see `bs` unknowns per point.
    pub fn new_aij_blocked(comm: &SimpleCommunicator, n_local: usize, bs: usize, d_nnz: &[i32], o_nnz: &[i32]) -> Result<Matrix> {
        if d_nnz.len() != n_local || o_nnz.len() != n_local {
            return err(
                ERR_ARG_SIZ,
                format!(
                    "preallocation for {n_local} rows, got d_nnz.len() = {}, o_nnz.len() = {}",
                    d_nnz.len(),
                    o_nnz.len()
                ),
            );
        }
        let n = to_int(n_local)?;
        let total: Vec<i32> = d_nnz.iter().zip(o_nnz).map(|(d, o)| d + o).collect();
        let mut m: sys::Mat = std::ptr::null_mut();
        // SAFETY: valid communicator and out-pointer.
        check(unsafe { sys::MatCreate(comm.as_raw(), &mut m) })?;
        let mat = Matrix { raw: m, owned: true };
        // SAFETY: valid matrix; the nnz arrays have `n_local` entries and are copied.
        // Only the preallocation routine matching the actual type takes effect.
        unsafe {
            check(sys::MatSetSizes(m, n, n, PETSC_DECIDE, PETSC_DECIDE))?;
            check(sys::MatSetType(m, c"aij".as_ptr()))?;
            check(sys::MatSetBlockSize(m, to_int(bs)?))?;
            check(sys::MatSeqAIJSetPreallocation(m, 0, total.as_ptr()))?;
            check(sys::MatMPIAIJSetPreallocation(m, 0, d_nnz.as_ptr(), 0, o_nnz.as_ptr()))?;
            check(sys::MatSetOption(
                m,
                sys::MatOption::MAT_NEW_NONZERO_ALLOCATION_ERR,
                petsc_bool(true),
            ))?;
        }
        Ok(mat)
    }

    /// Set all stored entries to zero, keeping the nonzero pattern.
    pub fn zero_entries(&mut self) -> Result<()> {
        // SAFETY: valid matrix.
        check(unsafe { sys::MatZeroEntries(self.raw) })
    }

    fn values(&mut self, rows: &[i32], cols: &[i32], values: &[f64], mode: sys::InsertMode::Type) -> Result<()> {
        if values.len() != rows.len() * cols.len() {
            return err(
                ERR_ARG_SIZ,
                format!("{} values for a {}x{} block", values.len(), rows.len(), cols.len()),
            );
        }
        // SAFETY: the arrays have the lengths passed; PETSc copies the values.
        check(unsafe {
            sys::MatSetValues(
                self.raw,
                to_int(rows.len())?,
                rows.as_ptr(),
                to_int(cols.len())?,
                cols.as_ptr(),
                values.as_ptr(),
                mode,
            )
        })
    }

    /// Add a dense row-major `rows.len() x cols.len()` block (global indices; negative ones are skipped).
    pub fn add_values(&mut self, rows: &[i32], cols: &[i32], values: &[f64]) -> Result<()> {
        self.values(rows, cols, values, sys::InsertMode::ADD_VALUES)
    }

    /// Insert a dense row-major `rows.len() x cols.len()` block (global indices).
    pub fn set_values(&mut self, rows: &[i32], cols: &[i32], values: &[f64]) -> Result<()> {
        self.values(rows, cols, values, sys::InsertMode::INSERT_VALUES)
    }

    /// `MatAssemblyBegin/End(MAT_FINAL_ASSEMBLY)`. Collective.
    pub fn assemble(&mut self) -> Result<()> {
        let t = sys::MatAssemblyType::MAT_FINAL_ASSEMBLY;
        // SAFETY: valid matrix.
        unsafe {
            check(sys::MatAssemblyBegin(self.raw, t))?;
            check(sys::MatAssemblyEnd(self.raw, t))
        }
    }

    fn info(&self) -> Result<sys::MatInfo> {
        // SAFETY: MatInfo is plain data; PETSc fills it.
        let mut info: sys::MatInfo = unsafe { std::mem::zeroed() };
        check(unsafe { sys::MatGetInfo(self.raw, sys::MatInfoType::MAT_GLOBAL_SUM, &mut info) })?;
        Ok(info)
    }

    /// Mallocs during assembly, summed over ranks (0 with exact preallocation). Collective.
    pub fn mallocs(&self) -> Result<f64> {
        Ok(self.info()?.mallocs)
    }

    /// Stored nonzeros in use, summed over ranks. Collective.
    pub fn nonzeros(&self) -> Result<f64> {
        Ok(self.info()?.nz_used)
    }

    /// `y <- self x`.
    pub fn mult(&self, x: &Vector, y: &mut Vector) -> Result<()> {
        // SAFETY: valid matrix and vectors; PETSc checks the layouts.
        check(unsafe { sys::MatMult(self.raw, x.as_raw(), y.as_raw()) })
    }
}

impl Drop for Matrix {
    fn drop(&mut self) {
        if self.owned && !self.raw.is_null() && petsc_alive() {
            // SAFETY: owned handle, destroyed once.
            unsafe { sys::MatDestroy(&mut self.raw) };
        }
    }
}
