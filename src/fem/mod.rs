//! Element-level finite element kernels for `capflow`.
//!
//! Q2 (9-node biquadratic, isoparametric) velocity / P1disc pressure elements for
//! incompressible Navier–Stokes in planar and axisymmetric geometry (thesis eq. 3-2,
//! 3-3, 4-1, 4-4; SPEC §2). Everything here is a pure function of reference data:
//! no PETSc, no MPI, no heap allocation inside the per-element kernels.
//!
//! Conventions (relied on by the assembly code):
//! * reference square `[-1,1]^2`; local node `k = a + 3*b`, `a` along ξ (x), `b` along η (y),
//!   `a, b ∈ {0,1,2} ↔ ξ, η ∈ {-1,0,1}`;
//! * element unknown vector of length 21: velocity of node `k`, component `c` at `2*k + c`,
//!   then the three pressure dofs at 18, 19, 20;
//! * P1disc pressure basis linear in *physical* coordinates: `1, (x-xc)/hx, (y-yc)/hy`;
//! * axisymmetric: `(x, r) = (x, y)`, measure `r dA` (one radian).

// Index loops mirror the index notation of the formulas; keep them.
#![allow(clippy::needless_range_loop)]

pub mod dual;
pub mod geometry;
pub mod kernels;
pub mod mass;
pub mod p1disc;
pub mod q2;
pub mod quadrature;

pub use geometry::{Edge, EdgeGeometry, ElementGeometry, Geometry};
pub use kernels::{
    eval_pressure, eval_velocity, eval_velocity_grad, ns_jacobian, ns_residual,
    ns_residual_jacobian, outlet_jacobian, outlet_residual, traction_residual, ElementInput,
    ElementMatrix, ElementVector, FluidParams, TimeTerm,
};
pub use p1disc::P1Frame;
pub use quadrature::{gauss_1d, TensorRule};

/// Number of velocity nodes per element.
pub const N_NODES: usize = 9;
/// Number of pressure dofs per element.
pub const N_PRESSURE: usize = 3;
/// Length of the element unknown vector (2*9 velocity + 3 pressure).
pub const N_DOFS: usize = 21;
/// Index of velocity component `c` of local node `k` in the element vector.
#[inline]
pub const fn vel_dof(k: usize, c: usize) -> usize {
    2 * k + c
}
/// Index of pressure dof `m` in the element vector.
#[inline]
pub const fn p_dof(m: usize) -> usize {
    18 + m
}

#[cfg(test)]
pub(crate) mod testutil {
    /// Tiny deterministic PRNG (xorshift64*), uniform in [-1, 1).
    pub struct Rng(pub u64);
    impl Rng {
        pub fn next(&mut self) -> f64 {
            let mut x = self.0;
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            self.0 = x;
            let v = x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
            (v as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    /// Node coordinates of element (i, j) of a structured NEX x NEY mesh of the
    /// cosine-wall channel `0 <= x <= 4.5`, `0 <= y <= H(x)`, with node row `jj` of a
    /// column at `y = jj/(2 NEY) * H(x)` (SPEC §2).
    pub fn cosine_element(i: usize, j: usize, nex: usize, ney: usize) -> [[f64; 2]; 9] {
        let len = 4.5;
        let h = |x: f64| 0.3575 + 0.1425 * (2.0 * std::f64::consts::PI * x / 4.5).cos();
        let dx = len / nex as f64;
        let mut c = [[0.0; 2]; 9];
        for b in 0..3 {
            for a in 0..3 {
                let x = i as f64 * dx + a as f64 * dx / 2.0;
                let jj = 2 * j + b;
                c[a + 3 * b] = [x, jj as f64 / (2 * ney) as f64 * h(x)];
            }
        }
        c
    }

    /// Straight-sided (bilinear) element from 4 corners given as (ξ,η) = (-1,-1), (1,-1), (-1,1), (1,1).
    pub fn bilinear_element(p: [[f64; 2]; 4]) -> [[f64; 2]; 9] {
        let mut c = [[0.0; 2]; 9];
        for b in 0..3 {
            for a in 0..3 {
                let s = a as f64 / 2.0;
                let t = b as f64 / 2.0;
                for d in 0..2 {
                    c[a + 3 * b][d] = (1.0 - s) * (1.0 - t) * p[0][d]
                        + s * (1.0 - t) * p[1][d]
                        + (1.0 - s) * t * p[2][d]
                        + s * t * p[3][d];
                }
            }
        }
        c
    }
}
