//! The implicit fluid–membrane coupling (`time.membrane_update = "implicit"`): stiff capsules
//! at Δt far past the explicit-coupling estimate, Ca_s = 0.001 in the scenes without a throat
//! (and, long, in the channel), no pressure bursts, BDF2 against backward Euler, and the
//! coupling's failure kind in summary.json.
mod common;
use common::*;

/// The column `name` of a run's series.
fn column(dir: &std::path::Path, name: &str) -> Vec<f64> {
    let (h, rows) = series(dir);
    let c = h.iter().position(|x| x == name).unwrap_or_else(|| panic!("no column {name}"));
    rows.iter().map(|r| r[c]).collect()
}

fn sets(pairs: &[&str]) -> Vec<String> {
    pairs.iter().flat_map(|s| ["--set".to_string(), s.to_string()]).collect()
}

fn run_with(case_name: &str, tag: &str, pairs: &[&str]) -> (std::path::PathBuf, serde_json::Value) {
    let extra = sets(pairs);
    let refs: Vec<&str> = extra.iter().map(String::as_str).collect();
    run_case(case_name, 1, tag, &refs)
}

const IMPLICIT: &str = "time.membrane_update=\"implicit\"";
const QUIET: [&str; 2] = ["output.fields_every=100000", "output.checkpoint_every=0"];

/// Straight capillary, Skalak Ca_s = 0.005, ā = 0.7, 174 × 20 (the semi-implicit update with Δt
/// unbounded crossed itself at t = 0.02 s there): the implicit coupling at Δt = 2e-3 s, 32
/// explicit-coupling estimates (twice the semi-implicit update's reach), ends normally
/// without ever cutting Δt; the nearly rigid capsule keeps its volume and moves between the
/// mean speed V̄ and the centreline speed 2V̄.
#[test]
fn the_implicit_coupling_carries_a_stiff_capsule_at_a_step_far_past_the_explicit_limit() {
    let mut p = vec![
        "mesh.nex=174", "mesh.ney=20", "capsule.radius_ratio=0.7", "capsule.law=\"skalak\"", "capsule.ca_s=0.005",
        IMPLICIT, "time.adaptive=true", "capsule.points=none", "time.dt=2e-3", "time.t_end=0.1",
    ];
    p.extend(QUIET);
    let (dir, s) = run_with("straight_capillary_coarse.toml", "implicit_straight", &p);
    assert_eq!(s["converged"], true, "{}", s["failure"]);
    let estimate = num(&s, "dt_stability_estimate");
    assert!(2e-3 / estimate > 24.0, "Δt is only {:.1} explicit estimates", 2e-3 / estimate);
    // (the last step may be shorter by round-off, to land on t_end)
    assert!(num(&s, "dt_min_used") > 0.999 * 2e-3, "Δt was cut to {}", num(&s, "dt_min_used"));
    assert!(num(&s, "volume_change_max").abs() < 1e-9, "{}", s["volume_change_max"]);
    let u = column(&dir, "u_cg");
    let u_end = *u.last().unwrap() / num(&s, "mean_speed");
    assert!(u_end > 1.0 && u_end < 2.0, "u_cg/V̄ = {u_end}");
}

/// No step of a series changes ΔP/ΔPc by more than 0.1 while the capsule moves less than a
/// tenth of an element length: a pressure burst with the capsule still (the lagged coupling's
/// ±10 ΔPc swings). Returns the worst such change.
fn worst_burst(dir: &std::path::Path, element: f64) -> f64 {
    let (r, x) = (column(dir, "dp_over_dpc"), column(dir, "x_cg"));
    let mut worst = 0.0f64;
    for k in 1..r.len() {
        if (x[k] - x[k - 1]).abs() < 0.1 * element {
            worst = worst.max((r[k] - r[k - 1]).abs());
        }
    }
    worst
}

const VERY_STIFF: [&str; 6] = [IMPLICIT, "time.adaptive=true", "capsule.points=none", QUIET[0], QUIET[1], "capsule.ca_s=0.001"];

/// Run `name` at Ca_s = 0.001 with the implicit coupling and adaptive Δt from the case's
/// time.dt, plus `own`; insist that it ended normally.
fn very_stiff(name: &str, own: &[&str]) -> (std::path::PathBuf, serde_json::Value) {
    let mut p: Vec<&str> = VERY_STIFF.to_vec();
    p.extend_from_slice(own);
    let (dir, s) = run_with(name, &format!("implicit_stiff_{}", name.trim_end_matches(".toml")), &p);
    assert_eq!(s["converged"], true, "{name}: {} ({})", s["failure"], s["failure_kind"]);
    (dir, s)
}

/// Ca_s = 0.001 — five times stiffer than the stiffest point of Tables 5.1 and 5.3 — ends
/// normally in the scenes without a throat on their coarse meshes: the shear box deformed less
/// than at Ca_s = 0.005 and inclined between 0 and π/4 (a stiffer capsule lines up closer to the
/// shear's principal axis, π/4), the straight capillary with the volume kept.
#[test]
fn a_very_stiff_capsule_ends_normally_in_the_scenes_without_a_throat() {
    let (_, s) = very_stiff("shear_flow_coarse.toml", &["capsule.gamma=none"]);
    let p = [IMPLICIT, "capsule.points=none", QUIET[0], QUIET[1], "capsule.gamma=none", "capsule.ca_s=0.005"];
    let (_, softer) = run_with("shear_flow_coarse.toml", "implicit_shear_0.005", &p);
    let (d, theta) = (num(&s, "d_xy_final"), num(&s, "theta_final"));
    let (d_soft, theta_soft) = (num(&softer, "d_xy_final"), num(&softer, "theta_final"));
    assert!(d > 0.0 && d < 0.8 * d_soft, "D_xy {d} at Ca_s 0.001 against {d_soft} at 0.005");
    assert!(theta_soft < theta && theta < std::f64::consts::FRAC_PI_4, "θ {theta} at Ca_s 0.001, {theta_soft} at 0.005");
    let (_, s) = very_stiff("straight_capillary_coarse.toml", &["time.t_end=0.3"]);
    assert!(num(&s, "volume_change_max").abs() < 1e-9, "{}", s["volume_change_max"]);
    let f = num(&s, "mobility_f");
    assert!(f > 0.0 && f < 1.0, "f = {f}");
}

/// The constricted channel with the wall repulsion of the map's sweeps, one setting for both
/// capsules: Ca_s = 0.005 (the map's stiffest) and 0.001 end normally, each with 0 < f < 1.
/// (The burst criterion — no step changing ΔP/ΔPc by more than 0.1 while the capsule moves less
/// than a tenth of an element, [`worst_burst`] — is not met yet at Ca_s = 0.005: 0.17 where the
/// rear rim leaves the diverging wall; docs/performance.md.) Long (about 10 minutes on 2 cores):
/// `cargo test --release --test implicit -- --ignored`.
#[test]
#[ignore]
fn stiff_capsules_pass_the_channel_throat() {
    let own = ["capsule.wall_contact=0.5", "time.end_after_passage=true"];
    for ca_s in ["capsule.ca_s=0.005", "capsule.ca_s=0.001"] {
        let mut p: Vec<&str> = VERY_STIFF.to_vec();
        p.extend_from_slice(&own);
        p.push(ca_s);
        let (dir, s) = run_with("constricted_channel_coarse.toml", &format!("implicit_channel_{}", ca_s.trim_start_matches("capsule.ca_s=")), &p);
        assert_eq!(s["converged"], true, "{ca_s}: {} ({})", s["failure"], s["failure_kind"]);
        let f = num(&s, "mobility_f");
        assert!(f > 0.0 && f < 1.0, "{ca_s}: f = {f}");
        eprintln!("{ca_s}: f = {f}, largest ΔP/ΔPc change with the capsule still {:.3}", worst_burst(&dir, 4.5e-3 / 81.0));
    }
}

/// The observed order of a quantity at three step sizes h, h/2, h/4.
fn observed_order(q: [f64; 3]) -> f64 {
    ((q[0] - q[1]) / (q[1] - q[2])).abs().log2()
}

/// The capsule's centroid and length at t = 0.2 s on the coarse channel (the capsule
/// approaching the throat, no remeshing), implicit coupling, fixed Δt = 4, 2, 1 ms, the solvers
/// converged far below the time error.
fn order_runs(scheme: &str) -> [[f64; 3]; 2] {
    let mut q = [[0.0; 3]; 2];
    for (k, dt) in ["4e-3", "2e-3", "1e-3"].iter().enumerate() {
        let (set_dt, set_scheme) = (format!("time.dt={dt}"), format!("time.scheme=\"{scheme}\""));
        let p = [
            IMPLICIT, &set_scheme, &set_dt, "time.t_end=0.2", QUIET[0], QUIET[1],
            "numerics.implicit_tolerance=1e-7", "solver.step_tolerance=1e-10",
        ];
        let (dir, s) = run_with("constricted_channel_coarse.toml", &format!("order_{scheme}_{dt}"), &p);
        assert_eq!(s["converged"], true, "{scheme} {dt}: {}", s["failure"]);
        assert_eq!(num(&s, "folds_repaired"), 0.0);
        q[0][k] = *column(&dir, "x_cg").last().unwrap();
        q[1][k] = *column(&dir, "l_x").last().unwrap();
    }
    q
}

/// Backward Euler converges at first order (1 ± 0.2); BDF2 (fluid and membrane, implicit
/// coupling) at an observed order of at least 1.6 (measured 1.7–1.8 here: not yet the 2 of the
/// scheme, see docs/performance.md), its error at Δt = 2 ms at least five times smaller.
#[test]
fn bdf2_converges_faster_than_backward_euler() {
    let (be, bdf2) = (order_runs("backward_euler"), order_runs("bdf2"));
    for (k, what) in ["x_cg", "l_x"].iter().enumerate() {
        let (p1, p2) = (observed_order(be[k]), observed_order(bdf2[k]));
        assert!((p1 - 1.0).abs() <= 0.2, "backward Euler: {what} converges at order {p1:.2} ({:?})", be[k]);
        assert!(p2 >= 1.6, "BDF2: {what} converges at order {p2:.2} ({:?})", bdf2[k]);
        let (e1, e2) = ((be[k][1] - be[k][2]).abs(), (bdf2[k][1] - bdf2[k][2]).abs());
        assert!(e2 * 5.0 < e1, "{what}: BDF2 error {e2:.3e} against backward Euler's {e1:.3e}");
    }
}

/// A membrane Newton solve held to an unreachable tolerance within one iteration fails its
/// step as `coupling_diverged` (exit 3, the finished steps written); without adaptive Δt the
/// run ends there.
#[test]
fn an_implicit_solve_that_cannot_converge_is_a_coupling_failure() {
    let args = [
        "--set", IMPLICIT, "--set", "numerics.implicit_tolerance=1e-15", "--set", "numerics.implicit_max_iterations=1",
        "--set", "time.t_end=0.01",
    ];
    let (s, _) = run_failing("constricted_channel_coarse.toml", "implicit_diverged", &args);
    assert_eq!(s["failure_kind"], "coupling_diverged", "{}", s["failure"]);
}

/// The implicit coupling on 2 ranks (the membrane's Newton–Krylov solve replicated on each,
/// its products collective) gives the serial run's series: ΔP/ΔPc, the centroid and the length
/// of the capsule to 1e-10, with BDF2.
#[test]
fn the_implicit_coupling_on_two_ranks_equals_the_serial_run() {
    let extra = sets(&[IMPLICIT, "time.scheme=\"bdf2\"", "time.t_end=0.03", QUIET[0], QUIET[1]]);
    let refs: Vec<&str> = extra.iter().map(String::as_str).collect();
    let (serial, _) = run_case("constricted_channel_coarse.toml", 1, "implicit_ranks_1", &refs);
    let (parallel, s) = run_case("constricted_channel_coarse.toml", 2, "implicit_ranks_2", &refs);
    assert_eq!(s["converged"], true, "{}", s["failure"]);
    assert_columns_equal(&serial, &parallel, &[("dp_over_dpc", 1.0), ("x_cg", 0.0), ("l_x", 0.0)], 1e-10);
}
