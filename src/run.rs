//! One run from a validated case: set-up, the single-phase ΔPc, the steady solve or the time
//! loop, output (`summary.json`, `series.csv`, `fields.h5`/`fields.xdmf`, `case.toml`).

use crate::case::{Case, Scene};
use crate::error::{Error, Result};
use crate::fem::geometry::Geometry;
use crate::fem::kernels::FluidParams;
use crate::flow::post::{self, ExactSolution, NodalFields};
use crate::flow::{BoundaryConditions, FlowSolver, SolverOptions};
use crate::mesh::{DofLayout, StructuredMesh};
use crate::output::{write_json_atomic, FieldMesh, FieldWriter, SeriesWriter};
use crate::petsc::Petsc;
use crate::stepper::{self, CapsuleStage, PhaseTimes};
use crate::membrane::laws::{prestress_axisymmetric, prestress_planar, LawParams};
use crate::membrane::bending::{sphere_pressure, Bending};
use crate::membrane::contact::WallContact;
use crate::membrane::metrics::{min_wall_gap, Measure};
use crate::membrane::{Membrane, Topology};
use crate::output::{Checkpoint, Polyline};
use serde_json::{json, Map, Value};
use std::path::Path;
use std::time::Instant;

/// Columns of `series.csv` (SPEC §5).
pub const SERIES_COLUMNS: [&str; NCOL] = [
    "step", "t", "dt", "dp", "dp_over_dpc", "x_cg", "u_cg", "area_or_volume", "volume_change", "h_min", "d_xy",
    "theta", "newton_its", "ksp_its", "wall_s", "t1_max", "t1_min", "volume_shift", "membrane_points", "l_x", "l_r",
    "x_front", "x_rear", "t1_oscillation",
];
const NCOL: usize = 24;

/// The mesh of a scene.
pub fn build_mesh(case: &Case) -> StructuredMesh {
    match case.scene {
        Scene::ShearBox => StructuredMesh::shear_box(case.length, case.nex, case.ney),
        _ => StructuredMesh::channel(case.length, case.nex, case.ney, |x| case.wall(x)),
    }
}

/// Fluid parameters of a case.
pub fn fluid_params(case: &Case) -> FluidParams {
    FluidParams { density: case.density, viscosity: case.viscosity, inertia: case.inertia && case.re > 0.0 }
}

/// The known exact solutions: Poiseuille in the straight channel and pipe, linear shear.
pub enum Exact {
    /// u = u_max (1 − (y/H)²), p = G (L − x).
    Poiseuille { u_max: f64, h: f64, g: f64, length: f64 },
    /// u = k y, p = 0.
    LinearShear { k: f64 },
}

impl Exact {
    pub fn for_case(case: &Case) -> Option<Exact> {
        if case.capsule.is_some() {
            return None;
        }
        let (mu, v, h) = (case.viscosity, case.speed, case.half_height);
        match case.scene {
            Scene::ConstrictedChannel if case.beta == 1.0 => {
                Some(Exact::Poiseuille { u_max: 1.5 * v, h, g: 3.0 * mu * v / (h * h), length: case.length })
            }
            Scene::ConstrictedCapillary if case.beta == 1.0 => {
                Some(Exact::Poiseuille { u_max: 2.0 * v, h, g: 8.0 * mu * v / (h * h), length: case.length })
            }
            Scene::ShearBox => Some(Exact::LinearShear { k: case.speed }),
            _ => None,
        }
    }
}

impl ExactSolution for Exact {
    fn velocity(&self, x: [f64; 2]) -> [f64; 2] {
        match *self {
            Exact::Poiseuille { u_max, h, .. } => [u_max * (1.0 - (x[1] / h).powi(2)), 0.0],
            Exact::LinearShear { k } => [k * x[1], 0.0],
        }
    }
    fn velocity_grad(&self, x: [f64; 2]) -> [[f64; 2]; 2] {
        match *self {
            Exact::Poiseuille { u_max, h, .. } => [[0.0, -2.0 * u_max * x[1] / (h * h)], [0.0, 0.0]],
            Exact::LinearShear { k } => [[0.0, k], [0.0, 0.0]],
        }
    }
    fn pressure(&self, x: [f64; 2]) -> f64 {
        match *self {
            Exact::Poiseuille { g, length, .. } => g * (length - x[0]),
            Exact::LinearShear { .. } => 0.0,
        }
    }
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
    if case.nex < petsc.size() {
        return Err(Error::Input(format!(
            "mesh.nex = {}: fewer element columns than MPI ranks ({}); the mesh is split in x-slabs",
            case.nex,
            petsc.size()
        )));
    }
    let mesh = build_mesh(case);
    let bc = BoundaryConditions::for_case(case, &mesh);
    let layout = DofLayout::new(&mesh, petsc.size(), petsc.rank());
    let opts = SolverOptions {
        tolerance: case.tolerance,
        step_tolerance: case.step_tolerance,
        reuse_jacobian: case.reuse_jacobian,
        refresh_after: case.refresh_after,
    };
    let solver = FlowSolver::new(petsc, &mesh, layout, case.geometry, fluid_params(case), &bc, None, opts)?;
    Ok(Setup { mesh, bc, solver, setup_s: t.elapsed().as_secs_f64() })
}

/// ΔP = p_in − p_out of the current state (p_out = 0).
fn delta_p(petsc: &Petsc, s: &mut Setup) -> Result<f64> {
    let Setup { mesh, bc, solver, .. } = s;
    let x = &solver.x;
    let p = solver.snes.problem_mut();
    Ok(post::inlet_pressure(petsc.world(), p, mesh, &bc.inlet, x)?)
}

/// Snapshot writer on rank 0 (None elsewhere).
struct Fields {
    writer: Option<FieldWriter>,
}

impl Fields {
    /// A new `fields.h5`, or (`resume_at` = Some(t)) the existing one with the snapshots
    /// after t removed.
    fn create(petsc: &Petsc, out: &Path, mesh: &StructuredMesh, resume_at: Option<f64>) -> Result<Fields> {
        if petsc.rank() != 0 {
            return Ok(Fields { writer: None });
        }
        let fm = FieldMesh { nodes: mesh.nodes.clone(), cells: mesh.sub_quads() };
        let w = match resume_at {
            None => FieldWriter::create(out, &fm)?,
            Some(t) => FieldWriter::resume(out, &fm, t)?,
        };
        Ok(Fields { writer: Some(w) })
    }

    /// Gather the state to rank 0 and append a snapshot with the membrane (T1 on it). Collective.
    fn write(&mut self, mesh: &StructuredMesh, solver: &FlowSolver, capsule: Option<&CapsuleStage>, t: f64) -> Result<()> {
        let global = solver.x.gather_to_zero()?;
        if let (Some(w), Some(x)) = (self.writer.as_mut(), global) {
            let f = NodalFields::from_global(mesh, &solver.problem().layout, &x);
            let (pts, t1, t2) = match capsule {
                Some(c) => (
                    c.membrane.points.clone(),
                    point_values(&c.membrane, &c.t1()),
                    point_values(&c.membrane, &c.t2()),
                ),
                None => (Vec::new(), Vec::new(), Vec::new()),
            };
            let poly = capsule.map(|c| Polyline {
                points: &pts,
                closed: c.membrane.topology == Topology::Closed,
                point_data: vec![("T1", &t1[..]), ("T2", &t2[..])],
            });
            w.write_snapshot(t, &f.velocity, &f.node_pressure, &f.cell_pressure, poly.as_ref())?;
        }
        Ok(())
    }
}

/// Segment values averaged to the points (end points take their one segment).
fn point_values(m: &Membrane, seg: &[f64]) -> Vec<f64> {
    let n = m.points.len();
    let mut v = vec![0.0; n];
    let mut w = vec![0.0; n];
    for e in 0..m.n_segments() {
        let (a, b) = m.segment(e);
        v[a] += seg[e];
        v[b] += seg[e];
        w[a] += 1.0;
        w[b] += 1.0;
    }
    v.iter().zip(&w).map(|(a, b)| if *b > 0.0 { a / b } else { 0.0 }).collect()
}

/// Nodal maximum errors of velocity and pressure against an exact solution (on rank 0).
fn nodal_errors(mesh: &StructuredMesh, layout: &DofLayout, exact: &Exact, x: &[f64], case: &Case) -> (f64, f64) {
    let f = NodalFields::from_global(mesh, layout, x);
    let (mut eu, mut nu, mut ep, mut np) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (n, xy) in mesh.nodes.iter().enumerate() {
        let ue = exact.velocity(*xy);
        for c in 0..2 {
            eu = eu.max((f.velocity[n][c] - ue[c]).abs());
            nu = nu.max(ue[c].abs());
        }
        let pe = exact.pressure(*xy);
        ep = ep.max((f.node_pressure[n] - pe).abs());
        np = np.max(pe.abs());
    }
    // Pressure scale where the exact pressure vanishes: the viscous stress μ V / H.
    let p_scale = np.max(case.viscosity * case.velocity_scale() / case.half_height);
    (eu / nu.max(f64::MIN_POSITIVE), ep / p_scale)
}

/// The capsule of a case at t = 0.
pub fn build_capsule(case: &Case) -> Option<CapsuleStage> {
    let c = case.capsule.as_ref()?;
    let topology = if case.scene == Scene::ShearBox { Topology::Closed } else { Topology::OpenHalf };
    let membrane = Membrane::circle(topology, c.center, c.radius, c.preinflation, c.points);
    let law = LawParams { law: c.law, shear_modulus: c.shear_modulus, poisson: c.poisson, thickness: c.thickness };
    let measure = if case.geometry == Geometry::Planar { Measure::Planar } else { Measure::Axisymmetric };
    let mut stage = CapsuleStage::new(membrane, law, measure, c.volume_correction);
    stage.semi_implicit = case.membrane_semi_implicit();
    stage.membrane_iterations = case.membrane_iterations;
    stage.tension_field = c.tension_field;
    if c.bending > 0.0 && c.shear_modulus > 0.0 {
        stage.bending = Some(Bending { modulus: c.bending_modulus(), curvature0: c.unstressed_curvature() });
    }
    if c.wall_contact > 0.0 && c.shear_modulus > 0.0 {
        stage.contact = Some(WallContact {
            range_fraction: c.wall_contact,
            pressure_scale: c.shear_modulus / c.radius,
            ney: case.ney,
            length: case.length,
            wall: Box::new(case.wall_profile()),
        });
    }
    Some(stage)
}

/// Maximum nodal speed of the state (the spurious speed of a static capsule). Collective.
fn max_speed(petsc: &Petsc, layout: &DofLayout, x: &crate::petsc::Vector) -> Result<f64> {
    let (c0, c1) = layout.node_cols[layout.rank];
    let nv = 2 * (c1 - c0) * (2 * layout.ney + 1);
    let m = x.read(|xa| xa[..nv].chunks(2).map(|u| (u[0] * u[0] + u[1] * u[1]).sqrt()).fold(0.0, f64::max))?;
    Ok(post::reduce_max(petsc.world(), &[m])[0])
}

/// Area-weighted mean pressure inside the membrane minus outside (SPEC §5), leaving out a band
/// of two element sizes around the membrane where the immersed boundary smears the jump.
/// Collective.
fn pressure_jump(petsc: &Petsc, s: &mut Setup, capsule: &CapsuleStage, case: &Case) -> Result<f64> {
    let m = &capsule.membrane;
    let mut poly = m.points.clone();
    if m.topology == Topology::OpenHalf {
        // close the half polygon along the symmetry line
        poly.push(m.points[0]);
    }
    let band = 2.0 * (case.length / case.nex as f64).max(case.half_height / case.ney as f64);
    let seg_dist = |p: [f64; 2]| -> f64 {
        let mut d = f64::INFINITY;
        for e in 0..m.n_segments() {
            let (a, b) = m.segment(e);
            let (a, b) = (m.points[a], m.points[b]);
            let ab = [b[0] - a[0], b[1] - a[1]];
            let l2 = ab[0] * ab[0] + ab[1] * ab[1];
            let t = if l2 > 0.0 { (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0) } else { 0.0 };
            let q = [a[0] + t * ab[0] - p[0], a[1] + t * ab[1] - p[1]];
            d = d.min((q[0] * q[0] + q[1] * q[1]).sqrt());
        }
        d
    };
    let inside = |p: [f64; 2]| -> bool {
        let mut c = false;
        let n = poly.len();
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
                c = !c;
            }
        }
        c
    };
    let x = &s.solver.x;
    let problem = s.solver.snes.problem_mut();
    let elements: Vec<([usize; 21], Vec<[f64; 2]>, Vec<[f64; 3]>, Vec<f64>)> = problem
        .elements
        .iter()
        .map(|e| (e.local, e.geom.x.clone(), e.geom.chi.clone(), e.geom.weight.clone()))
        .collect();
    let xl = problem.localize(x)?;
    let sums = xl.read_local_form(|xl| {
        let mut s = [0.0; 4];
        for (local, xs, chi, w) in &elements {
            let (_, p) = crate::flow::problem::gather(xl, local);
            for q in 0..w.len() {
                if seg_dist(xs[q]) < band {
                    continue;
                }
                let pq = crate::fem::kernels::eval_pressure(&chi[q], &p);
                let k = if inside(xs[q]) { 0 } else { 2 };
                s[k] += pq * w[q];
                s[k + 1] += w[q];
            }
        }
        s
    })?;
    let t = post::reduce_sum(petsc.world(), &sums);
    let mean = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
    Ok(mean(t[0], t[1]) - mean(t[2], t[3]))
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
pub fn run_case(petsc: &Petsc, case: &Case, out: &Path, start: Start) -> Result<Value> {
    let t_run = Instant::now();
    if case.capsule.is_some() && case.time.is_none() {
        return Err(Error::Input("[time] is missing: a capsule run is transient; give time.dt and time.t_end".into()));
    }
    let ckpt = match start {
        Start::Restart(c) => Some(c),
        Start::Fresh => None,
    };
    let root = petsc.rank() == 0;
    let mut s = setup(petsc, case)?;
    let layout = s.solver.problem().layout.clone();
    if root {
        let text = toml::to_string(&case.file).map_err(|e| Error::Solve(format!("case.toml: {e}")))?;
        std::fs::write(out.join("case.toml"), text)
            .map_err(|e| Error::Input(format!("--out {}: cannot write case.toml: {e}", out.display())))?;
        println!(
            "capflow: {} ({}), {}×{} elements, {} dofs on {} rank(s), Re = {:.4}, V = {:.4e} m/s{}",
            case.scene.name(),
            if case.geometry == Geometry::Planar { "planar" } else { "axisymmetric" },
            case.nex,
            case.ney,
            layout.n_global(),
            petsc.size(),
            case.re,
            case.velocity_scale(),
            match &case.capsule {
                Some(c) => format!(", capsule a = {:.4e} m, Ca_s = {}, α = {}", c.radius, c.ca_s, c.preinflation),
                None => String::new(),
            }
        );
    }
    let restart_step = ckpt.map(|c| c.meta["step"].as_u64().unwrap_or(0) as usize).unwrap_or(0);
    let restart_t = ckpt.map(|c| c.meta["t"].as_f64().unwrap_or(0.0)).unwrap_or(0.0);
    let mut series = match (root, ckpt) {
        (false, _) => None,
        (true, None) => Some(SeriesWriter::create(&out.join("series.csv"), &SERIES_COLUMNS)?),
        (true, Some(_)) => Some(SeriesWriter::resume(&out.join("series.csv"), &SERIES_COLUMNS, restart_step as f64)?),
    };
    let mut fields = Fields::create(petsc, out, &s.mesh, ckpt.map(|_| restart_t))?;
    let mut summary = Map::new();
    let steady;
    let dp_c;
    match ckpt {
        Some(c) => {
            summary = c.meta["summary"].as_object().cloned().unwrap_or_default();
            summary.insert("ranks".into(), json!(petsc.size()));
            summary.insert("ndofs_per_rank".into(), json!(layout.owned_counts()));
            dp_c = summary.get("dp_c").and_then(|v| v.as_f64()).unwrap_or(0.0);
            steady = None;
            if root {
                println!("restart from step {restart_step}, t = {restart_t:e} s (ΔPc = {dp_c:.6e} Pa from the checkpoint)");
            }
        }
        None => {
            summary.insert("scene".into(), json!(case.scene.name()));
            summary.insert("ranks".into(), json!(petsc.size()));
            summary.insert("ndofs".into(), json!(layout.n_global()));
            summary.insert("ndofs_per_rank".into(), json!(layout.owned_counts()));
            summary.insert("nex".into(), json!(case.nex));
            summary.insert("ney".into(), json!(case.ney));
            summary.insert("re".into(), json!(case.re));
            summary.insert("mean_speed".into(), json!(case.speed));
            // The single-phase ΔPc on this mesh: one steady solve (SPEC §2 / eq. 5-4).
            let rep = match s.solver.solve_steady() {
                Ok(r) => r,
                Err(e) => {
                    summary.insert("converged".into(), json!(false));
                    summary.insert("failure".into(), json!(e.to_string()));
                    finish(petsc, out, &mut summary, t_run)?;
                    return Err(e);
                }
            };
            dp_c = delta_p(petsc, &mut s)?;
            // centreline node at x = L/2: the symmetry line (y = 0) of the channel and
            // capillary, the middle row of the shear box
            let centre_row = if case.scene == Scene::ShearBox { s.mesh.ney } else { 0 };
            let throat = post::node_velocity(petsc.world(), &layout, &s.solver.x, s.mesh.nex, centre_row)?;
            summary.insert("dp_c".into(), json!(dp_c));
            summary.insert("u_centerline_throat".into(), json!(throat[0]));
            summary.insert("steady_newton_its".into(), json!(rep.newton_its));
            if root {
                println!(
                    "single-phase steady solve: ΔPc = {dp_c:.6e} Pa, centreline throat speed {:.6e} m/s ({} Newton its, {:.2} s)",
                    throat[0], rep.newton_its, rep.wall_s
                );
            }
            if let Some(exact) = Exact::for_case(case) {
                let n = post::error_norms(petsc.world(), s.solver.snes.problem_mut(), &s.mesh, &s.solver.x, &exact)?;
                let (l2, h1, pl2) = n.relative();
                summary.insert("error_u_l2".into(), json!(l2));
                summary.insert("error_u_h1".into(), json!(h1));
                summary.insert("error_p_l2".into(), json!(pl2));
                if let Some(x) = s.solver.x.gather_to_zero()? {
                    let (eu, ep) = nodal_errors(&s.mesh, &layout, &exact, &x, case);
                    summary.insert("error_u_max".into(), json!(eu));
                    summary.insert("error_p_max".into(), json!(ep));
                    println!("exact-solution check: nodal max error u {eu:.3e}, p {ep:.3e}; L2 u {l2:.3e}, H1 u {h1:.3e}, L2 p {pl2:.3e}");
                }
            }
            steady = Some(rep);
        }
    }

    let mut capsule = match ckpt {
        Some(c) => restore_capsule(case, c)?,
        None => build_capsule(case),
    };
    let mut times = PhaseTimes::default();
    let mut tr = match ckpt {
        Some(c) => serde_json::from_value(c.meta["tracker"].clone())
            .map_err(|e| Error::Input(format!("--restart: checkpoint tracker state unreadable: {e}")))?,
        None => Tracker::new(dp_c),
    };
    match case.time {
        None => {
            let Some(rep) = steady else {
                return Err(Error::Input("--restart: a steady case has no checkpoint to continue from".into()));
            };
            if let Some(w) = series.as_mut() {
                let mut row = [0.0; NCOL];
                row[3] = dp_c;
                row[4] = 1.0;
                row[12] = rep.newton_its as f64;
                row[13] = rep.ksp_its as f64;
                row[14] = rep.wall_s;
                w.write_row(&row)?;
            }
            fields.write(&s.mesh, &s.solver, None, 0.0)?;
            summary.insert("steps".into(), json!(0));
        }
        Some((dt, t_end)) => {
            let steps = case.steps();
            let ctl = stepper::TimeControl {
                dt,
                t_end: if case.adaptive() { t_end } else { steps as f64 * dt },
                steps,
                adaptive: case.adaptive(),
                regrow_after: 50,
                dt_min: dt / 1024.0,
                viscosity: case.viscosity,
            };
            let clock: stepper::Clock = match ckpt {
                Some(c) => serde_json::from_value(c.meta["clock"].clone())
                    .map_err(|e| Error::Input(format!("--restart: checkpoint clock unreadable: {e}")))?,
                None => stepper::Clock::start(dt),
            };
            if let (Some(c), None) = (capsule.as_ref(), ckpt) {
                let est = c.stability_limit(case.viscosity);
                summary.insert("dt_stability_estimate".into(), json!(est));
                if root && dt > est && !c.semi_implicit {
                    eprintln!(
                        "warning: Δt = {dt:e} s exceeds the explicit-coupling estimate {est:.3e} s (4 μ Δs / (E h/(1−ν²) + T h), Δs the shortest membrane segment); the membrane may oscillate or leave the fluid: lower time.dt, set time.adaptive = true or time.membrane_update = \"semi-implicit\""
                    );
                }
            }
            match ckpt {
                Some(c) => restore_fluid(&mut s, &layout, c)?,
                None => {
                    if case.start_from_rest() {
                        s.solver.reset_to_rest()?;
                    } else {
                        s.solver.reset_history();
                    }
                    if let Some(c) = capsule.as_ref() {
                        tr.start(&c.metrics(), &c.t1());
                        capsule_summary(case, c, &mut summary);
                    }
                    fields.write(&s.mesh, &s.solver, capsule.as_ref(), 0.0)?;
                }
            }
            let every = case.progress_every.unwrap_or((steps / 20).max(1));
            let fields_every = case.fields_every;
            let ckpt_every = case.checkpoint_every;
            let t_loop = Instant::now();
            let static_capsule = case.capsule.is_some() && case.speed == 0.0;
            let result = {
                let mesh = s.mesh.clone();
                let inlet = s.bc.inlet.clone();
                let fields = &mut fields;
                let series = &mut series;
                let tr = &mut tr;
                let layout = &layout;
                let summary = &summary;
                let wall = |x: f64| case.wall(x);
                stepper::run_transient(petsc.world(), &mesh, &mut s.solver, capsule.as_mut(), &ctl, clock, &mut times, |solver, cap, rec, clock| {
                    let x = &solver.x;
                    let dp = {
                        let p = solver.snes.problem_mut();
                        post::inlet_pressure(petsc.world(), p, &mesh, &inlet, x)?
                    };
                    if !dp.is_finite() {
                        return Err(Error::Solve("ΔP is not finite".into()));
                    }
                    let speed = if static_capsule { max_speed(petsc, layout, &solver.x)? } else { 0.0 };
                    let row = tr.record(rec, dp, cap, speed, case, &wall);
                    tr.dt_ceiling = clock.ceiling;
                    tr.dt_min_used = clock.dt_min_used;
                    if let Some(w) = series.as_mut() {
                        w.write_row(&row)?;
                    }
                    let last = rec.t >= ctl.t_end * (1.0 - 1e-12);
                    if rec.step % fields_every == 0 || last {
                        fields.write(&mesh, solver, cap, rec.t)?;
                    }
                    if ckpt_every > 0 && rec.step % ckpt_every == 0 && rec.t < ctl.t_end * (1.0 - 1e-12) {
                        write_checkpoint_now(petsc, out, case, layout, solver, cap, tr, summary, rec, clock)?;
                    }
                    if root && (rec.step % every == 0 || last) {
                        let el = t_loop.elapsed().as_secs_f64();
                        let done = rec.step - restart_step;
                        let eta = el / (rec.t - restart_t).max(1e-300) * (ctl.t_end - rec.t);
                        let extra = match cap {
                            Some(c) => format!(
                                "  x_cg = {:.4e} m  ΔV/V = {:+.2e}  points {}",
                                row[5], row[8], c.membrane.points.len()
                            ),
                            None => String::new(),
                        };
                        println!(
                            "step {:>7}/{steps}  t = {:.4e} s  ΔP = {dp:.6e} Pa  ΔP/ΔPc = {:.5}  newton {}  jac {}{extra}  {:.1} ms/step  ETA {:.0} s",
                            rec.step, rec.t, row[4], rec.newton_its, rec.jacobian_assemblies, 1e3 * el / done as f64, eta
                        );
                    }
                    Ok(())
                })
            };
            summary.insert("steps".into(), json!(tr.steps));
            summary.insert("t_final".into(), json!(tr.t_last));
            if result.is_ok() && capsule.is_some() {
                let at_outlet = tr.t_last < ctl.t_end - 0.5 * dt;
                summary.insert("ended".into(), json!(if at_outlet { "capsule reached the outlet" } else { "t_end" }));
            }
            if let Some(c) = capsule.as_ref() {
                let pj = pressure_jump(petsc, &mut s, c, case)?;
                summary.insert("pressure_jump".into(), json!(pj));
                if static_capsule {
                    summary.insert("spurious_speed_max".into(), json!(tr.spurious));
                }
            }
            tr.fill(&mut summary, capsule.as_ref());
            if let Err(e) = result {
                summary.insert("failure".into(), json!(e.to_string()));
                fields.write(&s.mesh, &s.solver, capsule.as_ref(), tr.t_last + 0.5 * dt)?;
                summary.insert("converged".into(), json!(false));
                finish(petsc, out, &mut summary, t_run)?;
                return Err(e);
            }
        }
    }
    tr.fill(&mut summary, capsule.as_ref());
    summary.insert("converged".into(), json!(true));
    let st = &s.solver.problem().stats;
    summary.insert("jacobian_assemblies".into(), json!(st.jacobians));
    summary.insert("residual_assemblies".into(), json!(st.residuals));
    summary.insert("setup_s".into(), json!(s.setup_s));
    let n = times.steps.max(1) as f64;
    summary.insert("fluid_s_per_step".into(), json!(times.fluid_s / n));
    summary.insert("coupling_s_per_step".into(), json!(times.coupling_s / n));
    summary.insert("membrane_s_per_step".into(), json!(times.membrane_s / n));
    summary.insert("output_s_per_step".into(), json!(times.output_s / n));
    if root {
        println!("{}", times.report());
        println!(
            "assemblies: {} Jacobian ({:.2} s), {} residual ({:.2} s)",
            st.jacobians, st.jacobian_s, st.residuals, st.residual_s
        );
    }
    drop(fields);
    finish(petsc, out, &mut summary, t_run)?;
    if root {
        println!("output in {}", out.display());
    }
    Ok(Value::Object(summary))
}

/// The capsule keys of the summary known at t = 0: prestress, Laplace jump, correction.
fn capsule_summary(case: &Case, c: &CapsuleStage, summary: &mut Map<String, Value>) {
    let p = &c.law;
    let t0 = if case.geometry == Geometry::Planar {
        prestress_planar(p, c_alpha(case))
    } else {
        prestress_axisymmetric(p, c_alpha(case))
    };
    let a = case.capsule.as_ref().map(|k| k.radius).unwrap_or(1.0);
    let gs_h = p.shear_modulus / p.thickness;
    let factor = if case.geometry == Geometry::Planar { 1.0 } else { 2.0 };
    summary.insert("t0_over_gs_h".into(), json!(if gs_h > 0.0 { t0 / gs_h } else { 0.0 }));
    summary.insert("t0".into(), json!(t0));
    summary.insert("laplace_jump".into(), json!(factor * t0 * p.thickness / a));
    summary.insert("volume_correction".into(), json!(if c.volume_correction { "on" } else { "off" }));
    summary.insert("membrane_update".into(), json!(if case.membrane_semi_implicit() { "semi-implicit" } else { "explicit" }));
    summary.insert("membrane_points_initial".into(), json!(c.membrane.points.len()));
    summary.insert("tension_field".into(), json!(c.tension_field));
    if let Some(b) = &c.bending {
        summary.insert("bending_modulus".into(), json!(b.modulus));
        summary.insert("bending_jump".into(), json!(sphere_pressure(b, a, c.measure)));
    }
    summary.insert("wall_contact".into(), json!(c.contact.as_ref().map_or(0.0, |w| w.range_fraction)));
}

/// Write `checkpoint.h5` (atomically, by rank 0): the fluid state, the predictor's previous
/// state, the state of the kept Jacobian, the membrane with its reference state, the step,
/// time, Δt, the running summary and the resolved case. Collective.
#[allow(clippy::too_many_arguments)]
fn write_checkpoint_now(
    petsc: &Petsc,
    out: &Path,
    case: &Case,
    layout: &DofLayout,
    solver: &FlowSolver,
    cap: Option<&CapsuleStage>,
    tr: &Tracker,
    summary: &Map<String, Value>,
    rec: &stepper::StepRecord,
    clock: &stepper::Clock,
) -> Result<()> {
    let x = solver.x.gather_to_zero()?;
    let (x_prev, dt_prev) = solver.history();
    let xp = x_prev.gather_to_zero()?;
    let p = solver.problem();
    let xj = p.x_jac.gather_to_zero()?;
    let jac_valid = p.jacobian.valid && p.inv_dt.is_some();
    if let (Some(x), Some(xp), Some(xj)) = (x, xp, xj) {
        let mut arrays = vec![
            ("x".to_string(), layout.to_natural(&x)),
            ("x_prev".to_string(), layout.to_natural(&xp)),
            ("x_jac".to_string(), layout.to_natural(&xj)),
        ];
        let mut meta = json!({
            "version": 1,
            "step": rec.step,
            "t": rec.t,
            "dt": rec.dt,
            "dt_prev": dt_prev,
            "jacobian_valid": jac_valid,
            "inv_dt": p.inv_dt,
            "ranks": petsc.size(),
            "case": toml::to_string(&case.file).unwrap_or_default(),
            "summary": Value::Object(summary.clone()),
            "tracker": serde_json::to_value(tr).unwrap_or(Value::Null),
            "clock": serde_json::to_value(clock).unwrap_or(Value::Null),
        });
        if let Some(c) = cap {
            let m = &c.membrane;
            arrays.push(("membrane_points".into(), m.points.iter().flat_map(|p| [p[0], p[1]]).collect()));
            arrays.push(("membrane_ref_length".into(), m.ref_length.clone()));
            arrays.push(("membrane_ref_radius".into(), m.ref_radius.clone()));
            meta["capsule_target"] = json!(c.target);
        }
        crate::output::write_checkpoint(&out.join("checkpoint.h5"), &crate::output::Checkpoint { meta, arrays })?;
    }
    use mpi::traits::*;
    petsc.world().barrier();
    Ok(())
}

/// Restore the fluid and the Jacobian state of a checkpoint (any rank count).
fn restore_fluid(s: &mut Setup, layout: &DofLayout, c: &Checkpoint) -> Result<()> {
    let get = |name: &str| -> Result<Vec<f64>> {
        let a = c.array(name).ok_or_else(|| Error::Input(format!("--restart: checkpoint has no array {name:?}")))?;
        if a.len() != layout.n_global() {
            return Err(Error::Input(format!(
                "--restart: checkpoint array {name:?} has {} values, this mesh needs {} (was the mesh changed?)",
                a.len(),
                layout.n_global()
            )));
        }
        Ok(layout.owned_from_natural(a))
    };
    let x = get("x")?;
    let xp = get("x_prev")?;
    let xj = get("x_jac")?;
    let dt_prev = c.meta["dt_prev"].as_f64();
    let jac = match (c.meta["jacobian_valid"].as_bool(), c.meta["inv_dt"].as_f64()) {
        (Some(true), Some(inv)) => Some((&xj[..], inv)),
        _ => None,
    };
    s.solver.restore(&x, &xp, dt_prev, jac)
}

/// The membrane of a checkpoint.
fn restore_capsule(case: &Case, c: &Checkpoint) -> Result<Option<CapsuleStage>> {
    let Some(mut stage) = build_capsule(case) else { return Ok(None) };
    let bad = |what: &str| Error::Input(format!("--restart: checkpoint membrane {what} missing or inconsistent"));
    let pts = c.array("membrane_points").ok_or_else(|| bad("points"))?;
    let rl = c.array("membrane_ref_length").ok_or_else(|| bad("reference lengths"))?;
    let rr = c.array("membrane_ref_radius").ok_or_else(|| bad("reference radii"))?;
    let m = &mut stage.membrane;
    m.points = pts.chunks(2).map(|p| [p[0], p[1]]).collect();
    m.ref_length = rl.to_vec();
    m.ref_radius = rr.to_vec();
    if m.ref_length.len() != m.n_segments() || m.ref_radius.len() != m.n_segments() {
        return Err(bad("segment counts"));
    }
    stage.target = c.meta["capsule_target"].as_f64().ok_or_else(|| bad("target volume"))?;
    Ok(Some(stage))
}

fn c_alpha(case: &Case) -> f64 {
    case.capsule.as_ref().map(|c| c.preinflation).unwrap_or(0.0)
}

/// Running quantities of a transient run: ΔP peak, capsule metrics and their extremes
/// (saved in checkpoints; sentinels are finite so they survive JSON).
#[derive(serde::Serialize, serde::Deserialize)]
struct Tracker {
    dp_c: f64,
    dp_max: f64,
    t_dp_max: f64,
    steps: usize,
    t_last: f64,
    x_cg0: f64,
    x_cg_prev: f64,
    area0: f64,
    u_cg_max: f64,
    u_cg_throat: Option<f64>,
    h_min: f64,
    volume_change_max: f64,
    volume_change_final: f64,
    d_xy: f64,
    theta: f64,
    spurious: f64,
    throat_x: f64,
    t1_max: f64,
    /// Adaptive Δt: the ceiling (largest Δt not known to fail) and the smallest Δt used.
    #[serde(default)]
    dt_ceiling: f64,
    #[serde(default)]
    dt_min_used: f64,
    #[serde(default)]
    t1_oscillation_max: f64,
    #[serde(default)]
    folds_repaired: usize,
    /// (L_x, L_r, x_cg, t) of every step, for the steady-shape metrics.
    history: Vec<[f64; 4]>,
}

impl Tracker {
    fn new(dp_c: f64) -> Tracker {
        Tracker {
            dp_c,
            dp_max: f64::MIN,
            t_dp_max: 0.0,
            steps: 0,
            t_last: 0.0,
            x_cg0: 0.0,
            x_cg_prev: 0.0,
            area0: 0.0,
            u_cg_max: 0.0,
            u_cg_throat: None,
            h_min: f64::MAX,
            volume_change_max: 0.0,
            volume_change_final: 0.0,
            d_xy: 0.0,
            theta: 0.0,
            spurious: 0.0,
            throat_x: 0.0,
            t1_max: 0.0,
            history: Vec::new(),
            dt_ceiling: 0.0,
            dt_min_used: 0.0,
            t1_oscillation_max: 0.0,
            folds_repaired: 0,
        }
    }

    fn start(&mut self, m: &crate::membrane::metrics::Metrics, t1: &[f64]) {
        self.x_cg0 = m.centroid[0];
        self.x_cg_prev = m.centroid[0];
        self.area0 = m.area_or_volume;
        self.t1_max = t1.iter().cloned().fold(0.0, f64::max);
    }

    /// One series row (SERIES_COLUMNS order).
    fn record(
        &mut self,
        rec: &stepper::StepRecord,
        dp: f64,
        cap: Option<&CapsuleStage>,
        speed: f64,
        case: &Case,
        wall: &dyn Fn(f64) -> f64,
    ) -> [f64; NCOL] {
        self.steps = rec.step;
        self.t_last = rec.t;
        self.folds_repaired += rec.folds;
        if dp > self.dp_max {
            self.dp_max = dp;
            self.t_dp_max = rec.t;
        }
        self.spurious = self.spurious.max(speed);
        // ΔP/ΔPc is undefined where there is no single-phase pressure drop (shear box, no flow)
        let ratio = if self.dp_c > 0.0 { dp / self.dp_c } else { 0.0 };
        let mut row = [0.0; NCOL];
        row[0] = rec.step as f64;
        row[1] = rec.t;
        row[2] = rec.dt;
        row[3] = dp;
        row[4] = ratio;
        row[12] = rec.newton_its as f64;
        row[13] = rec.ksp_its as f64;
        row[14] = rec.solve_s;
        if let Some(c) = cap {
            let m = c.metrics();
            let u_cg = (m.centroid[0] - self.x_cg_prev) / rec.dt;
            self.throat_x = case.length / 2.0;
            if self.u_cg_throat.is_none() && self.x_cg_prev < self.throat_x && m.centroid[0] >= self.throat_x {
                self.u_cg_throat = Some(u_cg);
            }
            self.x_cg_prev = m.centroid[0];
            self.u_cg_max = self.u_cg_max.max(u_cg);
            let dv = m.area_or_volume / self.area0 - 1.0;
            self.volume_change_final = dv;
            if dv.abs() > self.volume_change_max.abs() {
                self.volume_change_max = dv;
            }
            let h = match case.scene {
                Scene::ShearBox => {
                    let half = case.length / 2.0;
                    c.membrane.points.iter().map(|p| half - p[1].abs()).fold(f64::INFINITY, f64::min)
                }
                _ => min_wall_gap(&c.membrane, wall),
            };
            self.h_min = self.h_min.min(h);
            self.d_xy = m.d_xy;
            self.theta = m.theta;
            let t1 = c.t1();
            let (tmax, tmin) = t1.iter().fold((f64::NEG_INFINITY, f64::INFINITY), |(a, b), &t| (a.max(t), b.min(t)));
            self.t1_max = self.t1_max.max(tmax);
            row[5] = m.centroid[0];
            row[6] = u_cg;
            row[7] = m.area_or_volume;
            row[8] = dv;
            row[9] = h;
            row[10] = m.d_xy;
            row[11] = m.theta;
            row[15] = tmax;
            row[16] = tmin;
            row[17] = rec.volume_shift;
            row[18] = c.membrane.points.len() as f64;
            row[19] = m.extent[0];
            row[20] = m.max_y;
            row[21] = m.front_x;
            row[22] = m.rear_x;
            // grid-scale oscillation of T1 along the membrane: max |T_{e+1} − 2T_e + T_{e−1}|
            // over the segments, relative to max |T1|
            let tscale = t1.iter().fold(0.0f64, |a, t| a.max(t.abs()));
            let osc = t1.windows(3).map(|w| (w[2] - 2.0 * w[1] + w[0]).abs()).fold(0.0, f64::max);
            row[23] = if tscale > 0.0 { osc / tscale } else { 0.0 };
            self.t1_oscillation_max = self.t1_oscillation_max.max(row[23]);
            self.history.push([m.extent[0], m.max_y, m.centroid[0], rec.t]);
        }
        row
    }

    fn fill(&self, s: &mut Map<String, Value>, cap: Option<&CapsuleStage>) {
        let dp_max = if self.dp_max > f64::MIN { self.dp_max } else { self.dp_c };
        s.insert("dp_max".into(), json!(dp_max));
        s.insert("t_dp_max".into(), json!(self.t_dp_max));
        if self.dt_ceiling > 0.0 {
            s.insert("dt_largest_stable".into(), json!(self.dt_ceiling));
            s.insert("dt_min_used".into(), json!(self.dt_min_used));
        }
        s.insert("mobility_f".into(), json!(if dp_max > 0.0 && self.dp_c > 0.0 { self.dp_c / dp_max } else { 1.0 }));
        if let Some(c) = cap {
            let m = c.metrics();
            s.insert("u_cg_max".into(), json!(self.u_cg_max));
            if let Some(u) = self.u_cg_throat {
                s.insert("u_cg_throat".into(), json!(u));
            }
            if self.h_min < f64::MAX {
                s.insert("h_min".into(), json!(self.h_min));
            }
            s.insert("volume_change_max".into(), json!(self.volume_change_max));
            s.insert("volume_change_final".into(), json!(self.volume_change_final));
            s.insert("d_xy_final".into(), json!(self.d_xy));
            s.insert("theta_final".into(), json!(self.theta));
            s.insert("x_cg_final".into(), json!(m.centroid[0]));
            s.insert("l_x".into(), json!(m.extent[0]));
            s.insert("l_r".into(), json!(m.max_y));
            s.insert("x_front".into(), json!(m.front_x));
            s.insert("x_rear".into(), json!(m.rear_x));
            // steady shape (straight capillary): over the last 10% of the run, the largest
            // relative change of L_x and L_r, and of the mean capsule speed between the two
            // halves of that window (speeds from centroid displacements, not step noise)
            let n = self.history.len();
            if n >= 20 {
                let tail = &self.history[n - n / 10..];
                let mut worst = 0.0f64;
                for c in 0..2 {
                    let (lo, hi) = tail.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| (a.min(h[c]), b.max(h[c])));
                    let scale = tail.last().map(|h| h[c].abs()).unwrap_or(0.0);
                    if scale > 0.0 {
                        worst = worst.max((hi - lo) / scale);
                    }
                }
                let speed = |a: &[f64; 4], b: &[f64; 4]| (b[2] - a[2]) / (b[3] - a[3]);
                let (first, mid, last) = (&tail[0], &tail[tail.len() / 2], &tail[tail.len() - 1]);
                let (v1, v2) = (speed(first, mid), speed(mid, last));
                s.insert("u_cg_final".into(), json!(speed(first, last)));
                if v2 != 0.0 {
                    worst = worst.max((v2 - v1).abs() / v2.abs());
                }
                s.insert("steady_change".into(), json!(worst));
            }
            s.insert("t1_max".into(), json!(self.t1_max));
            s.insert("t1_oscillation_max".into(), json!(self.t1_oscillation_max));
            s.insert("folds_repaired".into(), json!(self.folds_repaired));
            s.insert("membrane_points_final".into(), json!(c.membrane.points.len()));
        }
    }
}

fn finish(petsc: &Petsc, out: &Path, summary: &mut Map<String, Value>, t_run: Instant) -> Result<()> {
    summary.insert("wall_s".into(), json!(t_run.elapsed().as_secs_f64()));
    if petsc.rank() == 0 {
        write_json_atomic(&out.join("summary.json"), &Value::Object(summary.clone()))?;
    }
    Ok(())
}
