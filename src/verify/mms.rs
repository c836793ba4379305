//! Manufactured solutions with inertia on the curved constricted mesh (SPEC §6).
//!
//! The exact fields are divergence-free by construction (a stream function), symmetric about
//! y = 0 (v = 0 and zero shear stress there, as the symmetry condition needs), and the body
//! force f = ρ u·∇u − ∇·τ is computed from second-order jets, so it carries no truncation
//! error. Dirichlet data on the inlet and wall, v = 0 on the symmetry line or axis, and the
//! exact traction τ·n on the outlet.

use crate::error::{Error, Result};
use crate::fem::geometry::Geometry;
use crate::fem::kernels::FluidParams;
use crate::flow::bc::{BoundaryConditions, NaturalEdge, Traction};
use crate::flow::post::{self, ErrorNorms, ExactSolution};
use crate::flow::{FlowSolver, SolverOptions};
use crate::fem::geometry::Edge;
use crate::mesh::{DofLayout, Grading, StructuredMesh};
use crate::petsc::Petsc;
use serde_json::{json, Value};
use std::ops::{Add, Mul, Sub};

/// A value with its gradient and Hessian in (x, y): exact first and second derivatives.
#[derive(Debug, Clone, Copy)]
pub struct Jet {
    pub v: f64,
    pub d: [f64; 2],
    pub h: [[f64; 2]; 2],
}

impl Jet {
    pub fn constant(v: f64) -> Jet {
        Jet { v, d: [0.0; 2], h: [[0.0; 2]; 2] }
    }
    /// The coordinate x_k at value v.
    pub fn var(v: f64, k: usize) -> Jet {
        let mut d = [0.0; 2];
        d[k] = 1.0;
        Jet { v, d, h: [[0.0; 2]; 2] }
    }
    /// g(self) for a scalar function with g, g', g''.
    fn chain(self, g: f64, g1: f64, g2: f64) -> Jet {
        let mut h = [[0.0; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                h[i][j] = g1 * self.h[i][j] + g2 * self.d[i] * self.d[j];
            }
        }
        Jet { v: g, d: [g1 * self.d[0], g1 * self.d[1]], h }
    }
    pub fn sin(self) -> Jet {
        let (s, c) = self.v.sin_cos();
        self.chain(s, c, -s)
    }
    pub fn cos(self) -> Jet {
        let (s, c) = self.v.sin_cos();
        self.chain(c, -s, -c)
    }
    pub fn scale(self, a: f64) -> Jet {
        self * Jet::constant(a)
    }
    pub fn laplacian(&self) -> f64 {
        self.h[0][0] + self.h[1][1]
    }
}

impl Add for Jet {
    type Output = Jet;
    fn add(self, o: Jet) -> Jet {
        let mut h = self.h;
        for i in 0..2 {
            for j in 0..2 {
                h[i][j] += o.h[i][j];
            }
        }
        Jet { v: self.v + o.v, d: [self.d[0] + o.d[0], self.d[1] + o.d[1]], h }
    }
}

impl Sub for Jet {
    type Output = Jet;
    fn sub(self, o: Jet) -> Jet {
        self + o.scale(-1.0)
    }
}

impl Mul for Jet {
    type Output = Jet;
    fn mul(self, o: Jet) -> Jet {
        let mut h = [[0.0; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                h[i][j] = self.h[i][j] * o.v + self.d[i] * o.d[j] + self.d[j] * o.d[i] + self.v * o.h[i][j];
            }
        }
        Jet {
            v: self.v * o.v,
            d: [self.d[0] * o.v + self.v * o.d[0], self.d[1] * o.v + self.v * o.d[1]],
            h,
        }
    }
}

/// The manufactured solution, in units where the domain is L × Hs with L = 2, Hs = 0.5.
#[derive(Debug, Clone, Copy)]
pub struct Manufactured {
    pub geometry: Geometry,
    pub density: f64,
    pub viscosity: f64,
    /// Wave numbers along x and y.
    pub a: f64,
    pub b: f64,
}

impl Manufactured {
    pub fn new(geometry: Geometry) -> Manufactured {
        Manufactured { geometry, density: 1.0, viscosity: 1.0, a: 1.3, b: 2.1 }
    }

    /// (u, v, p) as jets at x.
    ///
    /// Planar: ψ = sin(a x) sin(b y), u = ψ_y, v = −ψ_x.
    /// Axisymmetric: Stokes stream function ψ = ½ r² sin(a x) cos(b r), u = ψ_r / r,
    /// v = −ψ_x / r, i.e. u = sin(ax)(cos(br) − ½ b r sin(br)), v = −½ a r cos(ax) cos(br).
    /// Pressure p = cos(a x) cos(b y) in both.
    pub fn fields(&self, x: [f64; 2]) -> (Jet, Jet, Jet) {
        let (a, b) = (self.a, self.b);
        let ax = Jet::var(x[0], 0).scale(a);
        let by = Jet::var(x[1], 1).scale(b);
        let p = ax.cos() * by.cos();
        match self.geometry {
            Geometry::Planar => {
                let u = ax.sin() * by.cos().scale(b);
                let v = ax.cos() * by.sin().scale(-a);
                (u, v, p)
            }
            Geometry::Axisymmetric => {
                let r = Jet::var(x[1], 1);
                let u = ax.sin() * (by.cos() - (r * by.sin()).scale(0.5 * b));
                let v = (r * ax.cos() * by.cos()).scale(-0.5 * a);
                (u, v, p)
            }
        }
    }

    /// Body force f = ρ u·∇u − ∇·τ, τ = −p I + μ(∇u + ∇uᵀ), for the divergence-free field:
    /// ∇·τ = −∇p + μ Δu (planar); axisymmetric adds u_r/r to Δu and (v_r/r − v/r²) to Δv.
    pub fn body_force(&self, x: [f64; 2]) -> [f64; 2] {
        let (u, v, p) = self.fields(x);
        let (rho, mu) = (self.density, self.viscosity);
        let mut lap_u = u.laplacian();
        let mut lap_v = v.laplacian();
        if self.geometry == Geometry::Axisymmetric {
            let r = x[1];
            lap_u += u.d[1] / r;
            lap_v += v.d[1] / r - v.v / (r * r);
        }
        [
            rho * (u.v * u.d[0] + v.v * u.d[1]) - mu * lap_u + p.d[0],
            rho * (u.v * v.d[0] + v.v * v.d[1]) - mu * lap_v + p.d[1],
        ]
    }

    /// Traction τ·n of the exact solution.
    pub fn traction(&self, x: [f64; 2], n: [f64; 2]) -> [f64; 2] {
        let (u, v, p) = self.fields(x);
        let mu = self.viscosity;
        let txx = -p.v + 2.0 * mu * u.d[0];
        let tyy = -p.v + 2.0 * mu * v.d[1];
        let txy = mu * (u.d[1] + v.d[0]);
        [txx * n[0] + txy * n[1], txy * n[0] + tyy * n[1]]
    }
}

impl ExactSolution for Manufactured {
    fn velocity(&self, x: [f64; 2]) -> [f64; 2] {
        let (u, v, _) = self.fields(x);
        [u.v, v.v]
    }
    fn velocity_grad(&self, x: [f64; 2]) -> [[f64; 2]; 2] {
        let (u, v, _) = self.fields(x);
        [u.d, v.d]
    }
    fn pressure(&self, x: [f64; 2]) -> f64 {
        self.fields(x).2.v
    }
}

/// Geometry of the study: L = 2, Hs = 0.5, β = 0.43 (the thesis's constriction ratio).
pub const LENGTH: f64 = 2.0;
pub const HALF_HEIGHT: f64 = 0.5;
pub const BETA: f64 = 0.43;

fn wall(x: f64) -> f64 {
    let (hs, h0) = (HALF_HEIGHT, BETA * HALF_HEIGHT);
    0.5 * (hs + h0) + 0.5 * (hs - h0) * (2.0 * std::f64::consts::PI * x / LENGTH).cos()
}

/// One level of the study.
#[derive(Debug, Clone)]
pub struct Level {
    pub nex: usize,
    pub ney: usize,
    pub h: f64,
    pub ndofs: usize,
    pub errors: ErrorNorms,
}

/// Solve the manufactured problem on `levels` meshes (8·2^k × 2·2^k elements, k from 0), each
/// graded by `grading` (the same ratios at every level, so the levels refine one smooth map).
pub fn study(petsc: &Petsc, geometry: Geometry, levels: usize, grading: &Grading) -> Result<Vec<Level>> {
    let ms = Manufactured::new(geometry);
    let mut out = Vec::new();
    for k in 0..levels {
        let (nex, ney) = (8 << k, 2 << k);
        if nex < petsc.size() {
            return Err(Error::Input(format!("--levels: level {k} has fewer element columns than ranks")));
        }
        let mesh = StructuredMesh::graded_channel(LENGTH, nex, ney, grading, wall);
        let (nx, ny) = (mesh.node_columns(), mesh.nodes_per_column());
        let mut dirichlet = vec![[None, None]; nx * ny];
        for (n, xy) in mesh.nodes.iter().enumerate() {
            let (i, j) = (n / ny, n % ny);
            let ue = ms.velocity(*xy);
            if i == 0 || j == ny - 1 {
                dirichlet[n] = [Some(ue[0]), Some(ue[1])];
            } else if j == 0 {
                dirichlet[n][1] = Some(0.0);
            }
        }
        let natural: Vec<NaturalEdge> = (0..ney).map(|ey| NaturalEdge { ex: nex - 1, ey, edge: Edge::Right }).collect();
        let inlet = (0..ney).map(|ey| NaturalEdge { ex: 0, ey, edge: Edge::Left }).collect();
        let bc = BoundaryConditions {
            dirichlet,
            natural: natural.clone(),
            traction: Traction::Prescribed(Box::new(move |x, n| ms.traction(x, n))),
            outlet: natural.clone(),
            inlet,
        };
        let layout = DofLayout::new(&mesh, petsc.size(), petsc.rank());
        let ndofs = layout.n_global();
        let params = FluidParams { density: ms.density, viscosity: ms.viscosity, inertia: true };
        let force = move |x: [f64; 2]| ms.body_force(x);
        let opts = SolverOptions { tolerance: 1e-12, step_tolerance: 1e-12, reuse_jacobian: false, refresh_after: 3, scheme: Default::default() };
        let mut solver = FlowSolver::new(petsc, &mesh, layout, geometry, params, &bc, Some(&force), opts)?;
        solver.solve_steady()?;
        let x = &solver.x;
        let errors = post::error_norms(petsc.world(), solver.snes.problem_mut(), &mesh, x, &ms)?;
        out.push(Level { nex, ney, h: LENGTH / nex as f64, ndofs, errors });
    }
    Ok(out)
}

/// Observed orders log(e_k / e_{k+1}) / log(h_k / h_{k+1}) of one error column over levels
/// given as (h, errors), coarsest first.
pub fn observed_orders(levels: &[(f64, &ErrorNorms)], pick: impl Fn(&ErrorNorms) -> f64) -> Vec<f64> {
    levels.windows(2).map(|w| (pick(w[0].1) / pick(w[1].1)).ln() / (w[0].0 / w[1].0).ln()).collect()
}

/// The observed orders of the three error columns (u L2, u H1, p L2), in the JSON's "orders" and
/// in the tables' rate columns.
pub fn column_orders(levels: &[(f64, &ErrorNorms)]) -> [Vec<f64>; 3] {
    [observed_orders(levels, |e| e.u_l2), observed_orders(levels, |e| e.u_h1), observed_orders(levels, |e| e.p_l2)]
}

/// The JSON object of [`column_orders`].
pub fn orders_json(levels: &[(f64, &ErrorNorms)]) -> Value {
    let [u_l2, u_h1, p_l2] = column_orders(levels);
    json!({ "error_u_l2": u_l2, "error_u_h1": u_h1, "error_p_l2": p_l2 })
}

/// The rate cell of level k in a table: the order from level k − 1, "-" at the coarsest.
pub fn rate_cell(orders: &[Vec<f64>; 3], column: usize, k: usize) -> String {
    if k == 0 {
        "    -".to_string()
    } else {
        format!("{:5.2}", orders[column][k - 1])
    }
}

/// The JSON of SPEC §5.
pub fn to_json(levels: &[Level]) -> Value {
    json!({
        "levels": levels.iter().map(|l| json!({
            "h": l.h, "nex": l.nex, "ney": l.ney, "ndofs": l.ndofs,
            "error_u_l2": l.errors.u_l2, "error_u_h1": l.errors.u_h1, "error_p_l2": l.errors.p_l2,
        })).collect::<Vec<_>>(),
        "orders": orders_json(&levels.iter().map(|l| (l.h, &l.errors)).collect::<Vec<_>>()),
    })
}

/// The table printed by `capflow verify mms`.
pub fn table(levels: &[Level]) -> String {
    let mut s = String::from("  nex×ney        h       ndofs     |u−uh|_L2    rate   |∇(u−uh)|_L2  rate    |p−ph|_L2    rate\n");
    let o = column_orders(&levels.iter().map(|l| (l.h, &l.errors)).collect::<Vec<_>>());
    for (k, l) in levels.iter().enumerate() {
        let r = |c: usize| rate_cell(&o, c, k);
        s.push_str(&format!(
            "{:>5}×{:<4} {:9.3e} {:9}   {:11.4e}  {}   {:11.4e}  {}   {:11.4e}  {}\n",
            l.nex, l.ney, l.h, l.ndofs, l.errors.u_l2, r(0), l.errors.u_h1, r(1), l.errors.p_l2, r(2)
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The manufactured velocity is divergence-free and symmetric (v = 0, u_y = 0 on y = 0).
    #[test]
    fn manufactured_field_is_solenoidal_and_symmetric() {
        for g in [Geometry::Planar, Geometry::Axisymmetric] {
            let ms = Manufactured::new(g);
            for &x in &[[0.3, 0.2], [1.1, 0.05], [1.9, 0.4]] {
                let (u, v, _) = ms.fields(x);
                let div = u.d[0] + v.d[1] + if g == Geometry::Axisymmetric { v.v / x[1] } else { 0.0 };
                assert!(div.abs() < 1e-13, "{g:?} div {div}");
            }
            let (u, v, _) = ms.fields([0.7, 0.0]);
            assert_eq!(v.v, 0.0);
            assert!(u.d[1].abs() < 1e-14);
        }
    }

    /// Jets reproduce derivatives of a product of trigonometric functions.
    #[test]
    fn jet_derivatives_match_finite_differences() {
        let f = |x: [f64; 2]| {
            let a = Jet::var(x[0], 0).scale(1.7).sin();
            let b = Jet::var(x[1], 1).scale(0.9).cos();
            a * b + a * a
        };
        let x = [0.4, 0.8];
        let h = 1e-4;
        let j = f(x);
        let fx = |dx: f64, dy: f64| f([x[0] + dx, x[1] + dy]).v;
        let dxx = (fx(h, 0.0) - 2.0 * fx(0.0, 0.0) + fx(-h, 0.0)) / (h * h);
        let dxy = (fx(h, h) - fx(h, -h) - fx(-h, h) + fx(-h, -h)) / (4.0 * h * h);
        assert!((j.d[0] - (fx(h, 0.0) - fx(-h, 0.0)) / (2.0 * h)).abs() < 1e-7);
        assert!((j.h[0][0] - dxx).abs() < 1e-5);
        assert!((j.h[0][1] - dxy).abs() < 1e-5);
    }
}
