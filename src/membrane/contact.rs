//! Short-range wall repulsion: the lubrication pressure of films thinner than the mesh.
//!
//! The fluid mesh resolves a lubrication film between the membrane and the wall only while
//! the film spans a good part of the element next to the wall. Below that the immersed
//! boundary smears the membrane over the whole element, the film has no resistance in the
//! discrete flow, and a capsule pressed outward (a stiff capsule rebounding radially past a
//! throat) drifts into the wall until a point leaves the fluid. The thesis never met this
//! because its capsules lost 16–30% of their volume (§5.4); capflow conserves the volume.
//!
//! `capsule.wall_contact = c` (0, the default, is off) stands in for the missing film
//! pressure with a repulsion acting only within the range δ(x) = c · f_w H(x), a fraction c of
//! the height of the mesh's wall row at the point (f_w = 1/n_y on a uniform mesh, the wall
//! row's share of the half height on a graded one). At a normal gap d < δ the wall pushes the membrane
//! with the pressure
//!
//! p(d) = p_c (δ/d − 1)²,   p_c = Gs / a,
//!
//! (Gs the surface shear modulus in N/m, a the capsule radius: the elastic pressure scale of
//! the capsule) along the wall normal into the fluid. p vanishes with its slope at d = δ, so
//! the point forces stay smooth, and grows like (δ/d)² as the film closes, so no finite
//! pushing pressure closes it. Gaps below δ/50 are evaluated at δ/50 (a point on or across the
//! wall is a solver failure elsewhere).
//!
//! The repulsion is the gradient of the film energy
//!
//! W_c = Σ_k A_k Φ(d_k, δ_k),   Φ(d, δ) = ∫_d^δ p(s) ds = p_c [δ²/d − 2δ ln(δ/d) − d]
//!
//! (Φ = 0 beyond the range; below δ/50, where p is capped, Φ continues linearly with slope
//! −p(δ/50)), A_k the membrane area belonging to point k: ds_k (planar, per unit depth) or
//! y_k ds_k (axisymmetric, per radian, as the meridional terms of eq. 4-15), ds_k half the sum
//! of the adjacent segment lengths. Its point forces are G_c = ∂W_c/∂X, the sign convention
//! of the elastic and bending terms (the fluid receives −G): since ∂d/∂X is the wall normal
//! into the fluid n and ∂Φ/∂d = −p, G_c ≈ −p A_k n, so the fluid and the membrane with it are
//! pushed away from the wall. The derivatives, including those of A_k, of δ(x) and of the
//! wall's slope, are exact: each point's term is evaluated on [`Dual`] numbers over its
//! three-point stencil. The semi-implicit update treats the repulsion implicitly through the
//! same stiffness as the elastic forces.
//!
//! The volume correction leaves the membrane within the range where it is (see
//! [`WallContact::correction_weights`]).

use super::curve::{Membrane, Topology};
use crate::fem::dual::Dual;
use super::metrics::Measure;
use crate::mesh::WallProfile;

/// The repulsion pressure p(d) (Pa) at normal gap `d` for range `delta` and scale `p_c`.
pub fn repulsion_pressure(d: f64, delta: f64, p_c: f64) -> f64 {
    if d >= delta || delta <= 0.0 {
        return 0.0;
    }
    let s = (delta / d.max(delta / 50.0)) - 1.0;
    p_c * s * s
}

/// |dp/dd| (Pa/m) at gap `d`: the contact stiffness per unit membrane area.
pub fn repulsion_slope(d: f64, delta: f64, p_c: f64) -> f64 {
    if d >= delta || delta <= 0.0 {
        return 0.0;
    }
    let dd = d.max(delta / 50.0);
    2.0 * p_c * (delta / dd - 1.0) * delta / (dd * dd)
}

/// Φ(d, δ) = ∫_d^δ p(s) ds (J/m² per unit of A_k): the film energy per unit membrane area,
/// zero beyond the range and continued linearly below δ/50 where p is capped.
fn film_potential(d: Dual, delta: Dual, p_c: f64) -> Dual {
    let integral = |d: Dual| (delta * delta / d - (delta / d).ln() * delta.scale(2.0) - d).scale(p_c);
    let d_cap = delta.scale(1.0 / 50.0);
    if d.v >= d_cap.v {
        integral(d)
    } else {
        integral(d_cap) + (d_cap - d).scale(p_c * 49.0 * 49.0)
    }
}

/// The wall y = H(x) of a channel or capillary half domain and the mesh rows under it.
#[derive(Clone, Debug)]
pub struct WallContact {
    /// c of δ = c f_w H(x).
    pub range_fraction: f64,
    /// p_c = Gs / a (Pa).
    pub pressure_scale: f64,
    /// f_w: the share of the half height H(x) taken by the mesh's wall row (1/n_y uniform).
    pub wall_row: f64,
    /// H(x).
    pub wall: WallProfile,
    /// Planar (per unit depth) or axisymmetric (per radian) membrane area.
    pub measure: Measure,
}

impl WallContact {
    /// Normal gap d = (H(x) − y)/√(1 + H'²) of point `p`, the unit wall normal into the fluid
    /// (H', −1)/√(1 + H'²), and the range δ(x). The normal gap is the distance to the wall's
    /// tangent line at x, exact to O(d² H'') — well within δ for walls whose radius of
    /// curvature is many element sizes.
    pub fn gap(&self, p: [f64; 2]) -> (f64, [f64; 2], f64) {
        let (h, s) = (self.wall.height(p[0]), self.wall.slope(p[0]));
        let norm = (1.0 + s * s).sqrt();
        ((h - p[1]) / norm, [s / norm, -1.0 / norm], self.range_fraction * self.wall_row * h)
    }

    /// Point k's term A_k Φ(d_k, δ_k) of W_c on the stencil `q` = [X_{k−1}, X_k, X_{k+1}];
    /// a missing neighbour (`has` false, the ends of an open membrane) adds no length.
    fn point_energy(&self, q: [Dual; 6], has: [bool; 2]) -> Dual {
        let (h, s) = self.wall.height_and_slope_dual(q[2]);
        let d = (h - q[3]) / (Dual::constant(1.0) + s * s).sqrt();
        let delta = h.scale(self.range_fraction * self.wall_row);
        if d.v >= delta.v {
            return Dual::constant(0.0);
        }
        let length = |i: usize| ((q[i] - q[2]) * (q[i] - q[2]) + (q[i + 1] - q[3]) * (q[i + 1] - q[3])).sqrt();
        let mut ds = Dual::constant(0.0);
        for (present, i) in has.into_iter().zip([0, 4]) {
            if present {
                ds = ds + length(i);
            }
        }
        let area = match self.measure {
            Measure::Planar => ds.scale(0.5),
            Measure::Axisymmetric => ds.scale(0.5) * q[3],
        };
        area * film_potential(d, delta, self.pressure_scale)
    }

    /// Visit the terms of the points within range: `visit([k−1, k, k+1], term, has)`.
    fn for_each_term(&self, m: &Membrane, mut visit: impl FnMut([usize; 3], &Dual, [bool; 2])) {
        let n = m.n_points();
        let closed = m.topology == Topology::Closed;
        for k in 0..n {
            let (d, _, delta) = self.gap(m.points[k]);
            if d >= delta || n < 2 {
                continue;
            }
            let has = [closed || k > 0, closed || k + 1 < n];
            let idx = [(k + n - 1) % n, k, (k + 1) % n];
            let mut q = [Dual::constant(0.0); 6];
            for (j, &i) in idx.iter().enumerate() {
                q[2 * j] = Dual::variable(m.points[i][0], 2 * j);
                q[2 * j + 1] = Dual::variable(m.points[i][1], 2 * j + 1);
            }
            visit(idx, &self.point_energy(q, has), has);
        }
    }

    /// The film energy W_c (J per unit depth, or per radian).
    pub fn energy(&self, m: &Membrane) -> f64 {
        let mut w = 0.0;
        self.for_each_term(m, |_, t, _| w += t.v);
        w
    }

    /// The repulsion point forces G_c = ∂W_c/∂X (zero where every gap exceeds δ).
    pub fn forces(&self, m: &Membrane) -> Vec<[f64; 2]> {
        let mut g = vec![[0.0; 2]; m.n_points()];
        self.for_each_term(m, |idx, t, has| {
            for (j, &i) in idx.iter().enumerate() {
                if j == 1 || has[j / 2] {
                    g[i][0] += t.d[2 * j];
                    g[i][1] += t.d[2 * j + 1];
                }
            }
        });
        g
    }

    /// Largest contact stiffness per unit length of membrane (N/m² · m = N/m, comparable to
    /// the stretching stiffness E h/(1 − ν²)): max over points within range of |dp/dd| ds_k².
    pub fn stiffness_scale(&self, m: &Membrane) -> f64 {
        let lengths = m.lengths();
        (0..m.n_points())
            .map(|k| {
                let (d, _, delta) = self.gap(m.points[k]);
                let ds = 0.5 * self.adjacent_length(m, &lengths, k);
                repulsion_slope(d, delta, self.pressure_scale) * ds * ds
            })
            .fold(0.0, f64::max)
    }

    /// Weights of the volume correction (see [`crate::membrane::metrics::conserve_volume_weighted`]):
    /// 0 within the range (d ≤ δ), 1 beyond 2δ, linear between. The capsule leaks most where
    /// it is pressed against the wall, and a uniform outward shift would push the pressed
    /// membrane on into the wall, by more than the repulsion can move it back; the shift is
    /// taken up by the free membrane instead, and fades out before the repulsion sets in, so
    /// the two never act on the same point. (Fading over [δ/2, δ] instead lets the correction
    /// drive the Skalak Ca_s = 0.02 capillary capsule into the wall: it seals, ΔP/ΔPc climbs
    /// past 3.2 and the front tip crosses the axis at t = 0.87 s.) A membrane that never comes
    /// within 2δ of the wall is corrected exactly as without the repulsion.
    pub fn correction_weights(&self, m: &Membrane) -> Vec<f64> {
        m.points
            .iter()
            .map(|&p| {
                let (d, _, delta) = self.gap(p);
                if delta > 0.0 {
                    (d / delta - 1.0).clamp(0.0, 1.0)
                } else {
                    1.0
                }
            })
            .collect()
    }

    /// Sum of the lengths of the segments meeting at point k.
    fn adjacent_length(&self, m: &Membrane, lengths: &[f64], k: usize) -> f64 {
        let ns = lengths.len();
        let closed = ns == m.n_points();
        let before = if k > 0 { lengths[k - 1] } else if closed { lengths[ns - 1] } else { 0.0 };
        let after = if k < ns { lengths[k] } else { 0.0 };
        before + after
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::membrane::Topology;

    fn flat_wall(h: f64, measure: Measure) -> WallContact {
        let wall = WallProfile { inlet_half_height: h, throat_half_height: h, length: 1.0 };
        WallContact { range_fraction: 0.5, pressure_scale: 2.0, wall_row: 0.1, wall, measure }
    }

    #[test]
    fn pressure_is_smooth_at_the_range_and_grows_as_the_film_closes() {
        let (delta, pc) = (1e-5, 3.0);
        assert_eq!(repulsion_pressure(delta, delta, pc), 0.0);
        assert_eq!(repulsion_pressure(2.0 * delta, delta, pc), 0.0);
        // just inside the range: p ≈ p_c (ε/δ)², slope → 0
        let eps = 1e-9;
        let p = repulsion_pressure(delta - eps, delta, pc);
        assert!((p / (pc * (eps / delta).powi(2)) - 1.0).abs() < 1e-3);
        assert!(repulsion_slope(delta - eps, delta, pc) < 1e-3 * pc / delta);
        // at half the range p = p_c, at a quarter 9 p_c
        assert!((repulsion_pressure(0.5 * delta, delta, pc) - pc).abs() < 1e-12);
        assert!((repulsion_pressure(0.25 * delta, delta, pc) - 9.0 * pc).abs() < 1e-12);
        // slope against a central difference
        for s in [0.1, 0.3, 0.7] {
            let d = s * delta;
            let h = 1e-6 * delta;
            let fd = (repulsion_pressure(d - h, delta, pc) - repulsion_pressure(d + h, delta, pc)) / (2.0 * h);
            assert!((fd - repulsion_slope(d, delta, pc)).abs() < 1e-6 * fd, "s = {s}: {fd} vs {}", repulsion_slope(d, delta, pc));
        }
        // capped at δ/50: finite on and across the wall
        assert_eq!(repulsion_pressure(0.0, delta, pc), repulsion_pressure(-1.0, delta, pc));
        assert!((repulsion_pressure(0.0, delta, pc) - pc * 49.0 * 49.0).abs() < 1e-9);
    }

    #[test]
    fn gap_and_normal_of_a_sloping_wall() {
        let wall = WallProfile { inlet_half_height: 1.0, throat_half_height: 0.4, length: 2.0 };
        let c = WallContact { range_fraction: 1.0, pressure_scale: 1.0, wall_row: 0.25, wall, measure: Measure::Planar };
        let p = [0.3, 0.7];
        let (d, n, delta) = c.gap(p);
        let (h, s) = (wall.height(p[0]), wall.slope(p[0]));
        // distance from p to the wall's tangent line at x
        assert!((d - (h - p[1]) / (1.0 + s * s).sqrt()).abs() < 1e-15);
        assert!((n[0] * n[0] + n[1] * n[1] - 1.0).abs() < 1e-12);
        // normal is orthogonal to the wall tangent (1, H') and points down into the fluid
        assert!((n[0] + s * n[1]).abs() < 1e-12 && n[1] < 0.0);
        assert!((delta - h / 4.0).abs() < 1e-12);
    }

    #[test]
    fn the_fluid_is_pushed_away_from_the_wall_with_the_film_pressure() {
        // open half membrane along y ≈ 0.96 under a flat wall at 1: range 0.5 · 1/10 = 0.05
        let pts = vec![[0.0, 0.0], [0.1, 0.96], [0.2, 0.98], [0.3, 0.5], [0.4, 0.0]];
        let n = pts.len();
        let m = Membrane { topology: Topology::OpenHalf, points: pts, ref_length: vec![1.0; n - 1], ref_radius: vec![1.0; n - 1] };
        let lengths = m.lengths();
        for measure in [Measure::Planar, Measure::Axisymmetric] {
            let c = flat_wall(1.0, measure);
            let g = c.forces(&m);
            assert_eq!(g[4], [0.0, 0.0]);
            for k in [1usize, 2] {
                let d = 1.0 - m.points[k][1];
                let w = if measure == Measure::Planar { 1.0 } else { m.points[k][1] };
                let area = 0.5 * (lengths[k - 1] + lengths[k]) * w;
                // the force on the fluid, −G, points away from the wall (−y) with p(d) A_k to
                // leading order (the rest is Φ ∂A/∂y, Φ ≪ p d here)
                let push = -g[k][1];
                let pa = repulsion_pressure(d, 0.05, 2.0) * area;
                assert!(push < 0.0, "{measure:?} point {k}: the fluid is pulled into the wall ({push})");
                assert!((push + pa).abs() < 0.5 * pa, "{measure:?} point {k}: {push} vs −{pa}");
            }
            assert!(c.energy(&m) > 0.0);
        }
        let c = flat_wall(1.0, Measure::Planar);
        assert!(c.stiffness_scale(&m) > 0.0);
        // correction weights: 0 within δ = 0.05 (points 1 and 2), linear to 1 at 2δ, 1 beyond
        let w = c.correction_weights(&m);
        assert_eq!((w[1], w[2]), (0.0, 0.0));
        assert_eq!((w[0], w[3], w[4]), (1.0, 1.0, 1.0));
        let mut near = m.clone();
        near.points[2][1] = 1.0 - 0.075;
        assert!((c.correction_weights(&near)[2] - 0.5).abs() < 1e-12);
    }
}
