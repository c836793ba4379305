//! `capflow bench`: the cost breakdown of the single-phase constricted channel: dofs, nonzeros, time to assemble, to factor, to solve once, and the median wall
//! time per transient step with and without reuse of the Jacobian and its factorisation.

use crate::case::{self, Case};
use crate::error::Result;
use crate::petsc::{Ksp, Matrix, NonlinearProblem, Petsc};
use crate::run;
use serde_json::{json, Value};
use std::time::Instant;

/// The bench case: thesis geometry and fluid at Re = 1, mesh nex × ney, Δt given.
pub fn bench_case(nex: usize, ney: usize, dt: f64, steps: usize) -> Result<Case> {
    let text = format!(
        r#"scene = "constricted_channel"
[geometry]
length = 4.5e-3
inlet_half_height = 0.5e-3
beta = 0.43
[mesh]
nex = {nex}
ney = {ney}
[fluid]
density = 1000.0
viscosity = 1.0e-3
re = 1.0
[time]
dt = {dt:e}
t_end = {t_end:e}
"#,
        t_end = dt * steps as f64
    );
    case::from_str(&text, "bench", &[])
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Time `f` `repeats` times and return the median, synchronising ranks around each call.
fn timed(petsc: &Petsc, repeats: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    use mpi::traits::*;
    let mut t = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        petsc.world().barrier();
        let s = Instant::now();
        f()?;
        petsc.world().barrier();
        t.push(s.elapsed().as_secs_f64());
    }
    Ok(median(&mut t))
}

/// Median transient step from rest, with or without Jacobian reuse: `steps` steps of Δt = `dt`,
/// the first left out (it assembles and factors in both modes).
fn transient(petsc: &Petsc, case: &Case, dt: f64, steps: usize, reuse: bool) -> Result<Value> {
    use mpi::traits::*;
    let comm = petsc.world();
    let mut s = run::setup(petsc, case)?;
    s.solver.snes.problem_mut().jacobian.reuse = reuse;
    s.solver.reset_to_rest()?;
    let (mut t, mut its, mut jac) = (Vec::new(), Vec::new(), 0usize);
    for _ in 0..steps {
        comm.barrier();
        let st = Instant::now();
        let r = s.solver.step(dt)?;
        comm.barrier();
        t.push(st.elapsed().as_secs_f64());
        its.push(r.newton_its as f64);
        jac += r.jacobian_assemblies;
    }
    let mut rest = t[1.min(t.len())..].to_vec();
    Ok(json!({
        "reuse": reuse,
        "median_step_s": median(&mut rest),
        "mean_newton_its": its.iter().sum::<f64>() / its.len().max(1) as f64,
        "jacobian_assemblies": jac,
        "steps": steps,
    }))
}

/// Bench one mesh on the current communicator.
pub fn bench_mesh(petsc: &Petsc, nex: usize, ney: usize, dt: f64, steps: usize, repeats: usize) -> Result<Value> {
    let case = bench_case(nex, ney, dt, steps)?;
    let mut s = run::setup(petsc, &case)?;
    let comm = petsc.world();
    let layout = s.solver.problem().layout.clone();
    let (d_nnz, o_nnz) = s.solver.problem().preallocation(&s.mesh, &s.bc);
    let mut mat = Matrix::new_aij(comm, layout.n_owned(), &d_nnz, &o_nnz)?;
    let x = s.solver.x.duplicate()?;
    let mut xs = s.solver.x.duplicate()?;
    xs.copy_from(&s.solver.x)?;
    let mut f = x.duplicate()?;
    // residual and Jacobian assembly at the impulsive-start state
    let problem = s.solver.snes.problem_mut();
    let residual_s = timed(petsc, repeats, || {
        problem.residual(&xs, &mut f).map_err(crate::error::Error::Solve)
    })?;
    problem.jacobian.reuse = false;
    let assemble_s = timed(petsc, repeats, || {
        problem.jacobian(&xs, &mut mat).map_err(crate::error::Error::Solve).map(|_| ())
    })?;
    let mallocs = mat.mallocs()?;
    let nonzeros = mat.nonzeros()?;
    let mut ksp = Ksp::new(comm)?;
    ksp.configure_direct_lu("bench_")?;
    ksp.set_operators(&mat)?;
    let t0 = Instant::now();
    ksp.set_up()?;
    let first_factor_s = t0.elapsed().as_secs_f64();
    let mut factor_times = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        use mpi::traits::*;
        problem.jacobian(&xs, &mut mat).map_err(crate::error::Error::Solve)?;
        ksp.set_operators(&mat)?;
        comm.barrier();
        let t = Instant::now();
        ksp.set_up()?;
        comm.barrier();
        factor_times.push(t.elapsed().as_secs_f64());
    }
    let factor_s = median(&mut factor_times);
    let mut sol = x.duplicate()?;
    let solve_s = timed(petsc, repeats.max(5), || Ok(ksp.solve(&f, &mut sol)?))?;
    drop(ksp);

    let step_medians = [transient(petsc, &case, dt, steps, true)?, transient(petsc, &case, dt, steps, false)?];
    let with_reuse = step_medians[0]["median_step_s"].as_f64().unwrap_or(0.0);
    Ok(json!({
        "mesh": format!("{ney}x{nex}"),
        "nex": nex, "ney": ney,
        "ranks": petsc.size(),
        "ndofs": layout.n_global(),
        "nonzeros": nonzeros,
        "assembly_mallocs": mallocs,
        "residual_assembly_s": residual_s,
        "jacobian_assembly_s": assemble_s,
        "first_factorisation_s": first_factor_s,
        "refactorisation_s": factor_s,
        "back_solve_s": solve_s,
        "transient": step_medians,
        "step_over_back_solve_with_reuse": with_reuse / solve_s,
        "dt": dt,
    }))
}

/// One Markdown table row per result.
pub fn markdown(results: &[Value]) -> String {
    let mut s = String::from(
        "| mesh | ranks | dofs | nonzeros | mallocs | residual (ms) | Jacobian assembly (ms) | first factorisation (s) | refactorisation (s) | back-solve (ms) | step with reuse (ms) | Newton its | step without reuse (ms) | Newton its | reuse step / back-solve |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let f = |k: &str| r[k].as_f64().unwrap_or(0.0);
        let t = &r["transient"];
        s.push_str(&format!(
            "| {} | {} | {} | {:.0} | {:.0} | {:.2} | {:.1} | {:.3} | {:.3} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
            r["mesh"].as_str().unwrap_or(""),
            r["ranks"],
            r["ndofs"],
            f("nonzeros"),
            f("assembly_mallocs"),
            1e3 * f("residual_assembly_s"),
            1e3 * f("jacobian_assembly_s"),
            f("first_factorisation_s"),
            f("refactorisation_s"),
            1e3 * f("back_solve_s"),
            1e3 * t[0]["median_step_s"].as_f64().unwrap_or(0.0),
            t[0]["mean_newton_its"].as_f64().unwrap_or(0.0),
            1e3 * t[1]["median_step_s"].as_f64().unwrap_or(0.0),
            t[1]["mean_newton_its"].as_f64().unwrap_or(0.0),
            f("step_over_back_solve_with_reuse"),
        ));
    }
    s
}

/// A realistic semi-implicit membrane system: the thesis's capsule
/// (a = 0.35 mm, α = 0.1, Skalak, Gs = 1.67e-5 N/m, h = 10 µm) stretched to 1.3 × 0.8 of its
/// circle, open and axisymmetric (channel/capillary) or closed and planar (shear box), with
/// bending (reach 2) or without (reach 1); the right-hand side is −Δt M [G(X*) − G(X_k)] with
/// X_k the inflated circle, Δt = 1e-3 s, μ = 1e-3 Pa s: the system `semi_implicit_update`
/// solves at its first iteration.
pub struct MembraneSystem {
    pub n: usize,
    pub reach: usize,
    pub closed: bool,
    pub dt: f64,
    pub blocks: Vec<crate::membrane::stiffness::StiffnessBlock>,
    pub mobility: Vec<f64>,
    /// Pinned unknowns (y of the end points of an open membrane).
    pub pinned: Vec<usize>,
    pub rhs: Vec<f64>,
    membrane: crate::membrane::Membrane,
    measure: crate::membrane::metrics::Measure,
    bending: Option<crate::membrane::bending::Bending>,
}

impl MembraneSystem {
    pub fn new(n: usize, closed: bool, bending: bool) -> MembraneSystem {
        use crate::membrane::metrics::Measure;
        use crate::membrane::stiffness::{grid_mobility, stiffness};
        use crate::membrane::{Membrane, Topology};
        let (topology, measure) = if closed { (Topology::Closed, Measure::Planar) } else { (Topology::OpenHalf, Measure::Axisymmetric) };
        let a = 0.35e-3;
        let rest = Membrane::circle(topology, [1e-3, 0.0], a, 0.1, n);
        let mut m = rest.clone();
        for p in m.points.iter_mut() {
            p[0] = 1e-3 + 1.3 * (p[0] - 1e-3);
            p[1] *= 0.8;
        }
        let bending = bending.then(|| crate::membrane::bending::Bending { modulus: 1.6e-4 * 1.67e-5 * a * a, curvature0: 1.1 / a });
        let mut s = MembraneSystem {
            n,
            reach: if bending.is_some() { 2 } else { 1 },
            closed,
            dt: 1e-3,
            blocks: Vec::new(),
            mobility: grid_mobility(&m, measure, 1e-3),
            pinned: if closed { Vec::new() } else { vec![1, 2 * n - 1] },
            rhs: Vec::new(),
            membrane: m,
            measure,
            bending,
        };
        let (g, g_old) = (s.forces(&s.membrane), s.forces(&rest));
        s.rhs = (0..2 * n)
            .map(|d| if s.pinned.contains(&d) { 0.0 } else { -s.dt * s.mobility[d / 2] * (g[d / 2][d % 2] - g_old[d / 2][d % 2]) })
            .collect();
        s.blocks = stiffness(&s.membrane, s.reach, |q| s.forces(q));
        s
    }

    /// Skalak point forces (eq. 4-8 / 4-15) plus bending when on.
    fn forces(&self, m: &crate::membrane::Membrane) -> Vec<[f64; 2]> {
        use crate::membrane::forces::{point_forces, point_forces_axisymmetric};
        use crate::membrane::laws::{tensions, Law, LawParams};
        use crate::membrane::metrics::Measure;
        let law = LawParams { law: Law::Skalak, shear_modulus: 1.67e-5, poisson: 0.5, thickness: 1e-5 };
        let h = law.thickness;
        let (l1, l2) = (m.stretch(), m.hoop_stretch());
        let mut g = match self.measure {
            Measure::Planar => {
                let t: Vec<f64> = l1.iter().map(|&l| crate::membrane::laws::planar_tension(&law, l) * h).collect();
                point_forces(&t, &m.tangents(), m.n_points(), self.closed)
            }
            Measure::Axisymmetric => {
                let lengths = m.lengths();
                let tt: Vec<(f64, f64)> = l1.iter().zip(&l2).map(|(&a, &b)| tensions(&law, a, b)).collect();
                let mer: Vec<f64> = (0..m.n_segments()).map(|e| tt[e].0 * m.midpoint(e)[1] * h).collect();
                let hoop: Vec<f64> = (0..m.n_segments()).map(|e| tt[e].1 * h * lengths[e]).collect();
                point_forces_axisymmetric(&mer, &m.tangents(), &hoop, m.n_points())
            }
        };
        if let Some(b) = &self.bending {
            for (a, c) in g.iter_mut().zip(crate::membrane::bending::bending_forces(m, self.measure, b)) {
                a[0] += c[0];
                a[1] += c[1];
            }
        }
        g
    }

    /// Recompute the stiffness blocks (the per-step work both solvers share).
    pub fn restiffen(&mut self) {
        self.blocks = crate::membrane::stiffness::stiffness(&self.membrane, self.reach, |q| self.forces(q));
    }

    /// δ by [`crate::membrane::banded`]: assemble and solve.
    pub fn solve_banded(&self) -> Result<Vec<f64>> {
        let mut a = crate::membrane::banded::assemble_membrane_system(self.n, self.reach, self.closed, &self.blocks, self.dt, &self.mobility, &self.pinned);
        let mut x = self.rhs.clone();
        a.solve(&mut x).map_err(|e| crate::error::Error::Solve(e.to_string()))?;
        Ok(x)
    }

    /// δ by the PETSc path `semi_implicit_update` used: an AIJ matrix on PETSC_COMM_SELF
    /// (rows scaled by Δt m_p, identity added on the diagonal blocks, pinned rows identity),
    /// a KSP with LU from MUMPS (prefix `membrane_`), created, used and destroyed per solve.
    pub fn solve_petsc(&self) -> Result<Vec<f64>> {
        use crate::petsc::Vector;
        use mpi::topology::SimpleCommunicator;
        let n = self.n;
        let comm = SimpleCommunicator::self_comm();
        let nnz = vec![2 * (2 * self.reach as i32 + 1); 2 * n];
        let mut a = Matrix::new_aij(&comm, 2 * n, &nnz, &vec![0; 2 * n])?;
        for b in &self.blocks {
            for r in 0..2 {
                if self.pinned.contains(&(2 * b.row + r)) {
                    continue;
                }
                let row = [(2 * b.row + r) as i32];
                let cols = [(2 * b.col) as i32, (2 * b.col + 1) as i32];
                let s = self.dt * self.mobility[b.row];
                let mut v = [s * b.block[r][0], s * b.block[r][1]];
                if b.row == b.col {
                    v[r] += 1.0;
                }
                a.add_values(&row, &cols, &v)?;
            }
        }
        for &d in &self.pinned {
            a.add_values(&[d as i32], &[d as i32], &[1.0])?;
        }
        a.assemble()?;
        let mut rhs = Vector::new_mpi(&comm, 2 * n)?;
        rhs.write(|r| r.copy_from_slice(&self.rhs))?;
        let mut delta = rhs.duplicate()?;
        let mut ksp = Ksp::new(&comm)?;
        ksp.configure_direct_lu("membrane_")?;
        ksp.set_operators(&a)?;
        ksp.solve(&rhs, &mut delta)?;
        let mut out = vec![0.0; 2 * n];
        delta.read(|d| out.copy_from_slice(d))?;
        Ok(out)
    }
}

/// Median times (s) of the membrane update's pieces at `points` points for the four
/// membrane kinds (open axisymmetric / closed planar, without / with bending): the
/// stiffness K (shared), the PETSc solve (matrix, KSP and MUMPS LU built per call, as in
/// `semi_implicit_update`) and the banded solve (assembly and LU).
pub fn bench_membrane(points: usize, repeats: usize) -> Result<Value> {
    let mut rows = Vec::new();
    for (closed, bending) in [(false, false), (false, true), (true, false), (true, true)] {
        let mut sys = MembraneSystem::new(points, closed, bending);
        let time = |f: &mut dyn FnMut() -> Result<()>| -> Result<f64> {
            let mut t = Vec::with_capacity(repeats);
            for _ in 0..repeats {
                let s = Instant::now();
                f()?;
                t.push(s.elapsed().as_secs_f64());
            }
            Ok(median(&mut t))
        };
        let stiffness_s = time(&mut || {
            sys.restiffen();
            Ok(())
        })?;
        let petsc_s = time(&mut || sys.solve_petsc().map(|_| ()))?;
        let banded_s = time(&mut || sys.solve_banded().map(|_| ()))?;
        let (p, b) = (sys.solve_petsc()?, sys.solve_banded()?);
        let scale = p.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let diff = p.iter().zip(&b).fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        rows.push(json!({
            "points": points,
            "membrane": if closed { "closed planar" } else { "open axisymmetric" },
            "reach": sys.reach,
            "stiffness_s": stiffness_s,
            "petsc_solve_s": petsc_s,
            "banded_solve_s": banded_s,
            "relative_difference": diff / scale,
            "repeats": repeats,
        }));
    }
    Ok(Value::Array(rows))
}
