//! The `capflow` command line (SPEC §5).

use capflow::case::{self, Case};
use capflow::error::{Error, Result};
use capflow::fem::geometry::Geometry;
use capflow::petsc::Petsc;
use capflow::mesh::Grading;
use capflow::{bench, run, verify};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};

/// The default scene: the constricted channel at a coarse resolution.
const DEFAULT_CASE: &str = include_str!("../cases/constricted_channel_coarse.toml");

#[derive(Parser)]
#[command(name = "capflow", version, about = "Elastic capsule flowing through a pore throat: FEM (Q2/P1disc) + immersed boundary on PETSc", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run a case (the default scene without CASE). PETSc options go after `--`.
    Run(RunArgs),
    /// Validate a case and print the derived dimensional parameters.
    Check {
        case: PathBuf,
        /// Override a case key: --set mesh.nex=486 (dotted TOML path); --set capsule=none.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// The MPI ranks the case is meant for (default: those of `mpirun`, else 1).
        #[arg(long)]
        ranks: Option<usize>,
    },
    /// Verification studies.
    Verify {
        #[command(subcommand)]
        what: Verify,
    },
    /// Tabulate the membrane laws: prestress T0(α)/G of a sphere and of a planar ring for
    /// α ∈ [0, 0.2] (fig. 3.5), and uniaxial-stretch curves T1/G(λ1) (λ2 = 1), as Markdown.
    Laws {
        /// Poisson ratio of the Hooke law.
        #[arg(long, default_value_t = 0.499)]
        poisson: f64,
    },
    /// Cost breakdown of the single-phase constricted channel (dofs, assembly, factorisation,
    /// back-solve, transient step with and without Jacobian reuse) on the current rank count.
    Bench {
        /// Meshes as NEYxNEX.
        #[arg(long = "mesh", default_values = ["27x243", "54x486"])]
        mesh: Vec<String>,
        /// Transient steps per mode.
        #[arg(long, default_value_t = 20)]
        steps: usize,
        #[arg(long, default_value_t = 1e-4)]
        dt: f64,
        /// Repeats of each timed operation (the median is reported).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Write the results as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(last = true)]
        petsc: Vec<String>,
    },
    /// Run a parameter sweep: one `capflow run` per point of SWEEP.toml (a base case, axes of
    /// dotted keys), locally or as a SLURM job array; results in DIR/sweep.csv.
    Sweep(SweepArgs),
    /// Interpolate the mobility map: f = ΔPc/ΔPmax (with its error estimate and the mean ΔP/ΔPc
    /// over the passage) at one capsule and throat; PCHIP in ln Ca_s, multilinear in ā, α, β.
    Mobility(MobilityArgs),
}

#[derive(clap::Args)]
struct MobilityArgs {
    /// Scene: channel or capillary (or constricted_channel, constricted_capillary).
    #[arg(long)]
    scene: String,
    /// Membrane law: hooke or skalak (what the map has).
    #[arg(long)]
    law: String,
    /// Radius ratio ā = a/H0 (capsule radius over the throat half height or radius).
    #[arg(long, value_name = "A", allow_negative_numbers = true)]
    radius_ratio: f64,
    /// Preinflation α = a/a0 − 1.
    #[arg(long, value_name = "ALPHA", allow_negative_numbers = true)]
    preinflation: f64,
    /// Constriction ratio β = H0/Hs (the throat's half height or radius over the inlet's).
    #[arg(long, value_name = "B", allow_negative_numbers = true)]
    beta: f64,
    /// Capillary number Ca_s = μ V̄ / Gs.
    #[arg(long, value_name = "C", allow_negative_numbers = true)]
    ca_s: f64,
    /// The map (CSV; default: data/mobility_map.csv of the source tree).
    #[arg(long, value_name = "FILE")]
    map: Option<PathBuf>,
    /// Print one JSON object instead of the line.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct SweepArgs {
    /// Sweep file (TOML; README "Sweeps"); not with --collect.
    #[arg(required_unless_present = "collect", conflicts_with = "collect")]
    sweep: Option<PathBuf>,
    /// Points run at once (default: cores / ranks).
    #[arg(long, conflicts_with = "slurm")]
    jobs: Option<usize>,
    /// MPI ranks per point (`mpirun -n K` for K > 1).
    #[arg(long, default_value_t = 1)]
    ranks: usize,
    /// Sweep directory (default out/sweeps/NAME, NAME the sweep file's stem).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Run the points that failed again.
    #[arg(long)]
    retry_failed: bool,
    /// Override a case key for the points run now (not an axis), e.g. --set time.adaptive=true.
    #[arg(long = "set", value_name = "KEY=VALUE", conflicts_with = "collect")]
    set: Vec<String>,
    /// Only rebuild DIR/sweep.csv from the point directories.
    #[arg(long, value_name = "DIR")]
    collect: Option<PathBuf>,
    /// Write DIR/sweep.sbatch (a job array, one task per point still to run) and submit it.
    #[arg(long)]
    slurm: bool,
    /// SLURM account (slurm.account of the sweep file).
    #[arg(long, requires = "slurm")]
    account: Option<String>,
    /// SLURM partition (slurm.partition).
    #[arg(long, requires = "slurm")]
    partition: Option<String>,
    /// SLURM quality of service (slurm.qos).
    #[arg(long, requires = "slurm")]
    qos: Option<String>,
    /// SLURM time limit per point, e.g. 2:00:00 (default: derived from the step budgets).
    #[arg(long, requires = "slurm")]
    time: Option<String>,
    /// Memory per node, e.g. 8G (slurm.mem; not with --mem-per-cpu).
    #[arg(long, requires = "slurm")]
    mem: Option<String>,
    /// Memory per CPU, e.g. 2G (slurm.mem-per-cpu).
    #[arg(long, requires = "slurm")]
    mem_per_cpu: Option<String>,
    /// CPUs per MPI rank (slurm.cpus-per-task).
    #[arg(long, requires = "slurm")]
    cpus_per_task: Option<String>,
    /// Node features (slurm.constraint), e.g. cascadelake.
    #[arg(long, requires = "slurm")]
    constraint: Option<String>,
    /// SLURM tasks per point (default: --ranks).
    #[arg(long, requires = "slurm")]
    ntasks: Option<String>,
    /// At most this many array tasks at once (slurm.array-limit: --array=...%N).
    #[arg(long, requires = "slurm", value_name = "N")]
    array_limit: Option<String>,
    /// How a point's ranks start: srun (default) or mpirun (slurm.launcher).
    #[arg(long, requires = "slurm")]
    launcher: Option<String>,
    /// srun's --mpi type, e.g. pmix (slurm.mpi).
    #[arg(long, requires = "slurm")]
    mpi: Option<String>,
    /// One more #SBATCH option, e.g. --sbatch=--mail-type=END (repeatable; after slurm.sbatch).
    #[arg(long, requires = "slurm", value_name = "OPTION", allow_hyphen_values = true)]
    sbatch: Vec<String>,
    /// A shell line run before each task, e.g. "module load openmpi" (repeatable; after slurm.setup).
    #[arg(long, requires = "slurm", value_name = "LINE", allow_hyphen_values = true)]
    setup: Vec<String>,
    /// Seconds per time step for the derived time limit (slurm.seconds-per-step).
    #[arg(long, requires = "slurm", value_name = "S")]
    seconds_per_step: Option<String>,
    /// Safety factor of the derived time limit (slurm.time-factor).
    #[arg(long, requires = "slurm", value_name = "F")]
    time_factor: Option<String>,
    /// Only write DIR/sweep.sbatch and print it with what would be submitted.
    #[arg(long, requires = "slurm")]
    dry_run: bool,
    /// Wait for the SLURM job to end (sbatch --wait), then collect.
    #[arg(long, requires = "slurm", conflicts_with = "dry_run")]
    wait: bool,
}

#[derive(clap::Args)]
struct RunArgs {
    /// Case file (TOML); without it the default scene runs.
    case: Option<PathBuf>,
    /// Output directory (default ./out).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override a case key: --set mesh.nex=486 (dotted TOML path); --set capsule=none.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Continue the run whose checkpoint is DIR/checkpoint.h5 (the case comes from the
    /// checkpoint; --set may change it, e.g. time.t_end; output continues in DIR unless --out).
    #[arg(long, value_name = "DIR", conflicts_with = "case")]
    restart: Option<PathBuf>,
    /// PETSc options, after `--`.
    #[arg(last = true)]
    petsc: Vec<String>,
}

#[derive(Subcommand)]
enum Verify {
    /// Manufactured solutions with inertia on the curved constricted mesh.
    Mms {
        #[arg(long, value_enum)]
        geometry: GeometryArg,
        /// Mesh levels (8·2^k × 2·2^k elements).
        #[arg(long, default_value_t = 4)]
        levels: usize,
        /// Row height at the symmetry line over row height at the wall (as mesh.wall_grading).
        #[arg(long, default_value_t = 1.0)]
        wall_grading: f64,
        /// Element length far from the throat over at the throat (as mesh.throat_refinement).
        #[arg(long, default_value_t = 1.0)]
        throat_refinement: f64,
        /// Half width of the refined band in units of L (as mesh.throat_width).
        #[arg(long, default_value_t = 0.1)]
        throat_width: f64,
        /// Write the study as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(last = true)]
        petsc: Vec<String>,
    },
    /// Variable viscosity: two-layer Poiseuille flow with a viscosity jump (fitted, unfitted
    /// sharp, unfitted smoothed) and manufactured solutions with a smooth viscosity.
    Viscosity {
        /// Mesh levels (two-layer 8·2^k × 4·2^k, manufactured 8·2^k × 2·2^k elements).
        #[arg(long, default_value_t = 4)]
        levels: usize,
        /// λ of the two-layer core.
        #[arg(long, default_value_t = 5.0)]
        ratio: f64,
        /// Half-width of the smoothed interface in element sizes.
        #[arg(long, default_value_t = 1.0)]
        width: f64,
        /// Write the studies as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(last = true)]
        petsc: Vec<String>,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum GeometryArg {
    Planar,
    Axisymmetric,
}

fn main() {
    let cli = Cli::parse();
    let code = match cli.command {
        None => cmd_run(RunArgs { case: None, out: None, set: Vec::new(), restart: None, petsc: Vec::new() }),
        Some(Command::Run(a)) => cmd_run(a),
        Some(Command::Check { case, set, ranks }) => cmd_check(&case, &set, ranks),
        Some(Command::Verify { what: Verify::Mms { geometry, levels, wall_grading, throat_refinement, throat_width, json, petsc } }) => {
            let grading = Grading { wall_ratio: wall_grading, throat_ratio: throat_refinement, throat_width };
            cmd_mms(geometry, levels, grading, json, &petsc)
        }
        Some(Command::Verify { what: Verify::Viscosity { levels, ratio, width, json, petsc } }) => {
            cmd_viscosity(levels, ratio, width, json, &petsc)
        }
        Some(Command::Laws { poisson }) => cmd_laws(poisson),
        Some(Command::Bench { mesh, steps, dt, repeats, json, petsc }) => {
            cmd_bench(&mesh, steps, dt, repeats, json, &petsc)
        }
        Some(Command::Sweep(a)) => cmd_sweep(a),
        Some(Command::Mobility(a)) => cmd_mobility(a),
    };
    std::process::exit(code);
}

/// `capflow sweep`: hand the arguments to `capflow::sweep`.
fn cmd_sweep(a: SweepArgs) -> i32 {
    let slurm = match a.slurm.then(|| slurm_flags(&a)).transpose() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return e.exit_code();
        }
    };
    let req = capflow::sweep::Request {
        sweep: a.sweep,
        jobs: a.jobs,
        ranks: a.ranks,
        out: a.out,
        retry_failed: a.retry_failed,
        sets: a.set,
        collect: a.collect,
        slurm,
    };
    capflow::sweep::command(&req).unwrap_or_else(|e| {
        eprintln!("{e}");
        e.exit_code()
    })
}

/// The SLURM flags of `capflow sweep --slurm`, validated as the `[slurm]` keys are.
fn slurm_flags(a: &SweepArgs) -> Result<capflow::sweep::slurm::Options> {
    let one = [
        ("account", &a.account),
        ("partition", &a.partition),
        ("qos", &a.qos),
        ("time", &a.time),
        ("mem", &a.mem),
        ("mem-per-cpu", &a.mem_per_cpu),
        ("cpus-per-task", &a.cpus_per_task),
        ("constraint", &a.constraint),
        ("ntasks", &a.ntasks),
        ("array-limit", &a.array_limit),
        ("launcher", &a.launcher),
        ("mpi", &a.mpi),
        ("seconds-per-step", &a.seconds_per_step),
        ("time-factor", &a.time_factor),
    ];
    let mut flags: Vec<(&str, String)> = one.iter().filter_map(|(k, v)| v.as_ref().map(|v| (*k, v.clone()))).collect();
    flags.extend(a.sbatch.iter().map(|l| ("sbatch", l.clone())));
    flags.extend(a.setup.iter().map(|l| ("setup", l.clone())));
    Ok(capflow::sweep::slurm::Options {
        flags: capflow::sweep::settings::Settings::from_flags(&flags)?,
        dry_run: a.dry_run,
        wait: a.wait,
    })
}

/// `capflow mobility`: hand the query to `capflow::mobility`.
fn cmd_mobility(a: MobilityArgs) -> i32 {
    let q = capflow::mobility::Query {
        scene: a.scene,
        law: a.law,
        radius_ratio: a.radius_ratio,
        preinflation: a.preinflation,
        beta: a.beta,
        ca_s: a.ca_s,
    };
    match capflow::mobility::command(a.map.as_deref(), &q, a.json) {
        Ok(line) => {
            println!("{line}");
            0
        }
        Err(e) => {
            eprintln!("{e}");
            e.exit_code()
        }
    }
}

fn load_case(path: Option<&Path>, set: &[String]) -> Result<Case> {
    match path {
        Some(p) => case::load(p, set),
        None => case::from_str(DEFAULT_CASE, "default scene (cases/constricted_channel_coarse.toml)", set),
    }
}

/// Initialise PETSc, report an error that happened before (on rank 0 only), run `body`.
fn with_petsc(cli: &[String], case_options: &str, early: Option<Error>, body: impl FnOnce(&Petsc) -> Result<()>) -> i32 {
    let petsc = match Petsc::init(cli, case_options) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: PETSc initialisation failed: {}", e.message);
            return 3;
        }
    };
    let result = match early {
        Some(e) => Err(e),
        None => body(&petsc),
    };
    let code = match &result {
        Ok(()) => 0,
        Err(e) => {
            if petsc.rank() == 0 {
                eprintln!("{e}");
            }
            e.exit_code()
        }
    };
    if petsc.rank() == 0 {
        let unused = petsc.unused_options();
        if !unused.is_empty() {
            eprintln!("warning: PETSc options never used: {}", unused.join(" "));
        }
    }
    drop(petsc);
    code
}

/// Read DIR/checkpoint.h5 and the case stored in it.
fn load_restart(dir: &Path, set: &[String]) -> Result<(Case, capflow::output::Checkpoint)> {
    let path = dir.join("checkpoint.h5");
    if !path.exists() {
        return Err(Error::Input(format!("--restart {}: no checkpoint.h5 there", dir.display())));
    }
    let ck = capflow::output::read_checkpoint(&path)
        .map_err(|e| Error::Input(format!("--restart {}: {}", dir.display(), e.0)))?;
    let text = ck.meta["case"].as_str().unwrap_or_default().to_string();
    let case = case::from_str(&text, &format!("{} (case of the checkpoint)", path.display()), set)?;
    Ok((case, ck))
}

fn cmd_run(a: RunArgs) -> i32 {
    capflow::sweep::local::tie_to_sweep();
    let mut checkpoint = None;
    let loaded = match &a.restart {
        Some(dir) => load_restart(dir, &a.set).map(|(c, k)| {
            checkpoint = Some(k);
            c
        }),
        None => load_case(a.case.as_deref(), &a.set),
    };
    let opts = loaded.as_ref().map(|c| c.petsc_options.clone()).unwrap_or_default();
    let out = a.out.clone().or_else(|| a.restart.clone()).unwrap_or_else(|| PathBuf::from("out"));
    let (case, early) = match loaded {
        Ok(c) => (Some(c), None),
        Err(e) => (None, Some(e)),
    };
    with_petsc(&a.petsc, &opts, early, |petsc| {
        let Some(case) = case else { return Err(Error::Input("no case to run".into())) };
        let ok = if petsc.rank() == 0 { case::prepare_output_dir(&out).err() } else { None };
        let failed = capflow::petsc::reduce_max(petsc.world(), &[if ok.is_some() { 1.0 } else { 0.0 }]);
        if let Some(e) = ok {
            return Err(e);
        }
        if failed[0] > 0.0 {
            return Err(Error::Input(format!("--out {}: not writable", out.display())));
        }
        let start = match &checkpoint {
            Some(k) => run::Start::Restart(k),
            None => run::Start::Fresh,
        };
        run::run_case(petsc, &case, &out, start).map(|_| ())
    })
}

fn cmd_check(path: &Path, set: &[String], ranks: Option<usize>) -> i32 {
    let launched = std::env::var("OMPI_COMM_WORLD_SIZE").ok().and_then(|n| n.parse().ok());
    let ranks = ranks.or(launched).unwrap_or(1);
    match case::load(path, set).and_then(|c| case::check_ranks(&c, ranks).map(|_| c)) {
        Ok(c) => {
            print!("{}", case::describe(&c));
            for w in case::warnings(&c) {
                eprintln!("warning: {w}");
            }
            0
        }
        Err(e) => {
            eprintln!("{e}");
            e.exit_code()
        }
    }
}

fn cmd_mms(geometry: GeometryArg, levels: usize, grading: Grading, json: Option<PathBuf>, petsc_opts: &[String]) -> i32 {
    let ratio_ok = |r: f64| (1.0..=1000.0).contains(&r);
    let early = if levels < 2 || levels > 7 {
        Some(Error::Input(format!("--levels {levels}: allowed 2..=7")))
    } else if !ratio_ok(grading.wall_ratio) {
        Some(Error::Input(format!("--wall-grading {}: a ratio of element sizes; allowed 1 (uniform) to 1000", grading.wall_ratio)))
    } else if !ratio_ok(grading.throat_ratio) {
        Some(Error::Input(format!("--throat-refinement {}: a ratio of element sizes; allowed 1 (uniform) to 1000", grading.throat_ratio)))
    } else if !(grading.throat_width > 0.0 && grading.throat_width <= 0.5) {
        Some(Error::Input(format!("--throat-width {}: half width of the refined band in units of L; allowed (0, 0.5]", grading.throat_width)))
    } else {
        None
    };
    let g = match geometry {
        GeometryArg::Planar => Geometry::Planar,
        GeometryArg::Axisymmetric => Geometry::Axisymmetric,
    };
    with_petsc(petsc_opts, "", early, |petsc| {
        let lv = verify::mms::study(petsc, g, levels, &grading)?;
        if petsc.rank() == 0 {
            let graded = if grading.is_graded() {
                format!(", rows graded {} to the wall, columns {}× denser at the throat", grading.wall_ratio, grading.throat_ratio)
            } else {
                String::new()
            };
            println!("manufactured solution, {:?}, inertia on, curved constricted mesh (β = {}){graded}:", g, verify::mms::BETA);
            print!("{}", verify::mms::table(&lv));
            if let Some(p) = &json {
                capflow::output::write_json_atomic(p, &verify::mms::to_json(&lv))
                    .map_err(|e| Error::Input(format!("--json {}: {}", p.display(), e.0)))?;
            }
        }
        Ok(())
    })
}

fn cmd_viscosity(levels: usize, ratio: f64, width: f64, json: Option<PathBuf>, petsc_opts: &[String]) -> i32 {
    let early = if !(2..=6).contains(&levels) {
        Some(Error::Input(format!("--levels {levels}: allowed 2..=6")))
    } else if !(0.01..=100.0).contains(&ratio) {
        Some(Error::Input(format!("--ratio {ratio}: λ = μ_in/μ_out; allowed 0.01 ..= 100")))
    } else if !(0.0..=4.0).contains(&width) {
        Some(Error::Input(format!("--width {width}: half-width in element sizes; allowed 0 ..= 4")))
    } else {
        None
    };
    with_petsc(petsc_opts, "", early, |petsc| {
        let studies = verify::viscous::all(petsc, levels, ratio, width)?;
        if petsc.rank() == 0 {
            for (_, what, lv) in &studies {
                println!("{what}:");
                print!("{}", verify::viscous::table(lv));
            }
            if let Some(p) = &json {
                let v: serde_json::Map<String, serde_json::Value> =
                    studies.iter().map(|(name, _, lv)| (name.clone(), verify::viscous::to_json(lv))).collect();
                capflow::output::write_json_atomic(p, &serde_json::Value::Object(v))
                    .map_err(|e| Error::Input(format!("--json {}: {}", p.display(), e.0)))?;
            }
        }
        Ok(())
    })
}

fn cmd_laws(poisson: f64) -> i32 {
    if !(0.0..0.5).contains(&poisson) {
        eprintln!("error: --poisson {poisson}: must lie in [0, 0.5)");
        return 2;
    }
    print!("{}", capflow::membrane::laws::table(poisson));
    0
}

fn parse_mesh(m: &str) -> Result<(usize, usize)> {
    let bad = || Error::Input(format!("--mesh {m:?}: expected NEYxNEX, e.g. 27x243"));
    let (a, b) = m.split_once('x').ok_or_else(bad)?;
    let ney: usize = a.trim().parse().map_err(|_| bad())?;
    let nex: usize = b.trim().parse().map_err(|_| bad())?;
    if ney == 0 || nex == 0 {
        return Err(bad());
    }
    Ok((nex, ney))
}

fn cmd_bench(meshes: &[String], steps: usize, dt: f64, repeats: usize, json: Option<PathBuf>, petsc_opts: &[String]) -> i32 {
    let parsed: Result<Vec<(usize, usize)>> = meshes.iter().map(|m| parse_mesh(m)).collect();
    let early = match (&parsed, steps, repeats) {
        (Err(e), _, _) => Some(Error::Input(e.to_string().trim_start_matches("error: ").to_string())),
        (_, 0, _) => Some(Error::Input("--steps 0: need at least 2 steps".into())),
        (_, _, 0) => Some(Error::Input("--repeats 0: need at least 1".into())),
        _ if !(dt > 0.0 && dt.is_finite()) => Some(Error::Input(format!("--dt {dt}: must be positive"))),
        _ => None,
    };
    with_petsc(petsc_opts, "", early, |petsc| {
        let mut results = Vec::new();
        for &(nex, ney) in parsed.as_deref().unwrap_or_default() {
            if petsc.rank() == 0 {
                eprintln!("bench: {ney}x{nex} on {} rank(s)...", petsc.size());
            }
            results.push(bench::bench_mesh(petsc, nex, ney, dt, steps.max(2), repeats)?);
        }
        if petsc.rank() == 0 {
            print!("{}", bench::markdown(&results));
            if let Some(p) = &json {
                capflow::output::write_json_atomic(p, &serde_json::Value::Array(results))
                    .map_err(|e| Error::Input(format!("--json {}: {}", p.display(), e.0)))?;
            }
        }
        Ok(())
    })
}
