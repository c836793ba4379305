//! Graded meshes (`mesh.wall_grading`, `mesh.throat_refinement`): exact solutions stay exact,
//! the single-phase ΔPc does not move at equal wall resolution, the static capsule's Laplace
//! jump holds where the membrane crosses elements of different sizes, and 2 ranks equal
//! serial. The manufactured-solution orders on a graded mesh are in tests/mms.rs.

mod common;
use common::*;

/// Rows 5× thinner at the wall than at the symmetry line, columns 3× denser at the middle.
const GRADED: [&str; 4] = ["--set", "mesh.wall_grading=5", "--set", "mesh.throat_refinement=3"];

/// The wall grading that gives 9 rows the wall row of 18 uniform rows, H/18: the rows form a
/// geometric series q^k with q^8 / Σ_{k<9} q^k = 1/18, g = q^−8.
const WALL_ROW_OF_18: &str = "mesh.wall_grading=3.4244416736809207";

/// Poiseuille flow lies in the Q2/P1disc space on any mesh whose elements are affine across
/// the channel, graded ones included: nodal errors at round-off, ΔP = 0.054 Pa (channel) and
/// 0.144 Pa (pipe) as on the uniform mesh.
#[test]
fn poiseuille_is_exact_on_a_graded_mesh() {
    for (name, tag, dp) in [("verify/poiseuille_channel.toml", "graded_poiseuille_channel", 0.054), ("verify/poiseuille_pipe.toml", "graded_poiseuille_pipe", 0.144)] {
        let (_, s) = run_case(name, 1, tag, &GRADED);
        assert_eq!(num(&s, "wall_grading"), 5.0);
        assert!(num(&s, "error_u_max") < 1e-9, "{tag}: {s}");
        assert!(num(&s, "error_p_max") < 1e-9, "{tag}: {s}");
        assert!(rel(num(&s, "dp_c"), dp) < 1e-9, "{tag}: dp_c = {}", num(&s, "dp_c"));
    }
}

/// The constricted channel and capillary: ΔPc on 9 graded rows whose wall row is that of 18
/// uniform rows (H/18) equals ΔPc on the 18 uniform rows to 0.01%, the wall element the
/// summary states is H0/18, and 2 ranks equal serial on the graded mesh.
#[test]
fn single_phase_dp_c_is_unchanged_at_equal_wall_resolution() {
    for (name, tag) in [("verify/single_phase_channel.toml", "graded_sp_channel"), ("verify/single_phase_capillary.toml", "graded_sp_capillary")] {
        let uniform = ["--set", "mesh.nex=162", "--set", "mesh.ney=18"];
        let graded = ["--set", "mesh.nex=162", "--set", "mesh.ney=9", "--set", WALL_ROW_OF_18];
        let (_, u) = run_case(name, 1, &format!("{tag}_uniform"), &uniform);
        let (_, g) = run_case(name, 1, &format!("{tag}_graded"), &graded);
        let (dpu, dpg) = (num(&u, "dp_c"), num(&g, "dp_c"));
        eprintln!("{tag}: dp_c uniform 162×18 {dpu:.9e}, graded 162×9 {dpg:.9e}, rel {:.2e}", rel(dpg, dpu));
        assert!(rel(dpg, dpu) < 1e-4, "{tag}: graded {dpg} vs uniform {dpu}");
        assert!(rel(num(&g, "wall_element_throat"), num(&u, "wall_element_throat")) < 1e-12);
        let (_, p) = run_case(name, 2, &format!("{tag}_graded_np2"), &graded);
        assert!(rel(num(&p, "dp_c"), dpg) < 1e-8, "{tag}: 2 ranks {} vs serial {dpg}", num(&p, "dp_c"));
    }
}

/// The prestressed capsule at rest on a graded mesh: centred at L/2 it spans columns from
/// 1× to 3× the throat's length and rows from 1× to 5× the wall row's height, and the
/// pressure inside still exceeds the outside by the Laplace jump T0 h / a (planar) and
/// 2 T0 h / a (axisymmetric) within 2%, its spurious speeds no larger than on the uniform mesh
/// (3.5e-5 and 1.0e-4 m/s there against V̄ = 1e-3 m/s of the thesis channel).
#[test]
fn static_capsule_laplace_jump_on_a_graded_mesh() {
    for (name, tag) in [("verify/static_capsule_planar.toml", "graded_static_planar"), ("verify/static_capsule_axisymmetric.toml", "graded_static_axisymmetric")] {
        let (_, s) = run_case(name, 1, tag, &GRADED);
        let (_, u) = run_case(name, 1, &format!("{tag}_uniform"), &[]);
        let (pj, lj) = (num(&s, "pressure_jump"), num(&s, "laplace_jump"));
        let (spurious, uniform) = (num(&s, "spurious_speed_max"), num(&u, "spurious_speed_max"));
        eprintln!("{tag}: pressure jump {pj:.6e}, Laplace {lj:.6e}, spurious {spurious:.3e} m/s (uniform {uniform:.3e})");
        assert!(rel(pj, lj) < 0.02, "{tag}: pressure jump {pj} vs Laplace {lj}");
        assert!(spurious <= uniform, "{tag}: spurious {spurious} above the uniform mesh's {uniform}");
    }
}

/// The graded coarse channel (`cases/constricted_channel_graded_coarse.toml`) with its capsule,
/// to t = 0.3 s (into the throat): 2 ranks equal serial in every column.
#[test]
fn graded_channel_with_a_capsule_on_two_ranks_equals_serial() {
    let args = ["--set", "time.t_end=0.3"];
    let (d1, s1) = run_case("constricted_channel_graded_coarse.toml", 1, "graded_channel_np1", &args);
    let (d2, s2) = run_case("constricted_channel_graded_coarse.toml", 2, "graded_channel_np2", &args);
    assert_eq!(s1["failure_kind"], serde_json::Value::Null, "{s1}");
    assert_eq!(num(&s1, "wall_grading"), 4.0);
    let columns = [("dp", 1e-2), ("x_cg", 1e-3), ("u_cg", 1e-4), ("area_or_volume", 0.0), ("h_min", 1e-5), ("t1_max", 1e-2)];
    assert_columns_equal(&d1, &d2, &columns, 1e-6);
    assert_eq!(s1["steps"], s2["steps"]);
}
