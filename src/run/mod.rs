//! One run from a validated case, in phases: set-up, the single-phase reference (ΔPc), the
//! steady output or the transient phase, the summary. The outputs are `summary.json`,
//! `series.csv`, `fields.h5`/`fields.xdmf` and `case.toml` (SPEC §5).
//!
//! - [`reference`]: the single-phase steady solve and the start-up reference;
//! - [`transient`]: the time loop with its [`observers`] (series, fields, checkpoints,
//!   progress) and the [`tracker`] of running quantities;
//! - [`capsule`], [`checkpoint`], [`post_capsule`], [`exact`]: the pieces they use.

pub mod capsule;
pub mod checkpoint;
pub mod exact;
pub mod observers;
pub mod post_capsule;
pub mod reference;
pub mod tracker;
pub mod transient;

pub use capsule::build_capsule;

use crate::case::{self, Case, Scene};
use crate::error::{Error, Result};
use crate::fem::geometry::Geometry;
use crate::fem::kernels::FluidParams;
use crate::flow::{BoundaryConditions, FlowSolver, SolverOptions, StepReport};
use crate::mesh::{DofLayout, StructuredMesh};
use crate::output::{Checkpoint, SeriesRow, Summary};
use crate::petsc::Petsc;
use crate::stepper::PhaseTimes;
use std::path::Path;
use std::time::Instant;

/// The mesh of a scene.
pub fn build_mesh(case: &Case) -> StructuredMesh {
    match case.scene {
        Scene::ShearBox => StructuredMesh::shear_box(case.length, case.nex, case.ney),
        _ => StructuredMesh::graded_channel(case.length, case.nex, case.ney, &case.grading, |x| case.wall(x)),
    }
}

/// Fluid parameters of a case.
pub fn fluid_params(case: &Case) -> FluidParams {
    FluidParams { density: case.density, viscosity: case.viscosity, inertia: case.inertia && case.re > 0.0 }
}

/// Everything a run sets up: mesh, conditions, layout and solver.
pub struct Setup {
    pub mesh: StructuredMesh,
    pub bc: BoundaryConditions,
    pub solver: FlowSolver,
    pub setup_s: f64,
}

/// Build the mesh, boundary conditions, dof layout and solver of a case.
pub fn setup(petsc: &Petsc, case: &Case) -> Result<Setup> {
    let t = Instant::now();
    case::check_ranks(case, petsc.size())?;
    let mesh = build_mesh(case);
    let bc = BoundaryConditions::for_scene(case.boundary(), &mesh);
    let layout = DofLayout::new(&mesh, petsc.size(), petsc.rank());
    let opts = SolverOptions {
        tolerance: case.tolerance,
        step_tolerance: case.step_tolerance,
        reuse_jacobian: case.reuse_jacobian,
        refresh_after: case.refresh_after,
        scheme: case.time_scheme,
    };
    let solver = FlowSolver::new(petsc, &mesh, layout, case.geometry, fluid_params(case), &bc, None, opts)?;
    Ok(Setup { mesh, bc, solver, setup_s: t.elapsed().as_secs_f64() })
}

/// Initial or restored state of a run.
pub enum Start<'a> {
    /// A fresh run.
    Fresh,
    /// Continue from a checkpoint written by an earlier run of the same case.
    Restart(&'a Checkpoint),
}

/// Run a case into `out`. Returns the summary; on a solver failure everything computed up to
/// the last good step is written (with `"converged": false`) and the error is returned.
pub fn run_case(petsc: &Petsc, case: &Case, out: &Path, start: Start) -> Result<Summary> {
    let t_run = Instant::now();
    let ckpt = match start {
        Start::Restart(c) => Some(c),
        Start::Fresh => None,
    };
    if ckpt.is_some() && case.time.is_none() {
        return Err(Error::Input("--restart: a steady case has no checkpoint to continue from".into()));
    }
    let mut s = {
        let _stage = crate::petsc::log::stage("capflow: set-up");
        setup(petsc, case)?
    };
    announce(petsc, case, &s, out)?;
    let mut outputs = transient::Outputs::open(petsc, case, out, &s, ckpt)?;
    let mut summary = match ckpt {
        Some(c) => restored_summary(petsc, &s, c)?,
        None => new_summary(case, &s),
    };
    summary.numerics = serde_json::to_value(case.numerics).ok();
    let outcome = match ckpt {
        Some(_) => Ok(None),
        None => {
            let _stage = crate::petsc::log::stage("capflow: single-phase reference");
            reference::single_phase(petsc, case, &mut s, &mut summary).map(Some)
        }
    };
    let outcome = match (outcome, case.time) {
        (Err(e), _) => Err(e),
        (Ok(steady), None) => steady_output(petsc, &mut outputs, &mut s, &summary, steady),
        (Ok(_), Some(_)) => transient::run(petsc, case, out, &mut s, &mut summary, ckpt, &mut outputs),
    };
    summarise(petsc, out, &s, &mut summary, t_run, outcome)
}

/// Write `case.toml` and print what is being run.
fn announce(petsc: &Petsc, case: &Case, s: &Setup, out: &Path) -> Result<()> {
    if petsc.rank() != 0 {
        return Ok(());
    }
    for w in case::warnings(case) {
        eprintln!("warning: {w}");
    }
    let text = toml::to_string(&case.file).map_err(|e| Error::Solve(format!("case.toml: {e}")))?;
    std::fs::write(out.join("case.toml"), text)
        .map_err(|e| Error::Input(format!("--out {}: cannot write case.toml: {e}", out.display())))?;
    let capsule = match &case.capsule {
        Some(c) => format!(", capsule a = {:.4e} m, Ca_s = {}, α = {}", c.radius, c.ca_s, c.preinflation),
        None => String::new(),
    };
    let g = &case.grading;
    let grading = if g.is_graded() {
        format!(" (rows graded {} to the wall, columns {}× denser at the throat over ±{} L)", g.wall_ratio, g.throat_ratio, g.throat_width)
    } else {
        String::new()
    };
    println!(
        "capflow: {} ({}), {}×{} elements{grading}, {} dofs on {} rank(s), Re = {:.4}, V = {:.4e} m/s{capsule}",
        case.scene.name(),
        if case.geometry == Geometry::Planar { "planar" } else { "axisymmetric" },
        case.nex,
        case.ney,
        s.solver.problem().layout.n_global(),
        petsc.size(),
        case.re,
        case.velocity_scale(),
    );
    Ok(())
}

/// The summary keys known before anything is solved.
fn new_summary(case: &Case, s: &Setup) -> Summary {
    let layout = &s.solver.problem().layout;
    let channel = case.scene != Scene::ShearBox;
    Summary {
        scene: case.scene.name().into(),
        ranks: layout.owned_counts().len(),
        ndofs: layout.n_global(),
        ndofs_per_rank: layout.owned_counts(),
        nex: case.nex,
        ney: case.ney,
        wall_grading: channel.then_some(case.grading.wall_ratio),
        throat_refinement: channel.then_some(case.grading.throat_ratio),
        throat_width: channel.then_some(case.grading.throat_width),
        wall_element_throat: channel.then(|| case.wall_element_height(0.5 * case.length)),
        re: case.re,
        mean_speed: case.speed,
        ..Default::default()
    }
}

/// The summary of the run a checkpoint continues, on this run's ranks.
fn restored_summary(petsc: &Petsc, s: &Setup, c: &Checkpoint) -> Result<Summary> {
    let mut summary: Summary = checkpoint::meta(c, "summary")?;
    summary.ranks = petsc.size();
    summary.ndofs_per_rank = s.solver.problem().layout.owned_counts();
    if petsc.rank() == 0 {
        let t = c.meta["t"].as_f64().unwrap_or(0.0);
        println!("restart from step {}, t = {t:e} s (ΔPc = {:.6e} Pa from the checkpoint)", c.meta["step"], summary.dp_c.unwrap_or(0.0));
    }
    Ok(summary)
}

/// A steady case: one series row (ΔPc) and one snapshot.
fn steady_output(petsc: &Petsc, outputs: &mut transient::Outputs, s: &mut Setup, summary: &Summary, rep: Option<StepReport>) -> Result<()> {
    let Some(rep) = rep else { return Ok(()) };
    let dp_c = summary.dp_c.unwrap_or(0.0);
    let row = SeriesRow {
        dp: dp_c,
        dp_over_dpc: 1.0,
        p_out: reference_outlet_pressure(petsc, s)?,
        newton_its: rep.newton_its as f64,
        ksp_its: rep.ksp_its as f64,
        solve_s: rep.wall_s,
        ..Default::default()
    };
    outputs.series.write(&row)?;
    outputs.fields.write(&s.solver, None, 0.0)
}

/// The measured mean outlet pressure of the current state. Collective.
fn reference_outlet_pressure(petsc: &Petsc, s: &mut Setup) -> Result<f64> {
    let field = s.solver.snes.problem_mut().local_field(&s.solver.x)?;
    Ok(crate::flow::post::section_pressure(petsc.world(), s.solver.problem(), &s.mesh, &s.bc.outlet, &field))
}

/// Finish the summary (costs, convergence, f of a steady case) and write it, whatever the
/// outcome; a failure is returned after the summary is on disk.
fn summarise(petsc: &Petsc, out: &Path, s: &Setup, summary: &mut Summary, t_run: Instant, outcome: Result<()>) -> Result<Summary> {
    if summary.steps.is_none() && outcome.is_ok() {
        summary.steps = Some(0);
        summary.dp_max = summary.dp_c;
        let defined = summary.scene != Scene::ShearBox.name() && summary.dp_c.is_some_and(|d| d > 0.0);
        summary.mobility_f = defined.then_some(1.0);
    }
    summary.converged = outcome.is_ok();
    if let Err(e) = &outcome {
        summary.failure.get_or_insert_with(|| e.to_string());
        if summary.failure_kind.is_none() {
            summary.failure_kind = e.kind_name().map(String::from);
        }
    }
    let st = &s.solver.problem().stats;
    summary.jacobian_assemblies = Some(st.jacobians);
    summary.residual_assemblies = Some(st.residuals);
    summary.linear_solves = Some(s.solver.linear_solves);
    summary.setup_s = Some(s.setup_s);
    summary.wall_s = t_run.elapsed().as_secs_f64();
    if petsc.rank() == 0 {
        println!(
            "assemblies: {} Jacobian ({:.2} s), {} residual ({:.2} s); {} linear solves",
            st.jacobians, st.jacobian_s, st.residuals, st.residual_s, s.solver.linear_solves
        );
        summary.write(&out.join("summary.json"))?;
        println!("output in {}", out.display());
    }
    outcome.map(|_| summary.clone())
}

/// The per-step cost of each phase into the summary, and its report line.
pub fn phase_costs(summary: &mut Summary, solver: &FlowSolver, times: &PhaseTimes) {
    let n = times.steps.max(1) as f64;
    summary.fluid_s_per_step = Some(times.fluid_s / n);
    summary.coupling_s_per_step = Some(times.coupling_s / n);
    summary.membrane_s_per_step = Some(times.membrane_s / n);
    summary.output_s_per_step = Some(times.output_s / n);
    if solver.problem().layout.rank == 0 {
        println!("{}", times.report());
    }
}

/// Maximum nodal speed of the state (the spurious speed of a static capsule). Collective.
pub fn max_speed(petsc: &Petsc, solver: &FlowSolver) -> Result<f64> {
    let layout = &solver.problem().layout;
    let (c0, c1) = layout.node_cols[layout.rank];
    let nv = 2 * (c1 - c0) * (2 * layout.ney + 1);
    let m = solver.x.read(|xa| xa[..nv].chunks(2).map(|u| u[0].hypot(u[1])).fold(0.0, f64::max))?;
    Ok(crate::petsc::reduce_max(petsc.world(), &[m])[0])
}

/// The (L_x, L_r, x_cg, t) rows of an earlier run's `series.csv` up to `through_step` (a
/// restart's shape history; empty where the file cannot be read).
pub fn read_shape_history(path: &Path, through_step: u64) -> impl Iterator<Item = [f64; 4]> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name);
    let cols = [col("l_x"), col("l_r"), col("x_cg"), col("t"), col("step")];
    let rows: Vec<[f64; 4]> = match cols {
        [Some(a), Some(b), Some(c), Some(d), Some(k)] => lines
            .filter_map(|l| {
                let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
                (v.len() == header.len() && v[k] <= through_step as f64 && v[k] > 0.0).then(|| [v[a], v[b], v[c], v[d]])
            })
            .collect(),
        _ => Vec::new(),
    };
    rows.into_iter()
}
