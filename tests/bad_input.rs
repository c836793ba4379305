//! Bad input (SPEC §8): exit code 2 and a message naming the key, never a panic.

mod common;
use common::*;

fn expect_exit(ranks: usize, args: &[&str], code: i32, phrase: &str) {
    let o = capflow(ranks, args);
    let err = String::from_utf8_lossy(&o.stderr).to_string() + &String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(code), "{args:?}: expected exit {code}, got {:?}\n{err}", o.status.code());
    assert!(err.contains(phrase), "{args:?}: message lacks {phrase:?}:\n{err}");
    assert!(!err.contains("panicked"), "{args:?} panicked:\n{err}");
}

fn temp_case(name: &str, text: &str) -> String {
    let d = out_dir(&format!("bad_{name}"));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("case.toml");
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

const CHANNEL: &str = "verify/single_phase_channel.toml";

#[test]
fn unknown_key() {
    expect_exit(1, &["check", &case(CHANNEL), "--set", "mesh.nexx=3"], 2, "nexx");
}

#[test]
fn unknown_section() {
    expect_exit(1, &["check", &case(CHANNEL), "--set", "fluids.density=3"], 2, "fluids");
}

#[test]
fn missing_key() {
    let p = temp_case("missing", "scene = \"constricted_channel\"\n[geometry]\nlength = 1e-3\ninlet_half_height = 1e-4\nbeta = 0.5\n[mesh]\nnex = 4\n[fluid]\ndensity = 1.0\nviscosity = 1.0\nre = 1.0\n");
    expect_exit(1, &["check", &p], 2, "ney");
}

#[test]
fn negative_length() {
    expect_exit(1, &["check", &case(CHANNEL), "--set", "geometry.length=-1e-3"], 2, "geometry.length");
}

#[test]
fn zero_elements() {
    expect_exit(1, &["check", &case(CHANNEL), "--set", "mesh.ney=0"], 2, "mesh.ney");
}

#[test]
fn beta_out_of_range() {
    expect_exit(1, &["check", &case(CHANNEL), "--set", "geometry.beta=1.2"], 2, "geometry.beta");
    expect_exit(1, &["check", &case(CHANNEL), "--set", "geometry.beta=0"], 2, "(0, 1]");
}

#[test]
fn nonpositive_time_step() {
    expect_exit(1, &["check", &case("verify/transient_channel_coarse.toml"), "--set", "time.dt=0"], 2, "time.dt");
    expect_exit(1, &["run", &case("verify/transient_channel_coarse.toml"), "--set", "time.dt=-1e-4", "--out", "target/test-out/bad_dt"], 2, "time.dt");
}

#[test]
fn toml_syntax_error_names_the_line() {
    let p = temp_case("syntax", "scene = \"constricted_channel\"\n[geometry]\nlength = = 1e-3\n");
    expect_exit(1, &["check", &p], 2, "line 3");
}

#[test]
fn unknown_scene() {
    expect_exit(1, &["check", &case(CHANNEL), "--set", "scene=\"pipe\""], 2, "scene");
}

#[test]
fn re_and_mean_speed_both_given() {
    expect_exit(1, &["check", &case(CHANNEL), "--set", "fluid.mean_speed=1e-3"], 2, "fluid.mean_speed");
}

#[test]
fn malformed_set() {
    expect_exit(1, &["check", &case(CHANNEL), "--set", "mesh.nex"], 2, "KEY=VALUE");
}

#[test]
fn missing_case_file() {
    expect_exit(1, &["run", "no/such/case.toml"], 2, "cannot read case file");
}

#[test]
fn unwritable_output_directory() {
    expect_exit(1, &["run", &case("verify/poiseuille_channel.toml"), "--out", "/proc/capflow-out"], 2, "--out");
}

#[test]
fn fewer_element_columns_than_ranks() {
    let out = out_dir("bad_ranks").display().to_string();
    expect_exit(2, &["run", &case("verify/poiseuille_channel.toml"), "--set", "mesh.nex=1", "--out", &out], 2, "mesh.nex");
}

#[test]
fn capsule_overlapping_the_wall() {
    let p = temp_case(
        "capsule_wall",
        &(std::fs::read_to_string(case(CHANNEL)).unwrap()
            + "[capsule]\nradius_ratio = 2.5\npreinflation = 0.1\nca_s = 0.06\ncenter_x = 0.45e-3\npoints = 238\n"),
    );
    expect_exit(1, &["check", &p], 2, "overlaps");
}

#[test]
fn too_few_membrane_points() {
    let p = temp_case(
        "capsule_points",
        &(std::fs::read_to_string(case(CHANNEL)).unwrap()
            + "[capsule]\nradius_ratio = 1.63\npreinflation = 0.1\nca_s = 0.06\ncenter_x = 0.6e-3\npoints = 4\n"),
    );
    expect_exit(1, &["check", &p], 2, "capsule.points");
}

#[test]
fn bad_law() {
    let p = temp_case(
        "capsule_law",
        &(std::fs::read_to_string(case(CHANNEL)).unwrap()
            + "[capsule]\nradius_ratio = 1.63\nca_s = 0.06\ncenter_x = 0.6e-3\npoints = 238\nlaw = \"rubber\"\n"),
    );
    expect_exit(1, &["check", &p], 2, "capsule.law");
}

#[test]
fn bad_mms_levels() {
    expect_exit(1, &["verify", "mms", "--geometry", "planar", "--levels", "1"], 2, "--levels");
}

/// A valid case passes `check` and prints the derived parameters.
#[test]
fn check_accepts_the_shipped_cases() {
    let mut n = 0;
    for dir in ["cases", "cases/verify"] {
        for e in std::fs::read_dir(root().join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let out = run_ok(1, &["check", &p.display().to_string()]);
                assert!(out.contains("case OK"), "{}: {out}", p.display());
                n += 1;
            }
        }
    }
    assert!(n >= 20, "only {n} shipped cases");
    let out = run_ok(1, &["check", &case(CHANNEL)]);
    assert!(out.contains("V̄ = 1.000000e-3"), "{out}");
}

/// A run that fails (here the coarse constricted capillary at Δt = 1e-3 s with the explicit
/// membrane update, past the explicit-coupling limit: at t = 0.42 s the membrane is advanced
/// past the axis, and since the axis fold is cut, the fluid solve diverges at that step)
/// stops with exit 3 naming the step, after writing everything up to the last good step, with
/// "converged": false in summary.json.
#[test]
fn solver_failure_exits_3_after_flushing() {
    let out = out_dir("fail_exit3");
    let o = out.display().to_string();
    expect_exit(1, &["run", &case("constricted_capillary_coarse.toml"), "--set", "time.dt=1e-3", "--set", "time.membrane_update=\"explicit\"", "--out", &o], 3, "step");
    let s = summary(&out);
    assert_eq!(s["converged"], false);
    let why = s["failure"].as_str().unwrap();
    assert!(why.contains("left the fluid domain") || why.contains("crosses itself") || why.contains("Newton did not converge"), "{s}");
    let (_, rows) = series(&out);
    assert_eq!(rows.len() as u64, s["steps"].as_u64().unwrap());
    assert!(out.join("fields.xdmf").exists() && out.join("fields.h5").exists());
}

/// The same case with the explicit membrane update and adaptive Δt follows the explicit-coupling
/// limit (which tightens as the membrane tension grows in the throat) and completes; the series
/// shows the smaller steps.
#[test]
fn adaptive_time_step_follows_the_coupling_limit() {
    let out = out_dir("adaptive_dt");
    let o = out.display().to_string();
    let r = capflow(1, &["run", &case("constricted_capillary_coarse.toml"), "--set", "time.dt=1e-3", "--set", "time.t_end=0.4", "--set", "time.adaptive=true", "--set", "time.membrane_update=\"explicit\"", "--out", &o]);
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert!(r.status.success(), "{err}");
    assert!(err.contains("exceeds the explicit-coupling estimate"), "no stability warning:\n{err}");
    let s = summary(&out);
    assert_eq!(s["converged"], true);
    let (h, rows) = series(&out);
    let c = h.iter().position(|x| x == "dt").unwrap();
    assert!(rows.iter().all(|r| r[c] < 1e-3), "Δt was not reduced to the coupling limit");
    let t = h.iter().position(|x| x == "t").unwrap();
    assert!((rows.last().unwrap()[t] - 0.4).abs() < 1e-12);
}

/// A step that fails (Newton limited to one iteration at an unreachable step tolerance) is
/// retried at half the step until Δt_min, then the run stops with exit 3 naming the step, Δt
/// and PETSc's reason.
#[test]
fn adaptive_time_step_retries_then_gives_up() {
    let out = out_dir("adaptive_retry");
    let o = out.display().to_string();
    let r = capflow(1, &["run", &case("verify/transient_channel_coarse.toml"), "--set", "time.adaptive=true", "--set", "solver.tolerance=0.5", "--set", "solver.step_tolerance=1e-15", "--out", &o, "--", "-snes_max_it", "1"]);
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert_eq!(r.status.code(), Some(3), "{err}");
    assert_eq!(err.matches("adaptive Δt: step 1 failed").count(), 10, "{err}");
    assert!(err.contains("Δt = 4.883e-6 s: Newton did not converge: DIVERGED_MAX_IT"), "{err}");
    assert_eq!(summary(&out)["converged"], false);
}

/// A capsule reaching the outlet ends the run normally (it has passed the throat).
#[test]
fn capsule_at_the_outlet_ends_the_run() {
    let out = out_dir("at_outlet");
    let o = out.display().to_string();
    run_ok(1, &["run", &case("verify/tracer_channel_coarse.toml"), "--set", "capsule.center_x=4.3e-3", "--out", &o]);
    let s = summary(&out);
    assert_eq!(s["ended"], "capsule reached the outlet");
    assert!(num(&s, "t_final") < 0.7);
}

#[test]
fn unknown_membrane_update() {
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time.membrane_update=\"rk4\""], 2, "time.membrane_update");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time.membrane_update=\"implicitly\""], 2, "\"semi-implicit\" and \"implicit\"");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time.scheme=\"crank_nicolson\""], 2, "time.scheme = \"crank_nicolson\": allowed are \"backward_euler\" and \"bdf2\"");
    // BDF2 with a first-order membrane update is refused; with the implicit coupling it is not
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time.scheme=\"bdf2\""], 2, "allowed with a capsule is time.membrane_update = \"implicit\"");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time.scheme=\"bdf2\"", "--set", "time.membrane_update=\"implicit\""], 0, "");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time.membrane_iterations=0"], 2, "time.membrane_iterations");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time.membrane_iterations=0"], 2, "1 to 20");
}

#[test]
fn wall_contact_out_of_range_or_in_the_shear_box() {
    expect_exit(1, &["check", &case("constricted_capillary_coarse.toml"), "--set", "capsule.wall_contact=1.5"], 2, "capsule.wall_contact = 1.5");
    expect_exit(1, &["check", &case("constricted_capillary_coarse.toml"), "--set", "capsule.wall_contact=-0.1"], 2, "allowed 0 (off) ..= 1");
    expect_exit(1, &["check", &case("shear_flow_coarse.toml"), "--set", "capsule.wall_contact=0.5"], 2, "not shear_box");
    expect_exit(1, &["check", &case("straight_capillary_coarse.toml"), "--set", "capsule.tension_field=1"], 2, "capsule.tension_field = 1: invalid type");
}

#[test]
fn wrong_type_names_key_and_value() {
    expect_exit(1, &["check", &case(CHANNEL), "--set", "mesh.nex=\"many\""], 2, "mesh.nex = \"many\": invalid type");
    expect_exit(1, &["check", &case(CHANNEL), "--set", "time.dt=true"], 2, "time.dt = true");
}

#[test]
fn bending_out_of_range() {
    expect_exit(1, &["check", &case("straight_capillary_coarse.toml"), "--set", "capsule.bending=2"], 2, "capsule.bending = 2: the bending modulus");
    expect_exit(1, &["check", &case("straight_capillary_coarse.toml"), "--set", "capsule.bending=-1e-4"], 2, "allowed 0 (none) ..= 1");
    expect_exit(1, &["check", &case("straight_capillary_coarse.toml"), "--set", "capsule.bending=\"stiff\""], 2, "capsule.bending = \"stiff\": invalid type");
}

/// `check` rejects what `run` rejects: a capsule without `[time]`, fewer element columns than
/// ranks, `[numerics]` knobs out of range.
#[test]
fn check_agrees_with_run() {
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time=none"], 2, "[time] is missing");
    expect_exit(1, &["run", &case("constricted_channel_coarse.toml"), "--set", "time=none", "--out", &out_dir("no_time").display().to_string()], 2, "[time] is missing");
    expect_exit(1, &["check", &case(CHANNEL), "--set", "mesh.nex=2", "--ranks", "3"], 2, "mesh.nex = 2: fewer element columns than MPI ranks (3)");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "numerics.split_fraction=0"], 2, "numerics.split_fraction = 0: allowed (0, 4]");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "numerics.max_fold=1"], 2, "numerics.max_fold = 1: allowed integers 2 to 64");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "numerics.semi_implicit_reach=0"], 2, "numerics.semi_implicit_reach = 0: allowed (0, 1000000]");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "numerics.reject_displacement=-1"], 2, "numerics.reject_displacement = -1: allowed (0, 1000000]");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "numerics.regrow_afterr=3"], 2, "regrow_afterr");
}

/// Without `capsule.points` the membrane gets the remeshing's spacing (half the element); a
/// stiff capsule far denser than that is warned about, by `check` as by `run`.
#[test]
fn membrane_points_follow_the_mesh() {
    let o = capflow(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "capsule.points=none"]);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(o.status.code(), Some(0), "{text}");
    // π a / (0.5 min(Δx, H(x_c)/n_y)) + 1 = π · 3.5045e-4 / (0.5 · 5.3e-5) + 1 → 43
    assert!(text.contains(", 43 points"), "{text}");
    // the case: ā = 0.7, Ca_s = 0.005 at 174×20, 160 points (1.8× the rule's 89)
    let args = ["check", &case("straight_capillary_coarse.toml"), "--set", "capsule.ca_s=0.005", "--set", "capsule.radius_ratio=0.7", "--set", "capsule.points=160", "--set", "mesh.nex=174", "--set", "mesh.ney=20"];
    let o = capflow(1, &args);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(0));
    assert!(err.contains("warning: capsule.points = 160: a stiff capsule"), "{err}");
    let o = capflow(1, &["check", &case("straight_capillary_coarse.toml"), "--set", "mesh.nex=174", "--set", "mesh.ney=20"]);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"), "a soft capsule is not warned about");
}

/// A stiff capsule in the constricted capillary with the one-iteration semi-implicit update is
/// warned about (Table 5.3's Ca_s = 0.005 points need five to end normally); more iterations or
/// a soft capsule are not.
#[test]
fn a_stiff_capsule_at_the_capillary_throat_is_told_to_iterate_the_membrane_update() {
    let c = case("constricted_capillary_coarse.toml");
    let stiff = |extra: &[&str]| {
        let mut args = vec!["check", c.as_str(), "--set", "capsule.ca_s=0.005", "--set", "capsule.points=none"];
        args.extend_from_slice(extra);
        let o = capflow(1, &args);
        assert_eq!(o.status.code(), Some(0));
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let err = stiff(&[]);
    assert!(err.contains("warning: time.membrane_iterations = 1: a stiff capsule (Ca_s = 0.005)"), "{err}");
    assert!(err.contains("give time.membrane_update = \"implicit\"") && err.contains("time.membrane_iterations = 5"), "{err}");
    assert!(!stiff(&["--set", "time.membrane_iterations=3"]).contains("warning"));
    assert!(!stiff(&["--set", "time.membrane_update=\"implicit\""]).contains("warning"));
    assert!(!stiff(&["--set", "capsule.ca_s=0.02"]).contains("warning"));
}

#[test]
fn run_budgets_out_of_range() {
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time.max_steps=0"], 2, "time.max_steps = 0: the step budget; allowed are integers ≥ 1");
    expect_exit(1, &["check", &case("constricted_channel_coarse.toml"), "--set", "time.max_wall=-1"], 2, "time.max_wall = -1");
}

/// A spent step budget ends the run with exit 3 after writing the finished steps: the series
/// has exactly `time.max_steps` rows, the summary names the budget and its f is of those steps.
/// The budget ends on a step the snapshot interval has just written (12 = 2 × 6): that
/// snapshot is not written twice (it was, and the output error hid the budget's message).
#[test]
fn a_spent_step_budget_ends_with_exit_3_and_the_finished_steps_written() {
    let out = out_dir("step_budget");
    let o = out.display().to_string();
    let args = ["run", &case("constricted_channel_coarse.toml"), "--set", "time.max_steps=12", "--set", "output.fields_every=6", "--out", &o];
    expect_exit(1, &args, 3, "time.max_steps = 12 attempts");
    let (_, rows) = series(&out);
    assert_eq!(rows.len(), 12);
    let s = summary(&out);
    assert!(s["failure"].as_str().unwrap().contains("the last finished step"), "{}", s["failure"]);
    assert_eq!(s["failure_kind"], "budget");
    assert!((num(&s, "t_final") - 0.012).abs() < 1e-12, "t_final {}", s["t_final"]);
    assert!(s["failed_state_t"].is_null());
}

/// `time.end_after_passage` ends the run at the first step whose capsule rear is past 3L/4
/// (the series' `x_rear` crosses it at its last row, not before), and is refused in the shear box.
#[test]
fn end_after_passage_stops_once_the_rear_has_passed_three_quarters() {
    let out = out_dir("end_after_passage");
    let o = out.display().to_string();
    run_ok(1, &["run", &case("constricted_channel_coarse.toml"), "--set", "time.end_after_passage=true", "--set", "output.fields_every=100000", "--out", &o]);
    let s = summary(&out);
    assert_eq!(s["ended"], "capsule passed the constriction");
    let (cols, rows) = series(&out);
    let rear = cols.iter().position(|c| c == "x_rear").unwrap();
    let quarter = 0.75 * 4.5e-3;
    let n = rows.len();
    assert!(rows[n - 1][rear] >= quarter && rows[n - 2][rear] < quarter, "x_rear {} then {}", rows[n - 2][rear], rows[n - 1][rear]);
    assert!(num(&s, "t_final") < 2.0 && s["mobility_f"].as_f64().unwrap() > 0.7);
    expect_exit(1, &["check", &case("shear_flow_coarse.toml"), "--set", "time.end_after_passage=true"], 2, "time.end_after_passage");
}

/// A fluid Newton solve that cannot reach its tolerance (one iteration allowed, an absolute
/// tolerance below round-off) ends the run with exit 3 and `failure_kind = "newton_diverged"`.
#[test]
fn a_diverged_fluid_solve_is_written_as_its_kind() {
    let args = ["--set", "time.t_end=0.005", "--", "-snes_max_it", "1", "-snes_atol", "1e-300", "-snes_rtol", "1e-300", "-snes_stol", "1e-300"];
    let (s, _) = run_failing("constricted_channel_coarse.toml", "newton_diverged", &args);
    assert_eq!(s["failure_kind"], "newton_diverged", "{}", s["failure"]);
}

/// An adaptive run whose every step moves a membrane point farther than
/// `numerics.reject_displacement` allows (here 1e-9 element sizes) halves Δt down to its floor
/// and then ends with exit 3 and `failure_kind = "jump"`, after the retries the kind allows.
#[test]
fn a_jump_at_the_smallest_step_is_written_as_its_kind() {
    let args = ["--set", "time.adaptive=true", "--set", "numerics.reject_displacement=1e-9", "--set", "time.t_end=0.01"];
    let (s, err) = run_failing("constricted_channel_coarse.toml", "jump_kind", &args);
    assert!(err.contains("retrying with"), "no retry before the failure: {err}");
    assert_eq!(s["failure_kind"], "jump", "{}", s["failure"]);
    assert_eq!(num(&s, "steps"), 0.0);
}

/// The mesh grading keys: ratios in [1, 1000], the band's width in (0, 0.5], rows graded only
/// with two rows or more, and no grading in the shear box.
#[test]
fn mesh_grading_out_of_range() {
    let c = case(CHANNEL);
    expect_exit(1, &["check", &c, "--set", "mesh.wall_grading=0.5"], 2, "mesh.wall_grading = 0.5");
    expect_exit(1, &["check", &c, "--set", "mesh.throat_refinement=2000"], 2, "mesh.throat_refinement = 2000");
    expect_exit(1, &["check", &c, "--set", "mesh.throat_width=0.7"], 2, "allowed (0, 0.5]");
    expect_exit(1, &["check", &c, "--set", "mesh.wall_grading=3", "--set", "mesh.ney=1"], 2, "needs mesh.ney ≥ 2");
    expect_exit(1, &["check", &case("shear_flow_coarse.toml"), "--set", "mesh.wall_grading=2"], 2, "scene shear_box has a uniform mesh");
    expect_exit(1, &["verify", "mms", "--geometry", "planar", "--wall-grading", "0"], 2, "--wall-grading 0");
}
