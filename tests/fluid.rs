//! The fluid foundation: exact solutions, the constricted channel and capillary
//! against lubrication theory and under refinement, serial against 2 ranks, reuse.

mod common;
use common::*;


/// Poiseuille is in the discrete space: nodal velocity and pressure to round-off, and
/// ΔP = 3 μ V̄ L / Hs² = 0.054 Pa.
#[test]
fn poiseuille_channel_is_exact() {
    let (_, s) = run_case("verify/poiseuille_channel.toml", 1, "poiseuille_channel", &[]);
    assert!(num(&s, "error_u_max") < 1e-9, "{s}");
    assert!(num(&s, "error_p_max") < 1e-9, "{s}");
    assert!(rel(num(&s, "dp_c"), 0.054) < 1e-9, "dp_c = {}", num(&s, "dp_c"));
}

/// Straight pipe: ΔP = 8 μ V̄ L / Rs² = 0.144 Pa.
#[test]
fn poiseuille_pipe_is_exact() {
    let (_, s) = run_case("verify/poiseuille_pipe.toml", 1, "poiseuille_pipe", &[]);
    assert!(num(&s, "error_u_max") < 1e-9, "{s}");
    assert!(num(&s, "error_p_max") < 1e-9, "{s}");
    assert!(rel(num(&s, "dp_c"), 0.144) < 1e-9, "dp_c = {}", num(&s, "dp_c"));
}

/// Linear shear u = k y in the shear box.
#[test]
fn linear_shear_is_exact() {
    let (_, s) = run_case("verify/linear_shear.toml", 1, "linear_shear", &[]);
    assert!(num(&s, "error_u_max") < 1e-9, "{s}");
    assert!(num(&s, "error_p_max") < 1e-9, "{s}");
}

/// Single-phase constricted channel and capillary at the thesis meshes: ΔPc within 1% of the
/// value at twice the resolution and within 5% of lubrication theory; centreline throat speed
/// within 3% of the local Poiseuille peak (1.5/β V̄ planar, 2/β² V̄ axisymmetric); 2 ranks
/// give the serial ΔPc to 1e-8 with the dofs really split.
#[test]
fn single_phase_constricted_channel_and_capillary() {
    let beta: f64 = 0.43;
    for (name, tag, lub, peak, fine) in [
        ("verify/single_phase_channel.toml", "sp_channel", 0.2458, 1.5 / beta, ["--set", "mesh.nex=486", "--set", "mesh.ney=54"]),
        ("verify/single_phase_capillary.toml", "sp_capillary", 1.2502, 2.0 / (beta * beta), ["--set", "mesh.nex=522", "--set", "mesh.ney=58"]),
    ] {
        let (_, s) = run_case(name, 1, tag, &[]);
        let dp = num(&s, "dp_c");
        let (_, s2) = run_case(name, 1, &format!("{tag}_fine"), &fine);
        let dp2 = num(&s2, "dp_c");
        let v = num(&s, "mean_speed");
        let uc = num(&s, "u_centerline_throat");
        eprintln!("{tag}: dp_c = {dp:.6e} (fine {dp2:.6e}, lubrication {lub}), u_c/V = {:.4} (peak {peak:.4})", uc / v);
        assert!(rel(dp, dp2) < 0.01, "{tag}: dp_c {dp} vs fine {dp2}");
        assert!(rel(dp, lub) < 0.05, "{tag}: dp_c {dp} vs lubrication {lub}");
        assert!(rel(uc / v, peak) < 0.03, "{tag}: u_c/V {} vs {peak}", uc / v);
        let (_, p) = run_case(name, 2, &format!("{tag}_np2"), &[]);
        let per: Vec<u64> = p["ndofs_per_rank"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect();
        assert_eq!(per.len(), 2);
        assert!(per.iter().all(|&n| n > 0) && per.iter().sum::<u64>() == p["ndofs"].as_u64().unwrap());
        assert!(rel(num(&p, "dp_c"), dp) < 1e-8, "{tag}: 2 ranks {} vs serial {dp}", num(&p, "dp_c"));
    }
}

/// Transient start from rest: keeping the Jacobian and its factorisation gives the same
/// series as refreshing it every Newton iteration, and 2 ranks give the serial series.
#[test]
fn transient_reuse_and_parallel_agree() {
    let steps = ["--set", "time.t_end=0.1", "--set", "time.dt=5e-3", "--set", "solver.step_tolerance=1e-11"];
    let mut a = steps.to_vec();
    a.extend(["--set", "solver.reuse_jacobian=true"]);
    let mut b = steps.to_vec();
    b.extend(["--set", "solver.reuse_jacobian=false"]);
    let (da, sa) = run_case("verify/transient_channel_coarse.toml", 1, "transient_reuse", &a);
    let (db, sb) = run_case("verify/transient_channel_coarse.toml", 1, "transient_noreuse", &b);
    // 2 ranks at the default (looser) step tolerance against the serial run
    let (dd, _) = run_case("verify/transient_channel_coarse.toml", 1, "transient_default_np1", &steps[..4]);
    let (dc, _) = run_case("verify/transient_channel_coarse.toml", 2, "transient_np2", &steps[..4]);
    assert!(num(&sa, "jacobian_assemblies") < num(&sb, "jacobian_assemblies"));
    let (h, ra) = series(&da);
    let (_, rb) = series(&db);
    let (_, rc) = series(&dc);
    let (_, rd) = series(&dd);
    let col = h.iter().position(|c| c == "dp").unwrap();
    assert_eq!(ra.len(), 20);
    assert_eq!(ra.len(), rb.len());
    assert_eq!(ra.len(), rc.len());
    for k in 0..ra.len() {
        assert!(rel(ra[k][col], rb[k][col]) < 1e-8, "step {k}: reuse {} vs fresh {}", ra[k][col], rb[k][col]);
        assert!(rel(rd[k][col], rc[k][col]) < 1e-6, "step {k}: serial {} vs 2 ranks {}", rd[k][col], rc[k][col]);
        assert!(rel(rd[k][col], ra[k][col]) < 1e-5, "step {k}: default step tolerance {} vs tight {}", rd[k][col], ra[k][col]);
    }
    // the flow develops from rest: ΔP relaxes toward the steady ΔPc from above
    let last = ra.last().unwrap()[col];
    assert!(last > 0.0 && last.is_finite());
    for name in ["summary.json", "series.csv", "fields.h5", "fields.xdmf", "case.toml"] {
        assert!(da.join(name).exists(), "{name} missing");
    }
}

/// `capflow` with no arguments runs the default scene (the coarse constricted channel with
/// its capsule) into ./out.
#[test]
fn default_scene_runs_into_out() {
    let dir = out_dir("default_scene_cwd");
    std::fs::create_dir_all(&dir).unwrap();
    let o = std::process::Command::new(bin())
        .current_dir(&dir)
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .output()
        .expect("run capflow");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&dir.join("out"));
    assert_eq!(s["scene"], "constricted_channel");
    assert!(num(&s, "mobility_f") < 1.0);
    assert!(dir.join("out/fields.xdmf").exists());
}
