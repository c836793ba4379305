//! Immersed-boundary coupling (sections 4.2.1, 4.5): point location on the structured mesh,
//! the inverse isoparametric map, velocity interpolation at membrane points (eq. 3-22) and the
//! spreading of membrane forces into the momentum residual (eq. 4-8).
//!
//! Spreading is the exact adjoint of interpolation: eq. 4-8,
//! R_i = Σ_e T1(e) h t1(e)·[φ_i(X_{e+1}) − φ_i(X_e)], is rewritten point by point as
//! R_i = Σ_k φ_i(X_k) G_k with G_k = (T1 h t1)_{k−1} − (T1 h t1)_k, so for any nodal field U,
//! Σ_i R_i·U_i = Σ_k G_k·u(X_k) = Σ_e (T1 h t1)_e·(u(X_{e+1}) − u(X_e)). The segment integral
//! ∫ T1 h t1·dW is exact for straight segments whatever elements they cross (W is continuous),
//! so the thesis's extra mid-segment nodes (fig. 4.4) are not needed.

pub mod capsule;
pub mod coupling;
pub mod implicit;
pub mod viscosity;

use crate::fem::geometry::inverse_map;
use crate::fem::q2;
use crate::mesh::StructuredMesh;

/// Where a point sits: element (ex, ey) and reference coordinates ξ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Location {
    pub ex: usize,
    pub ey: usize,
    pub xi: [f64; 2],
}

impl Location {
    /// Q2 basis values at the point.
    pub fn basis(&self) -> [f64; 9] {
        q2::basis(self.xi)
    }
}

/// Finds the element containing a point on a structured (channel or box) mesh, uniform or
/// graded: the element column by bisection in the column boundaries x_i, the row by bisection
/// in the row fractions s_j of the column's height at x (exact inside an element, whose map is
/// linear in the row fraction), then the inverse isoparametric map, stepping to a neighbour
/// where it lands outside.
pub struct Locator<'a> {
    mesh: &'a StructuredMesh,
    /// x of the element boundaries, nex + 1 of them.
    columns: Vec<f64>,
    /// Row fractions (y − y_bottom)/(y_top − y_bottom) of the element boundaries, ney + 1.
    rows: Vec<f64>,
}

impl<'a> Locator<'a> {
    pub fn new(mesh: &'a StructuredMesh) -> Locator<'a> {
        let columns = (0..=mesh.nex).map(|i| mesh.nodes[mesh.node_index(2 * i, 0)][0]).collect();
        let y = |j: usize| mesh.nodes[mesh.node_index(0, j)][1];
        let (bottom, top) = (y(0), y(2 * mesh.ney));
        let rows = (0..=mesh.ney).map(|j| (y(2 * j) - bottom) / (top - bottom)).collect();
        Locator { mesh, columns, rows }
    }

    /// Bottom and top of element column ex at x (quadratic through its three node columns).
    fn column_bounds(&self, ex: usize, x: f64) -> (f64, f64) {
        let m = self.mesh;
        let (x0, x1) = (self.columns[ex], self.columns[ex + 1]);
        let xi = (2.0 * x - x0 - x1) / (x1 - x0);
        let l = [0.5 * xi * (xi - 1.0), 1.0 - xi * xi, 0.5 * xi * (xi + 1.0)];
        let (mut lo, mut hi) = (0.0, 0.0);
        for a in 0..3 {
            lo += l[a] * m.nodes[m.node_index(2 * ex + a, 0)][1];
            hi += l[a] * m.nodes[m.node_index(2 * ex + a, m.nodes_per_column() - 1)][1];
        }
        (lo, hi)
    }

    /// The interval k of sorted boundaries b_0 < … < b_n with b_k ≤ v < b_{k+1}, clamped to 0..n.
    fn interval(boundaries: &[f64], v: f64) -> usize {
        let n = boundaries.len() - 1;
        boundaries.partition_point(|&b| b <= v).saturating_sub(1).min(n - 1)
    }

    /// The element containing `x` and its reference coordinates, or None outside the mesh.
    /// Deterministic: a point on an element boundary always gets the same element.
    pub fn locate(&self, x: [f64; 2]) -> Option<Location> {
        let m = self.mesh;
        let tol = 1e-10;
        if !x[0].is_finite() || !x[1].is_finite() {
            return None;
        }
        let (first, last) = (self.columns[0], self.columns[m.nex]);
        let slack = tol * (last - first);
        if x[0] < first - slack || x[0] > last + slack {
            return None;
        }
        let mut ex = Locator::interval(&self.columns, x[0]);
        let (lo, hi) = self.column_bounds(ex, x[0]);
        let fy = (x[1] - lo) / (hi - lo);
        if fy < -tol || fy > 1.0 + tol {
            return None;
        }
        let mut ey = Locator::interval(&self.rows, fy);
        for _ in 0..8 {
            let coords = m.element_coords(ex, ey);
            let xi = inverse_map(&coords, x, 1e-11)?;
            let (mut moved, eps) = (false, 1e-9);
            if xi[0] < -1.0 - eps && ex > 0 {
                ex -= 1;
                moved = true;
            } else if xi[0] > 1.0 + eps && ex + 1 < m.nex {
                ex += 1;
                moved = true;
            }
            if xi[1] < -1.0 - eps && ey > 0 {
                ey -= 1;
                moved = true;
            } else if xi[1] > 1.0 + eps && ey + 1 < m.ney {
                ey += 1;
                moved = true;
            }
            if !moved {
                if xi[0].abs() > 1.0 + 1e-7 || xi[1].abs() > 1.0 + 1e-7 {
                    return None;
                }
                return Some(Location { ex, ey, xi: [xi[0].clamp(-1.0, 1.0), xi[1].clamp(-1.0, 1.0)] });
            }
        }
        None
    }
}

/// Velocity at a point from the element's nodal velocities (eq. 3-22 right-hand side).
pub fn interpolate(loc: &Location, u: &[[f64; 2]; 9]) -> [f64; 2] {
    let phi = loc.basis();
    let mut v = [0.0; 2];
    for k in 0..9 {
        v[0] += phi[k] * u[k][0];
        v[1] += phi[k] * u[k][1];
    }
    v
}

/// The contribution of one point force to the element residual: R_{2k+c} += φ_k(X) G_c.
pub fn spread(loc: &Location, force: [f64; 2]) -> [[f64; 2]; 9] {
    let phi = loc.basis();
    let mut r = [[0.0; 2]; 9];
    for k in 0..9 {
        r[k] = [phi[k] * force[0], phi[k] * force[1]];
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::membrane::forces::{point_forces, point_forces_axisymmetric};

    fn channel() -> StructuredMesh {
        let (l, hs, h0) = (4.5e-3, 0.5e-3, 0.215e-3);
        StructuredMesh::channel(l, 27, 6, move |x| {
            0.5 * (hs + h0) + 0.5 * (hs - h0) * (2.0 * std::f64::consts::PI * x / l).cos()
        })
    }

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// The channel with rows 16× thinner at the wall and columns 4× denser at the throat.
    fn graded_channel() -> StructuredMesh {
        let (l, hs, h0) = (4.5e-3, 0.5e-3, 0.215e-3);
        let grading = crate::mesh::Grading { wall_ratio: 16.0, throat_ratio: 4.0, throat_width: 0.08 };
        StructuredMesh::graded_channel(l, 27, 6, &grading, move |x| {
            0.5 * (hs + h0) + 0.5 * (hs - h0) * (2.0 * std::f64::consts::PI * x / l).cos()
        })
    }

    /// Points mapped from random reference coordinates of random elements are found in their
    /// element (or a neighbour sharing the point) with the same physical position, uniform
    /// and graded; points off the mesh are not.
    #[test]
    fn locate_finds_nodes_and_random_points() {
        for m in [channel(), graded_channel()] {
            let loc = Locator::new(&m);
            let mut rng = Lcg(7);
            for _ in 0..500 {
                let ex = (rng.next() * m.nex as f64) as usize;
                let ey = (rng.next() * m.ney as f64) as usize;
                let xi = [2.0 * rng.next() - 1.0, 2.0 * rng.next() - 1.0];
                let x = crate::fem::geometry::map(&m.element_coords(ex, ey), xi);
                let l = loc.locate(x).expect("inside");
                assert!(l.ex.abs_diff(ex) <= 1 && l.ey.abs_diff(ey) <= 1);
                let back = crate::fem::geometry::map(&m.element_coords(l.ex, l.ey), l.xi);
                assert!((back[0] - x[0]).abs() < 1e-15 && (back[1] - x[1]).abs() < 1e-15);
            }
            assert!(loc.locate([-1e-4, 1e-4]).is_none());
            assert!(loc.locate([2.25e-3, 0.3e-3]).is_none(), "above the throat wall");
        }
    }

    /// Spreading is the adjoint of interpolation: Σ_i R_i·U_i = Σ_e T1 h t1·(u(X_{e+1}) − u(X_e)).
    #[test]
    fn spreading_is_the_adjoint_of_interpolation() {
        let m = channel();
        let loc = Locator::new(&m);
        let mut rng = Lcg(11);
        for closed in [false, true] {
            let n = 40;
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|k| {
                    let th = std::f64::consts::PI * k as f64 / (n - 1) as f64 * if closed { 2.0 } else { 1.0 };
                    if closed {
                        [1.0e-3 + 0.3e-3 * th.cos(), 0.18e-3 + 0.12e-3 * th.sin()]
                    } else {
                        [1.0e-3 + 0.3e-3 * th.cos(), 0.25e-3 * th.sin().abs()]
                    }
                })
                .collect();
            let nseg = if closed { n } else { n - 1 };
            let tension: Vec<f64> = (0..nseg).map(|_| 1e-3 * (1.0 + rng.next())).collect();
            let tangent: Vec<[f64; 2]> = (0..nseg)
                .map(|e| {
                    let (a, b) = (pts[e], pts[(e + 1) % n]);
                    let l = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                    [(b[0] - a[0]) / l, (b[1] - a[1]) / l]
                })
                .collect();
            let nodal: Vec<[f64; 2]> = (0..m.nodes.len()).map(|_| [rng.next() - 0.5, rng.next() - 0.5]).collect();
            let g = point_forces(&tension, &tangent, n, closed);
            let mut r = vec![[0.0; 2]; m.nodes.len()];
            let mut u_at = Vec::new();
            for (k, x) in pts.iter().enumerate() {
                let l = loc.locate(*x).expect("inside");
                let nodes = m.element_nodes(l.ex, l.ey);
                let s = spread(&l, g[k]);
                for a in 0..9 {
                    r[nodes[a]][0] += s[a][0];
                    r[nodes[a]][1] += s[a][1];
                }
                u_at.push(interpolate(&l, &nodes.map(|i| nodal[i])));
            }
            let lhs: f64 = r.iter().zip(&nodal).map(|(a, b)| a[0] * b[0] + a[1] * b[1]).sum();
            let rhs: f64 = (0..nseg)
                .map(|e| {
                    let (a, b) = (e, (e + 1) % n);
                    tension[e] * (tangent[e][0] * (u_at[b][0] - u_at[a][0]) + tangent[e][1] * (u_at[b][1] - u_at[a][1]))
                })
                .sum();
            assert!((lhs - rhs).abs() <= 1e-12 * rhs.abs().max(1e-30), "closed {closed}: {lhs} vs {rhs}");
            if closed {
                continue;
            }
            // axisymmetric (eq. 4-15): r-weighted meridional term plus the hoop term
            let mer: Vec<f64> = (0..nseg).map(|e| tension[e] * 0.5 * (pts[e][1] + pts[e + 1][1])).collect();
            let hoop: Vec<f64> = (0..nseg).map(|e| 0.3 * tension[e] * 2e-5).collect();
            let g = point_forces_axisymmetric(&mer, &tangent, &hoop, n);
            let lhs: f64 = g.iter().zip(&u_at).map(|(a, b)| a[0] * b[0] + a[1] * b[1]).sum();
            let rhs: f64 = (0..nseg)
                .map(|e| {
                    let (a, b) = (e, e + 1);
                    mer[e] * (tangent[e][0] * (u_at[b][0] - u_at[a][0]) + tangent[e][1] * (u_at[b][1] - u_at[a][1]))
                        + hoop[e] * 0.5 * (u_at[a][1] + u_at[b][1])
                })
                .sum();
            assert!((lhs - rhs).abs() <= 1e-12 * rhs.abs(), "axisymmetric: {lhs} vs {rhs}");
        }
    }
}
