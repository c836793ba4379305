//! Variable viscosity verified against exact solutions: two-layer Poiseuille flow with a
//! viscosity jump along the channel, and a manufactured solution with a smooth viscosity.
//!
//! Two-layer Poiseuille (planar, straight channel 0 ≤ y ≤ 1 over the symmetry line y = 0,
//! L = 2): the core y < d has viscosity λ μ_out, the outer layer μ_out, and a pressure
//! gradient −G drives it. The shear stress τ_xy = −G y is continuous, so
//! ```text
//! u(y) = G (1 − y²) / (2 μ_out)                               y ≥ d
//!      = G (1 − d²) / (2 μ_out) + G (d² − y²) / (2 λ μ_out)    y < d              (V-3)
//! p = G (L − x),  v = 0
//! ```
//! piecewise quadratic: inside the Q2 space when d is an element boundary (the fitted
//! interface, exact to round-off), not when d cuts elements (the unfitted interface, where the
//! viscosity comes from the indicator of [`crate::ib::viscosity`], sharp or smoothed).
//!
//! Smooth viscosity: the manufactured fields of [`super::mms`] with
//! μ(x, y) = 1 + ½ sin(1.1 x) cos(1.7 y) on the curved constricted mesh and the body force
//! f = ρ u·∇u − ∇·τ of the variable-viscosity stress (eq. V-4 at [`stress_divergence`]).

use super::mms::{Jet, Manufactured, BETA, HALF_HEIGHT, LENGTH};
use crate::error::{Error, Result};
use crate::fem::geometry::{Edge, Geometry};
use crate::fem::kernels::FluidParams;
use crate::flow::bc::{BoundaryConditions, NaturalEdge, Traction};
use crate::flow::post::{self, ErrorNorms, ExactSolution};
use crate::flow::{FlowSolver, SolverOptions};
use crate::ib::viscosity::smoothed_heaviside;
use crate::mesh::{DofLayout, StructuredMesh};
use crate::petsc::Petsc;
use serde_json::{json, Value};

/// One mesh level of a study.
#[derive(Debug, Clone)]
pub struct Level {
    pub nex: usize,
    pub ney: usize,
    pub h: f64,
    pub errors: ErrorNorms,
}

/// The two-layer flow (V-3) with G = 1, μ_out = 1.
#[derive(Debug, Clone, Copy)]
pub struct TwoLayer {
    /// Interface height d.
    pub depth: f64,
    /// λ of the core.
    pub ratio: f64,
}

impl TwoLayer {
    fn mu(&self, y: f64) -> f64 {
        if y < self.depth { self.ratio } else { 1.0 }
    }
}

impl ExactSolution for TwoLayer {
    fn velocity(&self, x: [f64; 2]) -> [f64; 2] {
        let (d, y) = (self.depth, x[1]);
        let u = if y >= d { 0.5 * (1.0 - y * y) } else { 0.5 * (1.0 - d * d) + 0.5 * (d * d - y * y) / self.ratio };
        [u, 0.0]
    }
    fn velocity_grad(&self, x: [f64; 2]) -> [[f64; 2]; 2] {
        [[0.0, -x[1] / self.mu(x[1])], [0.0, 0.0]]
    }
    fn pressure(&self, x: [f64; 2]) -> f64 {
        LENGTH - x[0]
    }
}

/// Dirichlet values of `exact` on the inlet (x = 0) and the wall (top), v = 0 on y = 0;
/// the exact traction `traction` on the outlet (x = L).
fn exact_conditions(mesh: &StructuredMesh, exact: &dyn ExactSolution, traction: Box<dyn Fn([f64; 2], [f64; 2]) -> [f64; 2]>) -> BoundaryConditions {
    let (nx, ny) = (mesh.node_columns(), mesh.nodes_per_column());
    let mut dirichlet = vec![[None, None]; nx * ny];
    for (n, xy) in mesh.nodes.iter().enumerate() {
        let (i, j) = (n / ny, n % ny);
        let ue = exact.velocity(*xy);
        if i == 0 || j == ny - 1 {
            dirichlet[n] = [Some(ue[0]), Some(ue[1])];
        } else if j == 0 {
            dirichlet[n][1] = Some(0.0);
        }
    }
    let (nex, ney) = (mesh.nex, mesh.ney);
    let natural: Vec<NaturalEdge> = (0..ney).map(|ey| NaturalEdge { ex: nex - 1, ey, edge: Edge::Right }).collect();
    let inlet = (0..ney).map(|ey| NaturalEdge { ex: 0, ey, edge: Edge::Left }).collect();
    BoundaryConditions { dirichlet, natural: natural.clone(), traction: Traction::Prescribed(traction), outlet: natural, inlet }
}

/// Solve a steady problem with viscosity `mu_at(x, h_e)` at the quadrature points and return
/// its error norms against `exact`.
#[allow(clippy::too_many_arguments)]
fn solve_variable(
    petsc: &Petsc,
    mesh: &StructuredMesh,
    geometry: Geometry,
    params: FluidParams,
    bc: &BoundaryConditions,
    body_force: Option<&dyn Fn([f64; 2]) -> [f64; 2]>,
    mu_at: &dyn Fn([f64; 2], f64) -> f64,
    exact: &dyn ExactSolution,
) -> Result<ErrorNorms> {
    let layout = DofLayout::new(mesh, petsc.size(), petsc.rank());
    let opts = SolverOptions { tolerance: 1e-12, step_tolerance: 1e-12, reuse_jacobian: false, refresh_after: 3, scheme: Default::default() };
    let mut solver = FlowSolver::new(petsc, mesh, layout, geometry, params, bc, body_force, opts)?;
    solver.snes.problem_mut().set_viscosity(|e| Some(e.geom.x.iter().map(|&x| mu_at(x, e.size)).collect()));
    solver.solve_steady()?;
    let x = &solver.x;
    Ok(post::error_norms(petsc.world(), solver.snes.problem_mut(), mesh, x, exact)?)
}

/// The two-layer study (V-3) on `levels` meshes of 8·2^k × 4·2^k square elements; the viscosity
/// at the quadrature points from the indicator of the core with half-width `width` element
/// sizes (0: sharp).
pub fn two_layer(petsc: &Petsc, flow: TwoLayer, width: f64, levels: usize) -> Result<Vec<Level>> {
    let mut out = Vec::new();
    for k in 0..levels {
        let (nex, ney) = (8 << k, 4 << k);
        if nex < petsc.size() {
            return Err(Error::Input(format!("--levels: level {k} has fewer element columns than ranks")));
        }
        let mesh = StructuredMesh::channel(LENGTH, nex, ney, |_| 1.0);
        let bc = exact_conditions(&mesh, &flow, Box::new(move |x, n| {
            // τ·n of (V-3): −p n + τ_xy (n_y, n_x)
            let (p, txy) = (flow.pressure(x), -x[1]);
            [-p * n[0] + txy * n[1], txy * n[0] - p * n[1]]
        }));
        let params = FluidParams { density: 1.0, viscosity: 1.0, inertia: false };
        let mu_at = |x: [f64; 2], h: f64| 1.0 + (flow.ratio - 1.0) * smoothed_heaviside(flow.depth - x[1], width * h);
        let errors = solve_variable(petsc, &mesh, Geometry::Planar, params, &bc, None, &mu_at, &flow)?;
        out.push(Level { nex, ney, h: 1.0 / ney as f64, errors });
    }
    Ok(out)
}

/// The smooth viscosity of the manufactured study, μ = 1 + ½ sin(1.1 x) cos(1.7 y), as a jet.
fn smooth_mu(x: [f64; 2]) -> Jet {
    let s = Jet::var(x[0], 0).scale(1.1).sin() * Jet::var(x[1], 1).scale(1.7).cos();
    Jet::constant(1.0) + s.scale(0.5)
}

/// ∇·τ of τ = −p I + μ (∇u + ∇uᵀ) with variable μ (y ≡ r in axisymmetric scenes):
/// ```text
/// (∇·τ)_x = −p_x + μ (2u_xx + u_yy + v_xy) + 2 μ_x u_x + μ_y (u_y + v_x) [+ μ (u_r + v_x)/r]
/// (∇·τ)_y = −p_y + μ (u_xy + v_xx + 2 v_yy) + μ_x (u_y + v_x) + 2 μ_y v_y [+ 2 μ (v_r − v/r)/r]   (V-4)
/// ```
pub fn stress_divergence(u: &Jet, v: &Jet, p: &Jet, mu: &Jet, r: Option<f64>) -> [f64; 2] {
    let shear = u.d[1] + v.d[0];
    let mut fx = -p.d[0] + mu.v * (2.0 * u.h[0][0] + u.h[1][1] + v.h[0][1]) + 2.0 * mu.d[0] * u.d[0] + mu.d[1] * shear;
    let mut fy = -p.d[1] + mu.v * (u.h[0][1] + v.h[0][0] + 2.0 * v.h[1][1]) + mu.d[0] * shear + 2.0 * mu.d[1] * v.d[1];
    if let Some(r) = r {
        fx += mu.v * shear / r;
        fy += 2.0 * mu.v * (v.d[1] - v.v / r) / r;
    }
    [fx, fy]
}

/// The manufactured study with the smooth viscosity on the meshes of [`super::mms`]
/// (8·2^k × 2·2^k elements on the curved constricted channel), inertia on.
pub fn smooth(petsc: &Petsc, geometry: Geometry, levels: usize) -> Result<Vec<Level>> {
    let ms = Manufactured::new(geometry);
    let axi = geometry == Geometry::Axisymmetric;
    let mut out = Vec::new();
    for k in 0..levels {
        let (nex, ney) = (8 << k, 2 << k);
        if nex < petsc.size() {
            return Err(Error::Input(format!("--levels: level {k} has fewer element columns than ranks")));
        }
        let (hs, h0) = (HALF_HEIGHT, BETA * HALF_HEIGHT);
        let wall = move |x: f64| 0.5 * (hs + h0) + 0.5 * (hs - h0) * (2.0 * std::f64::consts::PI * x / LENGTH).cos();
        let mesh = StructuredMesh::channel(LENGTH, nex, ney, wall);
        let bc = exact_conditions(&mesh, &ms, Box::new(move |x, n| {
            let (u, v, p) = ms.fields(x);
            let mu = smooth_mu(x).v;
            let (txx, tyy, txy) = (-p.v + 2.0 * mu * u.d[0], -p.v + 2.0 * mu * v.d[1], mu * (u.d[1] + v.d[0]));
            [txx * n[0] + txy * n[1], txy * n[0] + tyy * n[1]]
        }));
        let force = move |x: [f64; 2]| {
            let (u, v, p) = ms.fields(x);
            let div = stress_divergence(&u, &v, &p, &smooth_mu(x), axi.then_some(x[1]));
            let rho = ms.density;
            [rho * (u.v * u.d[0] + v.v * u.d[1]) - div[0], rho * (u.v * v.d[0] + v.v * v.d[1]) - div[1]]
        };
        let params = FluidParams { density: ms.density, viscosity: 1.0, inertia: true };
        let mu_at = |x: [f64; 2], _h: f64| smooth_mu(x).v;
        let errors = solve_variable(petsc, &mesh, geometry, params, &bc, Some(&force), &mu_at, &ms)?;
        out.push(Level { nex, ney, h: LENGTH / nex as f64, errors });
    }
    Ok(out)
}

/// The levels as (h, errors) for the shared order functions of `verify::mms`.
fn errors_by_h(levels: &[Level]) -> Vec<(f64, &ErrorNorms)> {
    levels.iter().map(|l| (l.h, &l.errors)).collect()
}

/// One study as JSON: the levels' absolute errors and the observed orders.
pub fn to_json(levels: &[Level]) -> Value {
    json!({
        "levels": levels.iter().map(|l| json!({
            "h": l.h, "nex": l.nex, "ney": l.ney,
            "error_u_l2": l.errors.u_l2, "error_u_h1": l.errors.u_h1, "error_p_l2": l.errors.p_l2,
            "error_u_l2_rel": l.errors.u_l2 / l.errors.exact_u_l2,
        })).collect::<Vec<_>>(),
        "orders": super::mms::orders_json(&errors_by_h(levels)),
    })
}

/// The table of one study.
pub fn table(levels: &[Level]) -> String {
    let mut s = String::from("  nex×ney        h      |u−uh|_L2    rate   |∇(u−uh)|_L2  rate    |p−ph|_L2    rate\n");
    let o = super::mms::column_orders(&errors_by_h(levels));
    for (k, l) in levels.iter().enumerate() {
        let r = |c: usize| super::mms::rate_cell(&o, c, k);
        s.push_str(&format!(
            "{:>5}×{:<4} {:9.3e}   {:11.4e}  {}   {:11.4e}  {}   {:11.4e}  {}\n",
            l.nex, l.ney, l.h, l.errors.u_l2, r(0), l.errors.u_h1, r(1), l.errors.p_l2, r(2)
        ));
    }
    s
}

/// Every study of `capflow verify viscosity`: (name, description, levels).
pub fn all(petsc: &Petsc, levels: usize, ratio: f64, width: f64) -> Result<Vec<(String, String, Vec<Level>)>> {
    let fitted = TwoLayer { depth: 0.5, ratio };
    let cut = TwoLayer { depth: 1.0 / 3.0, ratio };
    Ok(vec![
        ("two_layer_fitted".into(), format!("two-layer Poiseuille, λ = {ratio}, interface y = 1/2 on element edges, sharp"), two_layer(petsc, fitted, 0.0, levels)?),
        ("two_layer_unfitted_sharp".into(), format!("two-layer Poiseuille, λ = {ratio}, interface y = 1/3 cutting elements, sharp at the quadrature points"), two_layer(petsc, cut, 0.0, levels)?),
        ("two_layer_unfitted_smoothed".into(), format!("two-layer Poiseuille, λ = {ratio}, interface y = 1/3 cutting elements, smoothed over ±{width} element sizes"), two_layer(petsc, cut, width, levels)?),
        ("smooth_planar".into(), "manufactured solution, μ = 1 + ½ sin(1.1x) cos(1.7y), planar, inertia on, curved mesh".into(), smooth(petsc, Geometry::Planar, levels)?),
        ("smooth_axisymmetric".into(), "manufactured solution, μ = 1 + ½ sin(1.1x) cos(1.7r), axisymmetric, inertia on, curved mesh".into(), smooth(petsc, Geometry::Axisymmetric, levels)?),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (V-4) with constant μ is the constant-viscosity force of the mms study.
    #[test]
    fn stress_divergence_reduces_to_the_laplacian() {
        for g in [Geometry::Planar, Geometry::Axisymmetric] {
            let ms = Manufactured::new(g);
            for &x in &[[0.3, 0.2], [1.1, 0.05], [1.9, 0.4]] {
                let (u, v, p) = ms.fields(x);
                let div = stress_divergence(&u, &v, &p, &Jet::constant(1.0), (g == Geometry::Axisymmetric).then_some(x[1]));
                let f = ms.body_force(x);
                let conv = [u.v * u.d[0] + v.v * u.d[1], u.v * v.d[0] + v.v * v.d[1]];
                for c in 0..2 {
                    assert!((conv[c] - div[c] - f[c]).abs() < 1e-12, "{g:?} {x:?} {c}");
                }
            }
        }
    }

    /// (V-3) is continuous in u and in τ_xy = μ u_y at the interface.
    #[test]
    fn two_layer_profile_is_continuous() {
        let f = TwoLayer { depth: 0.4, ratio: 5.0 };
        let (below, above) = ([0.7, 0.4 - 1e-12], [0.7, 0.4]);
        assert!((f.velocity(below)[0] - f.velocity(above)[0]).abs() < 1e-11);
        let tau = |x: [f64; 2]| f.mu(x[1]) * f.velocity_grad(x)[0][1];
        assert!((tau(below) - tau(above)).abs() < 1e-11);
    }
}
