//! `summary.json`: written atomically (`<name>.tmp`, fsync, rename, fsync of the directory),
//! pretty-printed, and never with a NaN/inf disguised as `null`.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::{Context, OutputError};

/// Find the first value that is not an acceptable finite number. Returns its key path
/// (e.g. `levels[2].error_u_l2`).
///
/// `serde_json::Value` cannot hold NaN/inf: `Value::from(f64::NAN)` and `json!(f64::NAN)` are
/// already `null`. A `null` is therefore indistinguishable from a lost non-finite number and is
/// refused too; leave a key out instead of writing `null`.
fn find_non_finite(v: &Value, key: &mut String, nullable: &[&str]) -> Option<(String, &'static str)> {
    match v {
        Value::Null if nullable.contains(&key.as_str()) => None,
        Value::Null => Some((key.clone(), "null (a NaN/inf converted by serde_json, or an explicit null)")),
        Value::Number(n) => match n.as_f64() {
            Some(f) if f.is_finite() => None,
            _ => Some((key.clone(), "a non-finite number")),
        },
        Value::Bool(_) | Value::String(_) => None,
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                let len = key.len();
                key.push_str(&format!("[{i}]"));
                if let Some(r) = find_non_finite(x, key, nullable) {
                    return Some(r);
                }
                key.truncate(len);
            }
            None
        }
        Value::Object(m) => {
            for (k, x) in m {
                let len = key.len();
                if !key.is_empty() {
                    key.push('.');
                }
                key.push_str(k);
                if let Some(r) = find_non_finite(x, key, nullable) {
                    return Some(r);
                }
                key.truncate(len);
            }
            None
        }
    }
}

/// `serde_json::Value` from an f64, refusing NaN/inf (Err naming `key`) instead of the silent
/// `null` that `Value::from` gives.
pub fn finite(key: &str, v: f64) -> Result<Value, OutputError> {
    serde_json::Number::from_f64(v)
        .filter(|_| v.is_finite())
        .map(Value::Number)
        .ok_or_else(|| OutputError(format!("summary value '{key}' is not finite ({v})")))
}

/// Write a JSON value to `path` atomically (write `path.tmp`, fsync, rename), pretty-printed.
/// Refuses (Err naming the key) any number that is not finite and any `null` (which is what
/// serde_json makes of NaN/inf); nothing is written then and an existing file is left as it was.
pub fn write_json_atomic(path: &Path, value: &Value) -> Result<(), OutputError> {
    write_json_atomic_with_nulls(path, value, &[])
}

/// [`write_json_atomic`], accepting `null` at the top-level keys in `nullable` (values that
/// are undefined by definition, like the mobility factor of the shear box).
pub fn write_json_atomic_with_nulls(path: &Path, value: &Value, nullable: &[&str]) -> Result<(), OutputError> {
    let mut key = String::new();
    if let Some((k, what)) = find_non_finite(value, &mut key, nullable) {
        let k = if k.is_empty() { "<root>".to_string() } else { k };
        return Err(OutputError::at(path, format!("key '{k}' is {what}; nothing written")));
    }
    let mut text = serde_json::to_string_pretty(value).at(path)?;
    text.push('\n');

    let file_name = path
        .file_name()
        .ok_or_else(|| OutputError::at(path, "not a file path"))?;
    let mut tmp_name = file_name.to_os_string();
    tmp_name.push(".tmp");
    let tmp: PathBuf = path.with_file_name(tmp_name);

    let result = (|| -> std::io::Result<()> {
        let mut f = File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)?;
        // Make the rename itself durable (best effort: not every platform can open a directory).
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if let Ok(d) = File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(OutputError::at(path, e));
    }
    Ok(())
}

/// The keys of `summary.json` (SPEC §5), in file order. Keys a run does not compute are left
/// out (`None`), except [`Summary::mobility_f`], which is `null` where f is undefined.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Summary {
    /// Scene name.
    pub scene: String,
    /// MPI ranks of the run.
    pub ranks: usize,
    /// Global degrees of freedom and those owned by each rank.
    pub ndofs: usize,
    pub ndofs_per_rank: Vec<usize>,
    pub nex: usize,
    pub ney: usize,
    /// `mesh.wall_grading`, `mesh.throat_refinement`, `mesh.throat_width` of a channel or
    /// capillary run (1, 1, 0.1: uniform).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_grading: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub throat_refinement: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub throat_width: Option<f64>,
    /// Height of the wall row at the throat (m): films in wall elements are h / this.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_element_throat: Option<f64>,
    pub re: f64,
    /// V̄ (m/s), or the shear rate k (1/s) of the shear box.
    pub mean_speed: f64,
    /// The `[numerics]` knobs the run used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub numerics: Option<serde_json::Value>,
    /// Single-phase steady ΔPc (Pa) on this mesh.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dp_c: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_centerline_throat: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steady_newton_its: Option<i32>,
    /// Relative errors against the exact solution (straight channel and pipe, linear shear).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_u_l2: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_u_h1: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_p_l2: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_u_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_p_max: Option<f64>,
    /// The fluid's initial state of a transient run: "rest" or "steady".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start: Option<String>,
    /// Time (s) after which ΔP counts for ΔPmax: 0 for a steady start; from rest, when the
    /// single-phase start-up at the same Δt is within `numerics.startup_tolerance` of ΔPc.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_startup: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_stability_estimate: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t0_over_gs_h: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t0: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub laplace_jump: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub volume_correction: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub membrane_update: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub membrane_points_initial: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tension_field: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bending_modulus: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bending_jump: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_contact: Option<f64>,
    /// λ = μ_in/μ_out of the capsule (`capsule.viscosity_ratio`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub viscosity_ratio: Option<f64>,
    /// Time steps taken and the time reached.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steps: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_final: Option<f64>,
    /// "t_end", "capsule reached the outlet" or "capsule passed the constriction".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ended: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pressure_jump: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spurious_speed_max: Option<f64>,
    /// Largest ΔP after the start-up (Pa), its time and its ratio to ΔPc.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dp_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_dp_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dp_max_over_dpc: Option<f64>,
    /// f = ΔPc/ΔPmax; null where ΔPc is undefined (shear box).
    pub mobility_f: Option<f64>,
    /// Mean of the measured outlet pressure over the run (Pa).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p_out_mean: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_largest_stable: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_min_used: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_cg_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_cg_throat: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub h_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub volume_change_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub volume_change_final: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub d_xy_final: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta_final: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_cg_final: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub l_x: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub l_r: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_front: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x_rear: Option<f64>,
    /// Straight channel / capillary only: the capsule speed and the largest relative change
    /// of L_x, L_r and the speed over the last 10% of the run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u_cg_final: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steady_change: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t1_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t1_oscillation_max: Option<f64>,
    /// Grid-scale folds cut out of the membrane over the run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub folds_repaired: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub membrane_points_final: Option<usize>,
    pub converged: bool,
    /// The solver failure that ended the run, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// Its kind (the name of the error's failure kind, "solver" where not told apart).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure_kind: Option<String>,
    /// A failed run that sealed the throat: the evidence (see `numerics.seal_ratio`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diagnosis: Option<String>,
    /// A failed run: the time of the failed attempt, whose state is the last field snapshot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failed_state_t: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jacobian_assemblies: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual_assemblies: Option<usize>,
    /// Linear solves over the run (KSP iterations; back-solves with MUMPS LU).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub linear_solves: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub setup_s: Option<f64>,
    /// Per-step cost by phase (s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fluid_s_per_step: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coupling_s_per_step: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub membrane_s_per_step: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub output_s_per_step: Option<f64>,
    /// Wall time of the whole run (s).
    pub wall_s: f64,
}

impl Summary {
    /// The keys that may be `null`.
    pub const NULLABLE: &'static [&'static str] = &["mobility_f"];

    /// Write `summary.json` atomically.
    pub fn write(&self, path: &Path) -> Result<(), OutputError> {
        let v = serde_json::to_value(self).at(path)?;
        write_json_atomic_with_nulls(path, &v, Self::NULLABLE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::test_util::temp_dir;
    use serde_json::json;

    #[test]
    fn atomic_write_round_trip() {
        let d = temp_dir("json");
        let p = d.join("summary.json");
        let v = json!({
            "scene": "constricted_channel", "ranks": 2, "ndofs_per_rank": [100, 101],
            "dp_max": 1.0 / 3.0, "converged": true, "nested": {"x": [1e-300, -2.5]}
        });
        write_json_atomic(&p, &v).unwrap();
        let back: Value = serde_json::from_str(&fs::read_to_string(&p).unwrap()).unwrap();
        assert_eq!(back, v);
        assert_eq!(back["dp_max"].as_f64().unwrap().to_bits(), (1.0f64 / 3.0).to_bits());
        assert!(!d.join("summary.json.tmp").exists());
        // overwrite
        write_json_atomic(&p, &json!({"a": 1})).unwrap();
        assert_eq!(serde_json::from_str::<Value>(&fs::read_to_string(&p).unwrap()).unwrap(), json!({"a": 1}));
        let names: Vec<_> = fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "{names:?}");
        let _ = fs::remove_dir_all(&d);
    }

    #[test]
    fn refuses_non_finite() {
        let d = temp_dir("json_nan");
        let p = d.join("summary.json");
        write_json_atomic(&p, &json!({"ok": 1})).unwrap();
        let bad = json!({"scene": "x", "levels": [{"h": 0.1}, {"h": f64::NAN}]});
        let e = write_json_atomic(&p, &bad).unwrap_err();
        assert!(e.0.contains("levels[1].h") && e.0.contains("summary.json"), "{e}");
        let e = write_json_atomic(&p, &json!({"dp_max": f64::INFINITY})).unwrap_err();
        assert!(e.0.contains("dp_max"), "{e}");
        // the old file is intact and no temp file is left
        assert_eq!(serde_json::from_str::<Value>(&fs::read_to_string(&p).unwrap()).unwrap(), json!({"ok": 1}));
        assert!(!d.join("summary.json.tmp").exists());
        assert!(finite("dp_c", f64::NAN).unwrap_err().0.contains("dp_c"));
        assert_eq!(finite("dp_c", 2.5).unwrap(), json!(2.5));
        let _ = fs::remove_dir_all(&d);
    }
}
