//! Bending stiffness of the membrane (`capsule.bending`, off by default).
//!
//! The thesis's membrane carries no bending moments (section 3.2: "only subjected to stretching
//! and compression") and names bending as future work (chapter 6). Without it, a region of the
//! membrane whose tensions are small has nothing that sets its curvature at the grid scale: the
//! rear rim of a Neo-Hookean capsule's concave rear in the straight capillary (Ca_s = 0.1) is
//! such a soft region. This module adds the linear bending energy with the spontaneous curvature
//! of the unstressed capsule,
//!
//! W_b = (k_b / 2) ∫_S [(κ1 − κ0)² + (κ2 − κ0)²] dS,   κ0 = 1/a0,
//!
//! (planar: W_b = (k_b / 2) ∫ (κ − κ0)² ds per unit depth), k_b = E_b Gs a² the bending
//! modulus (N m), E_b the dimensionless `capsule.bending`, Gs the surface shear modulus and
//! a0 = a/(1+α) the unstressed radius. The energy is discretised point by point,
//!
//! W_b ≈ (k_b / 2) Σ_k w_k [(κ1,k − κ0)² + (κ2,k − κ0)²],
//!
//! with κ1,k = 2 (a × b) / (|a| |b| |c|) the signed curvature of the circle through X_{k−1},
//! X_k, X_{k+1} (a = X_k − X_{k−1}, b = X_{k+1} − X_k, c = X_{k+1} − X_{k−1}; exact for points
//! on a circle, however spaced), κ2,k = n_r / r_k = −c_x / (|c| r_k) the hoop curvature, and
//! w_k = r_k ℓ̄_k per radian (ℓ̄_k half the two adjacent segment lengths; planar: w_k = ℓ̄_k and
//! no hoop term). An end point of the open meridian, on the axis, takes the mirror image of its
//! neighbour as its other neighbour, κ2 = κ1 there, and the polar cap ∫_0^{ℓ/2} r ds = ℓ²/8 as
//! its weight (planar: ℓ/2, the upper half of its term). The point forces are G_k = ∂W_b/∂X_k, the sign convention of the elastic forces
//! of eq. 4-8/4-15 (G = ∂W/∂X); they are exact derivatives of the discrete energy, computed by
//! forward-mode differentiation of each point's term over its three points.
//!
//! A regular polygon inscribed in the unstressed circle, or a meridian inscribed in the
//! unstressed sphere with uniform spacing, has zero bending force. A sphere of radius R
//! carries the bending pressure dW_b/dV = 2 k_b κ0 (κ0 R − 1) / R² (a prestressed sphere,
//! R = (1+α) a0: 2 k_b (1+α) α / R³).

use super::curve::{Membrane, Topology};
use crate::fem::dual::Dual;
use super::metrics::Measure;

/// The linear bending law: modulus and spontaneous curvature.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bending {
    /// k_b (N m).
    pub modulus: f64,
    /// κ0 = 1/a0 (1/m), the curvature of the unstressed capsule.
    pub curvature0: f64,
}

/// Which curvatures and weight a point's energy term uses.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Stencil {
    /// Planar point: κ1 only, weight ℓ̄.
    Planar,
    /// Axisymmetric interior point: κ1 and κ2, weight r ℓ̄.
    Ring,
    /// Axisymmetric end point on the axis, the middle point of a mirrored stencil: κ2 = κ1,
    /// weight ℓ²/8.
    Pole,
    /// Planar end point on the symmetry line, the middle point of a mirrored stencil: κ1,
    /// weight ℓ/2 (the half of its term that belongs to the upper half).
    Mirror,
}

/// One point's term (k_b/2) w [(κ1 − κ0)² + (κ2 − κ0)²] of the discrete energy, as a function of
/// the stencil's coordinates `q` = [x_{k−1}, y_{k−1}, x_k, y_k, x_{k+1}, y_{k+1}].
fn point_energy(q: [Dual; 6], kind: Stencil, b: &Bending) -> Dual {
    let a = [q[2] - q[0], q[3] - q[1]];
    let bb = [q[4] - q[2], q[5] - q[3]];
    let c = [q[4] - q[0], q[5] - q[1]];
    let norm = |v: [Dual; 2]| (v[0] * v[0] + v[1] * v[1]).sqrt();
    let (la, lb, lc) = (norm(a), norm(bb), norm(c));
    if la.v <= 0.0 || lb.v <= 0.0 || lc.v <= 0.0 {
        return Dual::constant(0.0);
    }
    let two = Dual::constant(2.0);
    let half = Dual::constant(0.5);
    let k0 = Dual::constant(b.curvature0);
    let kappa1 = two * (a[0] * bb[1] - a[1] * bb[0]) / (la * lb * lc);
    let e1 = kappa1 - k0;
    let lbar = half * (la + lb);
    let sum = match kind {
        Stencil::Planar => lbar * e1 * e1,
        Stencil::Ring => {
            let r = q[3];
            if r.v <= 0.0 {
                return Dual::constant(0.0);
            }
            let kappa2 = -c[0] / (lc * r);
            let e2 = kappa2 - k0;
            r * lbar * (e1 * e1 + e2 * e2)
        }
        // ℓ²/8 times the two equal curvature terms
        Stencil::Pole => Dual::constant(0.25) * la * la * e1 * e1,
        Stencil::Mirror => half * la * e1 * e1,
    };
    Dual::constant(0.5 * b.modulus) * sum
}

/// The stencils of the discrete energy: (kind, [k−1, k, k+1], mirror the first / last point
/// in y = 0).
fn stencils(m: &Membrane, measure: Measure) -> Vec<(Stencil, [usize; 3], [bool; 3])> {
    let n = m.n_points();
    let none = [false; 3];
    match (m.topology, measure) {
        (Topology::Closed, _) => (0..n)
            .map(|k| (Stencil::Planar, [(k + n - 1) % n, k, (k + 1) % n], none))
            .collect(),
        (Topology::OpenHalf, _) if n < 3 => Vec::new(),
        (Topology::OpenHalf, _) => {
            let (end, interior) = match measure {
                Measure::Planar => (Stencil::Mirror, Stencil::Planar),
                Measure::Axisymmetric => (Stencil::Pole, Stencil::Ring),
            };
            let mut s = Vec::with_capacity(n);
            s.push((end, [1, 0, 1], [true, false, false]));
            s.extend((1..n - 1).map(|k| (interior, [k - 1, k, k + 1], none)));
            s.push((end, [n - 2, n - 1, n - 2], [false, false, true]));
            s
        }
    }
}

/// Evaluate every stencil's term with its derivatives; `visit(point indices, term, mirrored)`.
fn for_each_term(m: &Membrane, measure: Measure, b: &Bending, mut visit: impl FnMut([usize; 3], &Dual, [bool; 3])) {
    for (kind, idx, mirror) in stencils(m, measure) {
        let mut q = [Dual::constant(0.0); 6];
        for j in 0..3 {
            let p = m.points[idx[j]];
            let y = if mirror[j] { -p[1] } else { p[1] };
            q[2 * j] = Dual::variable(p[0], 2 * j);
            q[2 * j + 1] = Dual::variable(y, 2 * j + 1);
        }
        let w = point_energy(q, kind, b);
        visit(idx, &w, mirror);
    }
}

/// The discrete bending energy W_b (J per unit depth in planar scenes, per radian in
/// axisymmetric ones).
pub fn bending_energy(m: &Membrane, measure: Measure, b: &Bending) -> f64 {
    let mut w = 0.0;
    for_each_term(m, measure, b, |_, t, _| w += t.v);
    w
}

/// The bending point forces G_k = ∂W_b/∂X_k (N per unit depth, or per radian). The y forces
/// of the end points of an open meridian are zero: the mirror half's terms cancel them (and
/// the end points stay on the axis).
pub fn bending_forces(m: &Membrane, measure: Measure, b: &Bending) -> Vec<[f64; 2]> {
    let mut g = vec![[0.0; 2]; m.n_points()];
    for_each_term(m, measure, b, |idx, t, mirror| {
        for j in 0..3 {
            let sy = if mirror[j] { -1.0 } else { 1.0 };
            g[idx[j]][0] += t.d[2 * j];
            g[idx[j]][1] += sy * t.d[2 * j + 1];
        }
    });
    if m.topology == Topology::OpenHalf {
        if let Some(last) = g.last_mut() {
            last[1] = 0.0;
        }
        if let Some(first) = g.first_mut() {
            first[1] = 0.0;
        }
    }
    g
}

/// The bending pressure dW_b/d(enclosed area or volume) of a circle (planar) or sphere
/// (axisymmetric) of radius R: planar k_b (κ0² − 1/R²)/(2R), axisymmetric
/// 2 k_b κ0 (κ0 R − 1)/R² (Pa). For the prestressed capsule, κ0 R = 1 + α.
pub fn sphere_pressure(b: &Bending, radius: f64, measure: Measure) -> f64 {
    let (k0, r) = (b.curvature0, radius);
    match measure {
        Measure::Planar => b.modulus * (k0 * k0 - 1.0 / (r * r)) / (2.0 * r),
        Measure::Axisymmetric => 2.0 * b.modulus * k0 * (k0 * r - 1.0) / (r * r),
    }
}

/// The bending stiffness as a tension (N/m) for the explicit-coupling limit of Δt: a zig-zag
/// of amplitude δ on segments Δs has curvature ≈ 4δ/Δs², point force ≈ 16 k_b δ/Δs³, the force
/// of a tension 4 k_b/Δs² on the same zig-zag; `ds` is the shortest segment.
pub fn stiffness_scale(b: &Bending, ds: f64) -> f64 {
    if ds.is_finite() && ds > 0.0 {
        4.0 * b.modulus / (ds * ds)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// n points on a circle of radius `radius` (prestressed by α against its reference).
    fn circle(n: usize, radius: f64, alpha: f64, topology: Topology) -> Membrane {
        Membrane::circle(topology, [0.0, 0.0], radius, alpha, n)
    }

    fn fd_forces(m: &Membrane, measure: Measure, b: &Bending) -> Vec<[f64; 2]> {
        let h = 1e-7 * m.perimeter() / m.n_segments() as f64;
        let mut out = vec![[0.0; 2]; m.n_points()];
        for p in 0..m.n_points() {
            for c in 0..2 {
                let mut plus = m.clone();
                let mut minus = m.clone();
                plus.points[p][c] += h;
                minus.points[p][c] -= h;
                out[p][c] = (bending_energy(&plus, measure, b) - bending_energy(&minus, measure, b)) / (2.0 * h);
            }
        }
        out
    }

    fn wobble(m: &mut Membrane, amp: f64) {
        let n = m.n_points();
        for (k, p) in m.points.iter_mut().enumerate() {
            let s = (k as f64 * 2.3).sin() * amp;
            p[0] += s * (1.0 + (k % 3) as f64);
            if !(m.topology == Topology::OpenHalf && (k == 0 || k + 1 == n)) {
                p[1] += 0.7 * s;
            }
        }
    }

    #[test]
    fn forces_are_the_gradient_of_the_energy() {
        let b = Bending { modulus: 2.0e-12, curvature0: 1.0 / 4e-4 };
        for (topology, measure) in [
            (Topology::Closed, Measure::Planar),
            (Topology::OpenHalf, Measure::Planar),
            (Topology::OpenHalf, Measure::Axisymmetric),
        ] {
            let mut m = circle(24, 4e-4, 0.05, topology);
            wobble(&mut m, 1e-5);
            let g = bending_forces(&m, measure, &b);
            let f = fd_forces(&m, measure, &b);
            let scale = g.iter().map(|v| v[0].hypot(v[1])).fold(0.0, f64::max);
            assert!(scale > 0.0);
            let n = m.n_points();
            for p in 0..n {
                for c in 0..2 {
                    let pinned = topology == Topology::OpenHalf && c == 1 && (p == 0 || p + 1 == n);
                    let expect = if pinned { 0.0 } else { f[p][c] };
                    assert!((g[p][c] - expect).abs() < 1e-5 * scale, "{topology:?} point {p} comp {c}: {} vs {}", g[p][c], expect);
                }
            }
        }
    }

    #[test]
    fn unstressed_circle_and_sphere_carry_no_bending_force() {
        let a0 = 4e-4;
        let b = Bending { modulus: 2.0e-12, curvature0: 1.0 / a0 };
        for (topology, measure) in [
            (Topology::Closed, Measure::Planar),
            (Topology::OpenHalf, Measure::Planar),
            (Topology::OpenHalf, Measure::Axisymmetric),
        ] {
            let m = circle(40, a0, 0.0, topology);
            assert!(bending_energy(&m, measure, &b).abs() < 1e-12 * b.modulus);
            let g = bending_forces(&m, measure, &b);
            let unit = b.modulus / (a0 * a0);
            assert!(g.iter().all(|v| v[0].abs() < 1e-9 * unit && v[1].abs() < 1e-9 * unit), "{topology:?}");
        }
    }

    /// A circle with no spontaneous curvature: W_b = (k_b/2)(1/R²) 2πR = π k_b/R (planar);
    /// a sphere: W_b = (k_b/2)(2/R²) 4πR² / 2π = 2 k_b per radian, whatever R (the polygon's
    /// perimeter and the discrete ∫ r ds differ from the circle's by O(1/n²)).
    #[test]
    fn energy_of_circle_and_sphere_without_spontaneous_curvature() {
        let b = Bending { modulus: 3.0e-12, curvature0: 0.0 };
        let r = 5e-4;
        let planar = bending_energy(&circle(200, r, 0.0, Topology::Closed), Measure::Planar, &b);
        let exact = std::f64::consts::PI * b.modulus / r;
        assert!((planar / exact - 1.0).abs() < 1e-4, "planar {planar} vs {exact}");
        let sphere = bending_energy(&circle(201, r, 0.0, Topology::OpenHalf), Measure::Axisymmetric, &b);
        assert!((sphere / (2.0 * b.modulus) - 1.0).abs() < 1e-3, "sphere {sphere}");
    }

    /// The bending pressure of a prestressed circle / sphere: Σ G_k · X_k/R over the curve is
    /// dW_b/dR = p dA/dR, dA/dR = 2πR per unit depth (planar, closed circle) and
    /// dV/dR = 2R² per radian (axisymmetric), p = [`sphere_pressure`].
    #[test]
    fn bending_pressure_of_an_inflated_circle_and_sphere() {
        let (a0, alpha) = (4e-4, 0.1);
        let b = Bending { modulus: 2.0e-12, curvature0: 1.0 / a0 };
        let r = a0 * (1.0 + alpha);
        for (topology, measure, area_rate) in [
            (Topology::Closed, Measure::Planar, 2.0 * std::f64::consts::PI * r),
            (Topology::OpenHalf, Measure::Axisymmetric, 2.0 * r * r),
        ] {
            let m = circle(161, r, alpha, topology);
            let g = bending_forces(&m, measure, &b);
            let d_w_d_r: f64 = g.iter().zip(&m.points).map(|(gk, x)| (gk[0] * x[0] + gk[1] * x[1]) / r).sum();
            let exact = sphere_pressure(&b, r, measure) * area_rate;
            assert!(exact > 0.0);
            assert!((d_w_d_r / exact - 1.0).abs() < 5e-3, "{measure:?}: {d_w_d_r} vs {exact}");
        }
    }

    #[test]
    fn translation_along_the_axis_changes_nothing() {
        let b = Bending { modulus: 2.0e-12, curvature0: 1.0 / 4e-4 };
        let mut m = circle(30, 4e-4, 0.05, Topology::OpenHalf);
        wobble(&mut m, 1e-5);
        let g = bending_forces(&m, Measure::Axisymmetric, &b);
        let total: f64 = g.iter().map(|v| v[0]).sum();
        let scale = g.iter().map(|v| v[0].abs()).fold(0.0, f64::max);
        assert!(total.abs() < 1e-9 * scale, "net axial force {total}");
        let mut shifted = m.clone();
        for p in &mut shifted.points {
            p[0] += 3e-3;
        }
        let e0 = bending_energy(&m, Measure::Axisymmetric, &b);
        let e1 = bending_energy(&shifted, Measure::Axisymmetric, &b);
        assert!((e1 - e0).abs() <= 1e-9 * e0.abs());
    }

    /// A radial zig-zag δ(−1)^k on the unstressed circle: each point carries the bending force
    /// 16 k_b δ/Δs³, what a tension `stiffness_scale` gives on the same zig-zag (4 T δ/Δs).
    #[test]
    fn stiffness_scale_is_the_tension_of_a_zig_zag() {
        let r = 4e-4;
        let b = Bending { modulus: 2.0e-12, curvature0: 1.0 / r };
        let mut m = circle(64, r, 0.0, Topology::Closed);
        let ds = m.length(0);
        let delta = 1e-3 * ds;
        for (k, p) in m.points.iter_mut().enumerate() {
            let s = if k % 2 == 0 { delta } else { -delta };
            let n = [p[0] / r, p[1] / r];
            p[0] += s * n[0];
            p[1] += s * n[1];
        }
        let tension = stiffness_scale(&b, ds);
        let g = bending_forces(&m, Measure::Planar, &b);
        for (k, (gk, p)) in g.iter().zip(&m.points).enumerate() {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            let normal = sign * (gk[0] * p[0] + gk[1] * p[1]) / p[0].hypot(p[1]);
            assert!((normal / (4.0 * tension * delta / ds) - 1.0).abs() < 0.02, "point {k}: {normal}");
        }
        assert_eq!(stiffness_scale(&b, 0.0), 0.0);
    }
}
