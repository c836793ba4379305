//! Case files: schema, `--set` overrides, validation and the dimensionless groups of SPEC §4.

mod describe;
pub mod schema;

pub use describe::describe;

use crate::error::{input, Error, Result};
use crate::fem::geometry::Geometry;
use crate::ib::capsule::CouplingScheme;
use crate::ib::implicit::ImplicitSettings;
use crate::flow::bc::SceneBoundary;
use crate::flow::solver::TimeScheme;
use crate::membrane::laws::Law;
use crate::mesh::Grading;
pub use schema::CaseFile;
use std::path::Path;

/// The scenes capflow knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scene {
    ConstrictedChannel,
    ConstrictedCapillary,
    ShearBox,
}

impl Scene {
    pub fn name(self) -> &'static str {
        match self {
            Scene::ConstrictedChannel => "constricted_channel",
            Scene::ConstrictedCapillary => "constricted_capillary",
            Scene::ShearBox => "shear_box",
        }
    }
    /// Planar for the channel and the shear box, axisymmetric for the capillary.
    pub fn geometry(self) -> Geometry {
        match self {
            Scene::ConstrictedCapillary => Geometry::Axisymmetric,
            _ => Geometry::Planar,
        }
    }
}

/// Capsule parameters, dimensional (SI).
#[derive(Debug, Clone)]
pub struct CapsuleParams {
    /// Capsule radius a (m).
    pub radius: f64,
    /// Preinflation α = a/a0 − 1.
    pub preinflation: f64,
    /// Surface shear modulus Gs (N/m); 0 for a zero-stiffness tracer.
    pub shear_modulus: f64,
    /// Ca_s = μ V̄ / Gs (inf for a tracer).
    pub ca_s: f64,
    pub law: Law,
    pub poisson: f64,
    pub thickness: f64,
    pub center: [f64; 2],
    pub points: usize,
    pub volume_correction: bool,
    /// Range c of the wall repulsion, δ = c times the wall row's height (0: off; see `membrane::contact`).
    pub wall_contact: f64,
    /// Tension-field relaxation (see `membrane::laws::relaxed_tensions`).
    pub tension_field: bool,
    /// Bending modulus E_b = k_b/(Gs a²) (0: none; see `membrane::bending`).
    pub bending: f64,
    /// λ = μ_in/μ_out (1: the same liquid inside; see `ib::viscosity`).
    pub viscosity_ratio: f64,
}

impl CapsuleParams {
    /// k_b = E_b Gs a² (N m), the bending modulus of `capsule.bending`.
    pub fn bending_modulus(&self) -> f64 {
        self.bending * self.shear_modulus * self.radius * self.radius
    }

    /// 1/a0 = (1 + α)/a (1/m), the curvature of the unstressed capsule.
    pub fn unstressed_curvature(&self) -> f64 {
        (1.0 + self.preinflation) / self.radius
    }
}

/// A validated case with every derived dimensional parameter.
#[derive(Debug, Clone)]
pub struct Case {
    /// The case as resolved (after `--set`), written to `case.toml`.
    pub file: CaseFile,
    pub scene: Scene,
    pub geometry: Geometry,
    /// L (m).
    pub length: f64,
    /// Hs or Rs (m); for the shear box half the side.
    pub half_height: f64,
    /// β = H0/Hs (1 for the shear box).
    pub beta: f64,
    pub nex: usize,
    pub ney: usize,
    /// `mesh.wall_grading`, `mesh.throat_refinement`, `mesh.throat_width`.
    pub grading: Grading,
    pub density: f64,
    pub viscosity: f64,
    /// Reynolds number of SPEC §4.
    pub re: f64,
    /// V̄ (m/s) for channel and capillary; the shear rate k (1/s) for the shear box.
    pub speed: f64,
    pub inertia: bool,
    /// (Δt, t_end) for transient runs; None = steady solve.
    pub time: Option<(f64, f64)>,
    pub capsule: Option<CapsuleParams>,
    /// Transient runs start from rest (true) or from the steady single-phase flow.
    pub start_rest: bool,
    /// `time.membrane_update`: "explicit" (default), "semi-implicit" or "implicit".
    pub membrane_update: CouplingScheme,
    /// `time.scheme`: "backward_euler" (default) or "bdf2".
    pub time_scheme: TimeScheme,
    /// `time.membrane_iterations` (1..=20, default 1).
    pub membrane_iterations: usize,
    /// `time.max_steps`: the step budget (attempts, retries included); None = unlimited.
    pub max_steps: Option<usize>,
    /// `time.max_wall`: the wall-time budget of the time loop (s); None = unlimited.
    pub max_wall: Option<f64>,
    /// `time.end_after_passage`: end when the capsule's rear has passed 3L/4.
    pub end_after_passage: bool,
    pub reuse_jacobian: bool,
    pub refresh_after: usize,
    /// Newton tolerance of steady solves (× the impulsive-start residual).
    pub tolerance: f64,
    /// Newton tolerance of time steps (× the same residual).
    pub step_tolerance: f64,
    pub fields_every: usize,
    /// Steps between checkpoints (0 = none).
    pub checkpoint_every: usize,
    pub progress_every: Option<usize>,
    pub petsc_options: String,
    /// The `[numerics]` knobs, defaults filled in.
    pub numerics: Numerics,
    /// Error-controlled Δt (`time.tolerance`), None for fixed or stability-only Δt.
    pub error_control: Option<ErrorControl>,
}

/// Error-controlled Δt: see `time.tolerance`, `time.dt_max`, `time.max_displacement`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorControl {
    pub tolerance: f64,
    pub dt_max: f64,
    pub max_displacement: f64,
    /// Steps at one Δt before it may double (`numerics.grow_after`).
    pub grow_after: usize,
    /// The smallest Δt the error alone halves to (`numerics.error_dt_floor` × time.dt).
    pub dt_floor: f64,
}

/// The numerical knobs of `[numerics]` (see [`schema::NumericsSection`] for their meaning).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Numerics {
    pub split_fraction: f64,
    pub merge_fraction: f64,
    pub max_fold: usize,
    pub regrow_after: usize,
    pub dt_min_fraction: f64,
    pub stability_factor: f64,
    pub startup_tolerance: f64,
    pub jump_band: f64,
    pub grow_after: usize,
    pub contact_fade: bool,
    pub seal_ratio: f64,
    pub seal_film: f64,
    pub error_dt_floor: f64,
    /// `numerics.semi_implicit_reach`: the semi-implicit update's Δt bound in explicit-coupling
    /// estimates (adaptive and error-controlled runs).
    pub semi_implicit_reach: f64,
    /// `numerics.reject_displacement`: an adaptive run retries a step in which a membrane point
    /// moved farther than this many element sizes.
    pub reject_displacement: f64,
    /// `numerics.viscosity_interface`: half-width of the smoothed viscosity interface of a
    /// capsule with λ ≠ 1, in element sizes (0: sharp at the quadrature points).
    pub viscosity_interface: f64,
    /// `numerics.implicit_tolerance`, `numerics.implicit_max_iterations`,
    /// `numerics.implicit_krylov_rtol`: the implicit coupling's Newton–Krylov solve.
    #[serde(flatten)]
    pub implicit: ImplicitSettings,
}

impl Default for Numerics {
    fn default() -> Self {
        Numerics {
            split_fraction: 0.5,
            merge_fraction: 0.2,
            max_fold: 4,
            regrow_after: 50,
            dt_min_fraction: 1.0 / 1024.0,
            stability_factor: 4.0,
            startup_tolerance: 1e-3,
            jump_band: 2.0,
            grow_after: 10,
            contact_fade: true,
            seal_ratio: 3.0,
            seal_film: 0.5,
            error_dt_floor: 1.0 / 16.0,
            semi_implicit_reach: 16.0,
            reject_displacement: 2.0,
            viscosity_interface: 1.0,
            implicit: ImplicitSettings::default(),
        }
    }
}

impl Case {
    /// Mean inlet speed V̄ (channel, capillary) or wall speed V_wall = k L / 2 (shear box), m/s.
    pub fn velocity_scale(&self) -> f64 {
        match self.scene {
            Scene::ShearBox => self.speed * self.length / 2.0,
            _ => self.speed,
        }
    }
    /// The scene's boundary data for [`crate::flow::BoundaryConditions::for_scene`]: the inlet
    /// parabola's peak, 1.5 V̄ (channel, eq. 3-23) or 2 V̄ (capillary, eq. 3-24), or the shear
    /// box's wall speed.
    pub fn boundary(&self) -> SceneBoundary {
        match self.scene {
            Scene::ConstrictedChannel | Scene::ConstrictedCapillary => {
                let peak = if self.scene == Scene::ConstrictedChannel { 1.5 } else { 2.0 } * self.speed;
                SceneBoundary::Inflow { peak, half_height: self.half_height }
            }
            Scene::ShearBox => SceneBoundary::Shear { v_wall: self.velocity_scale() },
        }
    }
    /// The viscosity the membrane sees, ½ (μ_in + μ_out) = ½ (1 + λ) μ (μ itself without a
    /// capsule or at λ = 1): the scale of the explicit-coupling estimate and of the model
    /// mobility of the semi-implicit and implicit updates.
    pub fn membrane_viscosity(&self) -> f64 {
        self.capsule.as_ref().map_or(self.viscosity, |c| 0.5 * (1.0 + c.viscosity_ratio) * self.viscosity)
    }
    /// Minimum half height H0 = β Hs (m).
    pub fn throat_half_height(&self) -> f64 {
        self.beta * self.half_height
    }
    /// Number of time steps of a transient run.
    pub fn steps(&self) -> usize {
        match self.time {
            Some((dt, t_end)) => ((t_end / dt) - 1e-9).ceil().max(1.0) as usize,
            None => 0,
        }
    }
    /// Adaptive time stepping (`time.adaptive`, or implied by error control).
    pub fn adaptive(&self) -> bool {
        self.error_control.is_some() || self.file.time.as_ref().and_then(|t| t.adaptive).unwrap_or(false)
    }
    /// Semi-implicit membrane update (`time.membrane_update = "semi-implicit"`).
    pub fn membrane_semi_implicit(&self) -> bool {
        self.membrane_update == CouplingScheme::SemiImplicit
    }
    /// Whether a transient run starts from rest (otherwise from the steady single-phase flow).
    pub fn start_from_rest(&self) -> bool {
        self.start_rest
    }
    /// Wall half height H(x) (eq. 3-1); the shear box returns half its side.
    pub fn wall(&self, x: f64) -> f64 {
        self.wall_profile().height(x)
    }
    /// The length of the element column at x (m): L/nex on a uniform mesh.
    pub fn element_length(&self, x: f64) -> f64 {
        self.grading.element_length(self.length, self.nex, x)
    }
    /// The height of the wall row at x (m): H(x)/ney on a uniform mesh, the box's L/ney.
    pub fn wall_element_height(&self, x: f64) -> f64 {
        self.local_height(x) * self.grading.wall_row_fraction(self.ney)
    }
    /// The height of the row at the symmetry line (axis) at x (m), the mesh's tallest there.
    pub fn axis_element_height(&self, x: f64) -> f64 {
        self.local_height(x) * self.grading.axis_row_fraction(self.ney)
    }
    /// The span the rows divide at x: H(x), or the side L of the shear box.
    fn local_height(&self, x: f64) -> f64 {
        match self.scene {
            Scene::ShearBox => self.length,
            _ => self.wall(x),
        }
    }
    /// The largest element side of the mesh (m).
    pub fn largest_element(&self) -> f64 {
        let far = self.element_length(0.0).max(self.element_length(0.5 * self.length));
        far.max(self.axis_element_height(0.0))
    }
    /// The wall profile H(x) of eq. 3-1 (three numbers).
    pub fn wall_profile(&self) -> crate::mesh::WallProfile {
        crate::mesh::WallProfile {
            inlet_half_height: self.half_height,
            throat_half_height: self.throat_half_height(),
            length: self.length,
        }
    }
}

/// Read a case file, apply `--set KEY=VALUE` overrides, and validate it.
pub fn load(path: &Path, sets: &[String]) -> Result<Case> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::Input(format!("cannot read case file {}: {e}", path.display())))?;
    from_str(&text, &path.display().to_string(), sets)
}

/// Parse and validate case text; `origin` names it in messages.
pub fn from_str(text: &str, origin: &str, sets: &[String]) -> Result<Case> {
    let mut value: toml::Value = toml::from_str(text)
        .map_err(|e| Error::Input(format!("case file {origin}: TOML syntax error: {e}")))?;
    for s in sets {
        apply_set(&mut value, s)?;
    }
    validate(typed(&value, origin)?)
}

/// The case tree as the typed schema. A type error names the key and the value it got:
/// the tree is written back as TOML text and parsed from there, so the error carries a span,
/// and the span's line (`key = value`) under its `[section]` header is quoted.
fn typed(value: &toml::Value, origin: &str) -> Result<CaseFile> {
    let text = toml::to_string(value).map_err(|e| Error::Input(format!("case file {origin}: {e}")))?;
    toml::from_str::<CaseFile>(&text).map_err(|e| {
        let at = e.span().map(|span| {
            let start = span.start.min(text.len());
            let before = &text[..start];
            let line_start = before.rfind('\n').map_or(0, |i| i + 1);
            let line_end = text[start..].find('\n').map_or(text.len(), |i| start + i);
            let line = text[line_start..line_end].trim();
            let section = before[..line_start]
                .lines()
                .rev()
                .map(str::trim)
                .find(|l| l.starts_with('['))
                .map(|l| l.trim_matches(|c| c == '[' || c == ']').to_string());
            match section {
                Some(sec) if !line.starts_with('[') => format!("{sec}.{line}: "),
                _ if !line.is_empty() => format!("{line}: "),
                _ => String::new(),
            }
        });
        Error::Input(format!("case file {origin}: {}{}", at.unwrap_or_default(), e.message()))
    })
}

/// Apply one `KEY=VALUE` override to the TOML tree. `capsule=none` (or any `SECTION=none`)
/// removes the section; VALUE is parsed as a TOML value, or taken as a string if it is not one.
pub fn apply_set(root: &mut toml::Value, assignment: &str) -> Result<()> {
    let Some((key, raw)) = assignment.split_once('=') else {
        return input(format!("--set {assignment:?}: expected KEY=VALUE, e.g. --set mesh.nex=486"));
    };
    let key = key.trim();
    let raw = raw.trim();
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return input(format!("--set {assignment:?}: key {key:?} is not a dotted TOML path"));
    }
    let mut table = root
        .as_table_mut()
        .ok_or_else(|| Error::Input("case file is not a TOML table".into()))?;
    for p in &parts[..parts.len() - 1] {
        let entry = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()));
        table = entry.as_table_mut().ok_or_else(|| {
            Error::Input(format!("--set {assignment:?}: {p:?} is a value, not a section"))
        })?;
    }
    let last = parts[parts.len() - 1];
    if raw == "none" {
        table.remove(last);
        return Ok(());
    }
    let parsed = parse_value(raw);
    table.insert(last.to_string(), parsed);
    Ok(())
}

fn parse_value(raw: &str) -> toml::Value {
    match raw {
        "inf" | "+inf" => return toml::Value::Float(f64::INFINITY),
        _ => {}
    }
    let doc = format!("v = {raw}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}

fn positive(key: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        input(format!("{key} = {v}: must be a positive finite number"))
    }
}

fn required<T: Copy>(key: &str, scene: Scene, v: Option<T>) -> Result<T> {
    v.ok_or_else(|| Error::Input(format!("{key} is missing: scene {} needs it", scene.name())))
}

/// Check every value against what is allowed and derive the dimensional parameters.
pub fn validate(file: CaseFile) -> Result<Case> {
    let scene = match file.scene.as_str() {
        "constricted_channel" => Scene::ConstrictedChannel,
        "constricted_capillary" => Scene::ConstrictedCapillary,
        "shear_box" => Scene::ShearBox,
        other => {
            return input(format!(
                "scene = {other:?}: allowed are \"constricted_channel\", \"constricted_capillary\", \"shear_box\""
            ))
        }
    };
    let (length, half_height, beta) = validate_geometry(scene, &file.geometry)?;
    let mesh_count = |key: &str, v: i64| -> Result<usize> {
        if (1..=100_000).contains(&v) {
            Ok(v as usize)
        } else {
            input(format!("{key} = {v}: must be an integer between 1 and 100000"))
        }
    };
    let fluid = validate_fluid(&file, scene, length, half_height)?;
    let solver = validate_solver(file.solver.as_ref())?;
    let output = validate_output(file.output.as_ref())?;
    let mut case = Case {
        file: file.clone(),
        scene,
        geometry: scene.geometry(),
        length,
        half_height,
        beta,
        nex: mesh_count("mesh.nex", file.mesh.nex)?,
        ney: mesh_count("mesh.ney", file.mesh.ney)?,
        grading: validate_grading(scene, &file.mesh)?,
        density: fluid.density,
        viscosity: fluid.viscosity,
        re: fluid.re,
        speed: fluid.speed,
        inertia: fluid.inertia,
        time: validate_time_axis(file.time.as_ref())?,
        capsule: None,
        start_rest: true,
        membrane_update: CouplingScheme::Explicit,
        time_scheme: TimeScheme::BackwardEuler,
        membrane_iterations: 1,
        max_steps: None,
        max_wall: None,
        end_after_passage: false,
        reuse_jacobian: solver.reuse_jacobian,
        refresh_after: solver.refresh_after,
        tolerance: solver.tolerance,
        step_tolerance: solver.step_tolerance,
        fields_every: output.0,
        checkpoint_every: output.1,
        progress_every: output.2,
        petsc_options: file.petsc.as_ref().map(|p| p.options.clone()).unwrap_or_default(),
        numerics: Numerics::default(),
        error_control: None,
    };
    if let Some(n) = &file.numerics {
        case.numerics = validate_numerics(n)?;
    }
    if let Some(c) = &file.capsule {
        case.capsule = Some(validate_capsule(&case, c)?);
    }
    let explicit_refresh = file.solver.as_ref().and_then(|s| s.refresh_after).is_some();
    if case.capsule.as_ref().is_some_and(|c| c.viscosity_ratio != 1.0) && !explicit_refresh {
        // the kept Jacobian holds the viscosity of an earlier configuration: its chord
        // iterations converge more slowly, and a refactorisation costs about nine of them
        case.refresh_after = VISCOSITY_RATIO_REFRESH_AFTER;
    }
    validate_time_policy(&mut case, file.time.as_ref())?;
    Ok(case)
}

/// The mesh grading of `[mesh]`: each ratio in [1, 1000] (1 = uniform), the band's half width
/// in (0, 0.5] L, and only in the channel and capillary, whose walls it grades toward.
fn validate_grading(scene: Scene, m: &schema::MeshSection) -> Result<Grading> {
    let d = Grading::UNIFORM;
    let ratio = |key: &str, v: Option<f64>| -> Result<f64> {
        match v {
            None => Ok(1.0),
            Some(r) if (1.0..=1000.0).contains(&r) => Ok(r),
            Some(r) => input(format!("{key} = {r}: a ratio of element sizes; allowed 1 (uniform) to 1000")),
        }
    };
    let grading = Grading {
        wall_ratio: ratio("mesh.wall_grading", m.wall_grading)?,
        throat_ratio: ratio("mesh.throat_refinement", m.throat_refinement)?,
        throat_width: match m.throat_width {
            None => d.throat_width,
            Some(w) if w > 0.0 && w <= 0.5 => w,
            Some(w) => return input(format!("mesh.throat_width = {w}: half width of the refined band in units of L; allowed (0, 0.5]")),
        },
    };
    if scene == Scene::ShearBox && (grading.is_graded() || m.throat_width.is_some()) {
        return input("mesh.wall_grading / mesh.throat_refinement / mesh.throat_width: scene shear_box has a uniform mesh; remove them");
    }
    if grading.wall_ratio > 1.0 && m.ney < 2 {
        return input(format!("mesh.wall_grading = {}: grades the rows, needs mesh.ney ≥ 2 (ney = {})", grading.wall_ratio, m.ney));
    }
    Ok(grading)
}

/// L, Hs and β (the shear box: L, L/2 and 1).
fn validate_geometry(scene: Scene, g: &schema::GeometrySection) -> Result<(f64, f64, f64)> {
    let length = positive("geometry.length", g.length)?;
    let (half_height, beta) = match scene {
        Scene::ShearBox => {
            if g.inlet_half_height.is_some() || g.beta.is_some() {
                return input(
                    "geometry.inlet_half_height / geometry.beta: not used by scene shear_box (the box is length × length); remove them",
                );
            }
            (length / 2.0, 1.0)
        }
        _ => {
            let hs = positive(
                "geometry.inlet_half_height",
                required("geometry.inlet_half_height", scene, g.inlet_half_height)?,
            )?;
            let beta = required("geometry.beta", scene, g.beta)?;
            if !(beta > 0.0 && beta <= 1.0) {
                return input(format!("geometry.beta = {beta}: must lie in (0, 1] (1 = straight)"));
            }
            (hs, beta)
        }
    };
    Ok((length, half_height, beta))
}

/// The fluid of a case: ρ, μ, Re and the speed scale it sets (or the reverse).
struct Fluid {
    density: f64,
    viscosity: f64,
    re: f64,
    speed: f64,
    inertia: bool,
}

fn validate_fluid(file: &CaseFile, scene: Scene, length: f64, half_height: f64) -> Result<Fluid> {
    let f = &file.fluid;
    let density = positive("fluid.density", f.density)?;
    let viscosity = positive("fluid.viscosity", f.viscosity)?;
    let capsule_radius_hint = match (&file.capsule, scene) {
        (Some(c), Scene::ShearBox) => c.radius,
        _ => None,
    };
    let shear_radius = capsule_radius_hint.unwrap_or(length / 16.0);
    // Speed scale per SPEC §4: V̄ from Re = ρ V̄ 2Hs / μ; shear: k from Re = ρ k a² / μ.
    let re_to_speed = |re: f64| match scene {
        Scene::ShearBox => re * viscosity / (density * shear_radius * shear_radius),
        _ => re * viscosity / (density * 2.0 * half_height),
    };
    let (re, speed) = match (f.re, f.mean_speed) {
        (Some(_), Some(_)) => return input("fluid.re and fluid.mean_speed: give one of them, not both"),
        (None, None) => return input("fluid.re is missing: give fluid.re or fluid.mean_speed"),
        (Some(re), None) => {
            if !(re.is_finite() && re >= 0.0) {
                return input(format!("fluid.re = {re}: must be a finite number ≥ 0"));
            }
            (re, re_to_speed(re))
        }
        (None, Some(v)) => {
            if !(v.is_finite() && v >= 0.0) {
                return input(format!("fluid.mean_speed = {v}: must be a finite number ≥ 0"));
            }
            let re = v / re_to_speed(1.0);
            (re, v)
        }
    };
    let inertia = f.inertia.unwrap_or(true);
    Ok(Fluid { density, viscosity, re, speed, inertia })
}

/// (Δt, t_end) of a transient case.
fn validate_time_axis(time: Option<&schema::TimeSection>) -> Result<Option<(f64, f64)>> {
    Ok(match time {
        None => None,
        Some(t) => {
            if !(t.dt.is_finite() && t.dt > 0.0) {
                return input(format!("time.dt = {}: must be a positive finite number of seconds", t.dt));
            }
            if !(t.t_end.is_finite() && t.t_end > 0.0) {
                return input(format!("time.t_end = {}: must be a positive finite number of seconds", t.t_end));
            }
            if t.t_end / t.dt > 1e8 {
                return input(format!(
                    "time.t_end / time.dt = {:.3e}: more than 1e8 steps; raise time.dt",
                    t.t_end / t.dt
                ));
            }
            Some((t.dt, t.t_end))
        }
    })
}

/// The solver policy with its defaults.
struct SolverPolicy {
    reuse_jacobian: bool,
    refresh_after: usize,
    tolerance: f64,
    step_tolerance: f64,
}

/// The default of `solver.refresh_after` with a capsule of λ ≠ 1 (the cheapest of 3, 5 and 8
/// on the coarse constricted channel at λ = 5, docs/performance.md).
pub const VISCOSITY_RATIO_REFRESH_AFTER: usize = 5;

fn validate_solver(s: Option<&schema::SolverSection>) -> Result<SolverPolicy> {
    let reuse_jacobian = s.as_ref().and_then(|s| s.reuse_jacobian).unwrap_or(true);
    let refresh_after = match s.as_ref().and_then(|s| s.refresh_after) {
        None => 3,
        Some(n) if (1..=1000).contains(&n) => n as usize,
        Some(n) => return input(format!("solver.refresh_after = {n}: must be an integer in 1..=1000")),
    };
    let tol = |key: &str, v: Option<f64>, default: f64| -> Result<f64> {
        match v {
            None => Ok(default),
            Some(t) if t.is_finite() && t > 0.0 && t < 1.0 => Ok(t),
            Some(t) => input(format!("{key} = {t}: must lie in (0, 1)")),
        }
    };
    let tolerance = tol("solver.tolerance", s.as_ref().and_then(|s| s.tolerance), 1e-10)?;
    let step_tolerance = tol("solver.step_tolerance", s.as_ref().and_then(|s| s.step_tolerance), 1e-6)?;
    Ok(SolverPolicy { reuse_jacobian, refresh_after, tolerance, step_tolerance })
}

/// (fields_every, checkpoint_every, progress_every).
fn validate_output(o: Option<&schema::OutputSection>) -> Result<(usize, usize, Option<usize>)> {
    let fields_every = match o.as_ref().and_then(|o| o.fields_every) {
        None => 100,
        Some(n) if n >= 1 => n as usize,
        Some(n) => return input(format!("output.fields_every = {n}: must be an integer ≥ 1")),
    };
    let checkpoint_every = match o.as_ref().and_then(|o| o.checkpoint_every) {
        None => 1000,
        Some(n) if n >= 0 => n as usize,
        Some(n) => return input(format!("output.checkpoint_every = {n}: must be an integer ≥ 0 (0 = no checkpoints)")),
    };
    let progress_every = match o.as_ref().and_then(|o| o.progress_every) {
        None => None,
        Some(n) if n >= 1 => Some(n as usize),
        Some(n) => return input(format!("output.progress_every = {n}: must be an integer ≥ 1")),
    };
    Ok((fields_every, checkpoint_every, progress_every))
}

/// The time-stepping policy of a transient case (start, membrane update, error control); a
/// capsule needs `[time]`.
fn validate_time_policy(case: &mut Case, time: Option<&schema::TimeSection>) -> Result<()> {
    case.start_rest = match time.and_then(|t| t.start.as_deref()) {
        None => case.capsule.is_none(),
        Some("rest") => true,
        Some("steady") => false,
        Some(other) => return input(format!("time.start = {other:?}: allowed are \"rest\" and \"steady\"")),
    };
    case.membrane_update = match time.and_then(|t| t.membrane_update.as_deref()) {
        Some("semi-implicit") => CouplingScheme::SemiImplicit,
        Some("implicit") => CouplingScheme::Implicit,
        None | Some("explicit") => CouplingScheme::Explicit,
        Some(other) => {
            return input(format!("time.membrane_update = {other:?}: allowed are \"explicit\", \"semi-implicit\" and \"implicit\""))
        }
    };
    case.time_scheme = match time.and_then(|t| t.scheme.as_deref()) {
        None | Some("backward_euler") => TimeScheme::BackwardEuler,
        Some("bdf2") => TimeScheme::Bdf2,
        Some(other) => return input(format!("time.scheme = {other:?}: allowed are \"backward_euler\" and \"bdf2\"")),
    };
    let stiff = case.capsule.as_ref().is_some_and(|c| c.shear_modulus > 0.0);
    if case.time_scheme == TimeScheme::Bdf2 && stiff && case.membrane_update != CouplingScheme::Implicit {
        return input(format!(
            "time.scheme = \"bdf2\" with time.membrane_update = {:?}: that update is first order in time; allowed with a capsule is time.membrane_update = \"implicit\"",
            case.membrane_update.name()
        ));
    }
    case.membrane_iterations = match time.and_then(|t| t.membrane_iterations) {
        None => 1,
        Some(k) if (1..=20).contains(&k) => k as usize,
        Some(k) => return input(format!("time.membrane_iterations = {k}: allowed are integers 1 to 20")),
    };
    case.max_steps = match time.and_then(|t| t.max_steps) {
        None => None,
        Some(k) if k >= 1 => Some(k as usize),
        Some(k) => return input(format!("time.max_steps = {k}: the step budget; allowed are integers ≥ 1")),
    };
    case.max_wall = match time.and_then(|t| t.max_wall) {
        None => None,
        Some(w) if w > 0.0 && w.is_finite() => Some(w),
        Some(w) => return input(format!("time.max_wall = {w}: the wall-time budget in seconds; allowed > 0, finite")),
    };
    case.end_after_passage = time.and_then(|t| t.end_after_passage).unwrap_or(false);
    if case.end_after_passage && case.scene == Scene::ShearBox {
        return input("time.end_after_passage = true: the shear box has no constriction to pass; allowed only in channel and capillary scenes");
    }
    if case.capsule.is_some() && case.time.is_none() {
        return input("[time] is missing: a capsule run is transient; give time.dt and time.t_end");
    }
    if let (Some(t), Some((dt, _))) = (time, case.time) {
        case.error_control = validate_error_control(t, dt, &case.numerics)?;
    }
    Ok(())
}

/// `time.tolerance`, `time.dt_max`, `time.max_displacement`.
fn validate_error_control(t: &schema::TimeSection, dt: f64, n: &Numerics) -> Result<Option<ErrorControl>> {
    let Some(tolerance) = t.tolerance else {
        if t.dt_max.is_some() || t.max_displacement.is_some() {
            return input("time.dt_max / time.max_displacement: only used with error control; give time.tolerance too");
        }
        return Ok(None);
    };
    if !(tolerance > 0.0 && tolerance < 1.0) {
        return input(format!("time.tolerance = {tolerance}: the local error of ΔP/ΔPc per step; allowed (0, 1)"));
    }
    let dt_max = t.dt_max.unwrap_or(64.0 * dt);
    if !(dt_max >= dt && dt_max.is_finite()) {
        return input(format!("time.dt_max = {dt_max}: must be finite and ≥ time.dt = {dt}"));
    }
    let max_displacement = t.max_displacement.unwrap_or(0.25);
    if !(max_displacement > 0.0 && max_displacement <= 4.0) {
        return input(format!("time.max_displacement = {max_displacement}: element sizes per step; allowed (0, 4]"));
    }
    Ok(Some(ErrorControl { tolerance, dt_max, max_displacement, grow_after: n.grow_after, dt_floor: n.error_dt_floor * dt }))
}

/// `[numerics]`: every knob within the range where it means something.
fn validate_numerics(n: &schema::NumericsSection) -> Result<Numerics> {
    let d = Numerics::default();
    let real = |key: &str, v: Option<f64>, default: f64, lo: f64, hi: f64| -> Result<f64> {
        match v {
            None => Ok(default),
            Some(x) if x > lo && x <= hi => Ok(x),
            Some(x) => input(format!("numerics.{key} = {x}: allowed ({lo}, {hi}]")),
        }
    };
    let count = |key: &str, v: Option<i64>, default: usize, lo: i64, hi: i64| -> Result<usize> {
        match v {
            None => Ok(default),
            Some(k) if (lo..=hi).contains(&k) => Ok(k as usize),
            Some(k) => input(format!("numerics.{key} = {k}: allowed integers {lo} to {hi}")),
        }
    };
    let split_fraction = real("split_fraction", n.split_fraction, d.split_fraction, 0.0, 4.0)?;
    let merge_fraction = real("merge_fraction", n.merge_fraction, d.merge_fraction, 0.0, 0.45)?;
    Ok(Numerics {
        split_fraction,
        merge_fraction,
        max_fold: count("max_fold", n.max_fold, d.max_fold, 2, 64)?,
        regrow_after: count("regrow_after", n.regrow_after, d.regrow_after, 1, 1_000_000)?,
        dt_min_fraction: real("dt_min_fraction", n.dt_min_fraction, d.dt_min_fraction, 0.0, 1.0)?,
        stability_factor: real("stability_factor", n.stability_factor, d.stability_factor, 0.0, 100.0)?,
        startup_tolerance: real("startup_tolerance", n.startup_tolerance, d.startup_tolerance, 0.0, 0.5)?,
        jump_band: real("jump_band", n.jump_band, d.jump_band, 0.0, 100.0)?,
        grow_after: count("grow_after", n.grow_after, d.grow_after, 2, 1_000_000)?,
        contact_fade: n.contact_fade.unwrap_or(d.contact_fade),
        seal_ratio: real("seal_ratio", n.seal_ratio, d.seal_ratio, 1.0, 1e6)?,
        seal_film: real("seal_film", n.seal_film, d.seal_film, 0.0, 10.0)?,
        error_dt_floor: real("error_dt_floor", n.error_dt_floor, d.error_dt_floor, 0.0, 1.0)?,
        semi_implicit_reach: real("semi_implicit_reach", n.semi_implicit_reach, d.semi_implicit_reach, 0.0, 1e6)?,
        reject_displacement: real("reject_displacement", n.reject_displacement, d.reject_displacement, 0.0, 1e6)?,
        viscosity_interface: match n.viscosity_interface {
            None => d.viscosity_interface,
            Some(w) if (0.0..=4.0).contains(&w) => w,
            Some(w) => return input(format!("numerics.viscosity_interface = {w}: half-width of the smoothed viscosity interface in element sizes; allowed 0 (sharp) ..= 4")),
        },
        implicit: ImplicitSettings {
            tolerance: real("implicit_tolerance", n.implicit_tolerance, d.implicit.tolerance, 0.0, 1.0)?,
            max_iterations: count("implicit_max_iterations", n.implicit_max_iterations, d.implicit.max_iterations, 1, 1000)?,
            krylov_rtol: real("implicit_krylov_rtol", n.implicit_krylov_rtol, d.implicit.krylov_rtol, 0.0, 1.0)?,
        },
    })
}

/// Checks that need the rank count: the mesh is split in x-slabs, at least one element
/// column per rank.
pub fn check_ranks(case: &Case, ranks: usize) -> Result<()> {
    if case.nex < ranks {
        return input(format!(
            "mesh.nex = {}: fewer element columns than MPI ranks ({ranks}); the mesh is split in x-slabs, allowed nex ≥ ranks",
            case.nex
        ));
    }
    Ok(())
}

/// The speed U of Ca_s = μ U / Gs: the mean speed V̄ in the channel and capillary, k a in the
/// shear box (the shear capillary number μ k a / Gs; with Γ = μ k a / (E h) of section 5.1,
/// Ca_s = 2 (1 + ν) Γ).
fn capillary_speed(case: &Case, radius: f64) -> f64 {
    if case.scene == Scene::ShearBox { case.speed * radius } else { case.speed }
}

/// Gs (N/m) from exactly one of `capsule.ca_s`, `capsule.gamma` (shear box),
/// `capsule.shear_modulus`.
fn validate_stiffness(case: &Case, c: &schema::CapsuleSection, radius: f64, poisson: f64) -> Result<f64> {
    let shear = case.scene == Scene::ShearBox;
    let v = case.velocity_scale();
    let mu = case.viscosity;
    let given = [c.ca_s.is_some(), c.gamma.is_some(), c.shear_modulus.is_some()]
        .iter()
        .filter(|b| **b)
        .count();
    if given != 1 {
        return input("capsule stiffness: give exactly one of capsule.ca_s, capsule.gamma, capsule.shear_modulus");
    }
    if let Some(ca) = c.ca_s {
        if ca.is_nan() || ca <= 0.0 {
            return input(format!("capsule.ca_s = {ca}: must be > 0 (inf for a zero-stiffness tracer)"));
        }
        if v == 0.0 {
            return input("capsule.ca_s: undefined without flow (mean speed 0); give capsule.shear_modulus");
        }
        Ok(if ca.is_infinite() { 0.0 } else { mu * capillary_speed(case, radius) / ca })
    } else if let Some(gamma) = c.gamma {
        if !shear {
            return input("capsule.gamma: only the shear_box scene takes Γ; use capsule.ca_s");
        }
        let gamma = positive("capsule.gamma", gamma)?;
        // Γ = μ k a / (E h), Gs = E h / (2(1+ν)).
        let eh = mu * case.speed * radius / gamma;
        Ok(eh / (2.0 * (1.0 + poisson)))
    } else {
        positive("capsule.shear_modulus", c.shear_modulus.unwrap_or(0.0))
    }
}

/// The capsule centre, and the capsule inside the box or the wall.
fn validate_center(case: &Case, c: &schema::CapsuleSection, radius: f64) -> Result<[f64; 2]> {
    let shear = case.scene == Scene::ShearBox;
    let center = if shear {
        [
            c.center_x.unwrap_or(case.length / 2.0),
            c.center_y.unwrap_or(0.0),
        ]
    } else {
        if c.center_y.is_some_and(|y| y != 0.0) {
            return input("capsule.center_y: channel and capillary capsules sit on the symmetry line (0)");
        }
        [required("capsule.center_x", case.scene, c.center_x)?, 0.0]
    };
    let [cx, cy] = center;
    if shear {
        let half = case.length / 2.0;
        if cx - radius <= 0.0 || cx + radius >= case.length || (cy.abs() + radius) >= half {
            return input(format!(
                "capsule.radius = {radius:.4e} m at centre ({cx:.4e}, {cy:.4e}): the capsule does not fit in the box of side {:.4e} m",
                case.length
            ));
        }
    } else {
        if cx - radius <= 0.0 {
            return input(format!(
                "capsule.center_x = {cx:.4e} m: the capsule (radius {radius:.4e} m) overlaps the inlet; need center_x > radius"
            ));
        }
        if cx + radius >= case.length {
            return input(format!(
                "capsule.center_x = {cx:.4e} m: the capsule (radius {radius:.4e} m) overlaps the outlet"
            ));
        }
        // The circle must stay inside the wall H(x) with a gap of a few percent.
        let n = 400;
        for k in 0..=n {
            let x = cx - radius + 2.0 * radius * k as f64 / n as f64;
            let y = (radius * radius - (x - cx) * (x - cx)).max(0.0).sqrt();
            if y >= 0.98 * case.wall(x) {
                return input(format!(
                    "capsule.radius_ratio = {:.4}: a capsule of radius {radius:.4e} m at center_x = {cx:.4e} m overlaps the wall (H = {:.4e} m at x = {x:.4e} m)",
                    radius / case.throat_half_height(),
                    case.wall(x)
                ));
            }
        }
    }
    Ok(center)
}

/// `capsule.law`: hooke (the default), skalak or neo_hookean.
fn validate_law(name: Option<&str>) -> Result<Law> {
    match name.unwrap_or("hooke") {
        "hooke" => Ok(Law::Hooke),
        "skalak" => Ok(Law::Skalak),
        "neo_hookean" => Ok(Law::NeoHookean),
        other => input(format!("capsule.law = {other:?}: allowed are \"hooke\", \"skalak\", \"neo_hookean\"")),
    }
}

/// `capsule.wall_contact`: the wall repulsion's range in radial elements, 0 (off, the default)
/// to 1; channel and capillary scenes only.
fn validate_wall_contact(value: Option<f64>, shear: bool) -> Result<f64> {
    match value {
        None => Ok(0.0),
        Some(v) if shear && v != 0.0 => input(format!(
            "capsule.wall_contact = {v}: the wall repulsion is for the channel and capillary scenes, not shear_box (allowed: 0)"
        )),
        Some(v) if (0.0..=1.0).contains(&v) => Ok(v),
        Some(v) => input(format!(
            "capsule.wall_contact = {v}: the range of the wall repulsion as a fraction of the radial element size; allowed 0 (off) ..= 1"
        )),
    }
}

fn validate_capsule(case: &Case, c: &schema::CapsuleSection) -> Result<CapsuleParams> {
    let shear = case.scene == Scene::ShearBox;
    let radius = if shear {
        if c.radius_ratio.is_some() {
            return input("capsule.radius_ratio: not used by scene shear_box (give capsule.radius, default L/16)");
        }
        positive("capsule.radius", c.radius.unwrap_or(case.length / 16.0))?
    } else {
        if c.radius.is_some() {
            return input("capsule.radius: channel and capillary scenes take capsule.radius_ratio (ā = a/H0)");
        }
        let ratio = positive(
            "capsule.radius_ratio",
            required("capsule.radius_ratio", case.scene, c.radius_ratio)?,
        )?;
        ratio * case.throat_half_height()
    };
    let preinflation = c.preinflation.unwrap_or(0.0);
    if !(preinflation.is_finite() && (0.0..1.0).contains(&preinflation)) {
        return input(format!("capsule.preinflation = {preinflation}: must lie in [0, 1)"));
    }
    let law = validate_law(c.law.as_deref())?;
    let poisson = c.poisson.unwrap_or(0.5 - 1e-3);
    if !(poisson.is_finite() && (0.0..0.5).contains(&poisson)) {
        return input(format!("capsule.poisson = {poisson}: must lie in [0, 0.5)"));
    }
    let thickness = positive("capsule.thickness", c.thickness.unwrap_or(1e-5))?;
    let shear_modulus = validate_stiffness(case, c, radius, poisson)?;
    let ca_s = if shear_modulus == 0.0 { f64::INFINITY } else { case.viscosity * capillary_speed(case, radius) / shear_modulus };
    let points = match c.points {
        None => None,
        Some(n) if (16..=100_000).contains(&n) => Some(n as usize),
        Some(n) => return input(format!("capsule.points = {n}: too few or too many; allowed 16..=100000")),
    };
    let wall_contact = validate_wall_contact(c.wall_contact, shear)?;
    let bending = match c.bending {
        None => 0.0,
        Some(v) if (0.0..=1.0).contains(&v) => v,
        Some(v) => {
            return input(format!(
                "capsule.bending = {v}: the bending modulus k_b/(Gs a²); allowed 0 (none) ..= 1"
            ))
        }
    };
    let viscosity_ratio = match c.viscosity_ratio {
        None => 1.0,
        Some(v) if (0.01..=100.0).contains(&v) => v,
        Some(v) => {
            return input(format!(
                "capsule.viscosity_ratio = {v}: λ = μ_in/μ_out, the inner over the outer viscosity; allowed 0.01 ..= 100"
            ))
        }
    };
    let center = validate_center(case, c, radius)?;
    let rule = default_points(case, radius, center);
    let points = points.unwrap_or(rule);
    Ok(CapsuleParams {
        radius,
        preinflation,
        shear_modulus,
        ca_s,
        law,
        poisson,
        thickness,
        center,
        points,
        volume_correction: c.volume_correction.unwrap_or(true),
        wall_contact,
        tension_field: c.tension_field.unwrap_or(false),
        bending,
        viscosity_ratio,
    })
}

/// The default number of membrane points: the membrane's length (the half circle of the
/// channel and capillary, the whole circle of the shear box) over `numerics.split_fraction`
/// × h, h the smaller side of the element at the capsule centre — the spacing the remeshing
/// keeps the membrane at, at least 16.
pub fn default_points(case: &Case, radius: f64, center: [f64; 2]) -> usize {
    let h = element_size(case, center[0]);
    let (length, ends) = match case.scene {
        Scene::ShearBox => (2.0 * std::f64::consts::PI * radius, 0.0),
        _ => (std::f64::consts::PI * radius, 1.0),
    };
    ((length / (case.numerics.split_fraction * h)).ceil() + ends).max(16.0) as usize
}

/// The smaller side of the element at x on the symmetry line (m).
fn element_size(case: &Case, x: f64) -> f64 {
    case.element_length(x).min(case.axis_element_height(x))
}

/// The capillary number at and below which a capsule counts as stiff for [`warnings`]: the
/// stiff end of the thesis's tables (0.005, 0.01) where the membrane's point density and the
/// membrane update decide whether a run survives.
const STIFF_CA_S: f64 = 0.01;

/// Warnings a valid case deserves:
/// - a stiff capsule (Ca_s ≤ [`STIFF_CA_S`]) whose membrane points are more than 1.5× denser than
///   [`default_points`] (the straight capillary at 174×20, Skalak Ca_s = 0.005: 160 points,
///   1.8× the rule, cross themselves at t = 0.012 s at Re = 1; 60 points, remeshed to 119, run
///   through);
/// - a stiff capsule in the constricted capillary with the linearised semi-implicit update (one
///   iteration): the membrane stretched through the throat outgrows its linearisation (Table
///   5.3 at Ca_s = 0.005, 10×87: 0 of 6 Skalak points passed the throat with one iteration, 6 of
///   6 with three, and 5 of 6 end normally with five; docs/performance.md, "Stiff capsules").
pub fn warnings(case: &Case) -> Vec<String> {
    let Some(c) = &case.capsule else { return Vec::new() };
    let mut out = Vec::new();
    let rule = default_points(case, c.radius, c.center);
    let stiff = c.ca_s <= STIFF_CA_S;
    if stiff && c.points as f64 > 1.5 * rule as f64 {
        out.push(format!(
            "capsule.points = {}: a stiff capsule (Ca_s = {}) with {:.1}× the points of the default rule ({rule}: a spacing of {} element sizes); dense stiff membranes cross themselves or leave the fluid at the throat: leave capsule.points out or give about {rule}",
            c.points,
            c.ca_s,
            c.points as f64 / rule as f64,
            case.numerics.split_fraction
        ));
    }
    if stiff && case.scene == Scene::ConstrictedCapillary && case.membrane_semi_implicit() && case.membrane_iterations == 1 {
        out.push(format!(
            "time.membrane_iterations = 1: a stiff capsule (Ca_s = {}) in the constricted capillary outgrows the linearised semi-implicit update in the throat (the membrane crosses itself or leaves the fluid there): give time.membrane_update = \"implicit\" (Δt bounded by accuracy only), or time.membrane_iterations = 5",
            c.ca_s
        ));
    }
    out
}

/// Check that `dir` exists or can be created, and is writable.
pub fn prepare_output_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| {
        Error::Input(format!("--out {}: cannot create the output directory: {e}", dir.display()))
    })?;
    let probe = dir.join(".capflow_write_test");
    std::fs::write(&probe, b"ok").map_err(|e| {
        Error::Input(format!("--out {}: the output directory is not writable: {e}", dir.display()))
    })?;
    let _ = std::fs::remove_file(probe);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHANNEL: &str = r#"
scene = "constricted_channel"
[geometry]
length = 4.5e-3
inlet_half_height = 0.5e-3
beta = 0.43
[mesh]
nex = 243
ney = 27
[fluid]
density = 1000.0
viscosity = 1.0e-3
re = 1.0
"#;

    #[test]
    fn reynolds_number_sets_the_mean_speed() {
        let c = from_str(CHANNEL, "t", &[]).unwrap();
        // Re = ρ V̄ 2Hs / μ = 1 → V̄ = 1e-3 m/s.
        assert!((c.speed - 1e-3).abs() < 1e-15);
        assert!((c.throat_half_height() - 0.215e-3).abs() < 1e-15);
        assert!((c.wall(0.0) - 0.5e-3).abs() < 1e-15);
        assert!((c.wall(2.25e-3) - 0.215e-3).abs() < 1e-15);
    }

    #[test]
    fn set_overrides_and_removes() {
        let c = from_str(CHANNEL, "t", &["mesh.nex=486".into(), "time.dt=5e-5".into(), "time.t_end=1e-3".into()]).unwrap();
        assert_eq!(c.nex, 486);
        assert_eq!(c.time, Some((5e-5, 1e-3)));
        assert_eq!(c.steps(), 20);
        let c = from_str(CHANNEL, "t", &["capsule=none".into()]).unwrap();
        assert!(c.capsule.is_none());
    }

    #[test]
    fn bad_values_name_the_key() {
        let cases = [
            ("geometry.beta=1.5", "geometry.beta"),
            ("geometry.beta=0", "geometry.beta"),
            ("mesh.nex=0", "mesh.nex"),
            ("fluid.viscosity=-1", "fluid.viscosity"),
            ("geometry.length=0", "geometry.length"),
            ("mesh.foo=3", "foo"),
        ];
        for (set, key) in cases {
            let e = from_str(CHANNEL, "t", &[set.to_string()]).unwrap_err();
            assert_eq!(e.exit_code(), 2);
            assert!(e.to_string().contains(key), "{set}: {e}");
        }
    }

    /// The shear box's Ca_s is the shear capillary number μ k a / Gs: dimensionless, Ca_s =
    /// 2 (1 + ν) Γ gives the Gs of Γ, and the case reports the Ca_s it was given.
    #[test]
    fn shear_box_capillary_number_is_mu_k_a_over_gs() {
        let box_case = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/cases/shear_flow_coarse.toml")).unwrap();
        let by_gamma = from_str(&box_case, "t", &[]).unwrap();
        let (gamma, nu) = (0.0125, 0.0);
        let sets = ["capsule.gamma=none".to_string(), format!("capsule.ca_s={}", 2.0 * (1.0 + nu) * gamma)];
        let by_ca = from_str(&box_case, "t", &sets).unwrap();
        let (g, c) = (by_gamma.capsule.as_ref().unwrap(), by_ca.capsule.as_ref().unwrap());
        assert!((c.shear_modulus / g.shear_modulus - 1.0).abs() < 1e-12, "{} against {}", c.shear_modulus, g.shear_modulus);
        assert!((g.ca_s - 0.025).abs() < 1e-12 && (c.ca_s - 0.025).abs() < 1e-12, "{} {}", g.ca_s, c.ca_s);
        let mu_k_a = by_ca.viscosity * by_ca.speed * c.radius;
        assert!((mu_k_a / c.shear_modulus - 0.025).abs() < 1e-12);
    }
}
