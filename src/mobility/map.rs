//! The mobility map table (`data/mobility_map.csv`), read by its header's column names.
//!
//! One header line, then one row per simulated point:
//! `scene,law,radius_ratio,preinflation,beta,ca_s,status,f,f_error,dp_mean_passage_ratio,h_min_over_hs,diagnosis`.
//! The first eight columns are required, the last four may be absent (then empty everywhere);
//! other columns are ignored. Fields are split at commas and trimmed; a field in double quotes
//! may hold commas and doubled quotes (`"a, ""b"""` is `a, "b"`, as Python's `csv` writes it).
//! Empty lines are skipped.

use crate::error::{Error, Result};
use std::collections::HashMap;

/// The scenes a map row may name.
pub const SCENES: [&str; 2] = ["constricted_channel", "constricted_capillary"];
/// The laws a map row may name (the laws of `capsule.law`).
pub const LAWS: [&str; 3] = ["hooke", "skalak", "neo_hookean"];
/// The columns every map must have.
pub const REQUIRED: [&str; 8] = ["scene", "law", "radius_ratio", "preinflation", "beta", "ca_s", "status", "f"];
/// The columns a map may have.
pub const OPTIONAL: [&str; 4] = ["f_error", "dp_mean_passage_ratio", "h_min_over_hs", "diagnosis"];
/// The grid axes' columns, in the order of [`Row::params`]: ā, α, β, Ca_s.
pub const AXIS_COLUMNS: [&str; 4] = ["radius_ratio", "preinflation", "beta", "ca_s"];

/// How the point of a row ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// The capsule passed; f is defined.
    Ok,
    /// The capsule sealed the throat; f is not defined.
    Sealed,
    /// The run failed; f is not known.
    Failed,
    /// The sweep has not run the point yet (it resumes); f is not known.
    Pending,
    /// The sweep file excludes the point (e.g. a capsule wider than the channel); never run.
    Excluded,
}

impl Status {
    /// The name in the `status` column.
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Sealed => "sealed",
            Status::Failed => "failed",
            Status::Pending => "pending",
            Status::Excluded => "excluded",
        }
    }
}

/// One row of the map.
#[derive(Debug, Clone)]
pub struct Row {
    /// Line number in the file (1 = the header).
    pub line: usize,
    pub scene: String,
    pub law: String,
    /// (ā, α, β, Ca_s): radius ratio, preinflation, constriction ratio, capillary number.
    pub params: [f64; 4],
    pub status: Status,
    /// Mobility reduction f = ΔPc/ΔPmax (present whenever `status` is ok).
    pub f: Option<f64>,
    /// Absolute error estimate of f.
    pub f_error: Option<f64>,
    /// Mean ΔP/ΔPc over the capsule's passage of the throat.
    pub dp_mean_passage_ratio: Option<f64>,
    /// Smallest lubrication film over the membrane thickness scale.
    pub h_min_over_hs: Option<f64>,
    pub diagnosis: String,
}

/// A parsed map: its rows and where they came from (for messages).
#[derive(Debug, Clone)]
pub struct Map {
    pub source: String,
    pub rows: Vec<Row>,
}

impl Map {
    /// The distinct (scene, law) pairs of the map, sorted.
    pub fn pairs(&self) -> Vec<(String, String)> {
        let mut p: Vec<(String, String)> = self.rows.iter().map(|r| (r.scene.clone(), r.law.clone())).collect();
        p.sort();
        p.dedup();
        p
    }

    /// The pairs as `constricted_channel/hooke, constricted_capillary/skalak`.
    pub fn pairs_text(&self) -> String {
        let p: Vec<String> = self.pairs().iter().map(|(s, l)| format!("{s}/{l}")).collect();
        if p.is_empty() {
            "no rows".into()
        } else {
            p.join(", ")
        }
    }
}

/// The column index of every known column (`None` for an absent optional one).
struct Header {
    index: HashMap<&'static str, usize>,
    width: usize,
}

/// Read the header line: every required column present, no column twice.
fn parse_header(line: &str, source: &str) -> Result<Header> {
    let names: Vec<&str> = line.split(',').map(str::trim).collect();
    let mut index = HashMap::new();
    for (k, name) in names.iter().enumerate() {
        if names[..k].contains(name) {
            return Err(Error::Input(format!("{source}: line 1: column {name:?} appears twice in the header")));
        }
        if let Some(known) = REQUIRED.iter().chain(OPTIONAL.iter()).find(|c| *c == name) {
            index.insert(*known, k);
        }
    }
    if let Some(missing) = REQUIRED.iter().find(|c| !index.contains_key(*c)) {
        return Err(Error::Input(format!(
            "{source}: line 1: the header has no column {missing:?} (required: {})",
            REQUIRED.join(",")
        )));
    }
    Ok(Header { index, width: names.len() })
}

/// Parse the text of a map; `source` names it in messages.
pub fn parse(text: &str, source: &str) -> Result<Map> {
    let mut lines = text.lines().enumerate().map(|(k, l)| (k + 1, l.trim_end_matches('\r')));
    let header = match lines.next() {
        Some((_, h)) if !h.trim().is_empty() => parse_header(h, source)?,
        _ => return Err(Error::Input(format!("{source}: empty file, expected the header line"))),
    };
    let mut rows = Vec::new();
    for (n, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
        rows.push(parse_row(&header, line, n, source)?);
    }
    Ok(Map { source: source.to_string(), rows })
}

/// One data row, line `n`.
fn parse_row(h: &Header, line: &str, n: usize, source: &str) -> Result<Row> {
    let fields = split_fields(line).map_err(|why| Error::Input(format!("{source}: line {n}: {why}")))?;
    let fields: Vec<&str> = fields.iter().map(String::as_str).collect();
    if fields.len() != h.width {
        return Err(Error::Input(format!(
            "{source}: line {n}: {} fields, the header has {} columns",
            fields.len(),
            h.width
        )));
    }
    let at = |col: &str| Cell { text: h.index.get(col).map_or("", |&k| fields[k]), col: col.to_string(), n, source };
    let scene = at("scene").one_of(&SCENES)?;
    let law = at("law").one_of(&LAWS)?;
    let mut params = [0.0; 4];
    for (p, col) in params.iter_mut().zip(AXIS_COLUMNS) {
        *p = at(col).number()?;
    }
    if params[3] <= 0.0 {
        return Err(at("ca_s").bad("must be positive (the map interpolates in ln Ca_s)"));
    }
    let status = at("status").status()?;
    let f = at("f").optional()?;
    if status == Status::Ok && f.is_none() {
        return Err(at("f").bad("is empty, but the status is ok"));
    }
    Ok(Row {
        line: n,
        scene,
        law,
        params,
        status,
        f,
        f_error: at("f_error").optional()?,
        dp_mean_passage_ratio: at("dp_mean_passage_ratio").optional()?,
        h_min_over_hs: at("h_min_over_hs").optional()?,
        diagnosis: at("diagnosis").text.to_string(),
    })
}

/// The fields of one line: split at commas outside double quotes, each trimmed; a quoted
/// field loses its quotes and `""` inside it is one `"`.
fn split_fields(line: &str) -> std::result::Result<Vec<String>, String> {
    let (mut fields, mut cur, mut quoted, mut was_quoted) = (Vec::new(), String::new(), false, false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                cur.push('"');
            }
            ('"', true) => quoted = false,
            ('"', false) if cur.trim().is_empty() && !was_quoted => {
                (quoted, was_quoted) = (true, true);
                cur.clear();
            }
            (',', false) => {
                fields.push(if was_quoted { std::mem::take(&mut cur) } else { cur.trim().to_string() });
                cur.clear();
                was_quoted = false;
            }
            // blanks between a closing quote and the comma
            (c, false) if was_quoted && c.is_whitespace() => {}
            _ => cur.push(c),
        }
    }
    if quoted {
        return Err("a quoted field is not closed".into());
    }
    fields.push(if was_quoted { cur } else { cur.trim().to_string() });
    Ok(fields)
}

/// One field of a row, with what a message about it needs.
struct Cell<'a> {
    text: &'a str,
    col: String,
    n: usize,
    source: &'a str,
}

impl Cell<'_> {
    /// A bad-input error naming the line, the column and the field.
    fn bad(&self, why: &str) -> Error {
        Error::Input(format!("{}: line {}, column {}: {:?} {why}", self.source, self.n, self.col, self.text))
    }

    /// A finite number.
    fn number(&self) -> Result<f64> {
        match self.text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.bad("is not a finite number")),
        }
    }

    /// A finite number, or `None` for an empty field.
    fn optional(&self) -> Result<Option<f64>> {
        if self.text.is_empty() {
            Ok(None)
        } else {
            self.number().map(Some)
        }
    }

    /// One of `allowed`.
    fn one_of(&self, allowed: &[&str]) -> Result<String> {
        if allowed.contains(&self.text) {
            Ok(self.text.to_string())
        } else {
            Err(self.bad(&format!("is not one of {}", allowed.join(", "))))
        }
    }

    /// `ok`, `sealed`, `failed`, `pending` or `excluded`.
    fn status(&self) -> Result<Status> {
        match self.text {
            "ok" => Ok(Status::Ok),
            "sealed" => Ok(Status::Sealed),
            "failed" => Ok(Status::Failed),
            "pending" => Ok(Status::Pending),
            "excluded" => Ok(Status::Excluded),
            _ => Err(self.bad("is not one of ok, sealed, failed, pending, excluded")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "scene,law,radius_ratio,preinflation,beta,ca_s,status,f,f_error,dp_mean_passage_ratio,h_min_over_hs,diagnosis";

    fn err(text: &str) -> String {
        parse(text, "m.csv").unwrap_err().to_string()
    }

    #[test]
    fn map_reads_columns_by_name() {
        let text = "diagnosis,f,status,ca_s,beta,preinflation,radius_ratio,law,scene,extra\n\
                    passed,0.7,ok,0.1,0.3,0.05,1.63,hooke,constricted_channel,x\n\
                    film closed,,sealed,0.005,0.3,0.05,1.63,hooke,constricted_channel,y\n";
        let m = parse(text, "m.csv").unwrap();
        assert_eq!(m.rows.len(), 2);
        assert_eq!(m.rows[0].params, [1.63, 0.05, 0.3, 0.1]);
        assert_eq!(m.rows[0].f, Some(0.7));
        assert_eq!(m.rows[0].f_error, None);
        assert_eq!(m.rows[1].status, Status::Sealed);
        assert_eq!(m.rows[1].diagnosis, "film closed");
        assert_eq!(m.rows[1].line, 3);
        assert_eq!(m.pairs_text(), "constricted_channel/hooke");
    }

    #[test]
    fn every_status_name_reads_back() {
        for status in [Status::Ok, Status::Sealed, Status::Failed, Status::Pending, Status::Excluded] {
            let f = if status == Status::Ok { "0.7" } else { "" };
            let row = format!("constricted_channel,hooke,2.33,0.05,0.43,0.1,{},{f},,,,why", status.name());
            assert_eq!(parse(&format!("{HEAD}\n{row}\n"), "m.csv").unwrap().rows[0].status, status);
        }
        assert!(err(&format!("{HEAD}\nconstricted_channel,hooke,1.63,0.05,0.3,0.1,skipped,,,,,\n")).contains("excluded"));
    }

    #[test]
    fn map_reads_quoted_fields() {
        let row = r#"constricted_channel,hooke,1.63,0.05,0.3,0.1,sealed,,,,,"sealed, h = 0 (""film"")""#;
        let m = parse(&format!("{HEAD}\r\n{row}\r\n"), "m.csv").unwrap();
        assert_eq!(m.rows[0].diagnosis, r#"sealed, h = 0 ("film")"#);
        assert_eq!(split_fields(r#" a , "b,c" ,d"#).unwrap(), ["a", "b,c", "d"]);
    }

    #[test]
    fn map_names_line_and_column_of_bad_input() {
        let e = err(&format!("{HEAD}\nconstricted_channel,hooke,1.63,0.05,0.3,abc,ok,0.7,,,,\n"));
        assert!(e.contains("line 2, column ca_s") && e.contains("\"abc\""), "{e}");
        let e = err(&format!("{HEAD}\nconstricted_channel,hooke,1.63,0.05,0.3,0.1,ok,,,,,\n"));
        assert!(e.contains("line 2, column f"), "{e}");
        let e = err(&format!("{HEAD}\nconstricted_channel,hooke,1.63,0.05,0.3,0.1,ok,0.7,,,\n"));
        assert!(e.contains("line 2: 11 fields"), "{e}");
        let e = err(&format!("{HEAD}\nconstricted_pipe,hooke,1.63,0.05,0.3,0.1,ok,0.7,,,,\n"));
        assert!(e.contains("line 2, column scene"), "{e}");
        let e = err(&format!("{HEAD}\nconstricted_channel,hooke,1.63,0.05,0.3,0.1,passed,0.7,,,,\n"));
        assert!(e.contains("line 2, column status"), "{e}");
        let e = err(&format!("{HEAD}\nconstricted_channel,hooke,1.63,0.05,0.3,0.1,sealed,,,,,\"open\n"));
        assert!(e.contains("line 2: a quoted field is not closed"), "{e}");
        let e = err("scene,law,radius_ratio,preinflation,beta,status,f\n");
        assert!(e.contains("line 1") && e.contains("\"ca_s\""), "{e}");
    }
}
