//! The membrane's point forces as a sum of terms, each with its energy.
//!
//! Every term knows its energy W(X), its point forces G(X) = ∂W/∂X (the fluid receives −G
//! through the immersed boundary, eq. 4-8 / 4-15: a stretched membrane pulls the fluid inward)
//! and a stiffness scale (N/m) for the explicit-coupling limit of Δt. The terms:
//! - [`Elastic`]: the membrane law, eq. 4-8 (planar) and eq. 4-15 (axisymmetric), with
//!   W = Σ_e ℓ_e,ref w(λ1) (planar, per unit depth) or Σ_e ℓ_e,ref r_e,ref w(λ1, λ2) (per
//!   radian), w the law's energy per reference area ([`laws::energy_density`]);
//! - [`Bending`]: the bending energy of [`crate::membrane::bending`];
//! - [`WallContact`]: the film energy of [`crate::membrane::contact`].
//!
//! [`MembraneForces`] sums them; one property test checks G = ∇W by central differences for
//! every term on smooth and wrinkled curves, planar and axisymmetric.

use super::bending::{self, Bending};
use super::contact::WallContact;
use super::curve::{Membrane, Topology};
use super::laws::{self, LawParams};
use super::metrics::Measure;

/// One force term of the membrane.
pub trait ForceTerm {
    /// A short name for messages and tests.
    fn name(&self) -> &'static str;
    /// The energy W(X) (J per unit depth, or per radian); None where the term is defined by
    /// its stresses and has none (Hooke's law in axisymmetric scenes, see
    /// [`laws::energy_density`]).
    fn energy(&self, m: &Membrane) -> Option<f64>;
    /// The point forces G_k = ∂W/∂X_k (N per unit depth, or per radian).
    fn forces(&self, m: &Membrane) -> Vec<[f64; 2]>;
    /// The stiffness as a tension (N/m) for the explicit-coupling limit of Δt.
    fn stiffness_scale(&self, m: &Membrane) -> f64;
    /// How many neighbours on each side a point's force depends on.
    fn reach(&self) -> usize;
}

/// The membrane law: tensions T1, T2 per segment and the elastic point forces.
#[derive(Clone, Copy, Debug)]
pub struct Elastic {
    pub law: LawParams,
    pub measure: Measure,
    /// Tension-field relaxation of compressive tensions (`capsule.tension_field`).
    pub tension_field: bool,
}

impl Elastic {
    /// (T1, T2) per segment (Pa) from the stretches against the unstressed state: planar
    /// eq. 3-8/3-9 (λ2 = 1; T2 zero, it does not enter the force), axisymmetric
    /// eq. 3-19/3-20/3-21 with λ2 = r/r_ref; relaxed by the tension field when that is on.
    /// The one source of tensions (forces, summary, fields).
    pub fn tensions(&self, m: &Membrane) -> Vec<(f64, f64)> {
        let l1 = m.stretch();
        let p = &self.law;
        match (self.measure, self.tension_field) {
            (Measure::Planar, false) => l1.iter().map(|&l| (laws::planar_tension(p, l), 0.0)).collect(),
            (Measure::Planar, true) => l1.iter().map(|&l| (laws::relaxed_planar_tension(p, l), 0.0)).collect(),
            (Measure::Axisymmetric, relax) => {
                let law = if relax { laws::relaxed_tensions } else { laws::tensions };
                l1.iter().zip(m.hoop_stretch()).map(|(&a, b)| law(p, a, b)).collect()
            }
        }
    }
}

impl ForceTerm for Elastic {
    fn name(&self) -> &'static str {
        "elastic"
    }

    fn energy(&self, m: &Membrane) -> Option<f64> {
        let p = &self.law;
        let l1 = m.stretch();
        match self.measure {
            Measure::Planar => {
                let w = if self.tension_field { laws::relaxed_planar_energy_density } else { laws::planar_energy_density };
                Some(l1.iter().zip(&m.ref_length).map(|(&l, l0)| l0 * w(p, l)).sum())
            }
            Measure::Axisymmetric => {
                let w = if self.tension_field { laws::relaxed_energy_density } else { laws::energy_density };
                let l2 = m.hoop_stretch();
                let mut sum = 0.0;
                for e in 0..m.n_segments() {
                    sum += m.ref_length[e] * m.ref_radius[e] * w(p, l1[e], l2[e])?;
                }
                Some(sum)
            }
        }
    }

    /// Eq. 4-8 (planar: G from the tensions T1 h along the segments) or eq. 4-15
    /// (axisymmetric: meridional T1 r h t1 and hoop T2 h ℓ e_r).
    fn forces(&self, m: &Membrane) -> Vec<[f64; 2]> {
        let h = self.law.thickness;
        let t = self.tensions(m);
        match self.measure {
            Measure::Planar => {
                let tension: Vec<f64> = t.iter().map(|t| t.0 * h).collect();
                point_forces(&tension, &m.tangents(), m.n_points(), m.topology == Topology::Closed)
            }
            Measure::Axisymmetric => {
                let lengths = m.lengths();
                let mer: Vec<f64> = (0..m.n_segments()).map(|e| t[e].0 * m.midpoint(e)[1] * h).collect();
                let hoop: Vec<f64> = (0..m.n_segments()).map(|e| t[e].1 * h * lengths[e]).collect();
                point_forces_axisymmetric(&mer, &m.tangents(), &hoop, m.n_points())
            }
        }
    }

    /// K + T_max h: the stretching stiffness K = E h/(1 − ν²) plus the largest tension, which
    /// stiffens the transverse modes as the capsule is pulled through a throat.
    fn stiffness_scale(&self, m: &Membrane) -> f64 {
        let (law, h) = (&self.law, self.law.thickness);
        let k = law.young_modulus() * h / (1.0 - law.poisson * law.poisson);
        let tmax = self.tensions(m).iter().fold(0.0f64, |a, t| a.max(t.0.abs()).max(t.1.abs()));
        k + tmax * h
    }

    fn reach(&self) -> usize {
        1
    }
}

/// The bending term: [`Bending`] in a planar or axisymmetric scene.
#[derive(Clone, Copy, Debug)]
pub struct BendingTerm {
    pub bending: Bending,
    pub measure: Measure,
}

impl ForceTerm for BendingTerm {
    fn name(&self) -> &'static str {
        "bending"
    }
    fn energy(&self, m: &Membrane) -> Option<f64> {
        Some(bending::bending_energy(m, self.measure, &self.bending))
    }
    fn forces(&self, m: &Membrane) -> Vec<[f64; 2]> {
        bending::bending_forces(m, self.measure, &self.bending)
    }
    fn stiffness_scale(&self, m: &Membrane) -> f64 {
        let ds = m.lengths().into_iter().fold(f64::INFINITY, f64::min);
        bending::stiffness_scale(&self.bending, ds)
    }
    fn reach(&self) -> usize {
        2
    }
}

impl ForceTerm for WallContact {
    fn name(&self) -> &'static str {
        "wall contact"
    }
    fn energy(&self, m: &Membrane) -> Option<f64> {
        Some(WallContact::energy(self, m))
    }
    fn forces(&self, m: &Membrane) -> Vec<[f64; 2]> {
        WallContact::forces(self, m)
    }
    fn stiffness_scale(&self, m: &Membrane) -> f64 {
        WallContact::stiffness_scale(self, m)
    }
    fn reach(&self) -> usize {
        1
    }
}

/// All force terms of a capsule, summed in one place.
#[derive(Clone, Debug)]
pub struct MembraneForces {
    pub elastic: Elastic,
    pub bending: Option<BendingTerm>,
    pub contact: Option<WallContact>,
}

impl MembraneForces {
    /// The terms that are on.
    pub fn terms(&self) -> Vec<&dyn ForceTerm> {
        let mut t: Vec<&dyn ForceTerm> = vec![&self.elastic];
        if let Some(b) = &self.bending {
            t.push(b);
        }
        if let Some(c) = &self.contact {
            t.push(c);
        }
        t
    }

    /// G = Σ G_term.
    pub fn forces(&self, m: &Membrane) -> Vec<[f64; 2]> {
        let mut g = vec![[0.0; 2]; m.n_points()];
        for term in self.terms() {
            for (gk, tk) in g.iter_mut().zip(term.forces(m)) {
                gk[0] += tk[0];
                gk[1] += tk[1];
            }
        }
        g
    }

    /// W = Σ W_term (None when a term has no energy).
    pub fn energy(&self, m: &Membrane) -> Option<f64> {
        self.terms().iter().map(|t| t.energy(m)).sum()
    }

    /// Σ of the terms' stiffness scales (N/m).
    pub fn stiffness_scale(&self, m: &Membrane) -> f64 {
        self.terms().iter().map(|t| t.stiffness_scale(m)).sum()
    }

    /// The largest reach of the terms (the bandwidth of the membrane system).
    pub fn reach(&self) -> usize {
        self.terms().iter().map(|t| t.reach()).max().unwrap_or(1)
    }
}

/// Point forces G_k = (T1 h t1)_{k−1} − (T1 h t1)_k of eq. 4-8 from the segment tensions
/// `tension[e]` = T1 h (N/m) and unit tangents `tangent[e]`. `closed`: segment n−1 joins point
/// n−1 to point 0.
pub fn point_forces(tension: &[f64], tangent: &[[f64; 2]], n_points: usize, closed: bool) -> Vec<[f64; 2]> {
    let mut g = vec![[0.0; 2]; n_points];
    for (e, (&t, d)) in tension.iter().zip(tangent).enumerate() {
        let (a, b) = (e, if closed { (e + 1) % n_points } else { e + 1 });
        for c in 0..2 {
            g[a][c] -= t * d[c];
            g[b][c] += t * d[c];
        }
    }
    g
}

/// Axisymmetric point forces of eq. 4-15: the meridional term with A_e = T1 r h t1 (r at the
/// segment midpoint; `meridional[e]` = T1 r h) as in `point_forces`, plus the hoop term
/// B_e = T2 h |X_{e+1} − X_e| e_r (`hoop[e]`), shared equally by the segment's two end points
/// (the trapezoidal rule; the thesis puts it all on X_e).
pub fn point_forces_axisymmetric(meridional: &[f64], tangent: &[[f64; 2]], hoop: &[f64], n_points: usize) -> Vec<[f64; 2]> {
    let mut g = point_forces(meridional, tangent, n_points, false);
    for (e, b) in hoop.iter().enumerate() {
        g[e][1] += 0.5 * b;
        g[e + 1][1] += 0.5 * b;
    }
    g
}

#[cfg(test)]
mod tests;
