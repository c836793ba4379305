//! The sweep file: parsing, the points it defines, and their validation before anything runs.
//!
//! ```toml
//! description = "Table 5.1 at a coarse resolution"   # optional
//! base = "../cases/constricted_channel_coarse.toml"  # relative to the sweep file
//! [overrides]                                        # --set for every point
//! "time.t_end" = 2.0
//! [axes]                                             # dotted case keys -> lists; cartesian product
//! "capsule.ca_s" = [0.06, 0.3]
//! "capsule.preinflation" = [0.05, 0.1]
//! exclude = [{ "capsule.ca_s" = 0.3, "capsule.preinflation" = 0.05 }]   # optional
//! points = [{ "capsule.ca_s" = 1.0, "capsule.preinflation" = 0.1 }]    # optional, added
//! ```
//!
//! Keys may also be written as nested tables (`[axes.capsule] ca_s = [...]`); every leaf is
//! flattened to its dotted key. Axes are ordered by their dotted key (a TOML table has no
//! order), and so are the IDs' parts and the CSV's axis columns. `exclude` and `points` sit at
//! the top level of the file (before any table header).

use super::point;
use super::settings::Settings;
use crate::case::{self, Case};
use crate::error::{input, Error, Result};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// The keys a sweep file may have at its top level.
const TOP_KEYS: [&str; 7] = ["description", "base", "overrides", "axes", "exclude", "points", "slurm"];

/// One point of a sweep: its ID and its value on every axis (in the order of `Sweep::axes`).
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    pub id: String,
    pub values: Vec<toml::Value>,
}

/// A validated sweep: the base case with the overrides applied, the axes and the points.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The sweep file (absolute), its text, and its stem (the default output name).
    pub file: PathBuf,
    pub text: String,
    pub name: String,
    /// The base case file (absolute).
    pub base: PathBuf,
    /// The base case tree with the overrides applied: what every point runs (`base.toml`).
    pub resolved: toml::Value,
    /// Dotted axis keys, sorted.
    pub axes: Vec<String>,
    pub points: Vec<Point>,
    /// The `[slurm]` section (scheduler settings of `--slurm`; docs/clusters.md).
    pub slurm: Settings,
}

impl Sweep {
    /// Read, parse and validate a sweep file (every point through the case validation).
    pub fn load(path: &Path) -> Result<Sweep> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Input(format!("cannot read sweep file {}: {e}", path.display())))?;
        let file = std::path::absolute(path)
            .map_err(|e| Error::Input(format!("sweep file {}: {e}", path.display())))?;
        Sweep::from_str(&text, &file)
    }

    /// Parse and validate sweep text; `file` is where it lives (relative `base` paths start
    /// from its directory).
    pub fn from_str(text: &str, file: &Path) -> Result<Sweep> {
        let origin = file.display().to_string();
        let root: toml::Table = toml::from_str(text)
            .map_err(|e| Error::Input(format!("sweep file {origin}: TOML syntax error: {e}")))?;
        if let Some(k) = root.keys().find(|k| !TOP_KEYS.contains(&k.as_str())) {
            return input(format!("sweep file {origin}: unknown key {k:?}: allowed are {}", TOP_KEYS.join(", ")));
        }
        let slurm = slurm_section(&root, &origin)?;
        let (base, resolved) = resolve_base(&root, file, &origin)?;
        let overrides = flatten_section(&root, "overrides", &origin)?;
        let mut axes = axes_of(&root, &origin)?;
        for k in axes.keys() {
            if overrides.iter().any(|(o, _)| o == k) {
                return input(format!("sweep file {origin}: {k} is both an axis and an override; keep one"));
            }
        }
        let explicit = explicit_points(&root, &origin, &mut axes)?;
        let keys: Vec<String> = axes.keys().cloned().collect();
        let mut values = cartesian(&axes);
        apply_excludes(&root, &origin, &keys, &mut values)?;
        values.extend(explicit);
        if values.is_empty() {
            return input(format!("sweep file {origin}: the sweep has no points (give [axes] or points)"));
        }
        let name = file.file_stem().map_or("sweep".into(), |s| s.to_string_lossy().into_owned());
        let points = make_points(&keys, values, &origin)?;
        let sweep = Sweep { file: file.to_path_buf(), text: text.to_string(), name, base, resolved, axes: keys, points, slurm };
        for p in &sweep.points {
            sweep.case(p).map_err(|e| Error::Input(format!("sweep file {origin}: point {}: {}", sweep.describe(p), bare(&e))))?;
        }
        Ok(sweep)
    }

    /// The resolved base case as TOML text (written to DIR/base.toml).
    pub fn base_text(&self) -> String {
        toml::to_string(&self.resolved).unwrap_or_default()
    }

    /// The `--set KEY=VALUE` arguments of a point.
    pub fn sets(&self, p: &Point) -> Vec<String> {
        self.axes.iter().zip(&p.values).map(|(k, v)| format!("{k}={}", literal(v))).collect()
    }

    /// The validated case of a point.
    pub fn case(&self, p: &Point) -> Result<Case> {
        case::from_str(&self.base_text(), &format!("{} (base case + overrides)", self.base.display()), &self.sets(p))
    }

    /// "ID (key = value, ...)" for messages.
    pub fn describe(&self, p: &Point) -> String {
        let kv: Vec<String> = self.axes.iter().zip(&p.values).map(|(k, v)| format!("{k} = {}", literal(v))).collect();
        format!("{} ({})", p.id, kv.join(", "))
    }

    /// CSV column names of the axes: the dotted key's last part, or the whole key where two
    /// axes share a last part.
    pub fn columns(&self) -> Vec<String> {
        column_names(&self.axes)
    }
}

/// The message of an error without its "error: " prefix.
fn bare(e: &Error) -> String {
    match e {
        Error::Input(m) | Error::Solve(m) | Error::Failed(_, m) => m.clone(),
    }
}

/// A TOML value as the text `--set` parses back into the same value.
pub fn literal(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(x) if x.is_infinite() => if *x > 0.0 { "inf".into() } else { "-inf".into() },
        other => other.to_string(),
    }
}

/// The axis columns' names (see `Sweep::columns`).
pub fn column_names(axes: &[String]) -> Vec<String> {
    let last = |k: &str| k.rsplit('.').next().unwrap_or(k).to_string();
    let mut count: HashMap<String, usize> = HashMap::new();
    for k in axes {
        *count.entry(last(k)).or_default() += 1;
    }
    axes.iter().map(|k| if count[&last(k)] > 1 { k.clone() } else { last(k) }).collect()
}

/// The `[slurm]` section, validated (empty settings without it).
pub(crate) fn slurm_section(root: &toml::Table, origin: &str) -> Result<Settings> {
    match root.get("slurm") {
        None => Ok(Settings::default()),
        Some(toml::Value::Table(t)) => Settings::from_table(t, origin),
        Some(v) => input(format!("sweep file {origin}: slurm = {v}: must be a table ([slurm] with account, partition, ...)")),
    }
}

/// The base case (absolute path) and its tree with `[overrides]` applied and validated.
fn resolve_base(root: &toml::Table, file: &Path, origin: &str) -> Result<(PathBuf, toml::Value)> {
    let rel = match root.get("base") {
        Some(toml::Value::String(s)) if !s.is_empty() => s.clone(),
        Some(v) => return input(format!("sweep file {origin}: base = {v}: must be the path of a case file (a string)")),
        None => return input(format!("sweep file {origin}: base is missing: give the case file every point starts from")),
    };
    let dir = file.parent().unwrap_or(Path::new("."));
    let base = dir.join(&rel);
    let text = std::fs::read_to_string(&base)
        .map_err(|e| Error::Input(format!("sweep file {origin}: base = {rel:?}: cannot read {}: {e}", base.display())))?;
    let mut tree: toml::Value = toml::from_str(&text)
        .map_err(|e| Error::Input(format!("sweep file {origin}: base = {rel:?}: TOML syntax error: {e}")))?;
    for (k, v) in flatten_section(root, "overrides", origin)? {
        case::apply_set(&mut tree, &format!("{k}={}", literal(&v)))
            .map_err(|e| Error::Input(format!("sweep file {origin}: overrides.{k}: {}", bare(&e))))?;
    }
    let resolved = toml::to_string(&tree).map_err(|e| Error::Input(format!("sweep file {origin}: {e}")))?;
    case::from_str(&resolved, &base.display().to_string(), &[])
        .map_err(|e| Error::Input(format!("sweep file {origin}: base case with the overrides: {}", bare(&e))))?;
    Ok((std::path::absolute(&base).unwrap_or(base), tree))
}

/// A top-level table flattened to (dotted key, leaf value), sorted by key.
fn flatten_section(root: &toml::Table, name: &str, origin: &str) -> Result<Vec<(String, toml::Value)>> {
    match root.get(name) {
        None => Ok(Vec::new()),
        Some(toml::Value::Table(t)) => Ok(flatten(t, "")),
        Some(v) => input(format!("sweep file {origin}: {name} = {v}: must be a table of dotted case keys")),
    }
}

/// Leaves of a table as (dotted key, value); nested tables extend the key.
pub(crate) fn flatten(t: &toml::Table, prefix: &str) -> Vec<(String, toml::Value)> {
    let mut out = Vec::new();
    for (k, v) in t {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(sub) => out.extend(flatten(sub, &key)),
            leaf => out.push((key, leaf.clone())),
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// `[axes]`: dotted key -> its values (non-empty, no value twice).
fn axes_of(root: &toml::Table, origin: &str) -> Result<BTreeMap<String, Vec<toml::Value>>> {
    let mut axes = BTreeMap::new();
    for (k, v) in flatten_section(root, "axes", origin)? {
        let toml::Value::Array(values) = v else {
            return input(format!("sweep file {origin}: axes.{k} = {v}: an axis is a list of values, e.g. [{v}]"));
        };
        if values.is_empty() {
            return input(format!("sweep file {origin}: axes.{k} = []: an axis needs at least one value"));
        }
        for (i, x) in values.iter().enumerate() {
            if values[..i].contains(x) {
                return input(format!("sweep file {origin}: axes.{k}: value {} appears twice (duplicate points)", literal(x)));
            }
        }
        axes.insert(k, values);
    }
    Ok(axes)
}

/// A top-level array of tables (`exclude`, `points`), each flattened.
fn table_list(root: &toml::Table, name: &str, origin: &str) -> Result<Vec<Vec<(String, toml::Value)>>> {
    match root.get(name) {
        None => Ok(Vec::new()),
        Some(toml::Value::Array(items)) => items
            .iter()
            .enumerate()
            .map(|(i, it)| match it {
                toml::Value::Table(t) => Ok(flatten(t, "")),
                other => input(format!("sweep file {origin}: {name}[{i}] = {other}: must be a table of dotted keys and values")),
            })
            .collect(),
        Some(v) => input(format!("sweep file {origin}: {name} = {v}: must be a list of tables, e.g. [{{ \"capsule.ca_s\" = 0.1 }}]")),
    }
}

/// The explicit `points`, as value lists over the axes. Without `[axes]`, the first point's
/// keys become the axes (with no values of their own: they add no cartesian points).
fn explicit_points(root: &toml::Table, origin: &str, axes: &mut BTreeMap<String, Vec<toml::Value>>) -> Result<Vec<Vec<toml::Value>>> {
    let list = table_list(root, "points", origin)?;
    let had_axes = !axes.is_empty();
    let keys: Vec<String> = if had_axes {
        axes.keys().cloned().collect()
    } else {
        list.first().map(|p| p.iter().map(|(k, _)| k.clone()).collect()).unwrap_or_default()
    };
    let mut out = Vec::new();
    for (i, p) in list.iter().enumerate() {
        if let Some((k, v)) = p.iter().find(|(k, _)| !keys.contains(k)) {
            return input(format!("sweep file {origin}: points[{i}]: {k} = {}: not an axis of this sweep (axes: {})", literal(v), keys.join(", ")));
        }
        let values: Result<Vec<toml::Value>> = keys
            .iter()
            .map(|k| {
                p.iter().find(|(pk, _)| pk == k).map(|(_, v)| v.clone()).ok_or_else(|| {
                    Error::Input(format!("sweep file {origin}: points[{i}]: {k} is missing: every point gives every axis"))
                })
            })
            .collect();
        out.push(values?);
    }
    if !had_axes {
        for k in keys {
            axes.insert(k, Vec::new());
        }
    }
    Ok(out)
}

/// The cartesian product of the axes (the first axis varies slowest). Axes without values
/// (those of an explicit point list) give no points.
fn cartesian(axes: &BTreeMap<String, Vec<toml::Value>>) -> Vec<Vec<toml::Value>> {
    if axes.is_empty() || axes.values().any(|v| v.is_empty()) {
        return Vec::new();
    }
    let mut out: Vec<Vec<toml::Value>> = vec![Vec::new()];
    for values in axes.values() {
        out = out.iter().flat_map(|p| values.iter().map(move |v| [p.clone(), vec![v.clone()]].concat())).collect();
    }
    out
}

/// Remove the points matching an `exclude` entry (all of its keys equal); an entry that
/// names a key that is not an axis, or matches nothing, is an error.
fn apply_excludes(root: &toml::Table, origin: &str, keys: &[String], points: &mut Vec<Vec<toml::Value>>) -> Result<()> {
    for (i, ex) in table_list(root, "exclude", origin)?.iter().enumerate() {
        let mut idx = Vec::new();
        for (k, v) in ex {
            let Some(j) = keys.iter().position(|a| a == k) else {
                return input(format!("sweep file {origin}: exclude[{i}]: {k} = {}: not an axis (axes: {})", literal(v), keys.join(", ")));
            };
            idx.push((j, v));
        }
        let before = points.len();
        points.retain(|p| !idx.iter().all(|(j, v)| &p[*j] == *v));
        if points.len() == before {
            let kv: Vec<String> = ex.iter().map(|(k, v)| format!("{k} = {}", literal(v))).collect();
            return input(format!("sweep file {origin}: exclude[{i}] ({}) matches no point", kv.join(", ")));
        }
    }
    Ok(())
}

/// Points with their IDs; two points with equal values or equal IDs are an error.
fn make_points(keys: &[String], values: Vec<Vec<toml::Value>>, origin: &str) -> Result<Vec<Point>> {
    let names = column_names(keys);
    let mut points: Vec<Point> = Vec::new();
    for v in values {
        let id = point::make_id(&names, &v);
        if let Some(other) = points.iter().find(|p| p.id == id) {
            let show = |vals: &[toml::Value]| -> String {
                keys.iter().zip(vals).map(|(k, x)| format!("{k} = {}", literal(x))).collect::<Vec<_>>().join(", ")
            };
            return input(format!(
                "sweep file {origin}: duplicate point {id}: ({}) and ({})",
                show(&other.values),
                show(&v)
            ));
        }
        points.push(Point { id, values: v });
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sweep(body: &str) -> Result<Sweep> {
        let dir = std::env::temp_dir().join(format!("capflow-spec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let base = std::path::absolute("cases/constricted_channel_coarse.toml").unwrap();
        let text = format!("base = {:?}\n{body}", base.display().to_string());
        Sweep::from_str(&text, &dir.join("s.toml"))
    }

    #[test]
    fn cartesian_product_with_excludes_and_points() {
        let s = sweep(
            "exclude = [{ \"capsule.ca_s\" = 0.3, \"capsule.preinflation\" = 0.05 }]\n\
             points = [{ \"capsule.ca_s\" = 1.0, \"capsule.preinflation\" = 0.1 }]\n\
             [axes]\n\"capsule.preinflation\" = [0.05, 0.1]\ncapsule.ca_s = [0.06, 0.3]\n",
        )
        .unwrap();
        assert_eq!(s.axes, ["capsule.ca_s", "capsule.preinflation"]);
        let ids: Vec<&str> = s.points.iter().map(|p| p.id.as_str()).collect();
        assert_eq!(ids, ["ca_s-0.06__preinflation-0.05", "ca_s-0.06__preinflation-0.1", "ca_s-0.3__preinflation-0.1", "ca_s-1__preinflation-0.1"]);
        assert_eq!(s.sets(&s.points[3]), ["capsule.ca_s=1.0", "capsule.preinflation=0.1"]);
        assert_eq!(s.columns(), ["ca_s", "preinflation"]);
    }

    #[test]
    fn strings_and_infinity_survive_the_command_line() {
        let s = sweep("[axes]\n\"capsule.law\" = [\"hooke\", \"skalak\"]\n\"capsule.ca_s\" = [inf]\n").unwrap();
        assert_eq!(s.sets(&s.points[1]), ["capsule.ca_s=inf", "capsule.law=\"skalak\""]);
        assert_eq!(s.points[1].id, "ca_s-inf__law-skalak");
        let c = s.case(&s.points[1]).unwrap();
        assert!(c.capsule.unwrap().ca_s.is_infinite());
    }

    #[test]
    fn bad_sweeps_name_the_key_and_value() {
        let cases = [
            ("[axes]\n\"capsule.ca_ss\" = [0.1]\n", "capsule.ca_ss"),
            ("[axes]\n\"capsule.ca_s\" = []\n", "axes.capsule.ca_s = []"),
            ("[axes]\n\"capsule.ca_s\" = 0.1\n", "axes.capsule.ca_s = 0.1"),
            ("[axes]\n\"capsule.ca_s\" = [-0.1]\n", "capsule.ca_s = -0.1"),
            ("[axes]\n\"capsule.ca_s\" = [\"soft\"]\n", "soft"),
            ("[axes]\n\"capsule.ca_s\" = [0.1, 0.1]\n", "value 0.1 appears twice"),
            ("[axes]\n\"capsule.ca_s\" = [1, 1.0]\n", "duplicate point ca_s-1"),
            ("points = [{ \"capsule.ca_s\" = 0.1 }, { \"capsule.ca_s\" = 0.1 }]\n", "duplicate point"),
            ("exclude = [{ \"capsule.ca_s\" = 0.2 }]\n[axes]\n\"capsule.ca_s\" = [0.1]\n", "matches no point"),
            ("exclude = [{ \"geometry.beta\" = 0.2 }]\n[axes]\n\"capsule.ca_s\" = [0.1]\n", "geometry.beta = 0.2: not an axis"),
            ("axis = 3\n", "unknown key \"axis\""),
            ("[overrides]\n\"mesh.nex\" = 0\n", "mesh.nex = 0"),
            ("[overrides]\n\"capsule.ca_s\" = 0.1\n[axes]\n\"capsule.ca_s\" = [0.2]\n", "both an axis and an override"),
        ];
        for (body, want) in cases {
            let e = sweep(body).unwrap_err();
            assert_eq!(e.exit_code(), 2, "{body}");
            assert!(e.to_string().contains(want), "{body}: {e}");
        }
    }
}
