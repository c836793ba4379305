//! What a run computes from the final state with the capsule in it.

use super::Setup;
use crate::case::Case;
use crate::error::Result;
use crate::fem::kernels::eval_pressure;
use crate::ib::capsule::CapsuleStage;
use crate::membrane::{Membrane, Topology};
use crate::petsc::Petsc;

/// Distance from `p` to the membrane polyline.
fn distance_to(m: &Membrane, p: [f64; 2]) -> f64 {
    let mut d = f64::INFINITY;
    for e in 0..m.n_segments() {
        let (a, b) = m.segment(e);
        let (a, b) = (m.points[a], m.points[b]);
        let ab = [b[0] - a[0], b[1] - a[1]];
        let l2 = ab[0] * ab[0] + ab[1] * ab[1];
        let t = if l2 > 0.0 { (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0) } else { 0.0 };
        let q = [a[0] + t * ab[0] - p[0], a[1] + t * ab[1] - p[1]];
        d = d.min(q[0].hypot(q[1]));
    }
    d
}

/// Whether `p` lies inside the closed polygon `poly` (crossings of the ray to +x).
fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut c = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            c = !c;
        }
    }
    c
}

/// Area-weighted mean pressure inside the membrane minus outside (SPEC §5), leaving out a band
/// of `numerics.jump_band` element sizes around the membrane where the immersed boundary
/// smears the jump. Collective.
pub fn pressure_jump(petsc: &Petsc, s: &mut Setup, capsule: &CapsuleStage, case: &Case) -> Result<f64> {
    let m = &capsule.membrane;
    let mut poly = m.points.clone();
    if m.topology == Topology::OpenHalf {
        // close the half polygon along the symmetry line
        poly.push(m.points[0]);
    }
    let h = case.largest_element();
    let band = case.numerics.jump_band * h;
    let field = s.solver.snes.problem_mut().local_field(&s.solver.x)?;
    let t = s.solver.problem().reduce_over_elements(petsc.world(), &field, |e, _, p| {
        let mut sums = [0.0; 4];
        for (q, &w) in e.geom.weight.iter().enumerate() {
            let x = e.geom.x[q];
            if distance_to(m, x) < band {
                continue;
            }
            let k = if inside(&poly, x) { 0 } else { 2 };
            sums[k] += eval_pressure(&e.geom.chi[q], &p) * w;
            sums[k + 1] += w;
        }
        sums
    });
    let mean = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
    Ok(mean(t[0], t[1]) - mean(t[2], t[3]))
}
