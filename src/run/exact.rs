//! The exact solutions a run checks itself against: Poiseuille in the straight channel and
//! pipe, linear shear in the shear box (SPEC §6).

use crate::case::{Case, Scene};
use crate::flow::post::{ExactSolution, NodalFields};
use crate::mesh::{DofLayout, StructuredMesh};

/// The known exact solutions: Poiseuille in the straight channel and pipe, linear shear.
pub enum Exact {
    /// u = u_max (1 − (y/H)²), p = G (L − x).
    Poiseuille { u_max: f64, h: f64, g: f64, length: f64 },
    /// u = k y, p = 0.
    LinearShear { k: f64 },
}

impl Exact {
    pub fn for_case(case: &Case) -> Option<Exact> {
        if case.capsule.is_some() {
            return None;
        }
        let (mu, v, h) = (case.viscosity, case.speed, case.half_height);
        match case.scene {
            Scene::ConstrictedChannel if case.beta == 1.0 => {
                Some(Exact::Poiseuille { u_max: 1.5 * v, h, g: 3.0 * mu * v / (h * h), length: case.length })
            }
            Scene::ConstrictedCapillary if case.beta == 1.0 => {
                Some(Exact::Poiseuille { u_max: 2.0 * v, h, g: 8.0 * mu * v / (h * h), length: case.length })
            }
            Scene::ShearBox => Some(Exact::LinearShear { k: case.speed }),
            _ => None,
        }
    }
}

impl ExactSolution for Exact {
    fn velocity(&self, x: [f64; 2]) -> [f64; 2] {
        match *self {
            Exact::Poiseuille { u_max, h, .. } => [u_max * (1.0 - (x[1] / h).powi(2)), 0.0],
            Exact::LinearShear { k } => [k * x[1], 0.0],
        }
    }
    fn velocity_grad(&self, x: [f64; 2]) -> [[f64; 2]; 2] {
        match *self {
            Exact::Poiseuille { u_max, h, .. } => [[0.0, -2.0 * u_max * x[1] / (h * h)], [0.0, 0.0]],
            Exact::LinearShear { k } => [[0.0, k], [0.0, 0.0]],
        }
    }
    fn pressure(&self, x: [f64; 2]) -> f64 {
        match *self {
            Exact::Poiseuille { g, length, .. } => g * (length - x[0]),
            Exact::LinearShear { .. } => 0.0,
        }
    }
}

/// Nodal maximum errors of velocity and pressure against an exact solution (on rank 0).
pub fn nodal_errors(mesh: &StructuredMesh, layout: &DofLayout, exact: &Exact, x: &[f64], case: &Case) -> (f64, f64) {
    let f = NodalFields::from_global(mesh, layout, x);
    let (mut eu, mut nu, mut ep, mut np) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (n, xy) in mesh.nodes.iter().enumerate() {
        let ue = exact.velocity(*xy);
        for c in 0..2 {
            eu = eu.max((f.velocity[n][c] - ue[c]).abs());
            nu = nu.max(ue[c].abs());
        }
        let pe = exact.pressure(*xy);
        ep = ep.max((f.node_pressure[n] - pe).abs());
        np = np.max(pe.abs());
    }
    // Pressure scale where the exact pressure vanishes: the viscous stress μ V / H.
    let p_scale = np.max(case.viscosity * case.velocity_scale() / case.half_height);
    (eu / nu.max(f64::MIN_POSITIVE), ep / p_scale)
}

