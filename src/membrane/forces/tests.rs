//! The shared property test of every force term: G = ∂W/∂X by central differences.

use super::*;
use crate::membrane::laws::Law;
use crate::mesh::WallProfile;

/// Curves to test on: a prestressed circle (smooth) and the same curve deformed (stretched
/// along x, squeezed along y) with a grid-scale zig-zag (wrinkled), for each topology/measure.
fn curves(topology: Topology, center: [f64; 2], radius: f64) -> Vec<(&'static str, Membrane)> {
    let smooth = Membrane::circle(topology, center, radius, 0.05, 40);
    let mut wrinkled = smooth.clone();
    let n = wrinkled.n_points();
    let ds = smooth.perimeter() / smooth.n_segments() as f64;
    for (k, p) in wrinkled.points.iter_mut().enumerate() {
        let zig = if k % 2 == 0 { 0.15 } else { -0.15 } * ds;
        p[0] = center[0] + 1.25 * (p[0] - center[0]) + 0.3 * zig;
        let on_axis = topology == Topology::OpenHalf && (k == 0 || k + 1 == n);
        if !on_axis {
            p[1] = center[1] + 0.8 * (p[1] - center[1]) + zig + 0.02 * ds * (k as f64 * 1.7).sin();
        }
    }
    vec![("smooth", smooth), ("wrinkled", wrinkled)]
}

/// Central-difference gradient of `energy` at the free coordinates (the end points of an open
/// meridian stay on the axis: their y is not free).
fn fd_gradient(m: &Membrane, energy: &dyn Fn(&Membrane) -> f64) -> Vec<[Option<f64>; 2]> {
    let h = 1e-6 * m.perimeter() / m.n_segments() as f64;
    let n = m.n_points();
    (0..n)
        .map(|k| {
            std::array::from_fn(|c| {
                if m.topology == Topology::OpenHalf && c == 1 && (k == 0 || k + 1 == n) {
                    return None;
                }
                let at = |s: f64| {
                    let mut q = m.clone();
                    q.points[k][c] += s;
                    energy(&q)
                };
                Some((at(h) - at(-h)) / (2.0 * h))
            })
        })
        .collect()
}

/// max |G − ∇W| over the free coordinates, relative to max |G|.
fn gradient_error(term: &dyn ForceTerm, m: &Membrane) -> f64 {
    let g = term.forces(m);
    let fd = fd_gradient(m, &|q| term.energy(q).expect("energy"));
    let scale = g.iter().flat_map(|p| [p[0].abs(), p[1].abs()]).fold(0.0, f64::max);
    assert!(scale > 0.0, "{}: no force on this curve", term.name());
    let mut worst = 0.0f64;
    for (gk, fk) in g.iter().zip(&fd) {
        for c in 0..2 {
            if let Some(f) = fk[c] {
                worst = worst.max((gk[c] - f).abs() / scale);
            }
        }
    }
    worst
}

fn law(law: Law) -> LawParams {
    LawParams { law, shear_modulus: 0.05, poisson: 0.499, thickness: 1e-5 }
}

const CASES: [(Topology, Measure); 3] = [
    (Topology::Closed, Measure::Planar),
    (Topology::OpenHalf, Measure::Planar),
    (Topology::OpenHalf, Measure::Axisymmetric),
];

#[test]
fn elastic_forces_are_the_gradient_of_the_strain_energy() {
    for (topology, measure) in CASES {
        for (shape, m) in curves(topology, [0.0, 0.0], 1e-3) {
            for l in [Law::Hooke, Law::Skalak, Law::NeoHookean] {
                for tension_field in [false, true] {
                    let term = Elastic { law: law(l), measure, tension_field };
                    if term.energy(&m).is_none() {
                        // only the stress–strain Hooke law of eq. 3-19 has no energy
                        assert!(l == Law::Hooke && measure == Measure::Axisymmetric);
                        continue;
                    }
                    let e = gradient_error(&term, &m);
                    assert!(e < 1e-6, "{l:?} tension_field {tension_field} {topology:?} {measure:?} {shape}: {e:e}");
                }
            }
        }
    }
}

#[test]
fn bending_forces_are_the_gradient_of_the_bending_energy() {
    for (topology, measure) in CASES {
        for (shape, m) in curves(topology, [0.0, 0.0], 1e-3) {
            let bending = Bending { modulus: 1e-9, curvature0: 1.0 / 0.9e-3 };
            let e = gradient_error(&BendingTerm { bending, measure }, &m);
            assert!(e < 1e-6, "{topology:?} {measure:?} {shape}: {e:e}");
        }
    }
}

#[test]
fn wall_forces_are_the_gradient_of_the_film_energy() {
    // a capsule of radius 0.9 mm under walls at about 1 mm, flat and sloping; the range
    // δ = 0.5 H takes in the upper part of the membrane (the closed one touches the flat wall:
    // gaps below δ/50, where the pressure is capped, are tested too)
    let walls = [
        WallProfile { inlet_half_height: 1e-3, throat_half_height: 1e-3, length: 4e-3 },
        WallProfile { inlet_half_height: 1.2e-3, throat_half_height: 0.8e-3, length: 4e-3 },
    ];
    for wall in walls {
        for (topology, measure) in CASES {
            let centre = if topology == Topology::Closed { [1e-3, 0.1e-3] } else { [1e-3, 0.0] };
            for (shape, m) in curves(topology, centre, 0.9e-3) {
                let c = WallContact { range_fraction: 0.5, pressure_scale: 50.0, wall_row: 1.0, wall, measure };
                let e = gradient_error(&c, &m);
                assert!(e < 1e-6, "{wall:?} {topology:?} {measure:?} {shape}: {e:e}");
            }
        }
    }
}

#[test]
fn the_sum_is_the_gradient_of_the_total_energy() {
    let m = &curves(Topology::OpenHalf, [1e-3, 0.0], 0.9e-3)[1].1;
    let measure = Measure::Axisymmetric;
    let wall = WallProfile { inlet_half_height: 1.2e-3, throat_half_height: 0.8e-3, length: 4e-3 };
    let all = MembraneForces {
        elastic: Elastic { law: law(Law::Skalak), measure, tension_field: false },
        bending: Some(BendingTerm { bending: Bending { modulus: 1e-9, curvature0: 1.0 / 0.9e-3 }, measure }),
        contact: Some(WallContact { range_fraction: 0.5, pressure_scale: 50.0, wall_row: 0.5, wall, measure }),
    };
    let g = all.forces(m);
    let fd = fd_gradient(m, &|q| all.energy(q).unwrap());
    let scale = g.iter().flat_map(|p| [p[0].abs(), p[1].abs()]).fold(0.0, f64::max);
    for (gk, fk) in g.iter().zip(&fd) {
        for c in 0..2 {
            if let Some(f) = fk[c] {
                assert!((gk[c] - f).abs() < 1e-6 * scale, "{} vs {f}", gk[c]);
            }
        }
    }
    assert_eq!(all.reach(), 2);
}

#[test]
fn tensions_at_rest_give_the_prestress() {
    let p = LawParams { law: Law::Hooke, shear_modulus: 0.02, poisson: 0.499, thickness: 1e-5 };
    let m = Membrane::circle(Topology::OpenHalf, [0.0, 0.0], 1e-4, 0.1, 51);
    let g = p.shear_stress_modulus();
    for tension_field in [false, true] {
        for t in (Elastic { law: p, measure: Measure::Planar, tension_field }).tensions(&m) {
            assert!((t.0 / g - 0.2 / 0.501).abs() < 1e-9 && t.1 == 0.0);
        }
        let t0 = crate::membrane::laws::prestress_axisymmetric(&p, 0.1);
        for t in (Elastic { law: p, measure: Measure::Axisymmetric, tension_field }).tensions(&m) {
            assert!((t.0 - t0).abs() < 1e-9 * t0 && (t.1 - t0).abs() < 1e-9 * t0);
        }
    }
}
