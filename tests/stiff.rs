//! Stiff capsules (Ca_s = 0.005, the stiffest point of Tables 5.1 and 5.3) end normally in the
//! scenes without a throat; the constricted scenes' stiff points are the
//! sweeps of docs/mobility.md.
mod common;
use common::*;

/// The column `name` of a run's series.
fn column(dir: &std::path::Path, name: &str) -> Vec<f64> {
    let (h, rows) = series(dir);
    let c = h.iter().position(|x| x == name).unwrap_or_else(|| panic!("no column {name}"));
    rows.iter().map(|r| r[c]).collect()
}

/// Largest relative change of `v` over its last fifth.
fn drift(v: &[f64]) -> f64 {
    let tail = &v[v.len() * 4 / 5..];
    let last = *tail.last().unwrap();
    tail.iter().map(|x| rel(*x, last)).fold(0.0, f64::max)
}

/// Shear box, Ca_s = μ k a / Gs = 0.005 (Γ = 0.0025 at ν = 0), the default number of points,
/// semi-implicit update: it ends normally at a steady deformation, smaller than the
/// Γ = 0.0125 (Ca_s = 0.025) capsule's, and inclined between 0 and π/4.
#[test]
fn a_stiff_capsule_reaches_a_steady_shape_in_the_shear_box() {
    let semi = "time.membrane_update=\"semi-implicit\"";
    let (stiff, s) = run_case("shear_flow_coarse.toml", 1, "stiff_shear", &["--set", "capsule.gamma=none", "--set", "capsule.ca_s=0.005", "--set", "capsule.points=none", "--set", semi]);
    let (_, soft) = run_case("shear_flow_coarse.toml", 1, "stiff_shear_ref", &["--set", "capsule.points=none", "--set", semi]);
    assert_eq!(s["converged"], true);
    let (d, theta) = (s["d_xy_final"].as_f64().unwrap(), s["theta_final"].as_f64().unwrap());
    let d_soft = soft["d_xy_final"].as_f64().unwrap();
    assert!(d > 0.0 && d < 0.9 * d_soft, "D_xy {d} at Ca_s 0.005 against {d_soft} at 0.025");
    assert!(theta > 0.0 && theta < std::f64::consts::FRAC_PI_4, "θ = {theta}");
    let dxy = column(&stiff, "d_xy");
    assert!(drift(&dxy) < 0.01, "D_xy still moves by {:.2e} over the last fifth", drift(&dxy));
}

/// Straight capillary, Skalak Ca_s = 0.005, ā = 0.7, α = 0, 174 × 20, semi-implicit with
/// adaptive Δt and the default points: with Δt unbounded (it reached 16 explicit-coupling
/// estimates) the membrane crossed itself at the front pole at t = 0.02 s; the default
/// `numerics.semi_implicit_reach` = 16 bounds Δt against the current membrane and the run ends
/// normally. The nearly rigid capsule keeps its volume and settles at a speed between the mean
/// speed V̄ and the centreline speed 2V̄ of Poiseuille flow.
#[test]
fn a_stiff_capsule_runs_through_the_straight_capillary() {
    let sets = [
        "mesh.nex=174", "mesh.ney=20", "capsule.radius_ratio=0.7", "capsule.law=\"skalak\"", "capsule.ca_s=0.005",
        "time.membrane_update=\"semi-implicit\"", "time.adaptive=true", "capsule.points=none", "time.t_end=0.5",
        "output.fields_every=100000", "output.checkpoint_every=0",
    ];
    let extra: Vec<&str> = sets.iter().flat_map(|s| ["--set", *s]).collect();
    let (dir, s) = run_case("straight_capillary_coarse.toml", 1, "stiff_straight", &extra);
    assert_eq!(s["converged"], true);
    assert!(s["volume_change_max"].as_f64().unwrap() < 1e-9, "{}", s["volume_change_max"]);
    let v = s["mean_speed"].as_f64().unwrap();
    let u = column(&dir, "u_cg");
    let u_end = *u.last().unwrap() / v;
    assert!(u_end > 1.0 && u_end < 2.0, "u_cg/V̄ = {u_end}");
    assert!(drift(&u) < 5e-3, "u_cg still moves by {:.2e} over the last fifth", drift(&u));
}
