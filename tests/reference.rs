//! docs/reference.md cannot drift from the code: every case key of the schema (traced from
//! `capflow::case::schema::CaseFile` itself, with its type and whether it is required), every
//! series.csv column, every summary.json key that the shipped scenes write (coarse scenes run
//! briefly, plus the runs that add the conditional keys: an exact scene, a static capsule with
//! bending and adaptive Δt, a capsule crossing the throat, a failed run) and every flag of every
//! subcommand's `--help` has its row; and every row names something that exists.

mod common;
use common::*;
use std::collections::{BTreeMap, BTreeSet};

/// A serde Deserializer that deserializes nothing but records the shape of a type: every field
/// of every `deserialize_struct`, recursively, with its type and whether it is optional.
mod schema_trace {
    use serde::de::{self, value::Error, DeserializeSeed, IntoDeserializer, MapAccess, Visitor};
    use std::cell::RefCell;

    #[derive(Debug, Clone)]
    pub struct Key {
        /// Dotted path, e.g. `capsule.ca_s`.
        pub path: String,
        /// `float`, `integer`, `bool`, `string` or `section`.
        pub kind: &'static str,
        pub required: bool,
    }

    /// Every key of `T`, in declaration order.
    pub fn keys<T: de::DeserializeOwned>() -> Vec<Key> {
        let out = RefCell::new(Vec::new());
        T::deserialize(Tracer { path: String::new(), out: &out, required: true }).expect("trace the schema");
        out.into_inner()
    }

    struct Tracer<'a> {
        path: String,
        out: &'a RefCell<Vec<Key>>,
        required: bool,
    }

    impl Tracer<'_> {
        fn record(&self, kind: &'static str) {
            self.out.borrow_mut().push(Key { path: self.path.clone(), kind, required: self.required });
        }
    }

    macro_rules! leaf {
        ($($method:ident => $kind:literal, $visit:ident($value:expr);)*) => {
            $(fn $method<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Error> {
                self.record($kind);
                v.$visit($value)
            })*
        };
    }

    impl<'de> de::Deserializer<'de> for Tracer<'_> {
        type Error = Error;

        fn deserialize_any<V: Visitor<'de>>(self, _v: V) -> Result<V::Value, Error> {
            Err(de::Error::custom(format!("{}: a type the schema tracer does not know", self.path)))
        }

        leaf! {
            deserialize_bool => "bool", visit_bool(false);
            deserialize_i8 => "integer", visit_i8(0);
            deserialize_i16 => "integer", visit_i16(0);
            deserialize_i32 => "integer", visit_i32(0);
            deserialize_i64 => "integer", visit_i64(0);
            deserialize_u8 => "integer", visit_u8(0);
            deserialize_u16 => "integer", visit_u16(0);
            deserialize_u32 => "integer", visit_u32(0);
            deserialize_u64 => "integer", visit_u64(0);
            deserialize_f32 => "float", visit_f32(0.0);
            deserialize_f64 => "float", visit_f64(0.0);
            deserialize_str => "string", visit_str("");
            deserialize_string => "string", visit_string(String::new());
        }

        fn deserialize_enum<V: Visitor<'de>>(
            self,
            _name: &'static str,
            variants: &'static [&'static str],
            v: V,
        ) -> Result<V::Value, Error> {
            // a string-valued key with a fixed set of values
            self.record("string");
            v.visit_enum(variants[0].into_deserializer())
        }

        fn deserialize_option<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Error> {
            v.visit_some(Tracer { required: false, ..self })
        }

        fn deserialize_newtype_struct<V: Visitor<'de>>(self, _name: &'static str, v: V) -> Result<V::Value, Error> {
            v.visit_newtype_struct(self)
        }

        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _name: &'static str,
            fields: &'static [&'static str],
            v: V,
        ) -> Result<V::Value, Error> {
            if !self.path.is_empty() {
                self.record("section");
            }
            v.visit_map(Fields { parent: self.path, out: self.out, fields, next: 0 })
        }

        serde::forward_to_deserialize_any! {
            i128 u128 char bytes byte_buf unit unit_struct seq tuple tuple_struct map identifier ignored_any
        }
    }

    /// The fields of one struct, each handed to a tracer for its own path.
    struct Fields<'a> {
        parent: String,
        out: &'a RefCell<Vec<Key>>,
        fields: &'static [&'static str],
        next: usize,
    }

    impl<'de> MapAccess<'de> for Fields<'_> {
        type Error = Error;

        fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, Error> {
            match self.fields.get(self.next) {
                Some(f) => seed.deserialize(f.into_deserializer()).map(Some),
                None => Ok(None),
            }
        }

        fn next_value_seed<S: DeserializeSeed<'de>>(&mut self, seed: S) -> Result<S::Value, Error> {
            let f = self.fields[self.next];
            self.next += 1;
            let path = if self.parent.is_empty() { f.to_string() } else { format!("{}.{f}", self.parent) };
            seed.deserialize(Tracer { path, out: self.out, required: true })
        }
    }
}

/// The reference's table rows under the `## HEADING` section (up to the next `## `), keyed by
/// the backticked name in the first cell, with their cells; for `### ` subsections the key is
/// prefixed by the subsection's backticked title (`capflow run --out`).
fn rows(heading: &str) -> BTreeMap<String, Vec<String>> {
    let path = root().join("docs").join("reference.md");
    let doc = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut inside = false;
    let mut sub = String::new();
    let mut out = BTreeMap::new();
    for line in doc.lines() {
        if let Some(h) = line.strip_prefix("## ") {
            inside = h.trim() == heading;
            sub.clear();
            continue;
        }
        if !inside {
            continue;
        }
        if let Some(h) = line.strip_prefix("### ") {
            sub = h.trim().trim_matches('`').to_string();
            continue;
        }
        let Some(body) = line.trim().strip_prefix('|') else { continue };
        let cells: Vec<String> = body.trim_end_matches('|').split(" | ").map(|c| c.trim().to_string()).collect();
        let first = &cells[0];
        if !(first.starts_with('`') && first.ends_with('`') && first.len() > 2) {
            continue; // the header or separator row
        }
        let name = first.trim_matches('`').to_string();
        let key = if sub.is_empty() { name } else { format!("{sub} {name}") };
        assert!(out.insert(key.clone(), cells).is_none(), "docs/reference.md: {key} documented twice under ## {heading}");
    }
    assert!(!out.is_empty(), "docs/reference.md: no table under ## {heading}");
    out
}

/// Names missing from the reference and rows naming nothing, both ways.
fn assert_same(what: &str, have: &BTreeSet<String>, documented: &BTreeSet<String>) {
    let missing: Vec<_> = have.difference(documented).collect();
    let stale: Vec<_> = documented.difference(have).collect();
    assert!(
        missing.is_empty() && stale.is_empty(),
        "docs/reference.md, {what}: missing rows {missing:?}; rows for names that do not exist {stale:?}"
    );
}

#[test]
fn every_case_key_is_documented_with_its_type() {
    let keys = schema_trace::keys::<capflow::case::schema::CaseFile>();
    // the tracer sees the whole schema: sections, required and optional keys
    assert!(keys.iter().any(|k| k.path == "capsule.ca_s" && k.kind == "float" && !k.required), "{keys:?}");
    assert!(keys.iter().any(|k| k.path == "mesh.nex" && k.kind == "integer" && k.required), "{keys:?}");
    assert!(keys.iter().any(|k| k.path == "capsule" && k.kind == "section" && !k.required), "{keys:?}");
    let doc = rows("Case file");
    let have: BTreeSet<String> = keys.iter().map(|k| k.path.clone()).collect();
    assert_same("case keys", &have, &doc.keys().cloned().collect());
    for k in &keys {
        let cells = &doc[&k.path];
        assert!(cells.len() >= 6, "{}: a row needs key | type | unit | default | allowed | meaning", k.path);
        assert_eq!(cells[1], k.kind, "docs/reference.md: type of {}", k.path);
        let says_required = cells[3] == "required";
        assert_eq!(says_required, k.required, "docs/reference.md: {} is {}required in the schema, the default column says {:?}", k.path, if k.required { "" } else { "not " }, cells[3]);
    }
}

/// Short runs that together write every summary key: (case, extra arguments, expected exit).
fn summary_runs() -> Vec<(String, Vec<String>, i32)> {
    let mut runs = Vec::new();
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    // every shipped coarse scene, 25 steps of its own Δt (enough for the steady-shape keys)
    let mut coarse: Vec<_> = std::fs::read_dir(root().join("cases"))
        .expect("cases/")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with("_coarse.toml"))
        .collect();
    coarse.sort();
    assert!(coarse.len() >= 4, "coarse scenes: {coarse:?}");
    for name in coarse {
        let text = std::fs::read_to_string(root().join("cases").join(&name)).unwrap();
        let case: toml::Table = toml::from_str(&text).unwrap();
        let dt = case["time"]["dt"].as_float().expect("time.dt");
        runs.push((name, s(&["--set", &format!("time.t_end={:e}", 25.0 * dt)]), 0));
    }
    // an exact scene: the error norms
    runs.push(("verify/poiseuille_channel.toml".into(), vec![], 0));
    // a static capsule with bending and adaptive Δt: spurious speed, bending, Δt ceiling
    runs.push((
        "verify/static_capsule_planar.toml".into(),
        s(&["--set", "capsule.bending=1e-4", "--set", "time.adaptive=true", "--set", "time.t_end=2.5e-3"]),
        0,
    ));
    // a tracer that crosses the throat in its first steps: u_cg_throat
    runs.push(("verify/tracer_channel_coarse.toml".into(), s(&["--set", "capsule.center_x=2.2495e-3", "--set", "time.t_end=3e-3"]), 0));
    // a run that fails in a time step: a stiff capsule with the explicit update at 16× its
    // explicit-coupling limit leaves the fluid within a few steps (the failed state's time)
    runs.push((
        "constricted_channel_coarse.toml".into(),
        s(&["--set", "capsule.ca_s=0.005", "--set", "time.membrane_update=\"explicit\"", "--set", "time.t_end=0.1"]),
        3,
    ));
    // a failed run (Newton limited to one iteration at an unreachable tolerance)
    runs.push((
        "verify/transient_channel_coarse.toml".into(),
        s(&["--set", "solver.step_tolerance=1e-15", "--set", "time.t_end=0.05", "--", "-snes_max_it", "1"]),
        3,
    ));
    runs
}

#[test]
fn every_series_column_and_summary_key_is_documented() {
    let series_doc: BTreeSet<String> = rows("series.csv").keys().cloned().collect();
    let summary_doc: BTreeSet<String> = rows("summary.json").keys().cloned().collect();
    let columns: BTreeSet<String> = capflow::output::SeriesRow::COLUMNS.iter().map(|c| c.to_string()).collect();
    assert_same("series.csv columns", &columns, &series_doc);

    let mut keys = BTreeSet::new();
    let mut conditional = BTreeMap::new();
    for (k, (name, extra, code)) in summary_runs().into_iter().enumerate() {
        let out = out_dir(&format!("reference_{k}"));
        let o = out.display().to_string();
        let c = case(&name);
        let mut args = vec!["run", c.as_str(), "--out", o.as_str()];
        // the PETSc options after `--` stay last
        let split = extra.iter().position(|a| a == "--").unwrap_or(extra.len());
        args.extend(extra[..split].iter().map(|s| s.as_str()));
        args.extend(extra[split..].iter().map(|s| s.as_str()));
        let r = capflow(1, &args);
        assert_eq!(r.status.code(), Some(code), "{name} {extra:?}: exit\n{}", String::from_utf8_lossy(&r.stderr));
        let s = summary(&out);
        let (header, _) = series(&out);
        for h in header {
            assert!(series_doc.contains(&h), "docs/reference.md: series.csv column {h} (run of {name}) is not documented");
        }
        for key in s.as_object().expect("summary object").keys() {
            keys.insert(key.clone());
            conditional.entry(key.clone()).or_insert_with(|| name.clone());
        }
    }
    // the conditional keys really were exercised
    for key in ["error_u_l2", "spurious_speed_max", "bending_jump", "dt_largest_stable", "u_cg_throat", "steady_change", "failure"] {
        assert!(keys.contains(key), "no run wrote {key}: the runs of this test no longer cover it");
    }
    let missing: Vec<_> = keys.iter().filter(|k| !summary_doc.contains(*k)).map(|k| format!("{k} (written by {})", conditional[k])).collect();
    assert!(missing.is_empty(), "docs/reference.md: summary.json keys not documented: {missing:?}");
    // written only by runs too long for this test; `run::tracker`'s unit test checks the rule
    let elsewhere = ["diagnosis"];
    let stale: Vec<_> = summary_doc.difference(&keys).filter(|k| !elsewhere.contains(&k.as_str())).collect();
    assert!(stale.is_empty(), "docs/reference.md: summary rows that no run writes: {stale:?}");
}

/// The leaf subcommands (`capflow verify mms`) and their `--long` flags
/// (`capflow verify mms --levels`), from `--help`, recursively into nested commands.
fn cli(path: &[&str], commands: &mut BTreeSet<String>, flags: &mut BTreeSet<String>) {
    let mut args: Vec<&str> = path.to_vec();
    args.push("--help");
    let r = capflow(1, &args);
    assert!(r.status.success(), "capflow {args:?}");
    let help = String::from_utf8_lossy(&r.stdout).to_string();
    let mut section = "";
    let mut subcommands = Vec::new();
    for line in help.lines() {
        if !line.starts_with(' ') {
            section = line.trim_end_matches(':');
            continue;
        }
        let t = line.trim();
        match section {
            "Commands" => {
                let name = t.split_whitespace().next().unwrap_or("");
                if !name.is_empty() && name != "help" {
                    subcommands.push(name.to_string());
                }
            }
            "Options" if !path.is_empty() => {
                let flag = t.split_whitespace().map(|tok| tok.trim_end_matches(',')).find(|tok| tok.starts_with("--"));
                if let Some(flag) = flag.filter(|f| *f != "--help" && *f != "--version") {
                    flags.insert(format!("capflow {} {flag}", path.join(" ")));
                }
            }
            _ => {}
        }
    }
    if subcommands.is_empty() && !path.is_empty() {
        commands.insert(format!("capflow {}", path.join(" ")));
    }
    for s in subcommands {
        let mut p = path.to_vec();
        p.push(&s);
        cli(&p, commands, flags);
    }
}

/// The `### ` titles under `## HEADING`, without backticks.
fn subsections(heading: &str) -> BTreeSet<String> {
    let doc = std::fs::read_to_string(root().join("docs").join("reference.md")).unwrap();
    let mut inside = false;
    let mut out = BTreeSet::new();
    for line in doc.lines() {
        if let Some(h) = line.strip_prefix("## ") {
            inside = h.trim() == heading;
        } else if let Some(h) = line.strip_prefix("### ") {
            if inside {
                out.insert(h.trim().trim_matches('`').to_string());
            }
        }
    }
    out
}

#[test]
fn every_subcommand_and_flag_is_documented() {
    let (mut commands, mut flags) = (BTreeSet::new(), BTreeSet::new());
    cli(&[], &mut commands, &mut flags);
    assert!(commands.contains("capflow verify mms") && flags.contains("capflow bench --repeats"), "{commands:?} {flags:?}");
    assert_same("subcommands (### `capflow ...` sections)", &commands, &subsections("Command line"));
    assert_same("command-line flags", &flags, &rows("Command line").keys().cloned().collect());
}

/// Every line of every file a list of `dirs` holds recursively (text files only).
fn text_lines(dirs: &[&str]) -> Vec<(String, usize, String)> {
    let mut out = Vec::new();
    let mut stack: Vec<std::path::PathBuf> = dirs.iter().map(|d| root().join(d)).collect();
    while let Some(p) = stack.pop() {
        if p.is_dir() {
            stack.extend(std::fs::read_dir(&p).unwrap().map(|e| e.unwrap().path()));
        } else if let Ok(text) = std::fs::read_to_string(&p) {
            for (k, line) in text.lines().enumerate() {
                out.push((p.display().to_string(), k + 1, line.to_string()));
            }
        }
    }
    out
}

/// The project's text speaks of the software as it is: no "session N" or "issue N" in the
/// README, the manual, the code, the scripts, the sweep and case files, the examples or the
/// tests (history goes into CHANGELOG.md by date).
#[test]
fn no_text_speaks_of_sessions_or_issue_numbers() {
    let words = [["ses", "sion"].concat(), ["iss", "ue"].concat()];
    let mut found = Vec::new();
    for (file, k, line) in text_lines(&["README.md", "docs", "src", "scripts", "sweeps", "cases", "tests", "examples"]) {
        let lower = line.to_lowercase();
        for w in &words {
            for (at, _) in lower.match_indices(w.as_str()) {
                let rest = lower[at + w.len()..].trim_start_matches(['s', '-', ' ', '#']);
                if rest.starts_with(|c: char| c.is_ascii_digit()) {
                    found.push(format!("{file}:{k}: {line}"));
                }
            }
        }
    }
    assert!(found.is_empty(), "{} lines:\n{}", found.len(), found.join("\n"));
}
