//! The path past MUMPS: a Schur-complement fieldsplit with BoomerAMG on the velocity block
//! (block size 2, near-null space) and the exact block inverse of the pressure mass matrix,
//! chosen from the options database alone, gives the MUMPS ΔPc, and its FGMRES iterations stay
//! bounded as the mesh is refined.

mod common;
use common::*;

/// The options line of docs/performance.md, without its linear tolerance.
const FIELDSPLIT: &[&str] = &[
    "-ksp_type", "fgmres", "-ksp_gmres_restart", "200",
    "-pc_type", "fieldsplit", "-pc_fieldsplit_type", "schur", "-pc_fieldsplit_schur_fact_type", "upper",
    "-fieldsplit_u_ksp_type", "preonly", "-fieldsplit_u_pc_type", "hypre", "-fieldsplit_u_pc_hypre_type", "boomeramg",
    "-fieldsplit_u_pc_hypre_boomeramg_coarsen_type", "HMIS", "-fieldsplit_u_pc_hypre_boomeramg_interp_type", "ext+i",
    "-fieldsplit_u_pc_hypre_boomeramg_strong_threshold", "0.5",
    "-fieldsplit_p_ksp_type", "preonly", "-fieldsplit_p_pc_type", "pbjacobi",
    "-ksp_converged_reason",
];

/// Run `case_name` steady on `ranks` ranks with the `--set` overrides `sets` and `petsc`
/// options; returns (summary, stdout, stderr).
fn run(ranks: usize, tag: &str, case_name: &str, sets: &[&str], petsc: &[&str]) -> (serde_json::Value, String, String) {
    let dir = out_dir(tag);
    let (c, d) = (case(case_name), dir.display().to_string());
    let mut args = vec!["run", c.as_str(), "--out", d.as_str()];
    for s in sets {
        args.extend_from_slice(&["--set", s]);
    }
    args.push("--");
    args.extend_from_slice(petsc);
    let o = capflow(ranks, &args);
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout).to_string(), String::from_utf8_lossy(&o.stderr).to_string());
    assert!(o.status.success(), "{tag}: exit {:?}\n{stdout}\n{stderr}", o.status.code());
    (summary(&dir), stdout, stderr)
}

/// The iterations of every converged linear solve (`-ksp_converged_reason` lines).
fn linear_iterations(stdout: &str) -> Vec<usize> {
    stdout
        .lines()
        .filter(|l| l.contains("Linear solve converged"))
        .filter_map(|l| l.split_whitespace().last()?.parse().ok())
        .collect()
}

/// Serial and on 2 ranks: ΔPc with the fieldsplit equals the MUMPS ΔPc within the Newton
/// tolerance (1e-8 relative; it comes out ~1e-12), every linear solve was iterative (more
/// than one FGMRES iteration: not an LU), every fieldsplit option was used (the velocity
/// and pressure index sets reached the PC, so its sub-solvers exist), and `-ksp_view` shows
/// the velocity block with block size 2 and its near-null space, M_p/μ with block size 3.
#[test]
fn fieldsplit_gives_the_mumps_dp_c() {
    let (channel, mesh) = ("verify/single_phase_channel.toml", ["mesh.nex=81", "mesh.ney=9"]);
    let tight: Vec<&str> = FIELDSPLIT.iter().copied().chain(["-ksp_rtol", "1e-8", "-ksp_view"]).collect();
    for ranks in [1, 2] {
        let (lu, _, _) = run(ranks, &format!("fieldsplit_mumps_np{ranks}"), channel, &mesh, &["-ksp_converged_reason"]);
        let (fs, stdout, stderr) = run(ranks, &format!("fieldsplit_np{ranks}"), channel, &mesh, &tight);
        let (a, b) = (num(&lu, "dp_c"), num(&fs, "dp_c"));
        eprintln!("{ranks} rank(s): dp_c MUMPS {a:.15e}, fieldsplit {b:.15e}");
        assert!(((a - b) / a).abs() < 1e-8, "{ranks} rank(s): fieldsplit dp_c {b} vs MUMPS {a}");
        assert!(rel(a, 0.2504) < 1e-3, "dp_c {a}");
        let its = linear_iterations(&stdout);
        assert!(!its.is_empty() && its.iter().all(|&n| n > 1), "{ranks} rank(s): FGMRES iterations {its:?}\n{stdout}");
        assert!(!stderr.contains("never used"), "{ranks} rank(s): unused options\n{stderr}");
        for shown in ["bs=2", "has attached near null space", "type: pbjacobi"] {
            assert!(stdout.contains(shown), "{ranks} rank(s): -ksp_view lacks {shown:?}\n{stdout}");
        }
        let lines: Vec<&str> = stdout.lines().collect();
        let blocked_mass = lines.windows(2).any(|w| w[0].trim_end().ends_with(", bs=3") && !w[1].contains("nonzeros=0,"));
        assert!(blocked_mass, "{ranks} rank(s): no nonzero matrix with block size 3 (M_p/μ)\n{stdout}");
    }
}

/// The steady constricted channel at 27×243 and 54×486 on 2 ranks, the linear tolerance of
/// docs/performance.md (1e-6): the most FGMRES iterations of a Newton iteration grow by at most
/// 1.5× from one mesh to the next (measured: 30 → 32, 1.07×; with block size 1 and Jacobi on
/// M_p it was 96 → 187), and stay at most 40 at 27×243 and 45 at 54×486 (measured 30 and 32:
/// the margin is for another CPU's round-off, far below the 96 and 187 of the scalar AMG).
/// ΔPc is the MUMPS value of docs/performance.md on both meshes.
#[test]
fn fieldsplit_iterations_grow_slowly_under_refinement() {
    let opts: Vec<&str> = FIELDSPLIT.iter().copied().chain(["-ksp_rtol", "1e-6"]).collect();
    let mut worst = Vec::new();
    for (mesh, bound) in [(["mesh.ney=27", "mesh.nex=243"], 40), (["mesh.ney=54", "mesh.nex=486"], 45)] {
        let sets = [&["capsule=none", "time=none"][..], &mesh[..]].concat();
        let tag = format!("fieldsplit_growth_{}", mesh[0].trim_start_matches("mesh.ney="));
        let (s, stdout, stderr) = run(2, &tag, "constricted_channel.toml", &sets, &opts);
        let its = linear_iterations(&stdout);
        eprintln!("{mesh:?}: FGMRES iterations {its:?}, dp_c {}", num(&s, "dp_c"));
        assert!(its.len() >= 2, "{mesh:?}: linear solves {its:?}\n{stdout}");
        let most = *its.iter().max().unwrap();
        assert!(most <= bound, "{mesh:?}: {most} FGMRES iterations (bound {bound}): {its:?}");
        assert!(rel(num(&s, "dp_c"), 0.2503984) < 1e-5, "{mesh:?}: dp_c {}", num(&s, "dp_c"));
        assert!(!stderr.contains("never used"), "{mesh:?}: unused options\n{stderr}");
        worst.push(most);
    }
    let growth = worst[1] as f64 / worst[0] as f64;
    assert!(growth <= 1.5, "FGMRES iterations {} → {}: {growth:.2}× per refinement", worst[0], worst[1]);
}
