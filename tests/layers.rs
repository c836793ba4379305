//! The crate's modules form layers (the order is stated in the doc comment of src/lib.rs): a
//! module names only modules of the layers below its own, so there is no arrow up and no cycle
//! between top-level modules; and the submodules of one directory (`flow/post.rs`,
//! `flow/problem.rs`, …) import each other without a cycle. Read from the source: every
//! `crate::…` path and every `super::…` path in src/**/*.rs, in code and in doc comments (a
//! rustdoc link is a reference too), not in plain `//` comments. src/main.rs, the command
//! line, sits above everything and is not read; nor is src/lib.rs, which only declares the
//! modules.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layers, lowest first; the modules of one layer do not name each other.
const LAYERS: &[&[&str]] = &[
    &["petsc"],
    &["output"],
    &["error"],
    &["fem"],
    &["mesh"],
    &["membrane"],
    &["flow"],
    &["ib"],
    &["case"],
    &["stepper", "verify", "mobility", "sweep"],
    &["run"],
    &["bench"],
];

/// One reference from a file to a module: the file, its line, the target's top-level module and,
/// where the target lies in the file's own directory, the sibling submodule.
#[derive(Debug, Clone)]
struct Reference {
    file: String,
    line: usize,
    top: String,
    sibling: Option<String>,
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).expect("read src") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a file below src/: `flow/post.rs` → [flow, post], `flow/mod.rs` → [flow],
/// `membrane/forces/tests.rs` → [membrane, forces, tests].
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
    let last = parts.pop().expect("file name");
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" {
        parts.push(stem.to_string());
    }
    parts
}

fn ident_at(s: &str) -> String {
    s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect()
}

/// The first path segments after `prefix` at each of its occurrences in `code`: `crate::a::b`
/// gives [a, b]; a group `crate::{a, b::c}` gives [a] and [b, c].
fn paths_after(code: &str, prefix: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for (i, _) in code.match_indices(prefix) {
        let before = code[..i].chars().next_back();
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$') {
            continue;
        }
        let rest = &code[i + prefix.len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let inner = &group[..group.find('}').unwrap_or(group.len())];
            for item in inner.split(',') {
                out.push(item.trim().split("::").map(ident_at).filter(|s| !s.is_empty()).collect());
            }
        } else {
            let mut segs = Vec::new();
            let mut r = rest;
            loop {
                let id = ident_at(r);
                if id.is_empty() {
                    break;
                }
                r = &r[id.len()..];
                segs.push(id);
                match r.strip_prefix("::") {
                    Some(next) => r = next,
                    None => break,
                }
            }
            out.push(segs);
        }
    }
    out.retain(|p: &Vec<String>| !p.is_empty());
    out
}

/// Per directory module (`flow`), the names its mod.rs re-exports from each child
/// (`pub use problem::FluidProblem` maps FluidProblem → problem), so that `super::FluidProblem`
/// and `crate::flow::FluidProblem` count as references to `flow/problem.rs`.
fn reexports(src: &Path, dir: &str) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    let Ok(text) = std::fs::read_to_string(src.join(dir).join("mod.rs")) else { return map };
    for line in text.lines() {
        let Some(rest) = line.trim().strip_prefix("pub use ") else { continue };
        let child = ident_at(rest);
        let Some(items) = rest[child.len()..].strip_prefix("::") else { continue };
        let items = items.trim_end_matches(';').trim_start_matches('{').trim_end_matches('}');
        for item in items.split(',') {
            let name = item.split(" as ").last().unwrap_or("").trim();
            let name = name.rsplit("::").next().unwrap_or("").trim();
            if !name.is_empty() {
                map.insert(name.to_string(), child.clone());
            }
        }
    }
    map
}

/// Every reference of the crate's files, with the directory modules' children.
fn references(src: &Path) -> (Vec<Reference>, BTreeMap<String, BTreeSet<String>>) {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    files.sort();
    let mut children: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        let m = module_path(f.strip_prefix(src).expect("below src"));
        if m.len() >= 2 {
            children.entry(m[0].clone()).or_default().insert(m[1].clone());
        }
    }
    let mut re: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    for dir in children.keys() {
        re.insert(dir.clone(), reexports(src, dir));
    }
    let sibling_of = |dir: &str, seg: Option<&String>| -> Option<String> {
        let seg = seg?;
        if children.get(dir).is_some_and(|c| c.contains(seg)) {
            return Some(seg.clone());
        }
        re.get(dir).and_then(|r| r.get(seg)).cloned()
    };
    let mut refs = Vec::new();
    for f in &files {
        let rel = f.strip_prefix(src).expect("below src");
        let name = rel.to_string_lossy().into_owned();
        if name == "main.rs" || name == "lib.rs" {
            continue;
        }
        let m = module_path(rel);
        let text = std::fs::read_to_string(f).expect("read source");
        for (n, raw) in text.lines().enumerate() {
            let t = raw.trim_start();
            let code = if t.starts_with("///") || t.starts_with("//!") { raw } else { raw.split("//").next().unwrap_or("") };
            if code.trim().is_empty() {
                continue;
            }
            let mut push = |top: String, sibling: Option<String>| {
                refs.push(Reference { file: format!("src/{name}"), line: n + 1, top, sibling })
            };
            for p in paths_after(code, "crate::") {
                let sib = if p[0] == m[0] && m.len() >= 2 { sibling_of(&m[0], p.get(1)) } else { None };
                push(p[0].clone(), sib);
            }
            if m.len() >= 2 {
                for p in paths_after(code, "super::") {
                    let sib = match m.len() {
                        2 => sibling_of(&m[0], p.first()),
                        _ if p[0] == "super" => sibling_of(&m[0], p.get(1)),
                        _ => None,
                    };
                    push(m[0].clone(), sib);
                }
            }
        }
    }
    (refs, children)
}

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

/// Violations of the layer order: an import of a module of the same or a higher layer, or of a
/// module that no layer lists.
fn layer_violations(refs: &[Reference], modules: &BTreeSet<String>) -> Vec<String> {
    let mut bad = Vec::new();
    for m in modules {
        if layer_of(m).is_none() {
            bad.push(format!("src/{m}: module `{m}` is in no layer of LAYERS"));
        }
    }
    for r in refs {
        let from = r.file.trim_start_matches("src/").split(['/', '.']).next().unwrap_or("").to_string();
        if r.top == from {
            continue;
        }
        match (layer_of(&from), layer_of(&r.top)) {
            (Some(a), Some(b)) if b < a => {}
            (Some(a), Some(b)) => bad.push(format!(
                "{}:{}: `{from}` (layer {a}) imports `{}` (layer {b}), which is not below it",
                r.file, r.line, r.top
            )),
            _ => bad.push(format!("{}:{}: `{from}` imports `{}`, which no layer lists", r.file, r.line, r.top)),
        }
    }
    bad.sort();
    bad.dedup();
    bad
}

/// Sibling edges per (directory, submodule): target submodule → the first file and line.
type Edges = BTreeMap<(String, String), BTreeMap<String, (String, usize)>>;

/// Cycles between the submodules of one directory: for each sibling edge a → b, a path back
/// from b to a, named by the file and line of each edge.
fn sibling_cycles(refs: &[Reference]) -> Vec<String> {
    let mut edges: Edges = BTreeMap::new();
    for r in refs {
        let Some(to) = &r.sibling else { continue };
        let parts: Vec<&str> = r.file.trim_start_matches("src/").split('/').collect();
        if parts.len() < 2 {
            continue;
        }
        let from = parts[1].trim_end_matches(".rs");
        if from == "mod" || from == to {
            continue;
        }
        edges.entry((r.top.clone(), from.to_string())).or_default().entry(to.clone()).or_insert((r.file.clone(), r.line));
    }
    let mut cycles = Vec::new();
    for ((dir, from), targets) in &edges {
        for (to, at) in targets {
            if let Some(back) = path_between(&edges, dir, to, from) {
                let mut hops = vec![format!("{dir}::{from} → {dir}::{to} ({}:{})", at.0, at.1)];
                hops.extend(back);
                cycles.push(format!("cycle in {dir}/: {}", hops.join(", ")));
            }
        }
    }
    cycles
}

/// A path of sibling edges from `a` to `b` in directory `dir`, each hop with its file and line.
fn path_between(
    edges: &Edges,
    dir: &str,
    a: &str,
    b: &str,
) -> Option<Vec<String>> {
    let mut prev: BTreeMap<String, (String, (String, usize))> = BTreeMap::new();
    let mut queue = vec![a.to_string()];
    let mut seen = BTreeSet::from([a.to_string()]);
    while let Some(x) = queue.pop() {
        if x == b {
            let mut hops = Vec::new();
            let mut cur = x;
            while let Some((p, at)) = prev.get(&cur) {
                hops.push(format!("{dir}::{p} → {dir}::{cur} ({}:{})", at.0, at.1));
                cur = p.clone();
            }
            hops.reverse();
            return Some(hops);
        }
        for (y, at) in edges.get(&(dir.to_string(), x.clone())).into_iter().flatten() {
            if seen.insert(y.clone()) {
                prev.insert(y.clone(), (x.clone(), at.clone()));
                queue.push(y.clone());
            }
        }
    }
    None
}

fn src_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn modules_import_only_from_the_layers_below() {
    let src = src_dir();
    let (refs, _) = references(&src);
    let mut modules = BTreeSet::new();
    for e in std::fs::read_dir(&src).expect("read src") {
        let p = e.expect("entry").path();
        let stem = p.file_stem().expect("name").to_string_lossy().into_owned();
        if (p.is_dir() || p.extension().is_some_and(|x| x == "rs")) && stem != "main" && stem != "lib" {
            modules.insert(stem);
        }
    }
    assert!(refs.len() > 100, "the scan found only {} references", refs.len());
    let bad = layer_violations(&refs, &modules);
    assert!(bad.is_empty(), "imports against the layer order:\n{}", bad.join("\n"));
}

#[test]
fn submodules_of_a_directory_form_no_cycle() {
    let (refs, _) = references(&src_dir());
    let post_uses_problem = |r: &Reference| r.file == "src/flow/post.rs" && r.sibling.as_deref() == Some("problem");
    assert!(refs.iter().any(post_uses_problem), "the scan missed flow/post.rs → flow/problem.rs");
    let cycles = sibling_cycles(&refs);
    assert!(cycles.is_empty(), "import cycles:\n{}", cycles.join("\n"));
}

/// The scan itself: grouped paths, `super::` and re-exports resolve as the checks assume, and a
/// wrong import and a cycle are reported with file and line.
#[test]
fn the_scan_reads_paths_and_reports_violations() {
    assert_eq!(paths_after("use crate::{fem::q2, mesh};", "crate::"), vec![vec!["fem", "q2"], vec!["mesh"]]);
    assert_eq!(paths_after("x: crate::membrane::dual::Dual", "crate::"), vec![vec!["membrane", "dual", "Dual"]]);
    assert!(paths_after("use capflow_crate::x;", "crate::").is_empty());
    let r = |file: &str, line, top: &str, sib: Option<&str>| Reference {
        file: file.into(),
        line,
        top: top.into(),
        sibling: sib.map(Into::into),
    };
    let modules: BTreeSet<String> = ["mesh", "membrane"].map(String::from).into();
    let bad = layer_violations(&[r("src/mesh/wall.rs", 41, "membrane", None)], &modules);
    assert_eq!(bad.len(), 1);
    assert!(bad[0].starts_with("src/mesh/wall.rs:41:"), "{}", bad[0]);
    let refs = [r("src/flow/post.rs", 5, "flow", Some("problem")), r("src/flow/problem.rs", 217, "flow", Some("post"))];
    let cycles = sibling_cycles(&refs);
    assert!(!cycles.is_empty() && cycles[0].contains("src/flow/problem.rs:217"), "{cycles:?}");
}
