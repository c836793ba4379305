//! The immersed capsule: its membrane, the force terms, and the membrane stages of a time
//! step (section 4.6 c–d): advection in the frozen velocity field, the optional semi-implicit
//! correction, remeshing, fold repair and the area/volume correction, in that order.

use super::{coupling, Locator};
use crate::error::{Error, FailureKind, Result};
use crate::flow::problem::LocalField;
use crate::flow::FluidProblem;
use crate::membrane::folds::{first_crossing, repair_axis_folds, repair_folds};
use crate::membrane::forces::MembraneForces;
use crate::membrane::metrics::{conserve_volume, conserve_volume_weighted, metrics, Measure, Metrics};
use crate::membrane::remesh::{remesh, RemeshReport};
use crate::membrane::banded::assemble_membrane_system;
use crate::membrane::stiffness::{grid_mobility, stiffness};
use crate::membrane::{Membrane, Topology};
use crate::mesh::StructuredMesh;
use mpi::topology::SimpleCommunicator;

/// The numerical knobs of the membrane stages (`[numerics]` of the case file).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MembraneNumerics {
    /// Remeshing: split segments longer than this fraction of the local element size.
    pub split_fraction: f64,
    /// ... and merge those shorter than this fraction of the split length.
    pub merge_fraction: f64,
    /// Widest fold (in segments between the crossing pair) that is cut out.
    pub max_fold: usize,
    /// The factor c of the explicit-coupling estimate Δt ≲ c μ Δs / stiffness.
    pub stability_factor: f64,
    /// The volume correction leaves the membrane within the wall repulsion's range alone.
    pub contact_fade: bool,
}

impl Default for MembraneNumerics {
    fn default() -> Self {
        MembraneNumerics { split_fraction: 0.5, merge_fraction: 0.2, max_fold: 4, stability_factor: 4.0, contact_fade: true }
    }
}

/// How a step couples the membrane force to the fluid (`time.membrane_update`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CouplingScheme {
    /// The thesis's: the fluid sees G(X_k), the membrane is advected in the new velocity;
    /// stable below [`CapsuleStage::stability_limit`].
    Explicit,
    /// Explicit, then the correction X = X* + Δt M [f(X) − f(X_k)] with the model mobility M
    /// ([`crate::membrane::stiffness`]); Δt bounded by `numerics.semi_implicit_reach` limits.
    SemiImplicit,
    /// X solved with the fluid that G(X) drives ([`super::implicit`]); Δt bounded by accuracy.
    Implicit,
}

impl CouplingScheme {
    /// The case-file name.
    pub fn name(self) -> &'static str {
        match self {
            CouplingScheme::Explicit => "explicit",
            CouplingScheme::SemiImplicit => "semi-implicit",
            CouplingScheme::Implicit => "implicit",
        }
    }
}

/// What the membrane stages of one step did.
#[derive(Clone, Copy, Debug, Default)]
pub struct MembraneReport {
    /// Normal shift applied by the area/volume correction (m).
    pub volume_shift: f64,
    pub remesh: RemeshReport,
    /// Grid-scale folds cut out.
    pub folds: usize,
    /// Largest displacement of a membrane point over the step, in sizes of its element.
    pub displacement: f64,
}

/// The capsule: its membrane, force terms, and the policy of the membrane stages.
pub struct CapsuleStage {
    pub membrane: Membrane,
    pub forces: MembraneForces,
    pub measure: Measure,
    /// Enclosed area or volume at t = 0, the target of the correction.
    pub target: f64,
    pub volume_correction: bool,
    pub numerics: MembraneNumerics,
    /// How the membrane force is coupled to the fluid step (`time.membrane_update`).
    pub coupling: CouplingScheme,
    /// The solver settings of the implicit coupling.
    pub implicit: super::implicit::ImplicitSettings,
    /// X_{n−1}, the points before the last step, for a BDF2 step of the implicit coupling;
    /// None after a step that changed the points (remeshing, folds cut) and at the start.
    pub history: Option<Vec<[f64; 2]>>,
    /// Newton iterations of the semi-implicit update (1: linearly implicit).
    pub membrane_iterations: usize,
    /// The inner liquid's viscosity ratio and interface width; None for λ = 1 (the fluid's
    /// viscosity is then never touched).
    pub viscosity: Option<super::viscosity::ViscosityRatio>,
}

impl CapsuleStage {
    pub fn new(membrane: Membrane, forces: MembraneForces, volume_correction: bool) -> CapsuleStage {
        let measure = forces.elastic.measure;
        let target = metrics(&membrane, measure).area_or_volume;
        CapsuleStage {
            membrane,
            forces,
            measure,
            target,
            volume_correction,
            numerics: MembraneNumerics::default(),
            coupling: CouplingScheme::Explicit,
            implicit: Default::default(),
            history: None,
            membrane_iterations: 1,
            viscosity: None,
        }
    }

    /// Whether the membrane carries any stress (a zero-stiffness tracer does not).
    pub fn is_stiff(&self) -> bool {
        self.forces.elastic.law.shear_modulus > 0.0
    }

    /// (T1, T2) per segment (Pa), see [`crate::membrane::forces::Elastic::tensions`].
    pub fn t1_t2(&self) -> Vec<(f64, f64)> {
        self.forces.elastic.tensions(&self.membrane)
    }

    /// T1 per segment (Pa).
    pub fn t1(&self) -> Vec<f64> {
        self.t1_t2().iter().map(|t| t.0).collect()
    }

    /// T2 per segment (Pa; zero in planar scenes).
    pub fn t2(&self) -> Vec<f64> {
        self.t1_t2().iter().map(|t| t.1).collect()
    }

    /// μ at the fluid's quadrature points from the membrane at its present configuration
    /// ([`super::viscosity`]); nothing for λ = 1. Returns the elements given their own μ.
    pub fn set_fluid_viscosity(&self, problem: &mut FluidProblem) -> usize {
        let Some(vr) = self.viscosity else { return 0 };
        let poly = super::viscosity::Polygon { points: &self.membrane.points, closed: self.membrane.topology == Topology::Closed };
        super::viscosity::set_capsule_viscosity(problem, &poly, vr)
    }

    /// The point forces G = ∂W/∂X of every term (eq. 4-8 / 4-15, bending, wall contact).
    pub fn point_forces(&self) -> Vec<[f64; 2]> {
        self.forces.forces(&self.membrane)
    }

    pub fn metrics(&self) -> Metrics {
        metrics(&self.membrane, self.measure)
    }

    /// Explicit-coupling limit of Δt for the current membrane (s): the membrane is advanced
    /// explicitly, so a step must stay below the relaxation time of its shortest segment,
    /// Δt ≲ c μ Δs_min / Σ stiffness, the sum of the terms' stiffness scales (elastic
    /// K + T_max h, bending 4 k_b/Δs_min², the wall repulsion where it acts) and c
    /// `numerics.stability_factor` (4, calibrated on the coarse channel and capillary runs).
    pub fn stability_limit(&self, viscosity: f64) -> f64 {
        let ds = self.membrane.lengths().into_iter().fold(f64::INFINITY, f64::min);
        let stiff = self.forces.stiffness_scale(&self.membrane);
        if !(stiff > 0.0) {
            return f64::MAX;
        }
        self.numerics.stability_factor * viscosity * ds / stiff
    }

    /// RK4 in the frozen velocity field (the step's [`LocalField`], eq. 3-22); open-curve end
    /// points stay on the symmetry line. `locs0` are the locations of the current points (found once per step
    /// for the coupling force and reused for the first stage).
    pub fn advect(
        &mut self,
        comm: &SimpleCommunicator,
        locator: &Locator,
        (problem, field): (&FluidProblem, &LocalField),
        dt: f64,
        locs0: &[super::Location],
    ) -> Result<()> {
        let x0 = self.membrane.points.clone();
        let k1 = coupling::velocities(comm, problem, field, locs0)?;
        let half = self.membrane.topology == Topology::OpenHalf;
        // an RK4 stage of a point next to a pole may land just across the symmetry axis
        let vel = |pts: &[[f64; 2]]| coupling::velocities_at(comm, locator, (problem, field), pts, half);
        let shifted = |k: &[[f64; 2]], a: f64| -> Vec<[f64; 2]> {
            x0.iter().zip(k).map(|(p, v)| [p[0] + a * v[0], p[1] + a * v[1]]).collect()
        };
        let k2 = vel(&shifted(&k1, 0.5 * dt))?;
        let k3 = vel(&shifted(&k2, 0.5 * dt))?;
        let k4 = vel(&shifted(&k3, dt))?;
        for (k, p) in self.membrane.points.iter_mut().enumerate() {
            for c in 0..2 {
                p[c] = x0[k][c] + dt / 6.0 * (k1[k][c] + 2.0 * k2[k][c] + 2.0 * k3[k][c] + k4[k][c]);
            }
            if !p[0].is_finite() || !p[1].is_finite() {
                return Err(Error::Failed(FailureKind::NotFinite, format!("membrane point {k} is not finite after advection")));
            }
        }
        if self.membrane.topology == Topology::OpenHalf {
            let n = self.membrane.n_points();
            self.membrane.points[0][1] = 0.0;
            self.membrane.points[n - 1][1] = 0.0;
        }
        Ok(())
    }

    /// The membrane stages after the fluid step: advection, the semi-implicit correction
    /// (stiff capsules with `time.membrane_update = "semi-implicit"`), the area/volume
    /// correction, remeshing, fold repair, and the correction again, so that the area is exact
    /// at the end of the step whatever merges and cuts did. The correction comes before the
    /// remeshing too: its normal shift can carry the point next to the front or rear pole across
    /// the axis when that point sits nanometres from it, and only the merge that follows removes
    /// such a point (correcting only after the remeshing made the Skalak Ca_s = 0.02 capsule of
    /// the thesis-mesh capillary fail at t = 0.8355 s that way); the second shift is the area
    /// the remeshing changed, orders of magnitude smaller. `g_old` = G(X_k), the forces the
    /// fluid step used. A last pass cuts what the second correction carried across the axis.
    pub fn after_fluid_step(
        &mut self,
        comm: &SimpleCommunicator,
        mesh: &StructuredMesh,
        locator: &Locator,
        flow: (&FluidProblem, &LocalField),
        dt: f64,
        viscosity: f64,
        (locs, g_old): (&[super::Location], &[[f64; 2]]),
    ) -> Result<MembraneReport> {
        let before = self.membrane.points.clone();
        self.advect(comm, locator, flow, dt, locs)?;
        if self.coupling == CouplingScheme::SemiImplicit && self.is_stiff() {
            self.semi_implicit_update(dt, viscosity, g_old)?;
        }
        self.finish_step(mesh, locator, &before, locs)
    }

    /// The membrane stages after the position update: the correction, remeshing, fold
    /// repair, the correction again and the axis folds (see [`CapsuleStage::after_fluid_step`]).
    /// `before` = X_k at `locs`.
    pub fn finish_step(&mut self, mesh: &StructuredMesh, locator: &Locator, before: &[[f64; 2]], locs: &[super::Location]) -> Result<MembraneReport> {
        let displacement = self.displacement(mesh, before, locs);
        let mut volume_shift = self.correct();
        let remesh = self.remesh(mesh, locator);
        let mut folds = self.repair_folds()?;
        volume_shift += self.correct();
        // that second shift, too, can carry a point nanometres from a pole across the axis,
        // where the next step would find it outside the fluid (the stiff capillary points of
        // Table 5.3 failed so, past the throat)
        folds += self.repair_axis()?;
        // a point the update or the correction carried through the wall fails this step (an
        // adaptive run retries it at half the Δt), not the next one, which would start from it
        coupling::locate_all(locator, &self.membrane.points)?;
        Ok(MembraneReport { volume_shift, remesh, folds, displacement })
    }

    /// max_k |X_k − before_k| / h_k, h_k the smaller side of the element `locs[k]` the point
    /// started in.
    fn displacement(&self, mesh: &StructuredMesh, before: &[[f64; 2]], locs: &[super::Location]) -> f64 {
        let mut worst = 0.0f64;
        for ((x, b), l) in self.membrane.points.iter().zip(before).zip(locs) {
            let c = mesh.element_coords(l.ex, l.ey);
            let h = (c[2][0] - c[0][0]).abs().min((c[6][1] - c[0][1]).abs());
            if h > 0.0 {
                worst = worst.max((x[0] - b[0]).hypot(x[1] - b[1]) / h);
            }
        }
        worst
    }

    /// The residual X − X* + Δt M (G(X) − G(X_k)) of the implicit membrane equation, zero in
    /// the pinned components (y of an open membrane's end points).
    fn implicit_residual(&self, x_star: &[[f64; 2]], mob: &[f64], dt: f64, g_old: &[[f64; 2]]) -> Vec<f64> {
        let g = self.point_forces();
        let mut residual = vec![0.0; 2 * x_star.len()];
        for (p, x) in self.membrane.points.iter().enumerate() {
            for c in 0..2 {
                if !self.pinned(p, c) {
                    residual[2 * p + c] = x[c] - x_star[p][c] + dt * mob[p] * (g[p][c] - g_old[p][c]);
                }
            }
        }
        residual
    }

    fn pinned(&self, p: usize, c: usize) -> bool {
        let n = self.membrane.n_points();
        self.membrane.topology == Topology::OpenHalf && c == 1 && (p == 0 || p + 1 == n)
    }

    /// The semi-implicit correction after advection (see [`crate::membrane::stiffness`]):
    /// X = X* + Δt M [f(X) − f(X_k)] for the advected points X*, by Newton from X*:
    /// (I + Δt M K(X)) δ = −[X − X* + Δt M (G(X) − G(X_k))], X += δ, at most
    /// `membrane_iterations` times (1: the linearly implicit update) or until the residual has
    /// dropped by 1e-8. M is taken at X*.
    pub fn semi_implicit_update(&mut self, dt: f64, viscosity: f64, g_old: &[[f64; 2]]) -> Result<()> {
        debug_assert_eq!(g_old.len(), self.membrane.n_points());
        let x_star = self.membrane.points.clone();
        let mob = grid_mobility(&self.membrane, self.measure, viscosity);
        let mut first_norm = None;
        for _ in 0..self.membrane_iterations.max(1) {
            let residual = self.implicit_residual(&x_star, &mob, dt, g_old);
            let norm = residual.iter().map(|r| r * r).sum::<f64>().sqrt();
            match first_norm {
                None => first_norm = Some(norm),
                Some(r0) if norm <= 1e-8 * r0 => break,
                _ => {}
            }
            let delta = self.solve_membrane_system(&mob, dt, &residual)?;
            for (p, x) in self.membrane.points.iter_mut().enumerate() {
                x[0] += delta[2 * p];
                x[1] += delta[2 * p + 1];
            }
            if self.membrane.points.iter().any(|x| !x[0].is_finite() || !x[1].is_finite()) {
                return Err(Error::Failed(FailureKind::NotFinite, "membrane point not finite after the semi-implicit update".into()));
            }
        }
        Ok(())
    }

    /// δ of (I + Δt M K) δ = −r: the 2n × 2n block-banded system (tridiagonal; pentadiagonal
    /// with bending; cyclic for a closed membrane), the same on every rank, solved there by a
    /// banded LU with partial pivoting ([`crate::membrane::banded`], O(n)); pinned rows are
    /// identity rows.
    fn solve_membrane_system(&self, mob: &[f64], dt: f64, residual: &[f64]) -> Result<Vec<f64>> {
        let n = self.membrane.n_points();
        let reach = self.forces.reach();
        let k = stiffness(&self.membrane, reach, |m| self.forces.forces(m));
        let closed = self.membrane.topology == Topology::Closed;
        let pinned: Vec<usize> = if closed { Vec::new() } else { vec![1, 2 * n - 1] };
        let mut a = assemble_membrane_system(n, reach, closed, &k, dt, mob, &pinned);
        let mut delta: Vec<f64> = residual.iter().map(|r| -r).collect();
        a.solve(&mut delta).map_err(|e| Error::Solve(format!("semi-implicit membrane update: {e}")))?;
        Ok(delta)
    }

    /// Cut grid-scale folds out of the membrane ([`crate::membrane::folds::repair_folds`],
    /// `numerics.max_fold`); a wider loop is a solver failure.
    /// Folds across the symmetry axis first ([`repair_axis_folds`]: a point next to a pole
    /// pushed across it), then those within the membrane.
    pub fn repair_folds(&mut self) -> Result<usize> {
        let axis = self.repair_axis()?;
        let inner = repair_folds(&mut self.membrane, self.numerics.max_fold, first_crossing).map_err(|u| {
            Error::Failed(FailureKind::MembraneCrossed, format!(
                "the membrane crosses itself: segments {} and {} near ({:.6e}, {:.6e}) m",
                u.i, u.j, u.at[0], u.at[1]
            ))
        })?;
        Ok(axis + inner)
    }

    /// Cut the folds across the symmetry axis ([`repair_axis_folds`]); one farther than
    /// `numerics.max_fold` points from a pole is a solver failure.
    fn repair_axis(&mut self) -> Result<usize> {
        repair_axis_folds(&mut self.membrane, self.numerics.max_fold).map_err(|u| {
            Error::Failed(FailureKind::AxisFold, format!(
                "membrane point {} at ({:.6e}, {:.6e}) m crossed the symmetry axis farther than numerics.max_fold = {} points from a pole",
                u.j, u.at[0], u.at[1], self.numerics.max_fold
            ))
        })
    }

    /// Normal shift restoring the enclosed area/volume, uniform, or (`numerics.contact_fade`)
    /// faded out where the membrane is within the wall repulsion's range; returns the shift (m).
    pub fn correct(&mut self) -> f64 {
        if !self.volume_correction {
            return 0.0;
        }
        match &self.forces.contact {
            Some(c) if self.numerics.contact_fade => {
                let w = c.correction_weights(&self.membrane);
                conserve_volume_weighted(&mut self.membrane, self.target, self.measure, &w)
            }
            _ => conserve_volume(&mut self.membrane, self.target, self.measure),
        }
    }

    /// Split and merge segments against the local element size of `mesh` measured along the
    /// membrane: for an element of axial and radial extents Δx, Δy and a segment of unit
    /// tangent t, the chord of the element in direction t is
    /// ℓ(t) = 1 / √((t_x/Δx)² + (t_y/Δy)²), so a segment running along a stretched element is
    /// resolved against the element's long side, one crossing it against the short side.
    pub fn remesh(&mut self, mesh: &StructuredMesh, locator: &Locator) -> RemeshReport {
        let split = self.numerics.split_fraction;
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
        remesh(&mut self.membrane, size, self.numerics.merge_fraction)
    }
}
