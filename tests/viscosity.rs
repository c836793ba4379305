//! The viscosity ratio λ = μ_in/μ_out: exact solutions with a viscosity jump and with a smooth
//! viscosity, λ = 1 bit-identical to a run without the key, 2 ranks equal to 1 at λ = 5, the
//! capsule in shear against λ, and bad values.

mod common;
use common::*;

fn orders(v: &serde_json::Value, study: &str, key: &str) -> Vec<f64> {
    v[study]["orders"][key].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn errors(v: &serde_json::Value, study: &str, key: &str) -> Vec<f64> {
    v[study]["levels"].as_array().unwrap().iter().map(|l| l[key].as_f64().unwrap()).collect()
}

/// Two-layer Poiseuille at λ = 5: exact to round-off with the interface on element edges;
/// first order in u (L2) and p (L2) when it cuts the elements and the viscosity is smoothed
/// over ±1 element; bounded without an order when it is sharp at the quadrature points.
/// Smooth viscosity: orders 3 (u, L2), 2 (u, H1), 2 (p, L2), planar and axisymmetric.
#[test]
fn variable_viscosity_exact_solutions() {
    let out = out_dir("viscosity_verify");
    std::fs::create_dir_all(&out).unwrap();
    let json = out.join("viscosity.json");
    let j = json.display().to_string();
    let table = run_ok(1, &["verify", "viscosity", "--levels", "4", "--ratio", "5", "--width", "1", "--json", &j]);
    eprintln!("{table}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in ["error_u_l2", "error_u_h1", "error_p_l2"] {
        for e in errors(&v, "two_layer_fitted", key) {
            assert!(e < 1e-11, "fitted {key}: {e}");
        }
    }
    let u = orders(&v, "two_layer_unfitted_smoothed", "error_u_l2");
    for o in &u {
        assert!((o - 1.0).abs() < 0.15, "smoothed u L2 orders {u:?}");
    }
    let p = orders(&v, "two_layer_unfitted_smoothed", "error_p_l2");
    assert!((p.last().unwrap() - 1.0).abs() < 0.3, "smoothed p L2 orders {p:?}");
    for e in errors(&v, "two_layer_unfitted_sharp", "error_u_l2_rel") {
        assert!(e < 1e-2, "sharp relative u L2 error {e}");
    }
    for study in ["smooth_planar", "smooth_axisymmetric"] {
        for (key, expected) in [("error_u_l2", 3.0), ("error_u_h1", 2.0), ("error_p_l2", 2.0)] {
            let o = orders(&v, study, key);
            assert!((o.last().unwrap() - expected).abs() < 0.3, "{study} {key}: orders {o:?}, expected {expected}");
        }
    }
}

/// `capsule.viscosity_ratio = 1` is the run without the key, bit for bit (every series column
/// but the timings).
#[test]
fn lambda_one_is_bit_identical() {
    let short = ["--set", "time.t_end=0.1"];
    let (a, _) = run_case("constricted_channel_coarse.toml", 1, "viscosity_none", &short);
    let with: Vec<&str> = short.iter().copied().chain(["--set", "capsule.viscosity_ratio=1"]).collect();
    let (b, _) = run_case("constricted_channel_coarse.toml", 1, "viscosity_one", &with);
    let read = |d: &std::path::Path| std::fs::read_to_string(d.join("series.csv")).unwrap();
    let (ta, tb) = (read(&a), read(&b));
    let header: Vec<&str> = ta.lines().next().unwrap().split(',').collect();
    let skip = header.iter().position(|h| *h == "solve_s").unwrap();
    let strip = |t: &str| -> Vec<String> {
        t.lines().map(|l| l.split(',').enumerate().filter(|(k, _)| *k != skip).map(|(_, x)| x).collect::<Vec<_>>().join(",")).collect()
    };
    assert_eq!(strip(&ta), strip(&tb));
    assert!(ta.lines().count() > 90);
}

/// At λ = 5 the 2-rank run gives the serial series: ΔP/ΔPc, the centroid and the length.
#[test]
fn lambda_five_on_two_ranks_equals_the_serial_run() {
    let extra = ["--set", "capsule.viscosity_ratio=5", "--set", "time.t_end=0.05"];
    let (serial, _) = run_case("constricted_channel_coarse.toml", 1, "viscosity_ranks_1", &extra);
    let (parallel, s) = run_case("constricted_channel_coarse.toml", 2, "viscosity_ranks_2", &extra);
    assert_eq!(s["converged"], true, "{}", s["failure"]);
    assert_eq!(num(&s, "ranks"), 2.0);
    assert_columns_equal(&serial, &parallel, &[("dp_over_dpc", 1.0), ("x_cg", 0.0), ("l_x", 0.0)], 1e-8);
}

/// The capsule in simple shear (Γ = 0.0125, the coarse shear box): a more viscous interior
/// deforms the capsule less and tilts it less towards the extension axis.
#[test]
fn shear_deformation_falls_with_lambda() {
    let short = ["--set", "time.t_end=0.02"];
    let mut d = Vec::new();
    for lambda in ["0.2", "1", "5"] {
        let set = format!("capsule.viscosity_ratio={lambda}");
        let args: Vec<&str> = short.iter().copied().chain(["--set", set.as_str()]).collect();
        let (_, s) = run_case("shear_flow_coarse.toml", 1, &format!("viscosity_shear_{lambda}"), &args);
        d.push((num(&s, "d_xy_final"), num(&s, "theta_final")));
    }
    eprintln!("λ = 0.2, 1, 5: (D_xy, θ) = {d:?}");
    assert!(d[0].0 > d[1].0 && d[1].0 > d[2].0, "D_xy against λ: {d:?}");
    assert!(d[0].1 > d[1].1 && d[1].1 > d[2].1, "θ against λ: {d:?}");
}

/// Out-of-range λ and interface widths exit 2 naming the key, the value and what is allowed.
#[test]
fn bad_viscosity_settings_exit_2() {
    for (set, key) in [
        ("capsule.viscosity_ratio=0", "capsule.viscosity_ratio = 0"),
        ("capsule.viscosity_ratio=1000", "capsule.viscosity_ratio = 1000"),
        ("capsule.viscosity_ratio=nan", "capsule.viscosity_ratio = NaN"),
        ("numerics.viscosity_interface=5", "numerics.viscosity_interface = 5"),
    ] {
        let o = capflow(1, &["check", &case("shear_flow_coarse.toml"), "--set", set]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(key) && err.contains("allowed"), "{set}: {err}");
    }
}
