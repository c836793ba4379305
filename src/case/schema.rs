//! The case file as written by the user (TOML, SPEC §5). Unknown keys are errors.

use serde::{Deserialize, Serialize};

/// One case file. Sections a scene does not need are left out.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseFile {
    /// `constricted_channel` | `constricted_capillary` | `shear_box`
    pub scene: String,
    pub geometry: GeometrySection,
    pub mesh: MeshSection,
    pub fluid: FluidSection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capsule: Option<CapsuleSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<TimeSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<SolverSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output: Option<OutputSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub petsc: Option<PetscSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub numerics: Option<NumericsSection>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometrySection {
    /// L (m); for the shear box, the side of the square.
    pub length: f64,
    /// Hs (channel) or Rs (capillary), m. Not used by the shear box.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inlet_half_height: Option<f64>,
    /// β = H0/Hs, in (0, 1]; 1 = straight.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSection {
    /// Elements along x.
    pub nex: i64,
    /// Elements across (y or r).
    pub ney: i64,
    /// Row height at the symmetry line over row height at the wall, ≥ 1 (default 1: uniform
    /// rows); the rows form a geometric series (see `mesh::grading`). Channel and capillary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_grading: Option<f64>,
    /// Element length far from the throat over element length at the throat, ≥ 1 (default 1:
    /// uniform columns). Channel and capillary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub throat_refinement: Option<f64>,
    /// Half width of the refined band around the throat in units of L (default 0.1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub throat_width: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidSection {
    pub density: f64,
    pub viscosity: f64,
    /// Re = ρ V̄ 2Hs / μ (channel, capillary) or ρ k a² / μ (shear box).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub re: Option<f64>,
    /// V̄ (m/s), or the shear rate k (1/s) for the shear box, instead of `re`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_speed: Option<f64>,
    /// false = Stokes flow: the convective term is skipped entirely.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<bool>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CapsuleSection {
    /// ā = a/H0 (shear box: a = L/16 unless `radius` is given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_ratio: Option<f64>,
    /// a (m), shear box only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// α = a/a0 − 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preinflation: Option<f64>,
    /// Ca_s = μ V̄ / Gs; `inf` is a zero-stiffness tracer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ca_s: Option<f64>,
    /// Γ = μ k a / (E h), shear box.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f64>,
    /// Gs (N/m) directly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shear_modulus: Option<f64>,
    /// hooke | skalak | neo_hookean
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poisson: Option<f64>,
    /// h (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thickness: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center_x: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center_y: Option<f64>,
    /// Membrane points at t = 0 (default: the membrane length over `numerics.split_fraction`
    /// × the element size at the capsule, the spacing the remeshing keeps).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub points: Option<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub volume_correction: Option<bool>,
    /// Tension-field relaxation of compressive membrane tensions (default false).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tension_field: Option<bool>,
    /// Bending modulus E_b = k_b/(Gs a²) of the membrane (default 0: none, as in the thesis).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bending: Option<f64>,
    /// Range of the wall repulsion as a fraction of the radial element size (0 = off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_contact: Option<f64>,
    /// λ = μ_in/μ_out, the inner liquid's viscosity over the outer one's (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viscosity_ratio: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeSection {
    pub dt: f64,
    pub t_end: f64,
    /// Initial fluid state: "rest" (default without a capsule) or "steady" (the single-phase
    /// steady flow, default with a capsule, so ΔP/ΔPc starts at 1 and only the capsule moves it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<String>,
    /// Adaptive Δt: halve on a failed step and retry, grow back after `numerics.regrow_after`
    /// good steps
    /// (default false: a failed step ends the run with exit 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<bool>,
    /// Error-controlled Δt: the tolerance τ on the local error of ΔP/ΔPc per step (D_xy in
    /// the shear box), estimated from the linear-extrapolation predictor (eq. 4-16). Δt then
    /// starts at `dt`, doubles while the estimate stays below τ/8 and the membrane moves less
    /// than `max_displacement` element sizes a step, halves above τ; failed steps are retried
    /// as with `adaptive`. Default: none (fixed Δt).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Largest Δt of an error-controlled run (default 64 × dt).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt_max: Option<f64>,
    /// Largest membrane displacement per step of an error-controlled run, in local element
    /// sizes (default 0.25).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_displacement: Option<f64>,
    /// Membrane update: "explicit" (default; RK4 in the frozen velocity field, the thesis's
    /// scheme, stable only for Δt below the explicit-coupling limit), "semi-implicit" (the
    /// same RK4 followed by an implicit correction for the membrane stiffness with a model
    /// mobility, see `membrane::stiffness`; stiff capsules at the thesis Δt) or "implicit"
    /// (the new positions solved with the fluid their forces drive, see `ib::implicit`; Δt
    /// bounded by accuracy only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub membrane_update: Option<String>,
    /// Time scheme of the fluid and (with the implicit coupling) the membrane:
    /// "backward_euler" (default, first order) or "bdf2" (variable-step BDF2, second order;
    /// a capsule needs time.membrane_update = "implicit").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scheme: Option<String>,
    /// Newton iterations of the semi-implicit update (default 1, the linearly implicit update;
    /// more for very stiff membranes, up to 20).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub membrane_iterations: Option<i64>,
    /// Step budget: the most step attempts (retries included) a run may take before it ends
    /// with exit 3, its outputs flushed (default: none). A sweep's guard against stiff points
    /// whose Δt collapses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<i64>,
    /// Wall-time budget (s) of the time loop: past it the run ends as with `max_steps`
    /// (default: none). Not deterministic: the point it stops at depends on the machine.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_wall: Option<f64>,
    /// Channel and capillary: end the run once the capsule's rear has passed 3L/4, the end of
    /// the constricted half, where f and the passage mean are known (default false).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_after_passage: Option<bool>,
}

/// Solver policy (all optional).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverSection {
    /// Keep the assembled Jacobian and its factorisation across Newton iterations and time
    /// steps, refreshing only when convergence slows (default true for transient runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reuse_jacobian: Option<bool>,
    /// Newton iterations with a kept Jacobian after which it is refreshed (default 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refresh_after: Option<i64>,
    /// Newton tolerance of steady solves, relative to the residual of the impulsively started
    /// flow (default 1e-10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Newton tolerance of time steps, same scale (default 1e-6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_tolerance: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSection {
    /// Steps between field snapshots (default 100; the last step is always written).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fields_every: Option<i64>,
    /// Steps between checkpoints (`checkpoint.h5`, for `capflow run --restart DIR`);
    /// default 1000, 0 = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_every: Option<i64>,
    /// Print a progress line every this many steps (default: about 20 lines per run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub progress_every: Option<i64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PetscSection {
    /// PETSc options database string; the command line after `--` wins over these.
    pub options: String,
}

/// Numerical knobs with tested defaults (all optional; echoed in `summary.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NumericsSection {
    /// Membrane remeshing: split segments longer than this fraction of the local element size
    /// (default 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_fraction: Option<f64>,
    /// Merge segments shorter than this fraction of the split length (default 0.2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merge_fraction: Option<f64>,
    /// Widest grid-scale fold (segments between the crossing pair) that is cut out (default 4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_fold: Option<i64>,
    /// Adaptive Δt: good steps before Δt doubles again (default 50).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub regrow_after: Option<i64>,
    /// Adaptive Δt: the smallest Δt tried, as a fraction of time.dt (default 1/1024).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt_min_fraction: Option<f64>,
    /// The factor c of the explicit-coupling estimate Δt ≲ c μ Δs / stiffness (default 4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stability_factor: Option<f64>,
    /// Start from rest: ΔPmax counts once the single-phase start-up transient at the same Δt
    /// is within this fraction of ΔPc (default 1e-3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub startup_tolerance: Option<f64>,
    /// Band around the membrane left out of the pressure jump, in element sizes (default 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jump_band: Option<f64>,
    /// Error-controlled Δt: steps at one Δt before it may double (default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grow_after: Option<i64>,
    /// With `capsule.wall_contact`: the volume correction leaves the membrane within the
    /// repulsion's range alone, fading in over [δ, 2δ] (default true).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_fade: Option<bool>,
    /// A failed run is diagnosed as a sealed throat when ΔP/ΔPc is still rising at the failure,
    /// at least this large (default 3) ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seal_ratio: Option<f64>,
    /// ... and the film thinner than this many radial elements at the throat (default 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seal_film: Option<f64>,
    /// Error-controlled Δt: the smallest Δt the error estimate alone halves to, as a fraction
    /// of time.dt (default 1/16; the displacement limit and failed steps may go below).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_dt_floor: Option<f64>,
    /// Semi-implicit membrane update with adaptive Δt: Δt at most this multiple of the
    /// explicit-coupling estimate (default: none, no bound).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub semi_implicit_reach: Option<f64>,
    pub reject_displacement: Option<f64>,
    /// Implicit coupling: the membrane Newton solve stops when the RMS of its residual is below
    /// this fraction of the mean segment length (default 1e-4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub implicit_tolerance: Option<f64>,
    /// Implicit coupling: Newton iterations before the step fails and is retried (default 20).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub implicit_max_iterations: Option<i64>,
    /// Implicit coupling: relative tolerance of each GMRES solve of the Newton iteration
    /// (default 1e-3; PETSc options `-membrane_ksp_*`, `-membrane_snes_*` override).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub implicit_krylov_rtol: Option<f64>,
    /// With `capsule.viscosity_ratio` ≠ 1: half-width of the smoothed viscosity interface in
    /// element sizes (default 1; 0 = sharp at the quadrature points).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viscosity_interface: Option<f64>,
}
