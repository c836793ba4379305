//! The linear system of the semi-implicit membrane update, solved in O(n) without PETSc.
//!
//! **System.** For n membrane points the update of [`super::stiffness`] solves, with the
//! 2n unknowns ordered (x_0, y_0, x_1, y_1, …),
//!
//! A δ = b,   A = I + Δt M K,
//!
//! K = ∂G/∂X made of 2×2 blocks K_pq that vanish unless the points p and q are at most
//! `reach` segments apart (reach 1 for the elastic forces and the wall repulsion, 2 with
//! bending), M = diag(m_p) the grid mobility, and the rows of pinned unknowns (the y of the
//! end points of an open membrane, which stay on the axis) replaced by identity rows. For an
//! open membrane A is block-banded with block half-bandwidth `reach`; for a closed one
//! (the shear box) the band wraps around (the blocks K_{0,n−1}, K_{n−1,0}, … couple the ends).
//!
//! **Periodic band.** A cyclic band is made an ordinary band by the folding permutation
//! π(p) = 2p for 2p < n, π(p) = 2(n − 1 − p) + 1 otherwise (the order 0, n−1, 1, n−2, 2, …):
//! consecutive points (including n−1 and 0) land at most 2 positions apart, so points within
//! cyclic distance d land within 2d positions, and the permuted matrix is banded with scalar
//! half-bandwidth 2·(2·reach) + 1 instead of 2·reach + 1 (open).
//!
//! **Factorisation.** A is not symmetric (M K is not) and need not be diagonally dominant (a
//! compressed membrane has a K with negative eigenvalues, and the rows of M K scale with
//! Δt m_p), so the band is factored by Gaussian elimination with partial pivoting within
//! the band (LAPACK's `dgbtf2` scheme): P A = L U with L of lower bandwidth k_l and U of upper
//! bandwidth k_l + k_u (the fill of the row interchanges). The cost is O(N k_l (k_l + k_u))
//! for N = 2n unknowns: linear in the number of points.

use std::fmt;

/// A zero (or non-finite) pivot column: the matrix is singular to working precision.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SingularError {
    /// The unknown (index in the caller's ordering) whose elimination step found no pivot,
    /// or whose solution value came out non-finite.
    pub dof: usize,
}

impl fmt::Display for SingularError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "the membrane system is singular (no nonzero pivot for unknown {}: point {}, component {})",
            self.dof,
            self.dof / 2,
            self.dof % 2
        )
    }
}

impl std::error::Error for SingularError {}

/// A 2n × 2n matrix of 2×2 blocks with block half-bandwidth `reach`, cyclic when
/// `periodic`, factored in place by banded LU with partial pivoting.
///
/// Fill it with [`BlockBanded::add_block`] / [`BlockBanded::add`], then
/// [`BlockBanded::set_identity_row`] for pinned unknowns; [`BlockBanded::solve`] factors
/// it on its first call and reuses the factors afterwards.
#[derive(Debug, Clone)]
pub struct BlockBanded {
    n_blocks: usize,
    reach: usize,
    periodic: bool,
    /// Scalar lower (= upper) half-bandwidth of the permuted matrix.
    kl: usize,
    /// Stored entries per row: columns i − kl ..= i + 2 kl (the upper band plus the fill).
    width: usize,
    /// Position of each point in the elimination order.
    pos: Vec<usize>,
    /// Row-major band storage: entry (i, j) of the permuted matrix at i·width + j + kl − i.
    a: Vec<f64>,
    /// Row interchanged with row k at elimination step k.
    piv: Vec<usize>,
    factored: bool,
    work: Vec<f64>,
}

impl BlockBanded {
    /// The zero matrix of `n_blocks` points (2·`n_blocks` unknowns) coupling points at most
    /// `reach` apart (cyclically when `periodic`). Panics if `n_blocks` is 0.
    pub fn new(n_blocks: usize, reach: usize, periodic: bool) -> BlockBanded {
        assert!(n_blocks > 0, "a block-banded matrix needs at least one block");
        let n = 2 * n_blocks;
        let kl = if periodic { 4 * reach + 1 } else { 2 * reach + 1 }.min(n - 1);
        let width = 3 * kl + 1;
        let fold = |p: usize| if 2 * p < n_blocks { 2 * p } else { 2 * (n_blocks - 1 - p) + 1 };
        let pos = (0..n_blocks).map(|p| if periodic { fold(p) } else { p }).collect();
        BlockBanded {
            n_blocks,
            reach,
            periodic,
            kl,
            width,
            pos,
            a: vec![0.0; n * width],
            piv: vec![0; n],
            factored: false,
            work: vec![0.0; n],
        }
    }

    /// Number of unknowns, 2·`n_blocks`.
    pub fn dim(&self) -> usize {
        2 * self.n_blocks
    }

    /// Zero all entries (keeping the storage) so the matrix can be filled again.
    pub fn clear(&mut self) {
        self.a.iter_mut().for_each(|v| *v = 0.0);
        self.factored = false;
    }

    /// Block distance of points p and q (cyclic when periodic).
    fn block_distance(&self, p: usize, q: usize) -> usize {
        let d = p.abs_diff(q);
        if self.periodic {
            d.min(self.n_blocks - d)
        } else {
            d
        }
    }

    /// Position of unknown `dof` in the elimination order.
    fn perm(&self, dof: usize) -> usize {
        2 * self.pos[dof / 2] + dof % 2
    }

    /// Storage index of entry (i, j) of the permuted matrix (i − kl ≤ j ≤ i + 2 kl).
    #[inline]
    fn at(&self, i: usize, j: usize) -> usize {
        debug_assert!(j + self.kl >= i && j <= i + 2 * self.kl);
        i * self.width + j + self.kl - i
    }

    /// A[row_dof][col_dof] += v. Panics if the points of the two unknowns are more than
    /// `reach` apart or the matrix has been factored.
    pub fn add(&mut self, row_dof: usize, col_dof: usize, v: f64) {
        assert!(!self.factored, "BlockBanded::add after the factorisation (call clear first)");
        let n = self.dim();
        assert!(row_dof < n && col_dof < n, "unknown ({row_dof}, {col_dof}) outside a {n}×{n} matrix");
        let d = self.block_distance(row_dof / 2, col_dof / 2);
        assert!(d <= self.reach, "points {} and {} are {d} apart, beyond the reach {}", row_dof / 2, col_dof / 2, self.reach);
        let (i, j) = (self.perm(row_dof), self.perm(col_dof));
        let k = self.at(i, j);
        self.a[k] += v;
    }

    /// Block (row, col) += `block` (`block[a][b]` adds to unknown (2 row + a, 2 col + b)).
    pub fn add_block(&mut self, row: usize, col: usize, block: [[f64; 2]; 2]) {
        for (a, r) in block.iter().enumerate() {
            for (b, &v) in r.iter().enumerate() {
                self.add(2 * row + a, 2 * col + b, v);
            }
        }
    }

    /// Replace row `dof` by the identity row e_dof (a pinned unknown: δ_dof = b_dof). Call it
    /// after the last `add` touching that row.
    pub fn set_identity_row(&mut self, dof: usize) {
        assert!(!self.factored, "BlockBanded::set_identity_row after the factorisation");
        let i = self.perm(dof);
        let start = i * self.width;
        self.a[start..start + self.width].iter_mut().for_each(|v| *v = 0.0);
        let k = self.at(i, i);
        self.a[k] = 1.0;
    }

    /// y = A x (before factorisation; x, y in the caller's ordering).
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        assert!(!self.factored, "BlockBanded::mul_vec after the factorisation");
        let n = self.dim();
        assert!(x.len() == n && y.len() == n);
        let mut xp = vec![0.0; n];
        for (d, &v) in x.iter().enumerate() {
            xp[self.perm(d)] = v;
        }
        for d in 0..n {
            let i = self.perm(d);
            let (lo, hi) = (i.saturating_sub(self.kl), (i + self.kl).min(n - 1));
            y[d] = (lo..=hi).map(|j| self.a[self.at(i, j)] * xp[j]).sum();
        }
    }

    /// P A = L U in place (partial pivoting within the band); Err at a zero pivot column.
    pub fn factor(&mut self) -> Result<(), SingularError> {
        if self.factored {
            return Ok(());
        }
        let n = self.dim();
        let kl = self.kl;
        for k in 0..n {
            let last = (k + kl).min(n - 1);
            let p = (k..=last)
                .max_by(|&r, &s| self.a[self.at(r, k)].abs().total_cmp(&self.a[self.at(s, k)].abs()))
                .unwrap_or(k);
            let pivot = self.a[self.at(p, k)];
            if pivot == 0.0 || !pivot.is_finite() {
                return Err(SingularError { dof: self.dof_at(k) });
            }
            self.piv[k] = p;
            let jend = (k + 2 * kl).min(n - 1);
            if p != k {
                for j in k..=jend {
                    let (x, y) = (self.at(k, j), self.at(p, j));
                    self.a.swap(x, y);
                }
            }
            let inv = 1.0 / pivot;
            for i in k + 1..=last {
                let ik = self.at(i, k);
                let l = self.a[ik] * inv;
                self.a[ik] = l;
                if l != 0.0 {
                    for j in k + 1..=jend {
                        let (ij, kj) = (self.at(i, j), self.at(k, j));
                        self.a[ij] -= l * self.a[kj];
                    }
                }
            }
        }
        self.factored = true;
        Ok(())
    }

    /// The caller's unknown at elimination position `k`.
    fn dof_at(&self, k: usize) -> usize {
        let p = self.pos.iter().position(|&q| q == k / 2).unwrap_or(0);
        2 * p + k % 2
    }

    /// Solve A x = b in place (`rhs` holds b on entry and x on return, in the caller's
    /// ordering), factoring first if needed. Err if A is singular or x is not finite.
    pub fn solve(&mut self, rhs: &mut [f64]) -> Result<(), SingularError> {
        let n = self.dim();
        assert_eq!(rhs.len(), n, "right-hand side of length {} for {n} unknowns", rhs.len());
        self.factor()?;
        let mut w = std::mem::take(&mut self.work);
        for (d, &v) in rhs.iter().enumerate() {
            w[self.perm(d)] = v;
        }
        let kl = self.kl;
        // L y = P b, the interchanges applied as they were made
        for k in 0..n {
            w.swap(k, self.piv[k]);
            let wk = w[k];
            if wk != 0.0 {
                for i in k + 1..=(k + kl).min(n - 1) {
                    w[i] -= self.a[self.at(i, k)] * wk;
                }
            }
        }
        // U x = y
        for k in (0..n).rev() {
            let mut s = w[k];
            for j in k + 1..=(k + 2 * kl).min(n - 1) {
                s -= self.a[self.at(k, j)] * w[j];
            }
            w[k] = s / self.a[self.at(k, k)];
        }
        for (d, x) in rhs.iter_mut().enumerate() {
            *x = w[self.perm(d)];
        }
        self.work = w;
        match rhs.iter().position(|v| !v.is_finite()) {
            Some(d) => Err(SingularError { dof: d }),
            None => Ok(()),
        }
    }
}

/// The matrix of the semi-implicit membrane update as `CapsuleStage::semi_implicit_update`
/// builds it: A = I + Δt diag(m) K for `n_points` points, K given by its 2×2 blocks
/// (`stiffness::stiffness` with the same `reach`), row 2p + a scaled by Δt `mobility[p]`,
/// cyclic for a `closed` membrane, and the rows of the unknowns in `pinned` (dof indices
/// 2p + a) identity rows.
pub fn assemble_membrane_system(
    n_points: usize,
    reach: usize,
    closed: bool,
    k: &[super::stiffness::StiffnessBlock],
    dt: f64,
    mobility: &[f64],
    pinned: &[usize],
) -> BlockBanded {
    assert_eq!(mobility.len(), n_points);
    let mut a = BlockBanded::new(n_points, reach, closed);
    for d in 0..2 * n_points {
        a.add(d, d, 1.0);
    }
    for b in k {
        let s = dt * mobility[b.row];
        a.add_block(b.row, b.col, [[s * b.block[0][0], s * b.block[0][1]], [s * b.block[1][0], s * b.block[1][1]]]);
    }
    for &d in pinned {
        a.set_identity_row(d);
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    use crate::fem::testutil::Rng;

    fn cyclic(n: usize, p: usize, d: i64) -> usize {
        (p as i64 + d).rem_euclid(n as i64) as usize
    }

    /// A random block-banded matrix (also as a dense matrix) with entries in [-1, 1) and a
    /// diagonal scaled by `diag` (small: pivoting is needed), pinned unknowns as identity rows.
    fn random_system(rng: &mut Rng, n: usize, reach: usize, periodic: bool, diag: f64, pinned: &[usize]) -> (BlockBanded, DMatrix<f64>) {
        let mut b = BlockBanded::new(n, reach, periodic);
        let mut dense = DMatrix::zeros(2 * n, 2 * n);
        for p in 0..n {
            let mut cols: Vec<usize> = Vec::new();
            for d in -(reach as i64)..=reach as i64 {
                let q = if periodic { cyclic(n, p, d) } else if p as i64 + d >= 0 && ((p as i64 + d) as usize) < n { (p as i64 + d) as usize } else { continue };
                if !cols.contains(&q) {
                    cols.push(q);
                }
            }
            for q in cols {
                let mut blk = [[rng.next(), rng.next()], [rng.next(), rng.next()]];
                if p == q {
                    blk[0][0] *= diag;
                    blk[1][1] *= diag;
                }
                b.add_block(p, q, blk);
                for r in 0..2 {
                    for c in 0..2 {
                        dense[(2 * p + r, 2 * q + c)] += blk[r][c];
                    }
                }
            }
        }
        for &d in pinned {
            b.set_identity_row(d);
            dense.row_mut(d).fill(0.0);
            dense[(d, d)] = 1.0;
        }
        (b, dense)
    }

    fn check_against_dense(n: usize, reach: usize, periodic: bool, diag: f64, pinned: &[usize], seed: u64) {
        let mut rng = Rng(seed);
        let (mut b, dense) = random_system(&mut rng, n, reach, periodic, diag, pinned);
        let rhs: Vec<f64> = (0..2 * n).map(|_| rng.next()).collect();
        let mut ax = vec![0.0; 2 * n];
        let xr: Vec<f64> = (0..2 * n).map(|_| rng.next()).collect();
        b.mul_vec(&xr, &mut ax);
        let dense_ax = &dense * DVector::from_vec(xr.clone());
        for d in 0..2 * n {
            assert!((ax[d] - dense_ax[d]).abs() < 1e-14, "mul_vec n={n} reach={reach} periodic={periodic}");
        }
        let exact = dense.clone().lu().solve(&DVector::from_vec(rhs.clone())).expect("dense LU");
        let mut x = rhs.clone();
        b.solve(&mut x).unwrap();
        let scale = exact.amax();
        for d in 0..2 * n {
            assert!(
                (x[d] - exact[d]).abs() <= 1e-12 * scale,
                "n={n} reach={reach} periodic={periodic} diag={diag}: x[{d}] = {} vs dense {}",
                x[d],
                exact[d]
            );
        }
        // the factors are kept: a second right-hand side
        let mut y = dense_ax.as_slice().to_vec();
        b.solve(&mut y).unwrap();
        let xs = DVector::from_vec(xr.clone());
        let cond = exact.amax() / DVector::from_vec(rhs).amax();
        for d in 0..2 * n {
            assert!((y[d] - xr[d]).abs() <= 1e-12 * cond.max(1.0) * xs.amax(), "second solve: {} vs {}", y[d], xr[d]);
        }
    }

    /// Random banded and periodic systems against nalgebra's dense LU, with and without a
    /// dominant diagonal, with pinned rows, for reach 1 and 2 and small n (where the cyclic
    /// band covers the whole matrix).
    #[test]
    fn random_systems_match_dense_lu() {
        let mut seed = 7;
        for reach in [1, 2] {
            for periodic in [false, true] {
                for n in [1, 2, 3, 4, 5, 6, 7, 11, 40, 41, 300] {
                    if n < 2 && periodic {
                        continue;
                    }
                    for diag in [10.0, 1.0, 1e-3] {
                        seed += 1;
                        let pinned = if n > 2 { vec![1, 2 * n - 1] } else { vec![] };
                        check_against_dense(n, reach, periodic, diag, &pinned, seed);
                        check_against_dense(n, reach, periodic, diag, &[], seed + 1000);
                    }
                }
            }
        }
    }

    /// Zero diagonal blocks: elimination without row interchanges would divide by zero.
    #[test]
    fn needs_pivoting() {
        for periodic in [false, true] {
            let n = 9;
            let mut b = BlockBanded::new(n, 1, periodic);
            let mut dense = DMatrix::zeros(2 * n, 2 * n);
            for p in 0..n {
                let q = (p + 1) % n;
                if !periodic && q == 0 {
                    continue;
                }
                let blk = [[1.0 + p as f64, 2.0], [0.5, -1.0]];
                b.add_block(p, q, blk);
                b.add_block(q, p, [[blk[0][0], blk[1][0]], [blk[0][1], blk[1][1]]]);
                for r in 0..2 {
                    for c in 0..2 {
                        dense[(2 * p + r, 2 * q + c)] += blk[r][c];
                        dense[(2 * q + c, 2 * p + r)] += blk[r][c];
                    }
                }
            }
            if !periodic {
                // the chain's last point needs its own pivot
                b.add_block(n - 1, n - 1, [[0.0, 3.0], [3.0, 0.0]]);
                dense[(2 * n - 2, 2 * n - 1)] += 3.0;
                dense[(2 * n - 1, 2 * n - 2)] += 3.0;
            }
            let rhs: Vec<f64> = (0..2 * n).map(|d| (d as f64 * 0.7).sin()).collect();
            let exact = dense.lu().solve(&DVector::from_vec(rhs.clone())).expect("nonsingular");
            let mut x = rhs;
            b.solve(&mut x).unwrap();
            for d in 0..2 * n {
                assert!((x[d] - exact[d]).abs() < 1e-12 * exact.amax(), "periodic={periodic} x[{d}]");
            }
        }
    }

    #[test]
    fn singular_matrix_is_an_error() {
        let mut b = BlockBanded::new(5, 1, true);
        for p in 0..5 {
            b.add_block(p, p, [[1.0, 0.0], [0.0, 1.0]]);
        }
        b.set_identity_row(4);
        // unknown 7 (point 3, y) has an empty column
        b.add(7, 7, -1.0);
        let mut x = vec![1.0; 10];
        assert_eq!(b.solve(&mut x), Err(SingularError { dof: 7 }));
    }

    /// The folding permutation keeps cyclic neighbours within 2 positions of each other.
    #[test]
    fn folding_keeps_neighbours_close() {
        for n in 2..30 {
            let b = BlockBanded::new(n, 1, true);
            let mut seen = vec![false; n];
            for p in 0..n {
                assert!(!seen[b.pos[p]]);
                seen[b.pos[p]] = true;
                assert!(b.pos[p].abs_diff(b.pos[(p + 1) % n]) <= 2, "n={n} p={p}");
            }
        }
    }

    /// The assembled update matrix of a taut straight chain: I + Δt m K row by row, pinned
    /// rows identity.
    #[test]
    fn assembled_membrane_system() {
        use crate::membrane::stiffness::StiffnessBlock;
        let n: usize = 4;
        let mut k = Vec::new();
        for p in 0..n {
            for q in p.saturating_sub(1)..=(p + 1).min(n - 1) {
                let v = if p == q { 2.0 } else { -1.0 };
                k.push(StiffnessBlock { row: p, col: q, block: [[v, 0.5 * v], [0.0, v]] });
            }
        }
        let mob: Vec<f64> = (0..n).map(|p| 1.0 + p as f64).collect();
        let a = assemble_membrane_system(n, 1, false, &k, 0.1, &mob, &[1, 7]);
        let mut col = vec![0.0; 2 * n];
        let mut e = vec![0.0; 2 * n];
        e[2] = 1.0; // column of x_1
        a.mul_vec(&e, &mut col);
        // rows of point 0 (x) and 1, 2: −0.1 m_0, 1 + 0.2 m_1, 0 (x_1 → y_1: block[1][0] = 0), −0.1 m_2
        let expect = [-0.1 * 1.0, 0.0, 1.0 + 0.2 * 2.0, 0.0, -0.1 * 3.0, 0.0, 0.0, 0.0];
        for d in 0..2 * n {
            assert!((col[d] - expect[d]).abs() < 1e-15, "row {d}: {} vs {}", col[d], expect[d]);
        }
        e.fill(0.0);
        e[1] = 1.0; // pinned unknown y_0: its row is e_1, its column keeps the K entries
        a.mul_vec(&e, &mut col);
        assert_eq!(col[1], 1.0);
        assert!((col[0] - 0.1 * 1.0 * 0.5 * 2.0).abs() < 1e-15);
        assert!((col[2] - 0.1 * 2.0 * 0.5 * -1.0).abs() < 1e-15);
    }
}
