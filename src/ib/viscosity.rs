//! The viscosity of a capsule whose inner liquid is not the outer one: λ = μ_in/μ_out.
//!
//! At each quadrature point x_q of the fluid mesh
//! ```text
//! μ(x_q) = μ_out (1 + (λ − 1) H(φ(x_q)))                                  (V-1)
//! ```
//! with φ the signed distance to the membrane (positive inside) and H the capsule's indicator.
//! Inside/outside comes from a crossing count against the membrane polygon; in the half-domain
//! scenes (channel, capillary) the open half meridian is closed along the symmetry line y = 0,
//! which closes the polygon but is no interface, so φ is the distance to the membrane's own
//! segments only (the mirror image lies farther from any point with y ≥ 0).
//!
//! The interface is smoothed over a half-width ε = w h_e, w = `numerics.viscosity_interface`
//! element sizes, h_e = √(area) of the element holding the point:
//! ```text
//! H(φ) = 0                                  φ ≤ −ε
//!      = ½ (1 + φ/ε + sin(π φ/ε)/π)         |φ| < ε                        (V-2)
//!      = 1                                  φ ≥ ε
//! ```
//! and w = 0 is the sharp indicator at the quadrature points (no sub-element quadrature).
//! The field is frozen at the configuration X_k during a fluid step, as the spread forces are.

use crate::flow::problem::ElementData;
use crate::flow::FluidProblem;

/// The viscosity ratio of a capsule and the width of its smoothed interface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViscosityRatio {
    /// λ = μ_in/μ_out.
    pub ratio: f64,
    /// Half-width of the smoothed interface in element sizes (0: sharp), eq. (V-2).
    pub width: f64,
}

/// The smoothed Heaviside of eq. (V-2) with half-width `eps` (0: sharp, H = 1 for φ > 0).
pub fn smoothed_heaviside(phi: f64, eps: f64) -> f64 {
    if phi >= eps {
        if phi > 0.0 { 1.0 } else { 0.0 }
    } else if phi <= -eps {
        0.0
    } else {
        let s = phi / eps;
        0.5 * (1.0 + s + (std::f64::consts::PI * s).sin() / std::f64::consts::PI)
    }
}

/// The membrane polygon: its points and whether it is closed (the shear box) or an open half
/// meridian closed along y = 0.
#[derive(Clone, Copy, Debug)]
pub struct Polygon<'a> {
    pub points: &'a [[f64; 2]],
    pub closed: bool,
}

impl Polygon<'_> {
    /// The membrane segments (a, b), closing segment of a closed curve included, the segment
    /// along the symmetry line of a half meridian not.
    fn segments(&self) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + '_ {
        let n = self.points.len();
        let m = if self.closed { n } else { n.saturating_sub(1) };
        (0..m).map(move |k| (self.points[k], self.points[(k + 1) % n]))
    }

    /// Whether x lies inside (crossing count of a ray towards +x, the half meridian closed by
    /// its chord along the axis).
    pub fn contains(&self, x: [f64; 2]) -> bool {
        let n = self.points.len();
        let mut inside = false;
        for k in 0..n {
            let (a, b) = (self.points[k], self.points[(k + 1) % n]);
            if (a[1] > x[1]) != (b[1] > x[1]) {
                let xc = a[0] + (x[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
                if x[0] < xc {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Distance from x to the nearest membrane segment.
    pub fn distance(&self, x: [f64; 2]) -> f64 {
        let mut d2 = f64::INFINITY;
        for (a, b) in self.segments() {
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let (px, py) = (x[0] - a[0], x[1] - a[1]);
            let len2 = ex * ex + ey * ey;
            let t = if len2 > 0.0 { ((px * ex + py * ey) / len2).clamp(0.0, 1.0) } else { 0.0 };
            let (dx, dy) = (px - t * ex, py - t * ey);
            d2 = d2.min(dx * dx + dy * dy);
        }
        d2.sqrt()
    }

    /// Signed distance φ(x): positive inside.
    pub fn signed_distance(&self, x: [f64; 2]) -> f64 {
        let d = self.distance(x);
        if self.contains(x) { d } else { -d }
    }

    /// The bounding box (min, max) of the points.
    fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in self.points {
            for c in 0..2 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        (lo, hi)
    }
}

/// μ at the quadrature points of `e` by eq. (V-1), or None where H = 0 at all of them (the
/// element keeps the constant viscosity and its arithmetic). `box_` is the polygon's bounding
/// box widened by the largest ε; elements whose points all lie outside it are skipped.
fn element_viscosity(e: &ElementData, poly: &Polygon, mu_out: f64, vr: ViscosityRatio, box_: ([f64; 2], [f64; 2])) -> Option<Vec<f64>> {
    let eps = vr.width * e.size;
    let (lo, hi) = box_;
    let near = e.geom.x.iter().any(|x| x[0] >= lo[0] - eps && x[0] <= hi[0] + eps && x[1] >= lo[1] - eps && x[1] <= hi[1] + eps);
    if !near {
        return None;
    }
    let h: Vec<f64> = e.geom.x.iter().map(|&x| smoothed_heaviside(poly.signed_distance(x), eps)).collect();
    h.iter().any(|&v| v > 0.0).then(|| h.iter().map(|&v| mu_out * (1.0 + (vr.ratio - 1.0) * v)).collect())
}

/// Set the viscosity of every owned element from the membrane polygon, eq. (V-1)–(V-2).
/// Returns the number of elements with a viscosity of their own. Not called for λ = 1.
pub fn set_capsule_viscosity(problem: &mut FluidProblem, poly: &Polygon, vr: ViscosityRatio) -> usize {
    let mu_out = problem.params.viscosity;
    let (lo, hi) = poly.bounds();
    problem.set_viscosity(|e| element_viscosity(e, poly, mu_out, vr, (lo, hi)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(n: usize, r: f64, half: bool) -> Vec<[f64; 2]> {
        let span = if half { std::f64::consts::PI } else { 2.0 * std::f64::consts::PI };
        let m = if half { n - 1 } else { n };
        (0..n).map(|k| {
            let t = span * k as f64 / m as f64;
            [r * t.cos(), r * t.sin()]
        }).collect()
    }

    /// The signed distance of a finely sampled circle (closed, and as a half meridian closed
    /// along the axis) is r − |x| to the chord error.
    #[test]
    fn signed_distance_of_a_circle() {
        for half in [false, true] {
            let pts = circle(2001, 1.0, half);
            let poly = Polygon { points: &pts, closed: !half };
            for &x in &[[0.3, 0.2], [0.0, 0.9], [1.2, 0.1], [-0.5, 0.6], [0.7, 0.01], [-1.4, 0.3]] {
                let exact = 1.0 - (x[0] * x[0] + x[1] * x[1] as f64).sqrt();
                let phi = poly.signed_distance(x);
                assert!((phi - exact).abs() < 1e-5, "half={half} {x:?}: {phi} vs {exact}");
            }
        }
    }

    /// H is 0 and 1 outside the band, ½ on the interface, continuous with a continuous slope
    /// at ±ε, and integrates like the sharp step: ∫_{−ε}^{ε} (H − step) dφ = 0.
    #[test]
    fn smoothed_heaviside_properties() {
        let eps = 0.3;
        assert_eq!(smoothed_heaviside(-0.31, eps), 0.0);
        assert_eq!(smoothed_heaviside(0.31, eps), 1.0);
        assert!((smoothed_heaviside(0.0, eps) - 0.5).abs() < 1e-15);
        assert!((smoothed_heaviside(eps - 1e-9, eps) - 1.0).abs() < 1e-8);
        let n = 20_000;
        let d = 2.0 * eps / n as f64;
        let excess: f64 = (0..n).map(|k| {
            let phi = -eps + (k as f64 + 0.5) * d;
            (smoothed_heaviside(phi, eps) - if phi > 0.0 { 1.0 } else { 0.0 }) * d
        }).sum();
        assert!(excess.abs() < 1e-10, "{excess}");
        assert_eq!(smoothed_heaviside(1e-3, 0.0), 1.0);
        assert_eq!(smoothed_heaviside(-1e-3, 0.0), 0.0);
    }
}
