//! The path past MUMPS: a Schur-complement fieldsplit with BoomerAMG on
//! the velocity block, chosen from the options database alone, gives the MUMPS ΔPc.

mod common;
use common::*;

/// The options line of docs/performance.md (with a tight linear tolerance).
const FIELDSPLIT: &[&str] = &[
    "-ksp_type", "fgmres", "-ksp_gmres_restart", "200", "-ksp_rtol", "1e-8",
    "-pc_type", "fieldsplit", "-pc_fieldsplit_type", "schur", "-pc_fieldsplit_schur_fact_type", "upper",
    "-fieldsplit_u_ksp_type", "preonly", "-fieldsplit_u_pc_type", "hypre", "-fieldsplit_u_pc_hypre_type", "boomeramg",
    "-fieldsplit_u_pc_hypre_boomeramg_coarsen_type", "HMIS", "-fieldsplit_u_pc_hypre_boomeramg_interp_type", "ext+i",
    "-fieldsplit_u_pc_hypre_boomeramg_strong_threshold", "0.5",
    "-fieldsplit_p_ksp_type", "preonly", "-fieldsplit_p_pc_type", "jacobi",
    "-ksp_converged_reason",
];

/// Run the coarse single-phase channel (81 × 9, steady) on `ranks` ranks with `petsc`
/// options; returns (summary, stdout, stderr).
fn run(ranks: usize, tag: &str, petsc: &[&str]) -> (serde_json::Value, String, String) {
    let dir = out_dir(tag);
    let (c, d) = (case("verify/single_phase_channel.toml"), dir.display().to_string());
    let mut args = vec!["run", c.as_str(), "--out", d.as_str(), "--set", "mesh.nex=81", "--set", "mesh.ney=9", "--"];
    args.extend_from_slice(petsc);
    let o = capflow(ranks, &args);
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout).to_string(), String::from_utf8_lossy(&o.stderr).to_string());
    assert!(o.status.success(), "{tag}: exit {:?}\n{stdout}\n{stderr}", o.status.code());
    (summary(&dir), stdout, stderr)
}

/// Serial and on 2 ranks: ΔPc with the fieldsplit equals the MUMPS ΔPc within the Newton
/// tolerance (1e-8 relative; it comes out ~1e-12), every linear solve was iterative (more
/// than one FGMRES iteration: not an LU), and every fieldsplit option was used (the velocity
/// and pressure index sets reached the PC, so its sub-solvers exist).
#[test]
fn fieldsplit_gives_the_mumps_dp_c() {
    for ranks in [1, 2] {
        let (lu, _, _) = run(ranks, &format!("fieldsplit_mumps_np{ranks}"), &["-ksp_converged_reason"]);
        let (fs, stdout, stderr) = run(ranks, &format!("fieldsplit_np{ranks}"), FIELDSPLIT);
        let (a, b) = (num(&lu, "dp_c"), num(&fs, "dp_c"));
        eprintln!("{ranks} rank(s): dp_c MUMPS {a:.15e}, fieldsplit {b:.15e}");
        assert!(((a - b) / a).abs() < 1e-8, "{ranks} rank(s): fieldsplit dp_c {b} vs MUMPS {a}");
        assert!(rel(a, 0.2504) < 1e-3, "dp_c {a}");
        let its: Vec<usize> = stdout
            .lines()
            .filter(|l| l.contains("Linear solve converged"))
            .filter_map(|l| l.split_whitespace().last()?.parse().ok())
            .collect();
        assert!(!its.is_empty() && its.iter().all(|&n| n > 1), "{ranks} rank(s): FGMRES iterations {its:?}\n{stdout}");
        assert!(!stderr.contains("never used"), "{ranks} rank(s): unused options\n{stderr}");
    }
}
