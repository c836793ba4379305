//! Element residuals and exact Newton Jacobians of the incompressible Navier–Stokes
//! equations in stress form, Galerkin weighting (thesis eq. 3-2, 3-3, 4-1, 4-4; SPEC §2).
//!
//! Unknown ordering (length 21): velocity component `c` of node `k` at `2k + c`, pressure
//! dof `m` at `18 + m`. All kernels are allocation-free; the geometry (basis values,
//! physical gradients, weights including `|det J|` and, in axisymmetric scenes, `r`) is
//! precomputed in [`ElementGeometry`] / [`EdgeGeometry`].

use super::geometry::{EdgeGeometry, ElementGeometry, Geometry};

/// Element vector (residual), length 21.
pub type ElementVector = nalgebra::SVector<f64, 21>;
/// Element matrix (Jacobian) `J[(i, j)] = ∂R_i/∂U_j`, 21 × 21.
pub type ElementMatrix = nalgebra::SMatrix<f64, 21, 21>;

/// Fluid properties. `inertia = false` is Stokes flow: the convective term and its
/// Jacobian are skipped entirely.
#[derive(Clone, Copy, Debug)]
pub struct FluidParams {
    pub density: f64,
    pub viscosity: f64,
    pub inertia: bool,
}

/// Backward-Euler time term data: rho/dt * (u - u_old).
pub struct TimeTerm<'a> {
    /// `1 / Δt`.
    pub inv_dt: f64,
    /// Nodal velocities of the previous time level.
    pub u_old: &'a [[f64; 2]; 9],
}

/// Current element state.
pub struct ElementInput<'a> {
    /// Nodal velocities `u[k] = [u_x, u_y]` (y ≡ r in axisymmetric scenes).
    pub u: &'a [[f64; 2]; 9],
    /// P1disc pressure coefficients.
    pub p: &'a [f64; 3],
    /// Backward-Euler time term; `None` for steady problems.
    pub time: Option<TimeTerm<'a>>,
    /// Body force per unit volume at each quadrature point of the `ElementGeometry`
    /// (length = number of quadrature points); `None` for no body force.
    pub body_force: Option<&'a [[f64; 2]]>,
    /// Viscosity μ(x_q) at each quadrature point of the `ElementGeometry` (a capsule whose
    /// inner liquid differs, a variable-viscosity verification); `None`: `FluidParams::viscosity`
    /// everywhere, with the arithmetic of a constant-viscosity run.
    pub viscosity: Option<&'a [f64]>,
}

/// Velocity `u = Σ_k u_k φ_k` at a point with basis values `phi` (eq. 4-4).
#[inline]
pub fn eval_velocity(phi: &[f64; 9], u: &[[f64; 2]; 9]) -> [f64; 2] {
    let mut v = [0.0; 2];
    for k in 0..9 {
        v[0] += u[k][0] * phi[k];
        v[1] += u[k][1] * phi[k];
    }
    v
}

/// Velocity gradient `G[c][d] = ∂u_c/∂x_d = Σ_k u_k[c] ∂φ_k/∂x_d` from physical basis
/// gradients `grad` (eq. 4-4).
#[inline]
pub fn eval_velocity_grad(grad: &[[f64; 2]; 9], u: &[[f64; 2]; 9]) -> [[f64; 2]; 2] {
    let mut g = [[0.0; 2]; 2];
    for k in 0..9 {
        for c in 0..2 {
            for d in 0..2 {
                g[c][d] += u[k][c] * grad[k][d];
            }
        }
    }
    g
}

/// Pressure `p = Σ_m p_m χ_m` (eq. 4-4).
#[inline]
pub fn eval_pressure(chi: &[f64; 3], p: &[f64; 3]) -> f64 {
    chi[0] * p[0] + chi[1] * p[1] + chi[2] * p[2]
}

/// Navier–Stokes element residual, stress form, Galerkin (thesis eq. 4-1 with τ of eq. 3-3).
///
/// With `dΩ' = weight` (`w |det J|`, times `r` if axisymmetric), momentum row `(k, c)`:
/// ```text
/// R_{2k+c} = ∫ [ ρ (u_c − u_old_c)/Δt φ_k                    (if time)
///              + ρ (u·∇u_c) φ_k                              (if inertia)
///              + μ (∂_d u_c + ∂_c u_d) ∂_d φ_k − p ∂_c φ_k   (τ:∇W, eq. 3-3)
///              − f_c φ_k ] dΩ'
///          + δ_{c,r} ∫ (2μ v/r − p) φ_k / r dΩ'             (axisymmetric hoop term τθθ W_r / r)
/// ```
/// and continuity row `m`: `R_{18+m} = ∫ (∂_x u + ∂_y v [+ v/r]) χ_m dΩ'`.
/// μ is `FluidParams::viscosity`, or μ(x_q) of `ElementInput::viscosity` at each quadrature
/// point (μ_out (1 + (λ − 1) H) with a capsule of viscosity ratio λ).
/// Boundary tractions are not included (see [`outlet_residual`], [`traction_residual`]).
pub fn ns_residual(g: &ElementGeometry, prm: &FluidParams, inp: &ElementInput) -> ElementVector {
    ns_kernel::<true, false>(g, prm, inp).0
}

/// Exact Newton Jacobian `∂R/∂(u, p)` of [`ns_residual`] (thesis eq. 4-1):
/// ```text
/// ∂R_{2k+c}/∂u_{l,e} = ∫ [ δ_ce ρ/Δt φ_k φ_l
///                        + ρ φ_k (φ_l ∂_e u_c + δ_ce u·∇φ_l)       (if inertia)
///                        + μ (δ_ce ∇φ_l·∇φ_k + ∂_c φ_l ∂_e φ_k) ] dΩ'
///                    + δ_{c,r} δ_{e,r} ∫ 2μ φ_k φ_l / r² dΩ'      (axisymmetric)
/// ∂R_{2k+c}/∂p_m     = −∫ χ_m (∂_c φ_k + δ_{c,r} φ_k / r) dΩ'
/// ∂R_{18+m}/∂u_{l,e} =  ∫ χ_m (∂_e φ_l + δ_{e,r} φ_l / r) dΩ'
/// ∂R_{18+m}/∂p_n     = 0
/// ```
/// (the `1/r` terms only in axisymmetric scenes). The body force is independent of `u`.
pub fn ns_jacobian(g: &ElementGeometry, prm: &FluidParams, inp: &ElementInput) -> ElementMatrix {
    ns_kernel::<false, true>(g, prm, inp).1
}

/// Residual and Jacobian of [`ns_residual`] / [`ns_jacobian`] in one pass over the
/// quadrature points (eq. 4-1); identical results to the separate calls.
pub fn ns_residual_jacobian(
    g: &ElementGeometry,
    prm: &FluidParams,
    inp: &ElementInput,
) -> (ElementVector, ElementMatrix) {
    ns_kernel::<true, true>(g, prm, inp)
}

/// Shared quadrature loop; `RES` / `JAC` select what is computed (monomorphised).
#[inline(always)]
fn ns_kernel<const RES: bool, const JAC: bool>(
    g: &ElementGeometry,
    prm: &FluidParams,
    inp: &ElementInput,
) -> (ElementVector, ElementMatrix) {
    let mut res = ElementVector::zeros();
    let mut jac = ElementMatrix::zeros();
    let rho = prm.density;
    let axi = g.geometry == Geometry::Axisymmetric;
    let nq = g.weight.len();
    if let Some(f) = inp.body_force {
        debug_assert_eq!(f.len(), nq, "body_force: one value per quadrature point");
    }
    if let Some(m) = inp.viscosity {
        debug_assert_eq!(m.len(), nq, "viscosity: one value per quadrature point");
    }
    let u = inp.u;

    for q in 0..nq {
        let w = g.weight[q];
        let phi = &g.phi[q];
        let gr = &g.grad[q];
        let chi = &g.chi[q];
        let uq = eval_velocity(phi, u);
        let gu = eval_velocity_grad(gr, u);
        let inv_r = if axi { 1.0 / g.x[q][1] } else { 0.0 };

        // Coefficients for the time term
        let mt = match &inp.time {
            Some(t) => rho * t.inv_dt,
            None => 0.0,
        };

        let mu = inp.viscosity.map_or(prm.viscosity, |m| m[q]);
        let pt = QuadPoint { w, phi, gr, chi, uq, gu, inv_r, mt, mu, q };
        if RES {
            residual_at(&pt, prm, inp, axi, &mut res);
        }
        if JAC {
            jacobian_at(&pt, prm, axi, &mut jac);
        }
    }
    (res, jac)
}

/// What one quadrature point of [`ns_kernel`] shares between the residual and the Jacobian.
struct QuadPoint<'a> {
    w: f64,
    phi: &'a [f64; 9],
    gr: &'a [[f64; 2]; 9],
    chi: &'a [f64; 3],
    uq: [f64; 2],
    gu: [[f64; 2]; 2],
    /// 1/r (axisymmetric), 0 (planar).
    inv_r: f64,
    /// ρ/Δt, 0 for a steady solve.
    mt: f64,
    /// μ at this point.
    mu: f64,
    q: usize,
}

/// One quadrature point's contribution to the residual of eq. 4-4 (weak momentum and
/// continuity, stress form; the hoop terms in axisymmetric scenes).
fn residual_at(pt: &QuadPoint, prm: &FluidParams, inp: &ElementInput, axi: bool, res: &mut ElementVector) {
    let QuadPoint { w, phi, gr, chi, uq, gu, inv_r, mt, mu, q } = *pt;
    let rho = prm.density;
    let p = eval_pressure(chi, inp.p);
    // a[c]: everything multiplying φ_k; s[c][d]: everything multiplying ∂_d φ_k.
    let mut a = [0.0; 2];
    if let Some(t) = &inp.time {
        let uo = eval_velocity(phi, t.u_old);
        a[0] += mt * (uq[0] - uo[0]);
        a[1] += mt * (uq[1] - uo[1]);
    }
    if prm.inertia {
        for c in 0..2 {
            a[c] += rho * (uq[0] * gu[c][0] + uq[1] * gu[c][1]);
        }
    }
    if let Some(f) = inp.body_force {
        a[0] -= f[q][0];
        a[1] -= f[q][1];
    }
    let mut s = [[0.0; 2]; 2];
    for c in 0..2 {
        for d in 0..2 {
            s[c][d] = mu * (gu[c][d] + gu[d][c]);
        }
        s[c][c] -= p;
    }
    let mut div = gu[0][0] + gu[1][1];
    if axi {
        // hoop stress τθθ = −p + 2μ v/r, weighted by W_r / r
        a[1] += (2.0 * mu * uq[1] * inv_r - p) * inv_r;
        div += uq[1] * inv_r;
    }
    for k in 0..9 {
        for c in 0..2 {
            res[2 * k + c] += w * (a[c] * phi[k] + s[c][0] * gr[k][0] + s[c][1] * gr[k][1]);
        }
    }
    for m in 0..3 {
        res[18 + m] += w * div * chi[m];
    }
}

/// One quadrature point's contribution to the Jacobian of [`residual_at`].
fn jacobian_at(pt: &QuadPoint, prm: &FluidParams, axi: bool, jac: &mut ElementMatrix) {
    let QuadPoint { w, phi, gr, chi, uq, gu, inv_r, mt, mu, .. } = *pt;
    let rho = prm.density;
    let hoop = 2.0 * mu * inv_r * inv_r; // 0 in planar
    for l in 0..9 {
        // convective transport of φ_l: u·∇φ_l
        let adv = if prm.inertia { rho * (uq[0] * gr[l][0] + uq[1] * gr[l][1]) } else { 0.0 };
        for k in 0..9 {
            let pkl = phi[k] * phi[l];
            let diag = mt * pkl
                + adv * phi[k]
                + mu * (gr[k][0] * gr[l][0] + gr[k][1] * gr[l][1]);
            for c in 0..2 {
                for e in 0..2 {
                    let mut v = mu * gr[l][c] * gr[k][e];
                    if prm.inertia {
                        v += rho * pkl * gu[c][e];
                    }
                    if c == e {
                        v += diag;
                    }
                    if axi && c == 1 && e == 1 {
                        v += hoop * pkl;
                    }
                    jac[(2 * k + c, 2 * l + e)] += w * v;
                }
            }
        }
    }
    for k in 0..9 {
        // divergence of the test/trial function φ_k e_c: ∂_c φ_k (+ φ_k/r for c = r)
        let dk = [gr[k][0], gr[k][1] + phi[k] * inv_r];
        for m in 0..3 {
            for c in 0..2 {
                let v = w * chi[m] * dk[c];
                jac[(2 * k + c, 18 + m)] -= v;
                jac[(18 + m, 2 * k + c)] += v;
            }
        }
    }
}

/// Outlet ("fully developed", SPEC §2, thesis eq. 3-25) boundary residual.
///
/// With `n·∇u = 0` and `p = p_out`, the traction `τ·n` (eq. 3-3) reduces to
/// `t = −p_out n + μ n_x (∂u/∂y) e_y` (`u` the x-velocity, `y ≡ r` when axisymmetric),
/// entering the momentum residual as `R_{2k+c} = −∫ t_c φ_k ds'` with
/// `ds' = weight` (`w |dx/ds|`, times `r` if axisymmetric). Continuity rows are zero.
pub fn outlet_residual(
    e: &EdgeGeometry,
    prm: &FluidParams,
    u: &[[f64; 2]; 9],
    p_out: f64,
) -> ElementVector {
    let mut res = ElementVector::zeros();
    let mu = prm.viscosity;
    for q in 0..e.weight.len() {
        let w = e.weight[q];
        let n = e.normal[q];
        let phi = &e.phi[q];
        let gr = &e.grad[q];
        let mut dudy = 0.0;
        for k in 0..9 {
            dudy += u[k][0] * gr[k][1];
        }
        let t = [-p_out * n[0], -p_out * n[1] + mu * n[0] * dudy];
        for k in 0..9 {
            res[2 * k] -= w * t[0] * phi[k];
            res[2 * k + 1] -= w * t[1] * phi[k];
        }
    }
    res
}

/// Jacobian of [`outlet_residual`] (linear in `u`, independent of `p_out`):
/// `∂R_{2k+1}/∂u_{l,x} = −∫ μ n_x (∂φ_l/∂y) φ_k ds'`, all other entries zero.
pub fn outlet_jacobian(e: &EdgeGeometry, prm: &FluidParams) -> ElementMatrix {
    let mut jac = ElementMatrix::zeros();
    let mu = prm.viscosity;
    for q in 0..e.weight.len() {
        let c = e.weight[q] * mu * e.normal[q][0];
        let phi = &e.phi[q];
        let gr = &e.grad[q];
        for k in 0..9 {
            for l in 0..9 {
                jac[(2 * k + 1, 2 * l)] -= c * gr[l][1] * phi[k];
            }
        }
    }
    jac
}

/// Prescribed boundary traction `g` (one value per edge quadrature point):
/// `R_{2k+c} = −∫ g_c φ_k ds'` (natural boundary term of eq. 4-1); used by manufactured
/// solutions. Jacobian is zero.
pub fn traction_residual(e: &EdgeGeometry, g: &[[f64; 2]]) -> ElementVector {
    debug_assert_eq!(g.len(), e.weight.len(), "traction: one value per edge point");
    let mut res = ElementVector::zeros();
    for q in 0..e.weight.len() {
        let w = e.weight[q];
        let phi = &e.phi[q];
        for k in 0..9 {
            res[2 * k] -= w * g[q][0] * phi[k];
            res[2 * k + 1] -= w * g[q][1] * phi[k];
        }
    }
    res
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fem::geometry::{Edge, EdgeGeometry, ElementGeometry, Geometry};
    use crate::fem::p1disc::P1Frame;
    use crate::fem::quadrature::TensorRule;
    use crate::fem::testutil::{bilinear_element, cosine_element, Rng};

    /// Randomly distorted element of size `h` with lower-left corner at (x0, y0);
    /// if `on_axis`, the bottom nodes stay on y = y0 exactly.
    fn distorted(rng: &mut Rng, x0: f64, y0: f64, h: f64, on_axis: bool) -> [[f64; 2]; 9] {
        let mut c = bilinear_element([[x0, y0], [x0 + h, y0], [x0, y0 + 0.8 * h], [x0 + h, y0 + 0.8 * h]]);
        for (k, p) in c.iter_mut().enumerate() {
            p[0] += 0.08 * h * rng.next();
            if !(on_axis && k < 3) {
                p[1] += 0.08 * h * rng.next();
            }
        }
        c
    }

    fn frob(m: &ElementMatrix) -> f64 {
        m.iter().map(|v| v * v).sum::<f64>().sqrt()
    }

    fn pack(u: &[[f64; 2]; 9], p: &[f64; 3]) -> [f64; 21] {
        let mut x = [0.0; 21];
        for k in 0..9 {
            x[2 * k] = u[k][0];
            x[2 * k + 1] = u[k][1];
        }
        x[18..21].copy_from_slice(p);
        x
    }
    fn unpack(x: &[f64; 21]) -> ([[f64; 2]; 9], [f64; 3]) {
        let mut u = [[0.0; 2]; 9];
        for k in 0..9 {
            u[k] = [x[2 * k], x[2 * k + 1]];
        }
        (u, [x[18], x[19], x[20]])
    }

    /// Central-difference Jacobian of `f` at `x0`, step `h_j` per dof.
    fn fd_jac(f: impl Fn(&[f64; 21]) -> ElementVector, x0: &[f64; 21], h: &[f64; 21]) -> ElementMatrix {
        let mut j = ElementMatrix::zeros();
        for col in 0..21 {
            let mut xp = *x0;
            let mut xm = *x0;
            xp[col] += h[col];
            xm[col] -= h[col];
            let d = (f(&xp) - f(&xm)) / (2.0 * h[col]);
            j.set_column(col, &d);
        }
        j
    }

    struct Case {
        name: &'static str,
        coords: [[f64; 2]; 9],
        geom: Geometry,
        rho: f64,
        mu: f64,
        uscale: f64,
        pscale: f64,
        inv_dt: f64,
    }

    fn cases() -> Vec<Case> {
        let mut rng = Rng(2024);
        let h = 2e-5;
        let mut v = Vec::new();
        for &geom in &[Geometry::Planar, Geometry::Axisymmetric] {
            // physical scales: u ~ 1e-3 m/s, h ~ 2e-5 m, water
            v.push(Case { name: "phys off-axis", coords: distorted(&mut rng, 1e-4, 1.3e-4, h, false), geom, rho: 1000.0, mu: 1e-3, uscale: 1e-3, pscale: 0.05, inv_dt: 1e4 });
            v.push(Case { name: "phys on-axis", coords: distorted(&mut rng, 3e-4, 0.0, h, true), geom, rho: 1000.0, mu: 1e-3, uscale: 1e-3, pscale: 0.05, inv_dt: 1e4 });
            // O(1) scales
            v.push(Case { name: "O(1) off-axis", coords: distorted(&mut rng, 0.5, 0.7, 1.0, false), geom, rho: 1.3, mu: 0.7, uscale: 1.0, pscale: 1.0, inv_dt: 2.0 });
            v.push(Case { name: "O(1) on-axis", coords: distorted(&mut rng, -0.5, 0.0, 1.0, true), geom, rho: 1.3, mu: 0.7, uscale: 1.0, pscale: 1.0, inv_dt: 2.0 });
            // curved cosine-wall element at the wall
            v.push(Case { name: "O(1) curved wall", coords: cosine_element(3, 2, 9, 3), geom, rho: 1.0, mu: 1.0, uscale: 1.0, pscale: 1.0, inv_dt: 5.0 });
        }
        v
    }

    #[test]
    fn ns_jacobian_matches_finite_differences() {
        let rule = TensorRule::gauss(3);
        let mut rng = Rng(31337);
        for cs in cases() {
            let g = ElementGeometry::new(&cs.coords, &rule, cs.geom);
            let mut u = [[0.0; 2]; 9];
            let mut uo = [[0.0; 2]; 9];
            for k in 0..9 {
                u[k] = [cs.uscale * rng.next(), cs.uscale * rng.next()];
                uo[k] = [cs.uscale * rng.next(), cs.uscale * rng.next()];
            }
            let p = [cs.pscale * rng.next(), cs.pscale * rng.next(), cs.pscale * rng.next()];
            let fscale = cs.pscale / (cs.coords[8][0] - cs.coords[0][0]);
            let bf: Vec<[f64; 2]> = (0..9).map(|_| [fscale * rng.next(), fscale * rng.next()]).collect();
            // a viscosity varying between the quadrature points (a capsule's interface)
            let varying: Vec<f64> = (0..g.n_points()).map(|_| cs.mu * (3.0 + 2.0 * rng.next())).collect();
            for (&(inertia, time), mu_q) in [(true, true), (false, false), (true, false), (false, true)]
                .iter()
                .zip([None, None, Some(varying.clone()), Some(varying.clone())])
            {
                let prm = FluidParams { density: cs.rho, viscosity: cs.mu, inertia };
                let mk = |u: &'_ [[f64; 2]; 9], p: &'_ [f64; 3]| -> ElementVector {
                    let inp = ElementInput {
                        u,
                        p,
                        time: if time { Some(TimeTerm { inv_dt: cs.inv_dt, u_old: &uo }) } else { None },
                        body_force: Some(&bf),
                        viscosity: mu_q.as_deref(),
                    };
                    ns_residual(&g, &prm, &inp)
                };
                let inp = ElementInput {
                    u: &u,
                    p: &p,
                    time: if time { Some(TimeTerm { inv_dt: cs.inv_dt, u_old: &uo }) } else { None },
                    body_force: Some(&bf),
                    viscosity: mu_q.as_deref(),
                };
                let j = ns_jacobian(&g, &prm, &inp);
                let x0 = pack(&u, &p);
                let mut h = [1e-6 * cs.uscale; 21];
                for m in 18..21 {
                    h[m] = 1e-6 * cs.pscale;
                }
                let jfd = fd_jac(|x| { let (uu, pp) = unpack(x); mk(&uu, &pp) }, &x0, &h);
                let rel = frob(&(j - jfd)) / frob(&j);
                println!("{:?} {} inertia={inertia} time={time}: rel err {rel:.2e}", cs.geom, cs.name);
                assert!(rel < 1e-6, "{:?} {} inertia={inertia} time={time}: rel {rel:e}", cs.geom, cs.name);
                // one pass == separate calls
                let (r2, j2) = ns_residual_jacobian(&g, &prm, &inp);
                let r1 = ns_residual(&g, &prm, &inp);
                assert!((r2 - r1).norm() <= 1e-14 * r1.norm());
                assert!(frob(&(j2 - j)) <= 1e-14 * frob(&j));
                // pressure-pressure block is zero
                for a in 18..21 {
                    for b in 18..21 {
                        assert_eq!(j[(a, b)], 0.0);
                    }
                }
            }
        }
    }

    /// A per-point viscosity equal to the constant one gives the same residual and Jacobian,
    /// bit for bit, as no per-point viscosity.
    #[test]
    fn constant_point_viscosity_is_bit_identical() {
        let rule = TensorRule::gauss(3);
        let mut rng = Rng(77);
        for cs in cases() {
            let g = ElementGeometry::new(&cs.coords, &rule, cs.geom);
            let u: [[f64; 2]; 9] = std::array::from_fn(|_| [cs.uscale * rng.next(), cs.uscale * rng.next()]);
            let p = [cs.pscale * rng.next(), cs.pscale * rng.next(), cs.pscale * rng.next()];
            let prm = FluidParams { density: cs.rho, viscosity: cs.mu, inertia: true };
            let mu_q = vec![cs.mu; g.n_points()];
            let with = |viscosity| ElementInput { u: &u, p: &p, time: Some(TimeTerm { inv_dt: cs.inv_dt, u_old: &u }), body_force: None, viscosity };
            let (r0, j0) = ns_residual_jacobian(&g, &prm, &with(None));
            let (r1, j1) = ns_residual_jacobian(&g, &prm, &with(Some(&mu_q)));
            assert_eq!(r0, r1, "{}", cs.name);
            assert_eq!(j0, j1, "{}", cs.name);
        }
    }

    #[test]
    fn outlet_jacobian_matches_finite_differences() {
        let mut rng = Rng(555);
        for cs in cases() {
            let prm = FluidParams { density: cs.rho, viscosity: cs.mu, inertia: true };
            for edge in [Edge::Right, Edge::Left, Edge::Top] {
                let e = EdgeGeometry::new(&cs.coords, edge, 3, cs.geom);
                let mut u = [[0.0; 2]; 9];
                for k in 0..9 {
                    u[k] = [cs.uscale * rng.next(), cs.uscale * rng.next()];
                }
                let p = [0.0; 3];
                let p_out = cs.pscale * rng.next();
                let j = outlet_jacobian(&e, &prm);
                let h = [1e-6 * cs.uscale; 21];
                let jfd = fd_jac(|x| outlet_residual(&e, &prm, &unpack(x).0, p_out), &pack(&u, &p), &h);
                let rel = frob(&(j - jfd)) / frob(&j);
                assert!(rel < 1e-6, "{} {edge:?}: {rel:e}", cs.name);
                // residual is affine in u: R(u) = R(0) + J u
                let r = outlet_residual(&e, &prm, &u, p_out);
                let r0 = outlet_residual(&e, &prm, &[[0.0; 2]; 9], p_out);
                let x = nalgebra::SVector::<f64, 21>::from_row_slice(&pack(&u, &p));
                assert!((r - r0 - j * x).norm() <= 1e-10 * r.norm());
            }
        }
    }

    #[test]
    fn outlet_pressure_term_and_traction() {
        // straight right edge x = 1 of the unit square: −∫ (−p_out n_x) φ_k ds = p_out ∫ φ_k ds
        let c = bilinear_element([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]);
        let e = EdgeGeometry::new(&c, Edge::Right, 3, Geometry::Planar);
        let prm = FluidParams { density: 1.0, viscosity: 1.0, inertia: false };
        let r = outlet_residual(&e, &prm, &[[0.0; 2]; 9], 2.0);
        // ∫ φ ds for a quadratic edge: 1/6, 4/6, 1/6 of the length
        for (k, wgt) in [(2, 1.0 / 6.0), (5, 4.0 / 6.0), (8, 1.0 / 6.0)] {
            assert!((r[2 * k] - 2.0 * wgt).abs() < 1e-14);
            assert!(r[2 * k + 1].abs() < 1e-14);
        }
        // traction_residual with g = −p_out n reproduces the pressure part
        let g: Vec<[f64; 2]> = e.normal.iter().map(|n| [-2.0 * n[0], -2.0 * n[1]]).collect();
        assert!((traction_residual(&e, &g) - r).norm() < 1e-14);
    }

    #[test]
    fn rigid_translation_has_zero_residual() {
        let rule = TensorRule::gauss(3);
        let mut rng = Rng(8);
        let coords = cosine_element(2, 1, 9, 3);
        for inertia in [false, true] {
            let prm = FluidParams { density: 1000.0, viscosity: 1e-3, inertia };
            // planar: any constant velocity
            let g = ElementGeometry::new(&coords, &rule, Geometry::Planar);
            let u = [[0.7, -0.3]; 9];
            let inp = ElementInput { u: &u, p: &[0.0; 3], time: None, body_force: None, viscosity: None };
            let r = ns_residual(&g, &prm, &inp);
            assert!(r.norm() < 1e-14, "planar {}", r.norm());
            // axisymmetric: translation along the axis only (v = 0)
            let g = ElementGeometry::new(&coords, &rule, Geometry::Axisymmetric);
            let u = [[0.7, 0.0]; 9];
            let inp = ElementInput { u: &u, p: &[0.0; 3], time: None, body_force: None, viscosity: None };
            let r = ns_residual(&g, &prm, &inp);
            assert!(r.norm() < 1e-14, "axi {}", r.norm());
            // a distorted element too
            let c2 = distorted(&mut rng, 0.0, 0.0, 2e-5, true);
            let g = ElementGeometry::new(&c2, &rule, Geometry::Axisymmetric);
            let r = ns_residual(&g, &prm, &inp);
            assert!(r.norm() < 1e-18, "axi distorted {}", r.norm());
        }
    }

    #[test]
    fn continuity_vanishes_for_divergence_free_fields() {
        let rule = TensorRule::gauss(3);
        let prm = FluidParams { density: 1.0, viscosity: 1.0, inertia: true };
        for &(i, j) in &[(0, 0), (3, 1), (7, 2)] {
            let c = cosine_element(i, j, 9, 3);
            // planar: u = y, v = x
            let g = ElementGeometry::new(&c, &rule, Geometry::Planar);
            let mut u = [[0.0; 2]; 9];
            for k in 0..9 {
                u[k] = [c[k][1], c[k][0]];
            }
            let inp = ElementInput { u: &u, p: &[0.0; 3], time: None, body_force: None, viscosity: None };
            let r = ns_residual(&g, &prm, &inp);
            for m in 18..21 {
                assert!(r[m].abs() < 1e-14, "planar cont {m}: {}", r[m]);
            }
            // axisymmetric: u = −2x, v = r  (u_x + v_r + v/r = −2 + 1 + 1 = 0)
            let g = ElementGeometry::new(&c, &rule, Geometry::Axisymmetric);
            for k in 0..9 {
                u[k] = [-2.0 * c[k][0], c[k][1]];
            }
            let inp = ElementInput { u: &u, p: &[0.0; 3], time: None, body_force: None, viscosity: None };
            let r = ns_residual(&g, &prm, &inp);
            for m in 18..21 {
                assert!(r[m].abs() < 1e-14, "axi cont {m}: {}", r[m]);
            }
            // and a non-solenoidal field does not vanish: u = x, v = 0
            for k in 0..9 {
                u[k] = [c[k][0], 0.0];
            }
            let inp = ElementInput { u: &u, p: &[0.0; 3], time: None, body_force: None, viscosity: None };
            let r = ns_residual(&g, &prm, &inp);
            let vol: f64 = g.weight.iter().sum();
            assert!((r[18] - vol).abs() < 1e-13);
        }
    }

    /// Poiseuille flow on a 2×2 patch of rectangles with the outlet condition on the right:
    /// planar u = 1 − y², p = p0 + (g_x − 2μ) x; axisymmetric u = 1 − r², p = p0 + (g_x − 4μ) x;
    /// v = 0, body force (g_x, 0). Every node row not on the inlet (left) or wall (top)
    /// boundary must vanish (bottom: x rows in planar since the symmetry line is traction
    /// free in x; both rows on the axis since the boundary measure r ds is zero there).
    #[test]
    fn poiseuille_patch_with_outlet_is_exact() {
        let rule = TensorRule::gauss(3);
        let xs = [0.0, 0.7, 1.5];
        let ys = [0.0, 0.4, 1.0];
        let (nex, ney) = (2, 2);
        let (ni, nj) = (2 * nex + 1, 2 * ney + 1);
        for geom in [Geometry::Planar, Geometry::Axisymmetric] {
            for inertia in [false, true] {
                let mu = 0.37;
                let gx = 0.9;
                let p0 = 3.0;
                let prm = FluidParams { density: 2.0, viscosity: mu, inertia };
                let dpdx = gx - if geom == Geometry::Planar { 2.0 } else { 4.0 } * mu;
                let mut glob = vec![[0.0f64; 2]; ni * nj];
                let mut cont_max: f64 = 0.0;
                for i in 0..nex {
                    for j in 0..ney {
                        let c = bilinear_element([
                            [xs[i], ys[j]],
                            [xs[i + 1], ys[j]],
                            [xs[i], ys[j + 1]],
                            [xs[i + 1], ys[j + 1]],
                        ]);
                        let g = ElementGeometry::new(&c, &rule, geom);
                        let mut u = [[0.0; 2]; 9];
                        for k in 0..9 {
                            u[k] = [1.0 - c[k][1] * c[k][1], 0.0];
                        }
                        let frame = P1Frame::from_corners(&c);
                        let p = frame.coefficients_of_linear(p0, dpdx, 0.0);
                        let bf = vec![[gx, 0.0]; g.n_points()];
                        let inp = ElementInput {
                            u: &u,
                            p: &p,
                            time: Some(TimeTerm { inv_dt: 10.0, u_old: &u }),
                            body_force: Some(&bf),
                            viscosity: None,
                        };
                        let mut r = ns_residual(&g, &prm, &inp);
                        if i == nex - 1 {
                            let e = EdgeGeometry::new(&c, Edge::Right, 3, geom);
                            r += outlet_residual(&e, &prm, &u, p0 + dpdx * xs[nex]);
                        }
                        for m in 18..21 {
                            cont_max = cont_max.max(r[m].abs());
                        }
                        for b in 0..3 {
                            for a in 0..3 {
                                let gi = (2 * i + a) + ni * (2 * j + b);
                                glob[gi][0] += r[2 * (a + 3 * b)];
                                glob[gi][1] += r[2 * (a + 3 * b) + 1];
                            }
                        }
                    }
                }
                assert!(cont_max < 1e-14);
                let mut checked = 0;
                for jj in 0..nj - 1 {
                    for ii in 1..ni {
                        let rr = glob[ii + ni * jj];
                        let comps: &[usize] = if jj > 0 || geom == Geometry::Axisymmetric { &[0, 1] } else { &[0] };
                        for &c in comps {
                            assert!(rr[c].abs() < 1e-13, "{geom:?} inertia={inertia} node ({ii},{jj}) comp {c}: {}", rr[c]);
                            checked += 1;
                        }
                    }
                }
                assert!(checked >= 28);
                // sanity: a wall row is not zero
                assert!(glob[2 + ni * (nj - 1)][0].abs() > 1e-3);
            }
        }
    }

    #[test]
    fn eval_helpers() {
        let c = cosine_element(1, 1, 9, 3);
        let rule = TensorRule::gauss(3);
        let g = ElementGeometry::new(&c, &rule, Geometry::Planar);
        let mut u = [[0.0; 2]; 9];
        for k in 0..9 {
            u[k] = [2.0 * c[k][0] + 3.0 * c[k][1], -c[k][0]];
        }
        for q in 0..g.n_points() {
            let x = g.x[q];
            let v = eval_velocity(&g.phi[q], &u);
            assert!((v[0] - (2.0 * x[0] + 3.0 * x[1])).abs() < 1e-13 && (v[1] + x[0]).abs() < 1e-13);
            let gu = eval_velocity_grad(&g.grad[q], &u);
            let ex = [[2.0, 3.0], [-1.0, 0.0]];
            for a in 0..2 {
                for b in 0..2 {
                    assert!((gu[a][b] - ex[a][b]).abs() < 1e-12);
                }
            }
        }
        assert_eq!(eval_pressure(&[1.0, 2.0, 3.0], &[1.0, 1.0, 1.0]), 6.0);
    }

    /// The P1disc pressure basis, linear in physical coordinates, reproduces every linear
    /// function at the quadrature points and anywhere in a curved element.
    #[test]
    fn reproduces_physical_linear_functions_on_curved_element() {
        let mut rng = Rng(99);
        let rule = TensorRule::gauss(3);
        for &(i, j) in &[(0, 0), (1, 2), (3, 1), (5, 2)] {
            let coords = cosine_element(i, j, 8, 3);
            let f = P1Frame::from_corners(&coords);
            let g = ElementGeometry::new(&coords, &rule, Geometry::Planar);
            for _ in 0..5 {
                let (a, b, c) = (rng.next(), rng.next(), rng.next());
                let p = f.coefficients_of_linear(a, b, c);
                for q in 0..g.weight.len() {
                    let x = g.x[q];
                    let exact = a + b * x[0] + c * x[1];
                    let val = eval_pressure(&g.chi[q], &p);
                    assert!((val - exact).abs() < 1e-13, "{val} vs {exact}");
                }
                // also at random physical points (not only quadrature points)
                for _ in 0..5 {
                    let x = crate::fem::geometry::map(&coords, [rng.next(), rng.next()]);
                    let val = eval_pressure(&f.basis(x), &p);
                    assert!((val - (a + b * x[0] + c * x[1])).abs() < 1e-13);
                }
            }
        }
    }
}
