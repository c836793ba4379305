//! Manufactured solutions with inertia on the curved constricted mesh: observed orders 3 (u,
//! L2), 2 (u, H1), 2 (p, L2) within 0.25, planar and axisymmetric, 4 levels.

mod common;
use common::*;

#[test]
fn manufactured_solution_orders() {
    for geometry in ["planar", "axisymmetric"] {
        let out = out_dir(&format!("mms_{geometry}"));
        std::fs::create_dir_all(&out).unwrap();
        let json = out.join("mms.json");
        let j = json.display().to_string();
        let table = run_ok(1, &["verify", "mms", "--geometry", geometry, "--levels", "4", "--json", &j]);
        eprintln!("{geometry}:\n{table}");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["levels"].as_array().unwrap().len(), 4);
        for (key, expected) in [("error_u_l2", 3.0), ("error_u_h1", 2.0), ("error_p_l2", 2.0)] {
            let orders: Vec<f64> = v["orders"][key].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            assert_eq!(orders.len(), 3);
            let finest = *orders.last().unwrap();
            assert!((finest - expected).abs() < 0.25, "{geometry} {key}: orders {orders:?}, expected {expected}");
        }
    }
}

/// The same orders on a graded mesh: rows 4× thinner at the wall than at the symmetry line,
/// columns 3× denser at the throat (band ±0.1 L), the ratios fixed as the mesh refines. Five
/// levels: on the throat-refined axisymmetric mesh the pressure converges from above (2.45
/// at 64×16, 2.06 at 128×32).
#[test]
fn manufactured_solution_orders_on_a_graded_mesh() {
    for geometry in ["planar", "axisymmetric"] {
        let out = out_dir(&format!("mms_graded_{geometry}"));
        std::fs::create_dir_all(&out).unwrap();
        let json = out.join("mms.json");
        let j = json.display().to_string();
        let args = ["verify", "mms", "--geometry", geometry, "--levels", "5", "--wall-grading", "4", "--throat-refinement", "3", "--json", &j];
        let table = run_ok(1, &args);
        eprintln!("{geometry}, graded:\n{table}");
        assert!(table.contains("rows graded 4 to the wall"), "{table}");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        for (key, expected) in [("error_u_l2", 3.0), ("error_u_h1", 2.0), ("error_p_l2", 2.0)] {
            let orders: Vec<f64> = v["orders"][key].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            assert_eq!(orders.len(), 4);
            let finest = *orders.last().unwrap();
            assert!((finest - expected).abs() < 0.25, "{geometry} {key}: orders {orders:?}, expected {expected}");
        }
    }
}
