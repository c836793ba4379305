//! The capsule in planar flow: Laplace jump of a static prestressed capsule, the
//! passive tracer, the constricted channel and shear flow at coarse resolution, serial
//! against 2 ranks.

mod common;
use common::*;


/// Every column of two series agrees to `tol` relative to the column's largest value, or to
/// a physical floor where the column is only noise (ΔP of a static capsule, u_cg in shear).
fn assert_series_equal(a: &std::path::Path, b: &std::path::Path, tol: f64) {
    let columns = [
        ("dp", 1e-2),
        ("x_cg", 1e-3),
        ("u_cg", 1e-4),
        ("area_or_volume", 0.0),
        ("h_min", 1e-5),
        ("d_xy", 1e-2),
        ("theta", 1e-2),
        ("t1_max", 1e-2),
        ("l_x", 1e-4),
    ];
    assert_columns_equal(a, b, &columns, tol);
}

/// A prestressed capsule at rest: inner minus outer pressure is the Laplace jump T0 h / a
/// within 2%; T0/(Gs/h) = 0.399 at α = 0.1, ν = 0.499; spurious speeds small against the
/// thesis channel's V̄ = 1e-3 m/s.
#[test]
fn static_capsule_laplace_jump() {
    let (d1, s) = run_case("verify/static_capsule_planar.toml", 1, "static_np1", &[]);
    let pj = num(&s, "pressure_jump");
    let lj = num(&s, "laplace_jump");
    eprintln!("pressure jump {pj:.6e} Pa, Laplace {lj:.6e} Pa, spurious speed {:.3e} m/s", num(&s, "spurious_speed_max"));
    assert!(rel(pj, lj) < 0.02, "pressure jump {pj} vs Laplace {lj}");
    assert!((num(&s, "t0_over_gs_h") - 0.399).abs() < 5e-4);
    assert!(num(&s, "spurious_speed_max") < 0.05 * 1e-3);
    let (d2, _) = run_case("verify/static_capsule_planar.toml", 2, "static_np2", &[]);
    assert_series_equal(&d1, &d2, 1e-6);
}

/// A zero-stiffness tracer moves with the flow: centroid speed at the throat within 3% of
/// the single-phase centreline speed, area change below 0.5% without the correction.
#[test]
fn tracer_follows_the_centreline() {
    let (_, s) = run_case("verify/tracer_channel.toml", 1, "tracer", &[]);
    let u = num(&s, "u_cg_throat");
    let uc = num(&s, "u_centerline_throat");
    eprintln!("tracer: u_cg_throat {u:.6e}, centreline {uc:.6e}, volume change max {:.3e}", num(&s, "volume_change_max"));
    assert!(rel(u, uc) < 0.03, "u_cg_throat {u} vs centreline {uc}");
    assert!(num(&s, "volume_change_max").abs() < 0.005);
    assert_eq!(s["volume_correction"], "off");
}

/// The coarse constricted channel: ΔP/ΔPc rises to one peak as the capsule enters the throat
/// and falls back; f < 1; the area is held by the correction; 2 ranks equal serial.
#[test]
fn constricted_channel_coarse() {
    let (d1, s) = run_case("constricted_channel_coarse.toml", 1, "channel_np1", &[]);
    let (h, rows) = series(&d1);
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    let r: Vec<f64> = rows.iter().map(|x| x[col("dp_over_dpc")]).collect();
    let (kmax, &peak) = r.iter().enumerate().max_by(|a, b| a.1.partial_cmp(b.1).unwrap()).unwrap();
    eprintln!("peak ΔP/ΔPc {peak:.4} at step {kmax}, final {:.4}, f = {:.4}", r.last().unwrap(), num(&s, "mobility_f"));
    assert!(peak > 1.05, "no pressure peak: {peak}");
    assert!(kmax > 10 && kmax + 10 < r.len(), "peak at the start or end");
    assert!(r.last().unwrap() - 1.0 < 0.5 * (peak - 1.0), "ΔP/ΔPc does not return toward 1");
    // one peak: rises monotonically (up to small ripples) to it and falls after
    let rise_dips = r[..kmax].windows(2).filter(|w| w[1] < w[0] - 0.01 * (peak - 1.0)).count();
    assert!(rise_dips < 5, "ΔP/ΔPc oscillates before the peak");
    let f = num(&s, "mobility_f");
    assert!(f < 1.0 && f > 0.0);
    assert!(num(&s, "volume_change_max").abs() < 0.01);
    assert!((num(&s, "t0_over_gs_h") - 0.399).abs() < 5e-4);
    assert!(num(&s, "laplace_jump") > 0.0);
    let (d2, _) = run_case("constricted_channel_coarse.toml", 2, "channel_np2", &["--set", "time.t_end=0.6"]);
    let (d3, _) = run_case("constricted_channel_coarse.toml", 1, "channel_np1_short", &["--set", "time.t_end=0.6"]);
    assert_series_equal(&d3, &d2, 1e-6);
}

/// The impulsive start from rest does not decide ΔPmax: its ΔP ≈ ρ V̄ L/Δt (7.7 Pa against
/// ΔPc ≈ 0.25 Pa here) falls before the single-phase start-up reference has decayed, and f of
/// a run from rest equals that of the steady start within 0.5% (1.2e-4 measured). The measured
/// outlet pressure is in the series and stays a small fraction of ΔP (the traction condition
/// holds weakly).
#[test]
fn rest_and_steady_starts_give_the_same_mobility_factor() {
    let (_, steady) = run_case("constricted_channel_coarse.toml", 1, "channel_steady_start", &["--set", "time.t_end=1.2"]);
    let (d, rest) = run_case("constricted_channel_coarse.toml", 1, "channel_rest_start", &["--set", "time.t_end=1.2", "--set", "time.start=\"rest\""]);
    let (f_rest, f_steady) = (num(&rest, "mobility_f"), num(&steady, "mobility_f"));
    eprintln!("f rest {f_rest:.6}, steady {f_steady:.6}, start-up {:.4} s", num(&rest, "t_startup"));
    assert!(rel(f_rest, f_steady) < 5e-3, "f from rest {f_rest} against the steady start {f_steady}");
    assert!(num(&rest, "t_startup") > 0.0 && num(&steady, "t_startup") == 0.0);
    let (h, rows) = series(&d);
    let col = |n: &str| h.iter().position(|x| x == n).unwrap_or_else(|| panic!("no column {n}"));
    // the impulsive start is in the series, far above the peak that f comes from
    assert!(rows[0][col("dp")] > 5.0 * num(&rest, "dp_max"));
    let dp_c = num(&rest, "dp_c");
    let late = &rows[rows.len() / 2..];
    assert!(late.iter().all(|r| r[col("p_out")].abs() < 0.05 * dp_c), "outlet pressure not small against ΔPc");
    assert!(num(&rest, "p_out_mean").is_finite());
}

/// Shear flow, coarse: D_xy reaches a steady value, larger and less inclined at larger Γ;
/// 2 ranks equal serial.
#[test]
fn shear_flow_coarse() {
    let (d1, s1) = run_case("shear_flow_coarse.toml", 1, "shear_g0125", &[]);
    let (_, s2) = run_case("shear_flow_coarse.toml", 1, "shear_g125", &["--set", "capsule.gamma=0.125"]);
    let (h, rows) = series(&d1);
    let c = h.iter().position(|x| x == "d_xy").unwrap();
    let n = rows.len();
    let late: Vec<f64> = rows[n * 9 / 10..].iter().map(|r| r[c]).collect();
    let spread = late.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - late.iter().cloned().fold(f64::INFINITY, f64::min);
    let (d_lo, d_hi) = (num(&s1, "d_xy_final"), num(&s2, "d_xy_final"));
    let (t_lo, t_hi) = (num(&s1, "theta_final"), num(&s2, "theta_final"));
    eprintln!("Γ = 0.0125: D = {d_lo:.4}, θ = {t_lo:.4}; Γ = 0.125: D = {d_hi:.4}, θ = {t_hi:.4}; late spread {spread:.2e}");
    assert!(spread < 0.01 * d_lo, "D_xy not steady: spread {spread}");
    assert!(d_hi > d_lo && t_hi < t_lo);
    // no pressure drop in the shear box: f is undefined, written as null
    assert!(s1.get("mobility_f").is_some_and(|v| v.is_null()), "mobility_f: {:?}", s1.get("mobility_f"));
    assert!(s1.get("steady_change").is_none(), "steady_change is for the straight channel and capillary");
    let (d2, _) = run_case("shear_flow_coarse.toml", 2, "shear_np2", &["--set", "time.t_end=0.02"]);
    let (d3, _) = run_case("shear_flow_coarse.toml", 1, "shear_np1_short", &["--set", "time.t_end=0.02"]);
    assert_series_equal(&d3, &d2, 1e-6);
}

/// The semi-implicit membrane update carries a stiff capsule (Ca_s = 0.005, coarse channel) at
/// Δt = 1e-3 s, 16× the explicit-coupling estimate, where the explicit update fails within a
/// few steps (exit 3). Halving Δt twice, ΔP at t = 0.7 s (the capsule pressed into the throat)
/// converges at first order, as backward Euler does: the ratio of successive differences is
/// about 2 (1.79 measured; 2.02 for the next halving).
#[test]
fn semi_implicit_membrane_update_converges_at_first_order() {
    let stiff = ["--set", "capsule.ca_s=0.005", "--set", "time.t_end=0.7"];
    let out = out_dir("stiff_explicit");
    let o = out.display().to_string();
    let c = case("constricted_channel_coarse.toml");
    let mut args = vec!["run", c.as_str()];
    args.extend_from_slice(&stiff);
    args.extend_from_slice(&["--set", "time.membrane_update=\"explicit\"", "--out", &o]);
    let r = capflow(1, &args);
    assert_eq!(r.status.code(), Some(3), "the explicit update should fail: {}", String::from_utf8_lossy(&r.stderr));
    let mut dp = Vec::new();
    for (k, dt) in ["1e-3", "5e-4", "2.5e-4"].iter().enumerate() {
        let set_dt = format!("time.dt={dt}");
        let mut extra: Vec<&str> = stiff.to_vec();
        extra.extend_from_slice(&["--set", "time.membrane_update=\"semi-implicit\"", "--set", &set_dt]);
        let (d, s) = run_case("constricted_channel_coarse.toml", 1, &format!("stiff_si_{k}"), &extra);
        assert_eq!(s["converged"], true);
        assert_eq!(s["membrane_update"], "semi-implicit");
        assert!(num(&s, "volume_change_max").abs() < 1e-9);
        let (h, rows) = series(&d);
        let c = h.iter().position(|x| x == "dp").unwrap();
        dp.push(rows.last().unwrap()[c]);
    }
    let ratio = (dp[0] - dp[1]) / (dp[1] - dp[2]);
    eprintln!("ΔP(t = 0.7 s) at Δt = 1e-3, 5e-4, 2.5e-4 s: {dp:?}; ratio of differences {ratio:.3}");
    assert!((1.5..2.6).contains(&ratio), "ratio {ratio}: not first order");
}

/// A very stiff capsule (Ca_s = 0.001, coarse channel, adaptive Δt from 1e-3 s) with the
/// implicit coupling: Δt is never cut on the way to t = 0.3 s although it is about 80
/// explicit-coupling estimates (1.27e-5 s); the area is kept to 1e-9. (The semi-implicit update
/// needed five Newton iterations here and then sat at its stability edge: whether it crossed
/// itself depended on the CPU's round-off.)
#[test]
fn the_implicit_coupling_carries_a_very_stiff_capsule_without_cutting_the_step() {
    let extra = [
        "--set", "capsule.ca_s=0.001", "--set", "time.t_end=0.3", "--set", "time.adaptive=true",
        "--set", "time.membrane_update=\"implicit\"", "--set", "output.fields_every=100000",
    ];
    let (_, s) = run_case("constricted_channel_coarse.toml", 1, "very_stiff_implicit", &extra);
    assert_eq!(s["converged"], true, "{}", s["failure"]);
    assert!((num(&s, "t_final") - 0.3).abs() < 1e-9);
    // (the last step may be shorter by round-off, to land on t_end)
    assert!(num(&s, "dt_min_used") > 0.999e-3, "Δt was cut to {}", num(&s, "dt_min_used"));
    assert!(num(&s, "dt_stability_estimate") < 2e-5);
    assert!(num(&s, "volume_change_max").abs() < 1e-9);
}

/// The bending stiffness (`capsule.bending`) adds the bending pressure of the prestressed
/// circle / sphere to the Laplace jump: k_b (κ0² − 1/a²)/(2a) planar, 2 k_b κ0 (κ0 a − 1)/a²
/// axisymmetric (κ0 = 1/a0); at E_b = 0.5 that is 12% / 8% of the jump, the tolerance 2%.
#[test]
fn bending_pressure_adds_to_the_laplace_jump() {
    for geometry in ["planar", "axisymmetric"] {
        let (_, s) = run_case(
            &format!("verify/static_capsule_{geometry}.toml"),
            1,
            &format!("static_bending_{geometry}"),
            &["--set", "capsule.bending=0.5", "--set", "time.membrane_update=\"semi-implicit\""],
        );
        let (pj, lj, bj) = (num(&s, "pressure_jump"), num(&s, "laplace_jump"), num(&s, "bending_jump"));
        eprintln!("{geometry} sphere with bending: jump {pj:.6e}, Laplace {lj:.6e} + bending {bj:.6e}");
        assert!(bj > 0.05 * lj, "the bending part must be visible: {bj} against {lj}");
        assert!(rel(pj, lj + bj) < 0.02, "pressure jump {pj} vs {lj} + {bj}");
    }
}

/// Error-controlled Δt (`time.tolerance`) on the coarse channel: started at the fixed run's
/// Δt = 5e-4 s, Δt grows in the wide section and is held in the throat by the membrane
/// displacement; f and ΔPmax/ΔPc equal the fixed-Δt run's within 0.2% with at least 3× fewer
/// steps (measured: 811 steps against 8000 at Δt = 2.5e-4 s, f within 2.8e-4).
#[test]
fn error_controlled_steps_reproduce_the_fixed_step_mobility_factor() {
    let (_, fixed) = run_case("constricted_channel_coarse.toml", 1, "channel_fixed_dt", &["--set", "time.dt=5e-4"]);
    let (d, ec) = run_case("constricted_channel_coarse.toml", 1, "channel_error_dt", &["--set", "time.dt=5e-4", "--set", "time.tolerance=1e-3"]);
    let (f_fixed, f_ec) = (num(&fixed, "mobility_f"), num(&ec, "mobility_f"));
    let (n_fixed, n_ec) = (num(&fixed, "steps"), num(&ec, "steps"));
    eprintln!("f fixed {f_fixed:.6} ({n_fixed} steps), error-controlled {f_ec:.6} ({n_ec} steps)");
    assert!(rel(f_ec, f_fixed) < 2e-3, "f {f_ec} against {f_fixed}");
    assert!(rel(num(&ec, "dp_max_over_dpc"), num(&fixed, "dp_max_over_dpc")) < 2e-3);
    assert!(3.0 * n_ec <= n_fixed, "{n_ec} steps against {n_fixed}");
    assert_eq!(ec["ended"], fixed["ended"]);
    // Δt only doubles or halves from time.dt, and the run ends at t_end
    let (h, rows) = series(&d);
    let dt = h.iter().position(|c| c == "dt").unwrap();
    let t = h.iter().position(|c| c == "t").unwrap();
    for r in &rows[..rows.len() - 1] {
        let k = (r[dt] / 5e-4).log2();
        assert!((k - k.round()).abs() < 1e-9, "Δt {} is not 5e-4 · 2^k", r[dt]);
    }
    assert!(rows.iter().any(|r| r[dt] >= 4.0 * 5e-4), "Δt never grew");
    assert!((rows.last().unwrap()[t] - num(&fixed, "t_final")).abs() < 1e-9);
}
