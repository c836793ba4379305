//! The time loop (section 4.6). Each step:
//! a. spread the membrane forces of X_k into the momentum residual (held fixed, eq. 4-8);
//! b. solve the fluid at t_{k+1} (backward Euler, predictor eq. 4-16, Newton);
//! c. advance the membrane by RK4 in the new, frozen velocity field (eq. 3-22);
//! d. restore the enclosed area (optional uniform normal shift), remesh the membrane grid;
//! e. record metrics, series, fields and progress.

use crate::error::{Error, Result};
use crate::flow::FlowSolver;
use crate::ib::{coupling, point_forces, point_forces_axisymmetric, Locator};
use crate::membrane::bending::{self, bending_forces, Bending};
use crate::membrane::contact::WallContact;
use crate::membrane::laws::{planar_tension, relaxed_planar_tension, relaxed_tensions, tensions, LawParams};
use crate::membrane::metrics::{conserve_volume, conserve_volume_weighted, metrics, Measure, Metrics};
use crate::membrane::remesh::{remesh, RemeshReport};
use crate::membrane::stiffness::{grid_mobility, stiffness};
use crate::petsc::{Ksp, Matrix, Vector};
use crate::membrane::{Membrane, Topology};
use crate::mesh::StructuredMesh;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::time::Instant;

/// What the loop reports after each step.
pub struct StepRecord {
    pub step: usize,
    pub t: f64,
    pub dt: f64,
    pub newton_its: i32,
    pub ksp_its: i32,
    pub jacobian_assemblies: usize,
    pub solve_s: f64,
    /// Normal shift applied by the area correction this step (m).
    pub volume_shift: f64,
    pub remesh: RemeshReport,
    /// Grid-scale folds cut out of the membrane this step.
    pub folds: usize,
}

/// Per-phase wall time of a run (printed at the end of every run).
#[derive(Debug, Default, Clone)]
pub struct PhaseTimes {
    pub fluid_s: f64,
    pub coupling_s: f64,
    pub membrane_s: f64,
    pub output_s: f64,
    pub steps: usize,
}

impl PhaseTimes {
    pub fn report(&self) -> String {
        let n = self.steps.max(1) as f64;
        let ms = |s: f64| 1e3 * s / n;
        format!(
            "per-step cost over {} steps: fluid solve {:.2} ms, coupling {:.2} ms, membrane {:.2} ms, output {:.2} ms",
            self.steps,
            ms(self.fluid_s),
            ms(self.coupling_s),
            ms(self.membrane_s),
            ms(self.output_s)
        )
    }
}

/// The capsule: its membrane, law, and the policy of the membrane stages.
pub struct CapsuleStage {
    pub membrane: Membrane,
    pub law: LawParams,
    pub measure: Measure,
    /// Enclosed area or volume at t = 0, the target of the correction.
    pub target: f64,
    pub volume_correction: bool,
    /// Remeshing: split segments longer than `split_fraction` × the local element size.
    pub split_fraction: f64,
    /// ... and merge those shorter than `merge_fraction` × the split length.
    pub merge_fraction: f64,
    /// Semi-implicit membrane update (see [`crate::membrane::stiffness`]); false (default):
    /// the thesis's explicit update, stable below [`CapsuleStage::stability_limit`].
    pub semi_implicit: bool,
    /// Newton iterations of the semi-implicit update (1: linearly implicit).
    pub membrane_iterations: usize,
    /// Wall repulsion for films thinner than the mesh (`capsule.wall_contact`; None: off).
    pub contact: Option<WallContact>,
    /// Tension-field relaxation of compressive tensions (`capsule.tension_field`).
    pub tension_field: bool,
    /// Bending stiffness (`capsule.bending`; None: none, as in the thesis).
    pub bending: Option<Bending>,
}

impl CapsuleStage {
    pub fn new(membrane: Membrane, law: LawParams, measure: Measure, volume_correction: bool) -> CapsuleStage {
        let target = metrics(&membrane, measure).area_or_volume;
        CapsuleStage {
            membrane,
            law,
            measure,
            target,
            volume_correction,
            split_fraction: 0.5,
            merge_fraction: 0.2,
            semi_implicit: false,
            membrane_iterations: 1,
            contact: None,
            tension_field: false,
            bending: None,
        }
    }

    /// Whether the membrane carries any stress (a zero-stiffness tracer does not).
    pub fn is_stiff(&self) -> bool {
        self.law.shear_modulus > 0.0
    }

    /// (T1, T2) per segment (Pa) from the stretches against the unstressed state: planar
    /// eq. 3-8/3-9 (λ2 = 1, T2 not used), axisymmetric eq. 3-19/3-20/3-21 with λ2 = r/r_ref.
    pub fn t1_t2(&self) -> Vec<(f64, f64)> {
        let l1 = self.membrane.stretch();
        match self.measure {
            Measure::Planar => l1.iter().map(|&l| (self.planar_law_tension(l), 0.0)).collect(),
            Measure::Axisymmetric => {
                let l2 = self.membrane.hoop_stretch();
                l1.iter().zip(&l2).map(|(&a, &b)| self.law_tensions(a, b)).collect()
            }
        }
    }

    /// The axisymmetric law, relaxed by the tension field when that is on.
    fn law_tensions(&self, lambda1: f64, lambda2: f64) -> (f64, f64) {
        if self.tension_field {
            relaxed_tensions(&self.law, lambda1, lambda2)
        } else {
            tensions(&self.law, lambda1, lambda2)
        }
    }

    /// The planar law, relaxed by the tension field when that is on.
    fn planar_law_tension(&self, lambda1: f64) -> f64 {
        if self.tension_field {
            relaxed_planar_tension(&self.law, lambda1)
        } else {
            planar_tension(&self.law, lambda1)
        }
    }

    /// T1 per segment (Pa).
    pub fn t1(&self) -> Vec<f64> {
        self.t1_t2().iter().map(|t| t.0).collect()
    }

    /// T2 per segment (Pa; zero in planar scenes).
    pub fn t2(&self) -> Vec<f64> {
        self.t1_t2().iter().map(|t| t.1).collect()
    }

    /// The point forces G_k of eq. 4-8 (planar) or eq. 4-15 (axisymmetric).
    pub fn forces(&self) -> Vec<[f64; 2]> {
        self.forces_of(&self.membrane)
    }

    /// The point forces of membrane `m` (this capsule's law and measure), with the bending
    /// forces of [`crate::membrane::bending`] and the wall repulsion of
    /// [`crate::membrane::contact`] when they are on.
    fn forces_of(&self, m: &Membrane) -> Vec<[f64; 2]> {
        let mut g = self.elastic_forces_of(m);
        let mut add = |extra: Vec<[f64; 2]>| {
            for (gk, ck) in g.iter_mut().zip(extra) {
                gk[0] += ck[0];
                gk[1] += ck[1];
            }
        };
        if let Some(b) = &self.bending {
            add(bending_forces(m, self.measure, b));
        }
        if let Some(c) = &self.contact {
            add(c.forces(m, self.measure));
        }
        g
    }

    /// The elastic point forces of membrane `m`: eq. 4-8 (planar) or eq. 4-15 (axisymmetric).
    fn elastic_forces_of(&self, m: &Membrane) -> Vec<[f64; 2]> {
        let h = self.law.thickness;
        let l1 = m.stretch();
        match self.measure {
            Measure::Planar => {
                let tension: Vec<f64> = l1.iter().map(|&l| self.planar_law_tension(l) * h).collect();
                point_forces(&tension, &m.tangents(), m.points.len(), m.topology == Topology::Closed)
            }
            Measure::Axisymmetric => {
                let l2 = m.hoop_stretch();
                let lengths = m.lengths();
                let ns = m.n_segments();
                let mut mer = Vec::with_capacity(ns);
                let mut hoop = Vec::with_capacity(ns);
                for e in 0..ns {
                    let (t1, t2) = self.law_tensions(l1[e], l2[e]);
                    mer.push(t1 * m.midpoint(e)[1] * h);
                    hoop.push(t2 * h * lengths[e]);
                }
                point_forces_axisymmetric(&mer, &m.tangents(), &hoop, m.points.len())
            }
        }
    }

    /// The semi-implicit correction after advection (see [`crate::membrane::stiffness`]):
    /// X = X* + Δt M [f(X) − f(X_k)] for the advected points X*, by Newton from X*:
    /// (I + Δt M K(X)) δ = −[X − X* + Δt M (G(X) − G(X_k))], X += δ, at most
    /// `membrane_iterations` times (1: the linearly implicit update) or until the residual has
    /// dropped by 1e-8. `g_old` = G(X_k), the forces the fluid step used; M is taken at X*.
    /// Each 2n × 2n block-banded system (tridiagonal; pentadiagonal with bending) is the same
    /// on every rank and is solved there with PETSc (LU, options prefix `membrane_`); the end
    /// points of an open membrane stay on the axis.
    pub fn semi_implicit_update(&mut self, dt: f64, viscosity: f64, g_old: &[[f64; 2]]) -> Result<()> {
        let n = self.membrane.n_points();
        debug_assert_eq!(g_old.len(), n);
        let x_star = self.membrane.points.clone();
        let mob = grid_mobility(&self.membrane, self.measure, viscosity);
        let open = self.membrane.topology == Topology::OpenHalf;
        let pinned = |p: usize, c: usize| open && c == 1 && (p == 0 || p + 1 == n);
        let self_comm = SimpleCommunicator::self_comm();
        let mut first_norm = None;
        for _ in 0..self.membrane_iterations.max(1) {
            let g = self.forces();
            let mut residual = vec![0.0; 2 * n];
            for p in 0..n {
                for c in 0..2 {
                    if !pinned(p, c) {
                        residual[2 * p + c] =
                            self.membrane.points[p][c] - x_star[p][c] + dt * mob[p] * (g[p][c] - g_old[p][c]);
                    }
                }
            }
            let norm = residual.iter().map(|r| r * r).sum::<f64>().sqrt();
            match first_norm {
                None => first_norm = Some(norm),
                Some(r0) if norm <= 1e-8 * r0 => break,
                _ => {}
            }
            let reach = if self.bending.is_some() { 2 } else { 1 };
            let k = stiffness(&self.membrane, reach, |m| self.forces_of(m));
            let nnz = vec![2 * (2 * reach as i32 + 1); 2 * n];
            let mut a = Matrix::new_aij(&self_comm, 2 * n, &nnz, &vec![0; 2 * n])?;
            for b in &k {
                for r in 0..2 {
                    if pinned(b.row, r) {
                        continue;
                    }
                    let row = [(2 * b.row + r) as i32];
                    let cols = [(2 * b.col) as i32, (2 * b.col + 1) as i32];
                    let mut v = [dt * mob[b.row] * b.block[r][0], dt * mob[b.row] * b.block[r][1]];
                    if b.row == b.col {
                        v[r] += 1.0;
                    }
                    a.add_values(&row, &cols, &v)?;
                }
            }
            for p in [0, n - 1] {
                if pinned(p, 1) {
                    a.add_values(&[(2 * p + 1) as i32], &[(2 * p + 1) as i32], &[1.0])?;
                }
            }
            a.assemble()?;
            let mut rhs = Vector::new_mpi(&self_comm, 2 * n)?;
            rhs.write(|r| {
                for (ri, res) in r.iter_mut().zip(&residual) {
                    *ri = -res;
                }
            })?;
            let mut delta = rhs.duplicate()?;
            let mut ksp = Ksp::new(&self_comm)?;
            ksp.configure_direct_lu("membrane_")?;
            ksp.set_operators(&a)?;
            ksp.solve(&rhs, &mut delta)?;
            delta.read(|d| {
                for (p, x) in self.membrane.points.iter_mut().enumerate() {
                    x[0] += d[2 * p];
                    x[1] += d[2 * p + 1];
                }
            })?;
            if self.membrane.points.iter().any(|x| !x[0].is_finite() || !x[1].is_finite()) {
                return Err(Error::Solve("membrane point not finite after the semi-implicit update".into()));
            }
        }
        Ok(())
    }

    pub fn metrics(&self) -> Metrics {
        metrics(&self.membrane, self.measure)
    }

    /// RK4 in the frozen velocity field of `solver.x` (eq. 3-22); open-curve end points stay on
    /// the symmetry line. `locs0` are the locations of the current points (found once per step
    /// for the coupling force and reused for the first stage).
    pub fn advect(
        &mut self,
        comm: &SimpleCommunicator,
        locator: &Locator,
        solver: &mut FlowSolver,
        dt: f64,
        locs0: &[crate::ib::Location],
    ) -> Result<()> {
        let x0 = self.membrane.points.clone();
        let k1 = {
            let x = &solver.x;
            coupling::velocities(comm, solver.snes.problem_mut(), x, locs0)?
        };
        let mut vel = |pts: &[[f64; 2]]| -> Result<Vec<[f64; 2]>> {
            let locs = coupling::locate_all(locator, pts)?;
            let x = &solver.x;
            coupling::velocities(comm, solver.snes.problem_mut(), x, &locs)
        };
        let shifted = |k: &[[f64; 2]], a: f64| -> Vec<[f64; 2]> {
            x0.iter().zip(k).map(|(p, v)| [p[0] + a * v[0], p[1] + a * v[1]]).collect()
        };
        let k2 = vel(&shifted(&k1, 0.5 * dt))?;
        let k3 = vel(&shifted(&k2, 0.5 * dt))?;
        let k4 = vel(&shifted(&k3, dt))?;
        let open = self.membrane.topology == Topology::OpenHalf;
        let n = x0.len();
        for k in 0..n {
            for c in 0..2 {
                self.membrane.points[k][c] =
                    x0[k][c] + dt / 6.0 * (k1[k][c] + 2.0 * k2[k][c] + 2.0 * k3[k][c] + k4[k][c]);
            }
            if !self.membrane.points[k][0].is_finite() || !self.membrane.points[k][1].is_finite() {
                return Err(Error::Solve(format!("membrane point {k} is not finite after advection")));
            }
        }
        if open {
            self.membrane.points[0][1] = 0.0;
            self.membrane.points[n - 1][1] = 0.0;
        }
        Ok(())
    }

    /// Explicit-coupling limit of Δt for the current membrane (s): the membrane is advanced
    /// explicitly, so a step must stay below the relaxation time of its shortest segment,
    /// Δt ≲ 4 μ Δs_min / (K + T_max h), K = E h/(1 − ν²) the stretching stiffness and T_max h
    /// the largest tension (which stiffens the transverse modes as the capsule is pulled
    /// through a throat), plus the wall repulsion's stiffness where it acts and the bending
    /// stiffness 4 k_b/Δs_min² (`membrane::bending::stiffness_scale`). The factor 4 is
    /// calibrated on the coarse channel and capillary runs.
    pub fn stability_limit(&self, viscosity: f64) -> f64 {
        let h = self.law.thickness;
        let k = self.law.young_modulus() * h / (1.0 - self.law.poisson * self.law.poisson);
        let tmax = self.t1_t2().iter().fold(0.0f64, |a, t| a.max(t.0.abs()).max(t.1.abs()));
        let ds = self.membrane.lengths().into_iter().fold(f64::INFINITY, f64::min);
        let contact = self.contact.as_ref().map_or(0.0, |c| c.stiffness_scale(&self.membrane));
        let bending = self.bending.as_ref().map_or(0.0, |b| bending::stiffness_scale(b, ds));
        let stiff = k + tmax * h + contact + bending;
        if !(stiff > 0.0) {
            return f64::MAX;
        }
        4.0 * viscosity * ds / stiff
    }

    /// The first pair of non-adjacent intersecting segments (i < j), if any.
    fn first_crossing(&self) -> Option<(usize, usize)> {
        let m = &self.membrane;
        let n = m.n_segments();
        let cross = |a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]| -> bool {
            let o = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
            let (d1, d2, d3, d4) = (o(c, d, a), o(c, d, b), o(a, b, c), o(a, b, d));
            d1 * d2 < 0.0 && d3 * d4 < 0.0
        };
        let seg: Vec<([f64; 2], [f64; 2])> = (0..n)
            .map(|e| {
                let (a, b) = m.segment(e);
                (m.points[a], m.points[b])
            })
            .collect();
        for i in 0..n {
            let (a, b) = seg[i];
            let (xmin, xmax) = (a[0].min(b[0]), a[0].max(b[0]));
            for (j, &(c, d)) in seg.iter().enumerate().skip(i + 2) {
                if m.topology == Topology::Closed && i == 0 && j == n - 1 {
                    continue;
                }
                if c[0].max(d[0]) < xmin || c[0].min(d[0]) > xmax {
                    continue;
                }
                if cross(a, b, c, d) {
                    return Some((i, j));
                }
            }
        }
        None
    }

    /// Check the membrane for self-crossings. A grid-scale fold (two segments at most
    /// `MAX_FOLD` apart crossing: a zig-zag of a compressed membrane, which has no bending
    /// stiffness to resist it) is cut out: the points of the loop are removed and the new
    /// segment inherits the loop's total reference length (and the length-weighted reference
    /// radius), so no reference length is lost. Returns the number of folds cut; a larger loop
    /// is a solver failure.
    pub fn repair_folds(&mut self) -> Result<usize> {
        const MAX_FOLD: usize = 4;
        let mut cut = 0;
        while let Some((i, j)) = self.first_crossing() {
            let m = &mut self.membrane;
            let n_points = m.points.len();
            let open_end = m.topology == Topology::OpenHalf && (i == 0 && j + 1 >= m.n_segments());
            if j - i > MAX_FOLD || open_end || n_points - (j - i) < 8 || cut >= 100 {
                let p = m.points[m.segment(i).0];
                return Err(Error::Solve(format!(
                    "the membrane crosses itself: segments {i} and {j} near ({:.6e}, {:.6e}) m",
                    p[0], p[1]
                )));
            }
            // segments i..=j become one segment from point i to the end point of segment j
            let lref: f64 = m.ref_length[i..=j].iter().sum();
            let rref: f64 = m.ref_length[i..=j].iter().zip(&m.ref_radius[i..=j]).map(|(l, r)| l * r).sum::<f64>() / lref;
            m.points.drain(i + 1..=j);
            m.ref_length.splice(i..=j, [lref]);
            m.ref_radius.splice(i..=j, [rref]);
            cut += 1;
        }
        Ok(cut)
    }

    /// Normal shift restoring the enclosed area/volume, uniform, or faded out where the
    /// membrane is within the wall repulsion's range; returns the shift (m).
    pub fn correct(&mut self) -> f64 {
        if self.volume_correction {
            match &self.contact {
                None => conserve_volume(&mut self.membrane, self.target, self.measure),
                Some(c) => {
                    let w = c.correction_weights(&self.membrane);
                    conserve_volume_weighted(&mut self.membrane, self.target, self.measure, &w)
                }
            }
        } else {
            0.0
        }
    }

    /// Split and merge segments against the local element size of `mesh` measured along the
    /// membrane: for an element of axial and radial extents Δx, Δy and a segment of unit
    /// tangent t, the chord of the element in direction t is
    /// ℓ(t) = 1 / √((t_x/Δx)² + (t_y/Δy)²), so a segment running along a stretched element is
    /// resolved against the element's long side, one crossing it against the short side.
    pub fn remesh(&mut self, mesh: &StructuredMesh, locator: &Locator) -> RemeshReport {
        let split = self.split_fraction;
        let size = |x: [f64; 2], t: [f64; 2]| -> f64 {
            match locator.locate(x) {
                Some(l) => {
                    let c = mesh.element_coords(l.ex, l.ey);
                    let dx = (c[2][0] - c[0][0]).abs();
                    let dy = (c[6][1] - c[0][1]).abs().min((c[8][1] - c[2][1]).abs());
                    split / ((t[0] / dx).powi(2) + (t[1] / dy).powi(2)).sqrt()
                }
                None => f64::INFINITY,
            }
        };
        remesh(&mut self.membrane, size, self.merge_fraction)
    }
}

/// The time axis of a transient run.
#[derive(Debug, Clone, Copy)]
pub struct TimeControl {
    /// Nominal Δt (s), also the largest an adaptive run uses.
    pub dt: f64,
    pub t_end: f64,
    /// Number of nominal steps (fixed-step runs stop there).
    pub steps: usize,
    /// Halve Δt on a failed step (Newton failure, a membrane point leaving the fluid, the
    /// membrane crossing itself) and retry; double it again after `regrow_after` good steps.
    pub adaptive: bool,
    pub regrow_after: usize,
    /// Smallest Δt an adaptive run tries before giving up (exit 3).
    pub dt_min: f64,
    /// Fluid viscosity μ (Pa s), for the explicit-coupling limit.
    pub viscosity: f64,
}

/// Where the run stands: last finished step, its time, the current Δt, the good steps since
/// the last change of Δt, and (adaptive runs) the ceiling: half the smallest Δt that failed,
/// which Δt does not grow past again while the conditions of that failure last, so a run does
/// not return to a step size known to fail. The conditions are measured by the
/// explicit-coupling limit at the failure (`limit_at_failure`): once the current limit has
/// grown to twice that value (the capsule has left the throat, its tension has relaxed) the
/// ceiling is lifted back to the nominal Δt.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct Clock {
    pub step: usize,
    pub t: f64,
    pub dt: f64,
    pub good: usize,
    pub ceiling: f64,
    pub dt_min_used: f64,
    #[serde(default)]
    pub limit_at_failure: f64,
}

impl Clock {
    /// The clock of a fresh run with nominal step `dt`.
    pub fn start(dt: f64) -> Clock {
        Clock { step: 0, t: 0.0, dt, good: 0, ceiling: dt, dt_min_used: dt, limit_at_failure: 0.0 }
    }
}

/// Advance from `clock` to the end of the run; `after_step` records each finished step.
/// Fixed-step runs use t = step · Δt exactly, so a restart reproduces them bit for bit.
#[allow(clippy::too_many_arguments)]
pub fn run_transient(
    comm: &SimpleCommunicator,
    mesh: &StructuredMesh,
    solver: &mut FlowSolver,
    mut capsule: Option<&mut CapsuleStage>,
    ctl: &TimeControl,
    mut clock: Clock,
    times: &mut PhaseTimes,
    mut after_step: impl FnMut(&mut FlowSolver, Option<&CapsuleStage>, &StepRecord, &Clock) -> Result<()>,
) -> Result<()> {
    let locator = Locator::new(mesh);
    // one element short of the outlet plane
    let x_last = mesh.nodes[mesh.node_index(mesh.node_columns() - 1, 0)][0];
    let outlet_x = x_last - (x_last - mesh.nodes[0][0]) / mesh.nex as f64;
    // the run-time warning is for a limit that tightens during the run; a Δt beyond the
    // initial limit has been warned about before the run
    let mut warned = match capsule.as_deref() {
        Some(c) if c.is_stiff() && !c.semi_implicit => ctl.dt > c.stability_limit(ctl.viscosity),
        _ => true,
    };
    loop {
        let done = if ctl.adaptive { clock.t >= ctl.t_end * (1.0 - 1e-12) } else { clock.step >= ctl.steps };
        if done {
            return Ok(());
        }
        if let Some(c) = capsule.as_deref() {
            // a capsule reaching the outlet has passed the throat: the run ends there
            if c.membrane.topology == Topology::OpenHalf && c.metrics().front_x >= outlet_x {
                if comm.rank() == 0 {
                    eprintln!("the capsule front reached the outlet region (x ≥ {outlet_x:.4e} m) at t = {:.6e} s: the run ends here", clock.t);
                }
                return Ok(());
            }
        }
        let step = clock.step + 1;
        // the explicit-coupling limit bounds Δt of the explicit update; for both updates it
        // measures how stiff the membrane is now (for lifting the adaptive ceiling)
        let stiffness_limit = match capsule.as_deref() {
            Some(c) if c.is_stiff() && (ctl.adaptive || !c.semi_implicit) => c.stability_limit(ctl.viscosity),
            _ => f64::MAX,
        };
        let limit = match capsule.as_deref() {
            Some(c) if !c.semi_implicit => stiffness_limit,
            _ => f64::MAX,
        };
        let (dt, t) = if ctl.adaptive {
            // the largest Δt_nominal / 2^k within the current explicit-coupling limit
            let mut dt = clock.dt;
            while dt > limit && 0.5 * dt >= ctl.dt_min {
                dt *= 0.5;
            }
            let dt = dt.min(ctl.t_end - clock.t);
            (dt, clock.t + dt)
        } else {
            (ctl.dt, step as f64 * ctl.dt)
        };
        if !ctl.adaptive && !warned && dt > limit && comm.rank() == 0 {
            eprintln!(
                "warning: step {step}, t = {:.4e} s: Δt = {dt:.3e} s exceeds the current explicit-coupling limit {limit:.3e} s (membrane tension has grown); set time.adaptive = true to follow it or time.membrane_update = \"semi-implicit\"",
                clock.t
            );
            warned = true;
        }
        let at = |e: Error| match e {
            Error::Solve(m) => Error::Solve(format!("step {step}, t = {t:.6e} s, Δt = {dt:.3e} s: {m}")),
            other => other,
        };
        let backup = if ctl.adaptive { capsule.as_deref().map(|c| c.membrane.clone()) } else { None };
        let attempt = advance(comm, mesh, &locator, solver, capsule.as_deref_mut(), dt, ctl.viscosity, times);
        let (rep, shift, rm, folds) = match attempt {
            Ok(v) => v,
            Err(Error::Solve(m)) if ctl.adaptive && dt * 0.5 >= ctl.dt_min => {
                if let (Some(c), Some(b)) = (capsule.as_deref_mut(), backup) {
                    c.membrane = b;
                }
                solver.undo_step()?;
                if comm.rank() == 0 {
                    eprintln!("adaptive Δt: step {step} failed at Δt = {dt:.3e} s ({m}); retrying with {:.3e} s", 0.5 * dt);
                }
                clock.dt = 0.5 * dt;
                clock.ceiling = clock.ceiling.min(0.5 * dt);
                clock.limit_at_failure = stiffness_limit;
                clock.good = 0;
                continue;
            }
            Err(e) => return Err(at(e)),
        };
        clock.step = step;
        clock.t = t;
        clock.good += 1;
        clock.dt_min_used = clock.dt_min_used.min(dt);
        if ctl.adaptive && clock.ceiling < ctl.dt && stiffness_limit >= 2.0 * clock.limit_at_failure {
            if comm.rank() == 0 {
                eprintln!(
                    "adaptive Δt: t = {t:.4e} s: the explicit-coupling limit {stiffness_limit:.3e} s is twice its value at the last failure; Δt may grow back to {:.3e} s",
                    ctl.dt
                );
            }
            clock.ceiling = ctl.dt;
        }
        if ctl.adaptive && clock.good >= ctl.regrow_after && clock.dt < clock.ceiling {
            clock.dt = (2.0 * clock.dt).min(clock.ceiling);
            clock.good = 0;
        }
        times.steps += 1;
        let rec = StepRecord {
            step,
            t,
            dt,
            newton_its: rep.newton_its,
            ksp_its: rep.ksp_its,
            jacobian_assemblies: rep.jacobian_assemblies,
            solve_s: rep.wall_s,
            volume_shift: shift,
            remesh: rm,
            folds,
        };
        let t_out = Instant::now();
        after_step(solver, capsule.as_deref(), &rec, &clock).map_err(at)?;
        times.output_s += t_out.elapsed().as_secs_f64();
    }
}

/// One step of section 4.6 (a–d) with step size `dt`.
fn advance(
    comm: &SimpleCommunicator,
    mesh: &StructuredMesh,
    locator: &Locator,
    solver: &mut FlowSolver,
    capsule: Option<&mut CapsuleStage>,
    dt: f64,
    viscosity: f64,
    times: &mut PhaseTimes,
) -> Result<(crate::flow::StepReport, f64, RemeshReport, usize)> {
    let tc = Instant::now();
    let mut locs = Vec::new();
    let mut g_old = Vec::new();
    if let Some(c) = capsule.as_deref() {
        locs = coupling::locate_all(locator, &c.membrane.points)?;
        if c.is_stiff() {
            g_old = c.forces();
            coupling::set_point_forces(solver.snes.problem_mut(), &locs, &g_old);
        }
    }
    times.coupling_s += tc.elapsed().as_secs_f64();
    let rep = solver.step(dt)?;
    times.fluid_s += rep.wall_s;
    let mut shift = 0.0;
    let mut rm = RemeshReport::default();
    let mut folds = 0;
    if let Some(c) = capsule {
        let tm = Instant::now();
        c.advect(comm, locator, solver, dt, &locs)?;
        times.coupling_s += tm.elapsed().as_secs_f64();
        if c.semi_implicit && c.is_stiff() {
            let tm = Instant::now();
            c.semi_implicit_update(dt, viscosity, &g_old)?;
            times.membrane_s += tm.elapsed().as_secs_f64();
        }
        let tm = Instant::now();
        shift = c.correct();
        rm = c.remesh(mesh, locator);
        folds = c.repair_folds()?;
        times.membrane_s += tm.elapsed().as_secs_f64();
    }
    Ok((rep, shift, rm, folds))
}
