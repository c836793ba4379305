//! What the semi-implicit membrane update needs: the tangent stiffness K = ∂G/∂X of the
//! membrane point forces and the mobility of the grid-scale membrane modes.
//!
//! **Why.** The membrane force G(X_k) enters the fluid solve explicitly (section 4.6), so a
//! membrane mode of stiffness κ (force per displacement) and fluid mobility m (velocity per
//! force) is advanced as δ_{k+1} = (1 − Δt m κ) δ_k and grows once Δt m κ > 2. For the
//! zig-zag of neighbouring points the stiffness is κ = 4 k_t r/Δs, with k_t = h λ1 ∂T1/∂λ1
//! the tangent stretching stiffness (or T1 h for transverse zig-zags), and the Stokes mobility
//! of a force sheet of wavenumber k = π/Δs is 1/(4 μ k) per unit area, i.e.
//! m = 1/(4π μ) per unit depth (planar) or 1/(4π μ r) per radian (axisymmetric). The limit
//! Δt < 2π μ Δs / k_t follows; with k_t growing as λ1² (Hooke, Green strain) or faster
//! (Skalak), a capsule stretched through a throat crosses it.
//!
//! **Update.** After the RK4 advection to X*, the stepper solves
//!
//! X_{k+1} = X* + Δt M [f(X_{k+1}) − f(X_k)],   linearised at X*:
//! (I + Δt M K(X*)) (X_{k+1} − X*) = −Δt M [G(X*) − G(X_k)],
//!
//! with f = −G the force the membrane exerts on the fluid (G, the point forces of eq. 4-8/4-15,
//! carry the sign of the momentum residual), K = ∂G/∂X (positive for a restoring membrane) and
//! M the per-point mobility of [`grid_mobility`]. A mode then evolves as
//! δ_{k+1} = δ_k [1 − Δt m κ + Δt m κ · Δt M κ/(1 + Δt M κ)], which for M ≥ m/2 is damped for
//! every Δt (for M = m it is backward Euler, 1/(1 + Δt m κ)). The correction is O(Δt²) per step
//! and vanishes at a steady state (X* = X_k).

use super::curve::{Membrane, Topology};
use super::metrics::Measure;

/// One 2×2 block of K: ∂G_row/∂X_col, `block[a][b]` = ∂G_row[a]/∂X_col[b].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StiffnessBlock {
    pub row: usize,
    pub col: usize,
    pub block: [[f64; 2]; 2],
}

/// Points whose forces depend on point p: p − reach ..= p + reach (cyclic for a closed curve,
/// each point once).
fn neighbours(n: usize, p: usize, closed: bool, reach: usize) -> Vec<usize> {
    let mut v = Vec::with_capacity(2 * reach + 1);
    for d in -(reach as i64)..=reach as i64 {
        let q = p as i64 + d;
        let q = if closed { q.rem_euclid(n as i64) } else { q };
        if q >= 0 && (q as usize) < n && !v.contains(&(q as usize)) {
            v.push(q as usize);
        }
    }
    v
}

/// Distance-2·reach colouring of the points (no two points within 2·reach segments of each
/// other share a colour), so that perturbing all points of one colour at once changes every
/// force G_j through one point only.
fn colours(n: usize, closed: bool, reach: usize) -> Vec<usize> {
    let span = 2 * reach as i64;
    let palette = 2 * span as usize + 1;
    let mut c = vec![usize::MAX; n];
    for p in 0..n {
        let mut used = vec![false; palette];
        for d in (-span..=span).filter(|&d| d != 0) {
            let q = p as i64 + d;
            let q = if closed { q.rem_euclid(n as i64) } else { q };
            if q >= 0 && (q as usize) < n && q as usize != p && c[q as usize] != usize::MAX {
                used[c[q as usize]] = true;
            }
        }
        c[p] = (0..palette).find(|&k| !used[k]).unwrap_or(0);
    }
    c
}

/// K = ∂G/∂X of the point forces `force(m)` by central differences over a distance-2·reach
/// colouring (six or so force evaluations per component for reach 1, whatever the number of
/// points). G_j depends on X_{j−reach} ..= X_{j+reach} only — reach 1 for the elastic forces
/// (the two segments at point j) and the wall repulsion, 2 with bending (the curvatures at
/// j − 1, j, j + 1) — so K is block-banded (cyclic for a closed curve); the blocks are
/// returned row by row. The step is 1e-6 × the mean segment length.
pub fn stiffness(m: &Membrane, reach: usize, force: impl Fn(&Membrane) -> Vec<[f64; 2]>) -> Vec<StiffnessBlock> {
    let n = m.n_points();
    let closed = m.topology == Topology::Closed;
    let lengths = m.lengths();
    let mean = lengths.iter().sum::<f64>() / lengths.len().max(1) as f64;
    let eps = 1e-6 * mean;
    let colour = colours(n, closed, reach);
    let n_colours = colour.iter().max().map_or(0, |c| c + 1);
    let mut k: Vec<StiffnessBlock> = Vec::with_capacity((2 * reach + 1) * n);
    for p in 0..n {
        for q in neighbours(n, p, closed, reach) {
            k.push(StiffnessBlock { row: q, col: p, block: [[0.0; 2]; 2] });
        }
    }
    // index of block (row, col) in `k`, by column: blocks of column p start at start[p]
    let mut start = vec![0usize; n + 1];
    for p in 0..n {
        start[p + 1] = start[p] + neighbours(n, p, closed, reach).len();
    }
    let mut shifted = m.clone();
    for colour_k in 0..n_colours {
        for comp in 0..2 {
            let mut plus_minus = [Vec::new(), Vec::new()];
            for (s, sign) in [1.0, -1.0].into_iter().enumerate() {
                for p in 0..n {
                    shifted.points[p] = m.points[p];
                    if colour[p] == colour_k {
                        shifted.points[p][comp] += sign * eps;
                    }
                }
                plus_minus[s] = force(&shifted);
            }
            for p in (0..n).filter(|&p| colour[p] == colour_k) {
                for b in &mut k[start[p]..start[p + 1]] {
                    for a in 0..2 {
                        b.block[a][comp] = (plus_minus[0][b.row][a] - plus_minus[1][b.row][a]) / (2.0 * eps);
                    }
                }
            }
        }
    }
    k.sort_by_key(|b| (b.row, b.col));
    k
}

/// Mobility M_k of the grid-scale membrane modes at each point (velocity per point force):
/// 1/(4π μ) per unit depth in planar flow; 1/(4π μ r) per radian in axisymmetric flow. A ring
/// closer to the axis than ℓ̄ (the mean length of the two segments at the point) is not a sheet
/// but nearly a point force 2π G, whose velocity G/(c μ ℓ̄) (regularised over ℓ̄) exceeds the
/// sheet value; there r is replaced by r_eff = ℓ̄/(4π) + r (1 − 1/(4π)), which rises linearly
/// from ℓ̄/(4π) on the axis (M = 1/(μ ℓ̄), an upper bound: overestimating M only damps more)
/// to ℓ̄ at r = ℓ̄. Without it the end point on the axis oscillates axially (period two in
/// time) once the front is stretched (Skalak, Ca_s = 0.02, in the throat).
pub fn grid_mobility(m: &Membrane, measure: Measure, viscosity: f64) -> Vec<f64> {
    let planar = 1.0 / (4.0 * std::f64::consts::PI * viscosity);
    match measure {
        Measure::Planar => vec![planar; m.n_points()],
        Measure::Axisymmetric => {
            let lengths = m.lengths();
            let ns = lengths.len();
            (0..m.n_points())
                .map(|p| {
                    let before = if p > 0 { lengths[p - 1] } else { lengths[0] };
                    let after = if p < ns { lengths[p] } else { lengths[ns - 1] };
                    let lbar = 0.5 * (before + after);
                    let r = m.points[p][1].abs();
                    let k = 1.0 / (4.0 * std::f64::consts::PI);
                    let r_eff = if r >= lbar { r } else { lbar * k + r * (1.0 - k) };
                    planar / r_eff
                })
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::membrane::forces::{point_forces, point_forces_axisymmetric};
    use crate::membrane::laws::{tensions, Law, LawParams};
    use crate::membrane::bending::{bending_forces, Bending};

    fn law() -> LawParams {
        LawParams { law: Law::Skalak, shear_modulus: 2e-5, poisson: 0.5, thickness: 1e-5 }
    }

    fn bending() -> Bending {
        Bending { modulus: 5e-13, curvature0: 1.0 / 1e-4 }
    }

    fn forces_axi_bending(m: &Membrane) -> Vec<[f64; 2]> {
        let mut g = forces_axi(m);
        for (a, b) in g.iter_mut().zip(bending_forces(m, Measure::Axisymmetric, &bending())) {
            a[0] += b[0];
            a[1] += b[1];
        }
        g
    }

    fn forces_planar_bending(m: &Membrane) -> Vec<[f64; 2]> {
        let mut g = forces_planar(m);
        for (a, b) in g.iter_mut().zip(bending_forces(m, Measure::Planar, &bending())) {
            a[0] += b[0];
            a[1] += b[1];
        }
        g
    }

    fn forces_axi(m: &Membrane) -> Vec<[f64; 2]> {
        let p = law();
        let (l1, l2) = (m.stretch(), m.hoop_stretch());
        let lengths = m.lengths();
        let tt: Vec<(f64, f64)> = l1.iter().zip(&l2).map(|(&a, &b)| tensions(&p, a, b)).collect();
        let mer: Vec<f64> = (0..m.n_segments()).map(|e| tt[e].0 * m.midpoint(e)[1] * p.thickness).collect();
        let hoop: Vec<f64> = (0..m.n_segments()).map(|e| tt[e].1 * p.thickness * lengths[e]).collect();
        point_forces_axisymmetric(&mer, &m.tangents(), &hoop, m.n_points())
    }

    fn forces_planar(m: &Membrane) -> Vec<[f64; 2]> {
        let p = law();
        let t: Vec<f64> = m.stretch().iter().map(|&l| tensions(&p, l, 1.0).0 * p.thickness).collect();
        point_forces(&t, &m.tangents(), m.n_points(), m.topology == Topology::Closed)
    }

    fn deformed(topo: Topology, n: usize) -> Membrane {
        let mut m = Membrane::circle(topo, [0.0, 0.0], 1e-4, 0.1, n);
        for (k, p) in m.points.iter_mut().enumerate() {
            p[0] *= 1.4;
            if topo == Topology::Closed || p[1] != 0.0 {
                p[1] *= 0.8 + 0.05 * ((k * 7 % 5) as f64 / 5.0);
            }
        }
        m
    }

    /// K v against a directional difference of G for a random-ish direction v: the colouring
    /// must not mix contributions of different points.
    #[test]
    fn stiffness_matches_directional_derivative() {
        for (topo, n, reach, f) in [
            (Topology::OpenHalf, 40, 1, forces_axi as fn(&Membrane) -> Vec<[f64; 2]>),
            (Topology::Closed, 41, 1, forces_planar as fn(&Membrane) -> Vec<[f64; 2]>),
            (Topology::Closed, 30, 1, forces_planar as fn(&Membrane) -> Vec<[f64; 2]>),
            (Topology::OpenHalf, 40, 2, forces_axi_bending as fn(&Membrane) -> Vec<[f64; 2]>),
            (Topology::Closed, 31, 2, forces_planar_bending as fn(&Membrane) -> Vec<[f64; 2]>),
        ] {
            let m = deformed(topo, n);
            let k = stiffness(&m, reach, f);
            let v: Vec<[f64; 2]> = (0..n).map(|p| [((p * 13 % 7) as f64 - 3.0) / 3.0, ((p * 5 % 11) as f64 - 5.0) / 5.0]).collect();
            let mut kv = vec![[0.0; 2]; n];
            for b in &k {
                for a in 0..2 {
                    kv[b.row][a] += b.block[a][0] * v[b.col][0] + b.block[a][1] * v[b.col][1];
                }
            }
            let h = 1e-6 * m.perimeter() / n as f64;
            let step = |s: f64| {
                let mut q = m.clone();
                for (p, d) in q.points.iter_mut().zip(&v) {
                    p[0] += s * h * d[0];
                    p[1] += s * h * d[1];
                }
                f(&q)
            };
            let (gp, gm) = (step(1.0), step(-1.0));
            let scale = kv.iter().fold(0.0f64, |a, x| a.max(x[0].abs()).max(x[1].abs()));
            for p in 0..n {
                for a in 0..2 {
                    let fd = (gp[p][a] - gm[p][a]) / (2.0 * h);
                    assert!((fd - kv[p][a]).abs() < 1e-6 * scale, "{topo:?} n={n} point {p}: K v {} vs {}", kv[p][a], fd);
                }
            }
        }
    }

    /// A straight, uniformly stretched chain under a linear spring law T h = s (λ1 − 1): the
    /// tangential blocks of K = ∂G/∂X are 2s/ℓ_ref on the diagonal and −s/ℓ_ref off it, the
    /// transverse ones 2T h/ℓ and −T h/ℓ (a taut string); G = −f restores, so K is positive.
    #[test]
    fn straight_chain_tangential_stiffness() {
        let n = 9;
        let lref = 1e-6;
        let lam = 1.5;
        let m = Membrane {
            topology: Topology::OpenHalf,
            points: (0..n).map(|k| [k as f64 * lam * lref, 0.0]).collect(),
            ref_length: vec![lref; n - 1],
            ref_radius: vec![1.0; n - 1],
        };
        let spring = 3.0; // N/m per unit stretch
        let force = |m: &Membrane| {
            let t: Vec<f64> = m.stretch().iter().map(|&l| spring * (l - 1.0)).collect();
            point_forces(&t, &m.tangents(), m.n_points(), false)
        };
        let k = stiffness(&m, 1, force);
        let kt = spring / lref;
        for b in k.iter().filter(|b| b.row > 0 && b.row < n - 1) {
            let expect = if b.row == b.col { 2.0 * kt } else { -kt };
            assert!((b.block[0][0] - expect).abs() < 1e-6 * kt, "{b:?}");
            // transverse stiffness of a taut string: T/ℓ off the diagonal
            let t = spring * (lam - 1.0) / (lam * lref);
            let expect_t = if b.row == b.col { 2.0 * t } else { -t };
            assert!((b.block[1][1] - expect_t).abs() < 1e-6 * kt, "{b:?}");
            assert!(b.block[0][1].abs() < 1e-6 * kt && b.block[1][0].abs() < 1e-6 * kt);
        }
    }

    #[test]
    fn colouring_is_distance_two_reach() {
        for reach in [1, 2] {
            for (n, closed) in [(10, false), (10, true), (11, true), (12, true), (4, true), (23, true)] {
                let c = colours(n, closed, reach);
                for p in 0..n {
                    for q in 0..n {
                        let d = p.abs_diff(q);
                        let d = if closed { d.min(n - d) } else { d };
                        if p != q && d <= 2 * reach {
                            assert_ne!(c[p], c[q], "reach {reach} n={n} closed={closed}: {p} and {q}");
                        }
                    }
                }
                assert!(c.iter().max().unwrap() + 1 <= 4 * reach + 1);
            }
        }
    }

    #[test]
    fn mobility_of_a_sheet() {
        let mu = 1e-3;
        let m = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 1e-4, 0.0, 33);
        let planar = grid_mobility(&m, Measure::Planar, mu);
        assert!((planar[5] * 4.0 * std::f64::consts::PI * mu - 1.0).abs() < 1e-14);
        let axi = grid_mobility(&m, Measure::Axisymmetric, mu);
        let r = m.points[16][1];
        assert!((axi[16] * 4.0 * std::f64::consts::PI * mu * r - 1.0).abs() < 1e-12);
        // end points on the axis: the point-force bound 1/(μ ℓ̄)
        let l0 = m.length(0);
        assert!((axi[0] * mu * l0 - 1.0).abs() < 1e-12, "{}", axi[0] * mu * l0);
    }
}
