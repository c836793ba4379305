//! The axisymmetric capsule: Laplace jump of a prestressed sphere, the tracer in
//! the constricted capillary, the straight capillary with the three laws, and the coarse
//! constricted capillary, serial against 2 ranks.

mod common;
use common::*;


/// Prestressed sphere at rest: inner minus outer pressure is 2 T0 h / a within 2%.
#[test]
fn static_sphere_laplace_jump() {
    let (_, s) = run_case("verify/static_capsule_axisymmetric.toml", 1, "ax_static", &[]);
    let (pj, lj) = (num(&s, "pressure_jump"), num(&s, "laplace_jump"));
    eprintln!("sphere: pressure jump {pj:.6e}, 2 T0 h / a = {lj:.6e}, spurious {:.3e} m/s", num(&s, "spurious_speed_max"));
    assert!(rel(pj, lj) < 0.02, "pressure jump {pj} vs Laplace {lj}");
}

/// Zero-stiffness tracer in the constricted capillary: centroid speed at the throat within
/// 3% of the centreline speed, volume change below 0.5% without the correction.
#[test]
fn tracer_in_the_capillary() {
    let (_, s) = run_case("verify/tracer_capillary.toml", 1, "ax_tracer", &[]);
    let (u, uc) = (num(&s, "u_cg_throat"), num(&s, "u_centerline_throat"));
    eprintln!("capillary tracer: u_cg_throat {u:.6e}, centreline {uc:.6e}, volume change {:.3e}", num(&s, "volume_change_max"));
    assert!(rel(u, uc) < 0.03);
    assert!(num(&s, "volume_change_max").abs() < 0.005);
}

/// Straight capillary (coarse): capsule speed and axial length grow with Ca_s (Neo-Hookean);
/// at equal conditions Skalak deforms least, Neo-Hookean most, Hooke between.
#[test]
fn straight_capillary_laws_and_capillary_number() {
    let mut lx = Vec::new();
    let mut speed = Vec::new();
    for ca in ["0.02", "0.05", "0.1"] {
        let (_, s) = run_case("straight_capillary_coarse.toml", 1, &format!("ax_straight_nh_{ca}"), &["--set", &format!("capsule.ca_s={ca}")]);
        lx.push(num(&s, "l_x"));
        speed.push(num(&s, "u_cg_final"));
    }
    eprintln!("Neo-Hookean, Ca_s 0.02/0.05/0.1: L_x {lx:?}, u_cg {speed:?}");
    assert!(lx[0] < lx[1] && lx[1] < lx[2], "L_x does not grow with Ca_s: {lx:?}");
    assert!(speed[0] < speed[1] && speed[1] < speed[2], "speed does not grow with Ca_s: {speed:?}");
    let mut by_law = Vec::new();
    for law in ["skalak", "hooke", "neo_hookean"] {
        let (_, s) = run_case("straight_capillary_coarse.toml", 1, &format!("ax_straight_{law}"), &["--set", &format!("capsule.law=\"{law}\"")]);
        by_law.push(num(&s, "l_x"));
    }
    eprintln!("L_x Skalak / Hooke / Neo-Hookean at Ca_s = 0.05: {by_law:?}");
    assert!(by_law[0] < by_law[1] && by_law[1] < by_law[2], "law ordering: {by_law:?}");
}

/// Coarse constricted capillary: one pressure peak, f < 1, serial equals 2 ranks.
#[test]
fn constricted_capillary_coarse_parallel() {
    let (d1, s) = run_case("constricted_capillary_coarse.toml", 1, "ax_cc_np1", &["--set", "time.t_end=0.3"]);
    let (d2, _) = run_case("constricted_capillary_coarse.toml", 2, "ax_cc_np2", &["--set", "time.t_end=0.3"]);
    assert!(num(&s, "dp_max") > num(&s, "dp_c"));
    let columns = ["dp", "x_cg", "area_or_volume", "l_x", "l_r", "t1_max"].map(|c| (c, 0.0));
    assert_columns_equal(&d1, &d2, &columns, 1e-6);
}

/// The semi-implicit membrane update (the case file's) runs the coarse constricted capillary
/// at Δt = 1e-3 s, 4× its case file's Δt, where the explicit update lets a front point cross
/// the axis at t = 0.42 s: ΔPmax/ΔPc and f within 0.2% of the Δt = 2.5e-4 s run (0.04%
/// measured).
#[test]
fn constricted_capillary_semi_implicit_at_large_dt() {
    let (_, fine) = run_case("constricted_capillary_coarse.toml", 1, "ax_cc_si_fine", &[]);
    let (_, big) = run_case("constricted_capillary_coarse.toml", 1, "ax_cc_si_big", &["--set", "time.dt=1e-3"]);
    assert_eq!(big["membrane_update"], "semi-implicit");
    assert_eq!(big["converged"], true);
    for key in ["mobility_f", "t_dp_max"] {
        let (a, b) = (num(&fine, key), num(&big, key));
        eprintln!("{key}: Δt = 2.5e-4 s {a:.6}, Δt = 1e-3 s {b:.6}");
    }
    assert!(rel(num(&big, "mobility_f"), num(&fine, "mobility_f")) < 2e-3);
    let peak = |s: &serde_json::Value| num(s, "dp_max") / num(s, "dp_c");
    assert!(rel(peak(&big), peak(&fine)) < 2e-3);
    assert!(num(&big, "volume_change_max").abs() < 1e-3);
}

/// A stiff Skalak capsule (Ca_s = 0.05) on the coarse capillary rebounds against the diverging
/// wall past the throat in a film far thinner than the radial element (26 µm there): without
/// the wall repulsion (`capsule.wall_contact = 0`) a rim point is pushed through the wall, which
/// fails that step (exit 3, `failure_kind = "left_fluid"`, t ≈ 0.79 s; no state through the wall
/// is written); with the case's `capsule.wall_contact = 0.5` the film stays open and thicker, the
/// run reaches t_end and the volume is kept.
#[test]
fn wall_contact_keeps_the_film_open() {
    let base = ["--set", "capsule.ca_s=0.05", "--set", "capsule.law=\"skalak\""];
    let out = out_dir("ax_contact_off");
    let o = out.display().to_string();
    let c = case("constricted_capillary_coarse.toml");
    let mut args = vec!["run", c.as_str(), "--out", o.as_str(), "--set", "time.t_end=0.8", "--set", "capsule.wall_contact=0"];
    args.extend_from_slice(&base);
    let r = capflow(1, &args);
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert_eq!(r.status.code(), Some(3), "without the repulsion the film should close: {err}");
    assert!(err.contains("left the fluid domain"), "{err}");
    let off = summary(&out);
    assert_eq!(off["failure_kind"], "left_fluid", "{}", off["failure"]);

    let mut extra = base.to_vec();
    extra.extend_from_slice(&["--set", "capsule.wall_contact=0.5"]);
    let (_, on) = run_case("constricted_capillary_coarse.toml", 1, "ax_contact_on", &extra);
    assert_eq!(on["converged"], true);
    assert_eq!(on["wall_contact"], 0.5);
    assert!((num(&on, "t_final") - 1.0).abs() < 1e-9);
    // the film stays open: above δ/50 (the cap of the repulsion) of the smallest range
    // 0.5 · R0 / n_y = 10.75 µm
    let h = num(&on, "h_min");
    assert!(num(&off, "h_min") < h, "film without the repulsion {} against {h} with it", off["h_min"]);
    eprintln!("h_min with the repulsion: {h:.3e} m");
    assert!(h > 10.75e-6 / 50.0, "film {h} m");
    assert!(num(&on, "volume_change_max").abs() < 1e-3);
    // the pressure peak is the throat passage (t ≈ 0.52 s, ΔP/ΔPc ≈ 2.12), not a capsule
    // sealed against the wall behind it (without the repulsion ΔP/ΔPc climbs to 2.79 by 0.79 s)
    let peak = num(&on, "dp_max") / num(&on, "dp_c");
    eprintln!("peak ΔP/ΔPc {peak:.4} at t = {:.4} s", num(&on, "t_dp_max"));
    assert!(num(&on, "t_dp_max") < 0.6 && peak < 2.5, "peak {peak} at {}", num(&on, "t_dp_max"));
}

/// The bending stiffness in flow (coarse straight capillary, Neo-Hookean Ca_s = 0.1, the
/// thin-shell modulus E_b = (h/a)²/(6(1 − ν)) = 1.6e-4 of the case's membrane): k_b = E_b Gs a²
/// with Gs = μ V̄ / Ca_s, and 2 ranks equal serial (the banded membrane system of the
/// semi-implicit update is solved on every rank).
#[test]
fn bending_in_the_straight_capillary_serial_and_parallel() {
    let args = ["--set", "capsule.ca_s=0.1", "--set", "capsule.bending=1.6e-4", "--set", "time.membrane_update=\"semi-implicit\"", "--set", "time.t_end=0.6"];
    let (d1, s) = run_case("straight_capillary_coarse.toml", 1, "ax_bending_np1", &args);
    let (d2, _) = run_case("straight_capillary_coarse.toml", 2, "ax_bending_np2", &args);
    let (gs, a) = (1e-3 * 1e-3 / 0.1, 0.9 * 0.5e-3);
    assert!(rel(num(&s, "bending_modulus"), 1.6e-4 * gs * a * a) < 1e-12);
    let columns = ["dp", "x_cg", "area_or_volume", "l_x", "l_r", "x_rear"].map(|c| (c, 0.0));
    assert_columns_equal(&d1, &d2, &columns, 1e-6);
}
