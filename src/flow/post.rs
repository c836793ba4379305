//! Quantities computed from a flow state: inlet pressure and ΔP (SPEC §2), point velocities,
//! error norms against an exact solution, and the nodal fields for output.

use super::bc::NaturalEdge;
use super::problem::{FluidProblem, LocalField};
use crate::fem::geometry::{EdgeGeometry, ElementGeometry, Geometry};
use crate::fem::kernels::{eval_pressure, eval_velocity, eval_velocity_grad};
use crate::fem::p1disc::P1Frame;
use crate::fem::quadrature::TensorRule;
use crate::mesh::{DofLayout, StructuredMesh};
use crate::petsc::{reduce_sum, Result, Vector};
use mpi::topology::SimpleCommunicator;

/// Mean pressure over a section of natural edges (the inlet x = 0 or the outlet x = L):
/// (1/Hs) ∫ p dy planar, (2/Rs²) ∫ p r dr axisymmetric, i.e. the average of p over the
/// section with the scene's measure. p_in − p_out is ΔP (SPEC §2). Collective.
pub fn section_pressure(
    comm: &SimpleCommunicator,
    problem: &FluidProblem,
    mesh: &StructuredMesh,
    section: &[NaturalEdge],
    field: &LocalField,
) -> f64 {
    let layout = &problem.layout;
    let (e0, e1) = layout.my_elem_cols();
    let mut sums = [0.0, 0.0];
    for e in section.iter().filter(|e| e.ex >= e0 && e.ex < e1) {
        let coords = mesh.element_coords(e.ex, e.ey);
        let eg = EdgeGeometry::new(&coords, e.edge, 3, problem.geometry);
        let local = layout.element_dofs(e.ex, e.ey).map(|g| layout.local_index(g));
        let (_, p) = field.gather(&local);
        for q in 0..eg.weight.len() {
            sums[0] += eval_pressure(&eg.chi[q], &p) * eg.weight[q];
            sums[1] += eg.weight[q];
        }
    }
    let s = reduce_sum(comm, &sums);
    if s[1] > 0.0 {
        s[0] / s[1]
    } else {
        0.0
    }
}

/// Velocity at node (i, j), read by its owner and shared. Collective.
pub fn node_velocity(comm: &SimpleCommunicator, layout: &DofLayout, x: &Vector, i: usize, j: usize) -> Result<[f64; 2]> {
    let lo = layout.offset[layout.rank];
    let g = [layout.velocity_dof(i, j, 0), layout.velocity_dof(i, j, 1)];
    let mine = x.read(|xa| {
        let mut v = [0.0; 2];
        for c in 0..2 {
            if layout.owns(g[c]) {
                v[c] = xa[g[c] - lo];
            }
        }
        v
    })?;
    let s = reduce_sum(comm, &mine);
    Ok([s[0], s[1]])
}

/// An exact solution: velocity, its gradient ([c][d] = ∂u_c/∂x_d) and pressure.
pub trait ExactSolution {
    fn velocity(&self, x: [f64; 2]) -> [f64; 2];
    fn velocity_grad(&self, x: [f64; 2]) -> [[f64; 2]; 2];
    fn pressure(&self, x: [f64; 2]) -> f64;
}

/// Absolute and exact-solution norms of the error, by 5×5 Gauss with the scene's measure.
#[derive(Debug, Clone, Copy, Default)]
pub struct ErrorNorms {
    pub u_l2: f64,
    pub u_h1: f64,
    pub p_l2: f64,
    pub exact_u_l2: f64,
    pub exact_u_h1: f64,
    pub exact_p_l2: f64,
}

impl ErrorNorms {
    /// Relative errors (u L2, u H1 seminorm, p L2); a zero exact norm leaves the error absolute.
    pub fn relative(&self) -> (f64, f64, f64) {
        let rel = |e: f64, n: f64| if n > 0.0 { e / n } else { e };
        (rel(self.u_l2, self.exact_u_l2), rel(self.u_h1, self.exact_u_h1), rel(self.p_l2, self.exact_p_l2))
    }
}

/// L2 error of u, H1-seminorm error of u and L2 error of p against `exact` (5-point Gauss
/// rule per direction). Collective.
pub fn error_norms(
    comm: &SimpleCommunicator,
    problem: &mut FluidProblem,
    mesh: &StructuredMesh,
    x: &Vector,
    exact: &dyn ExactSolution,
) -> Result<ErrorNorms> {
    let geometry: Geometry = problem.geometry;
    let rule = TensorRule::gauss(5);
    let field = problem.local_field(x)?;
    let t = problem.reduce_over_elements(comm, &field, |e, u, p| {
        let g = ElementGeometry::new(&mesh.element_coords(e.ex, e.ey), &rule, geometry);
        error_sums(&g, u, p, exact, geometry)
    });
    Ok(ErrorNorms {
        u_l2: t[0].sqrt(),
        u_h1: t[1].sqrt(),
        p_l2: t[2].sqrt(),
        exact_u_l2: t[3].sqrt(),
        exact_u_h1: t[4].sqrt(),
        exact_p_l2: t[5].sqrt(),
    })
}

/// One element's squared errors and exact norms: [‖u − u_h‖², |u − u_h|²_H1, ‖p − p_h‖²,
/// ‖u‖², |u|²_H1, ‖p‖²] (the axisymmetric H1 seminorm with its hoop term v/r).
fn error_sums(g: &ElementGeometry, u: &[[f64; 2]; 9], p: &[f64; 3], exact: &dyn ExactSolution, geometry: Geometry) -> [f64; 6] {
    let mut s = [0.0; 6];
    for q in 0..g.weight.len() {
        let w = g.weight[q];
        let uh = eval_velocity(&g.phi[q], u);
        let gh = eval_velocity_grad(&g.grad[q], u);
        let ph = eval_pressure(&g.chi[q], p);
        let (ue, ge, pe) = (exact.velocity(g.x[q]), exact.velocity_grad(g.x[q]), exact.pressure(g.x[q]));
        for c in 0..2 {
            s[0] += w * (uh[c] - ue[c]).powi(2);
            s[3] += w * ue[c].powi(2);
            for d in 0..2 {
                s[1] += w * (gh[c][d] - ge[c][d]).powi(2);
                s[4] += w * ge[c][d].powi(2);
            }
        }
        if geometry == Geometry::Axisymmetric {
            let r = g.x[q][1];
            s[1] += w * ((uh[1] - ue[1]) / r).powi(2);
            s[4] += w * (ue[1] / r).powi(2);
        }
        s[2] += w * (ph - pe).powi(2);
        s[5] += w * pe.powi(2);
    }
    s
}

/// Nodal velocity, nodal pressure (average of the adjacent elements' P1disc values) and the
/// pressure at every sub-quadrilateral centre, from the whole state vector in global order.
pub struct NodalFields {
    pub velocity: Vec<[f64; 2]>,
    pub node_pressure: Vec<f64>,
    pub cell_pressure: Vec<f64>,
}

impl NodalFields {
    pub fn from_global(mesh: &StructuredMesh, layout: &DofLayout, x: &[f64]) -> NodalFields {
        let (nx, ny) = (mesh.node_columns(), mesh.nodes_per_column());
        let mut velocity = vec![[0.0; 2]; nx * ny];
        for i in 0..nx {
            for j in 0..ny {
                velocity[mesh.node_index(i, j)] =
                    [x[layout.velocity_dof(i, j, 0)], x[layout.velocity_dof(i, j, 1)]];
            }
        }
        let mut node_pressure = vec![0.0; nx * ny];
        let mut count = vec![0u32; nx * ny];
        let mut cell_pressure = Vec::with_capacity(4 * mesh.n_elements());
        for ex in 0..mesh.nex {
            for ey in 0..mesh.ney {
                let coords = mesh.element_coords(ex, ey);
                let frame = P1Frame::from_corners(&coords);
                let p = [0, 1, 2].map(|m| x[layout.pressure_dof(ex, ey, m)]);
                let nodes = mesh.element_nodes(ex, ey);
                for (k, &n) in nodes.iter().enumerate() {
                    node_pressure[n] += eval_pressure(&frame.basis(coords[k]), &p);
                    count[n] += 1;
                }
                for (a, b) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let k = a + 3 * b;
                    let c = [k, k + 1, k + 4, k + 3];
                    let centre = [
                        c.iter().map(|&m| coords[m][0]).sum::<f64>() / 4.0,
                        c.iter().map(|&m| coords[m][1]).sum::<f64>() / 4.0,
                    ];
                    cell_pressure.push(eval_pressure(&frame.basis(centre), &p));
                }
            }
        }
        for (p, c) in node_pressure.iter_mut().zip(&count) {
            *p /= *c as f64;
        }
        NodalFields { velocity, node_pressure, cell_pressure }
    }
}
