//! `fields.h5` + `fields.xdmf`: the fluid fields (and the membrane polyline) for ParaView.
//!
//! HDF5 layout (all float data f64, connectivity i64, zero-based):
//! ```text
//! /mesh/nodes                      N×3   node coordinates (x, y, 0)
//! /mesh/cells                      M×4   linear quadrilaterals, counter-clockwise
//! /step_000000                     group, attribute "time" (f64)
//!     velocity                     N×3   (u, v, 0)
//!     pressure                     N     node pressure
//!     cell_pressure                M     cell pressure
//!     membrane/points              K×3   (x, y, 0)              only when a polyline is given
//!     membrane/connectivity        S×2   segments (S = K closed, K-1 open)
//!     membrane/<name>              K     each point_data scalar
//! /step_000001 ...
//! ```
//! `fields.xdmf` is a temporal collection; each time step is a spatial collection holding the
//! grid `fluid` (Quadrilateral) and, when given, the grid `membrane` (Polyline topology, 2 nodes
//! per element, i.e. one line cell per segment). It is written after every snapshot, once the
//! HDF5 data are flushed: whole (via a temporary file and a rename) when it is created, at the
//! first snapshot and on resume; at every later snapshot only its end changes — the closing
//! tags are overwritten by the new time step's grid followed by the closing tags again, one
//! write at the end of the file — so a snapshot costs O(1), not O(snapshots). A run killed
//! between snapshots leaves a valid pair; a kill inside that single write can leave the tail
//! cut short, which the next writer repairs (a resume, or a writer that finds the file not
//! ending as it left it, rewrites it whole). Before the first snapshot it holds the bare mesh
//! (one Uniform grid, no time collection: ParaView 5.11's XDMFReader segfaults on an empty
//! temporal collection).
//! HDF5 paths in it are relative to the xdmf file (`fields.h5:/...`).
//! Read by ParaView 5.11's `XDMFReader` (Xdmf2) and `Xdmf3ReaderS`/`Xdmf3ReaderT`.

use std::fmt::Write as _;
use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use super::{Context, OutputError};

/// The fluid mesh as ParaView sees it: nodes (x, y) and linear quadrilateral cells (each Q2
/// element is passed as its 4 sub-quads, node indices counter-clockwise).
pub struct FieldMesh {
    pub nodes: Vec<[f64; 2]>,
    pub cells: Vec<[usize; 4]>,
}

/// A membrane polyline with per-point scalars (e.g. T1) — used later by the capsule code.
/// `closed`: the last point connects back to the first (do not repeat the first point).
pub struct Polyline<'a> {
    pub points: &'a [[f64; 2]],
    pub closed: bool,
    pub point_data: Vec<(&'a str, &'a [f64])>,
}

struct MembraneInfo {
    n_points: usize,
    n_segments: usize,
    fields: Vec<String>,
}

struct StepInfo {
    t: f64,
    group: String,
    membrane: Option<MembraneInfo>,
}

/// Writer of `fields.h5` + `fields.xdmf` (rank 0 only).
pub struct FieldWriter {
    h5_path: PathBuf,
    xdmf_path: PathBuf,
    h5_name: String,
    file: Option<hdf5::File>,
    n_nodes: usize,
    n_cells: usize,
    steps: Vec<StepInfo>,
    /// Number of the next `/step_NNNNNN` group (continues after the last kept one on resume).
    next_index: usize,
    /// Byte offset of [`XDMF_TAIL`] in `fields.xdmf` while the file on disk is the temporal
    /// collection this writer last wrote (None: the bare mesh, or unknown).
    tail_at: Option<u64>,
}

const H5_NAME: &str = "fields.h5";
const XDMF_NAME: &str = "fields.xdmf";
/// The start of `fields.xdmf`, up to and including `<Domain>`.
const XDMF_HEAD: &str = "<?xml version=\"1.0\" ?>\n<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n<Xdmf Version=\"3.0\" xmlns:xi=\"http://www.w3.org/2001/XInclude\">\n  <Domain>\n";
/// The closing tags of the temporal collection, the domain and the file.
const XDMF_TAIL: &str = "    </Grid>\n  </Domain>\n</Xdmf>\n";
const RESERVED_MEMBRANE_NAMES: [&str; 2] = ["points", "connectivity"];

fn check_finite(path: &Path, field: &str, data: &[f64], per: usize) -> Result<(), OutputError> {
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        let what = if per > 1 {
            format!("index {} component {}", i / per, i % per)
        } else {
            format!("index {i}")
        };
        return Err(OutputError::at(
            path,
            format!("non-finite value {} in field '{field}' at {what}; snapshot refused", data[i]),
        ));
    }
    Ok(())
}

fn check_len(path: &Path, field: &str, got: usize, want: usize) -> Result<(), OutputError> {
    if got != want {
        return Err(OutputError::at(
            path,
            format!("field '{field}' has {got} entries, expected {want}; snapshot refused"),
        ));
    }
    Ok(())
}

/// Flatten (x, y) pairs to (x, y, 0) triples.
fn xyz(p: &[[f64; 2]]) -> Vec<f64> {
    let mut v = Vec::with_capacity(3 * p.len());
    for q in p {
        v.extend_from_slice(&[q[0], q[1], 0.0]);
    }
    v
}

fn write_f64(g: &hdf5::Group, name: &str, shape: &[usize], data: &[f64]) -> hdf5::Result<()> {
    let ds = g.new_dataset::<f64>().shape(shape).create(name)?;
    ds.write_raw(data)
}

fn write_i64(g: &hdf5::Group, name: &str, shape: &[usize], data: &[i64]) -> hdf5::Result<()> {
    let ds = g.new_dataset::<i64>().shape(shape).create(name)?;
    ds.write_raw(data)
}

fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            _ => o.push(c),
        }
    }
    o
}

fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && !RESERVED_MEMBRANE_NAMES.contains(&s)
}

impl FieldWriter {
    /// Create `dir/fields.h5` (truncate) holding `/mesh/nodes` (N×3, z=0), `/mesh/cells` (M×4
    /// i64), and `dir/fields.xdmf` (an empty temporal collection until the first snapshot).
    pub fn create(dir: &Path, mesh: &FieldMesh) -> Result<FieldWriter, OutputError> {
        let h5_path = dir.join(H5_NAME);
        let xdmf_path = dir.join(XDMF_NAME);
        let n = mesh.nodes.len();
        let m = mesh.cells.len();
        if n == 0 || m == 0 {
            return Err(OutputError::at(&h5_path, format!("empty mesh ({n} nodes, {m} cells)")));
        }
        let flat = xyz(&mesh.nodes);
        check_finite(&h5_path, "mesh/nodes", &flat, 3)?;
        let mut cells = Vec::with_capacity(4 * m);
        for (c, cell) in mesh.cells.iter().enumerate() {
            for &k in cell {
                if k >= n {
                    return Err(OutputError::at(
                        &h5_path,
                        format!("cell {c} refers to node {k}, but the mesh has {n} nodes"),
                    ));
                }
                cells.push(k as i64);
            }
        }

        let file = hdf5::File::create(&h5_path).at(&h5_path)?;
        (|| -> hdf5::Result<()> {
            let g = file.create_group("mesh")?;
            write_f64(&g, "nodes", &[n, 3], &flat)?;
            write_i64(&g, "cells", &[m, 4], &cells)?;
            file.flush()
        })()
        .at(&h5_path)?;

        let mut w = FieldWriter {
            h5_path,
            xdmf_path,
            h5_name: H5_NAME.to_string(),
            file: Some(file),
            n_nodes: n,
            n_cells: m,
            steps: Vec::new(),
            next_index: 0,
            tail_at: None,
        };
        w.write_xdmf()?;
        Ok(w)
    }

    /// Reopen `dir/fields.h5` of an earlier run for a restart at time `t_keep` (if it does not
    /// exist, this is [`FieldWriter::create`]). The stored mesh must have the node and cell
    /// counts of `mesh` (Err naming the mismatch; the mesh data themselves are kept as stored).
    /// Every snapshot group with time > `t_keep` (+ a relative 1e-12 tolerance) is deleted, the
    /// kept ones are read back (time, membrane sizes and point-data names), numbering continues
    /// after the last kept group, and `fields.xdmf` is rewritten. Kept groups must carry a
    /// `time` attribute, the three fluid datasets with the mesh's sizes, and strictly
    /// increasing times in group order (Err naming the group otherwise).
    ///
    /// Deleted groups' space is not reclaimed by HDF5 (the file does not shrink; `h5repack`
    /// compacts it if needed).
    pub fn resume(dir: &Path, mesh: &FieldMesh, t_keep: f64) -> Result<FieldWriter, OutputError> {
        let h5_path = dir.join(H5_NAME);
        let xdmf_path = dir.join(XDMF_NAME);
        if !h5_path.exists() {
            return FieldWriter::create(dir, mesh);
        }
        let p = h5_path.clone();
        if t_keep.is_nan() {
            return Err(OutputError::at(&p, "resume time is NaN"));
        }
        let (n, m) = (mesh.nodes.len(), mesh.cells.len());
        let file = hdf5::File::open_rw(&h5_path).at(&h5_path)?;

        check_stored_mesh(&file, &p, n, m)?;
        let groups = snapshot_groups(&file, &p)?;
        let limit = t_keep + 1e-12 * t_keep.abs();
        let (kept, dropped): (Vec<_>, Vec<_>) = groups.into_iter().partition(|g| g.2 <= limit);
        // validate the kept groups before deleting anything
        let steps = kept_steps(&file, &p, &kept, n, m)?;
        let next_index = kept.last().map_or(0, |g| g.0 + 1);

        // ---- delete the snapshots after t_keep
        for (_, name, _) in &dropped {
            file.unlink(name)
                .map_err(|e| OutputError::at(&p, format!("deleting /{name}: {e}")))?;
        }
        file.flush().at(&p)?;

        let mut w = FieldWriter {
            h5_path,
            xdmf_path,
            h5_name: H5_NAME.to_string(),
            file: Some(file),
            n_nodes: n,
            n_cells: m,
            steps,
            next_index,
            tail_at: None,
        };
        w.write_xdmf()?;
        Ok(w)
    }

    /// Append one snapshot: node velocity (N×2 given; stored as N×3 with 0 z-component), node
    /// pressure (N), cell pressure (M), optional membrane polyline, in group `/step_NNNNNN`.
    /// Refuses (Err, nothing written) any NaN/inf in the data, naming the field and index, and
    /// any length mismatch. Flushes the h5 file, then appends the step to `fields.xdmf`.
    pub fn write_snapshot(
        &mut self,
        t: f64,
        velocity: &[[f64; 2]],
        node_pressure: &[f64],
        cell_pressure: &[f64],
        membrane: Option<&Polyline>,
    ) -> Result<(), OutputError> {
        let p = self.h5_path.clone();
        let file = self
            .file
            .as_ref()
            .ok_or_else(|| OutputError::at(&p, "file already closed"))?;

        // ---- validate everything before touching the file
        if !t.is_finite() {
            return Err(OutputError::at(&p, format!("non-finite snapshot time {t}")));
        }
        if let Some(last) = self.steps.last() {
            if t <= last.t {
                return Err(OutputError::at(
                    &p,
                    format!("snapshot time {t:e} does not increase (previous {:e})", last.t),
                ));
            }
        }
        check_len(&p, "velocity", velocity.len(), self.n_nodes)?;
        check_len(&p, "pressure", node_pressure.len(), self.n_nodes)?;
        check_len(&p, "cell_pressure", cell_pressure.len(), self.n_cells)?;
        let vel = xyz(velocity);
        check_finite(&p, "velocity", &vel, 3)?;
        check_finite(&p, "pressure", node_pressure, 1)?;
        check_finite(&p, "cell_pressure", cell_pressure, 1)?;

        let mem = membrane.map(|poly| checked_membrane(&p, poly)).transpose()?;

        // ---- write
        let group_name = format!("step_{:06}", self.next_index);
        (|| -> hdf5::Result<()> {
            let g = file.create_group(&group_name)?;
            g.new_attr::<f64>().create("time")?.write_scalar(&t)?;
            write_f64(&g, "velocity", &[self.n_nodes, 3], &vel)?;
            write_f64(&g, "pressure", &[self.n_nodes], node_pressure)?;
            write_f64(&g, "cell_pressure", &[self.n_cells], cell_pressure)?;
            if let (Some((pts, conn, _, nseg, k)), Some(poly)) = (&mem, membrane) {
                let mg = g.create_group("membrane")?;
                write_f64(&mg, "points", &[*k, 3], pts)?;
                write_i64(&mg, "connectivity", &[*nseg, 2], conn)?;
                for (name, data) in &poly.point_data {
                    write_f64(&mg, name, &[*k], data)?;
                }
            }
            file.flush()
        })()
        .map_err(|e| {
            // Drop a half-written group so that the next snapshot can reuse the name.
            if file.link_exists(&group_name) {
                let _ = file.unlink(&group_name);
            }
            OutputError::at(&p, format!("writing /{group_name}: {e}"))
        })?;

        self.next_index += 1;
        self.steps.push(StepInfo {
            t,
            group: group_name,
            membrane: mem.map(|(_, _, fields, n_segments, n_points)| MembraneInfo {
                n_points,
                n_segments,
                fields,
            }),
        });
        self.append_xdmf()
    }

    /// Number of snapshots written so far.
    pub fn snapshots(&self) -> usize {
        self.steps.len()
    }

    /// Path of `fields.xdmf`.
    pub fn xdmf_path(&self) -> &Path {
        &self.xdmf_path
    }

    /// Path of `fields.h5`.
    pub fn h5_path(&self) -> &Path {
        &self.h5_path
    }

    /// Flush and close the file (also done in Drop, which ignores errors).
    pub fn close(mut self) -> Result<(), OutputError> {
        self.close_inner()
    }

    fn close_inner(&mut self) -> Result<(), OutputError> {
        if let Some(f) = self.file.take() {
            f.flush().at(&self.h5_path)?;
            f.close().at(&self.h5_path)?;
        }
        Ok(())
    }

    /// The fluid grid; `step`: the group whose attributes it carries (None: mesh only).
    fn fluid_grid(&self, s: &mut String, ind: &str, step: Option<&str>) {
        let h5 = xml_escape(&self.h5_name);
        let (n, m) = (self.n_nodes, self.n_cells);
        let _ = writeln!(s, "{ind}<Grid Name=\"fluid\" GridType=\"Uniform\">");
        let _ = writeln!(s, "{ind}  <Topology TopologyType=\"Quadrilateral\" NumberOfElements=\"{m}\">");
        let _ = writeln!(s, "{ind}    <DataItem Dimensions=\"{m} 4\" NumberType=\"Int\" Precision=\"8\" Format=\"HDF\">{h5}:/mesh/cells</DataItem>");
        let _ = writeln!(s, "{ind}  </Topology>");
        let _ = writeln!(s, "{ind}  <Geometry GeometryType=\"XYZ\">");
        let _ = writeln!(s, "{ind}    <DataItem Dimensions=\"{n} 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">{h5}:/mesh/nodes</DataItem>");
        let _ = writeln!(s, "{ind}  </Geometry>");
        if let Some(g) = step {
            let attrs = [
                ("velocity", "Vector", "Node", format!("{n} 3")),
                ("pressure", "Scalar", "Node", format!("{n}")),
                ("cell_pressure", "Scalar", "Cell", format!("{m}")),
            ];
            for (name, kind, center, dims) in attrs {
                let _ = writeln!(s, "{ind}  <Attribute Name=\"{name}\" AttributeType=\"{kind}\" Center=\"{center}\">");
                let _ = writeln!(s, "{ind}    <DataItem Dimensions=\"{dims}\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">{h5}:/{g}/{name}</DataItem>");
                let _ = writeln!(s, "{ind}  </Attribute>");
            }
        }
        let _ = writeln!(s, "{ind}</Grid>");
    }

    /// The grid of one time step: a spatial collection of the fluid and the membrane.
    fn step_text(&self, st: &StepInfo) -> String {
        let h5 = xml_escape(&self.h5_name);
        let mut s = String::new();
        let g = &st.group;
        let _ = writeln!(s, "      <Grid Name=\"{g}\" GridType=\"Collection\" CollectionType=\"Spatial\">");
        let _ = writeln!(s, "        <Time Value=\"{:e}\"/>", st.t);
        self.fluid_grid(&mut s, "        ", Some(g));
        if let Some(mi) = &st.membrane {
            let (k, ns) = (mi.n_points, mi.n_segments);
            s.push_str("        <Grid Name=\"membrane\" GridType=\"Uniform\">\n");
            let _ = writeln!(s, "          <Topology TopologyType=\"Polyline\" NodesPerElement=\"2\" NumberOfElements=\"{ns}\">");
            let _ = writeln!(s, "            <DataItem Dimensions=\"{ns} 2\" NumberType=\"Int\" Precision=\"8\" Format=\"HDF\">{h5}:/{g}/membrane/connectivity</DataItem>");
            s.push_str("          </Topology>\n");
            s.push_str("          <Geometry GeometryType=\"XYZ\">\n");
            let _ = writeln!(s, "            <DataItem Dimensions=\"{k} 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">{h5}:/{g}/membrane/points</DataItem>");
            s.push_str("          </Geometry>\n");
            for name in &mi.fields {
                let _ = writeln!(s, "          <Attribute Name=\"{name}\" AttributeType=\"Scalar\" Center=\"Node\">");
                let _ = writeln!(s, "            <DataItem Dimensions=\"{k}\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">{h5}:/{g}/membrane/{name}</DataItem>");
                s.push_str("          </Attribute>\n");
            }
            s.push_str("        </Grid>\n");
        }
        s.push_str("      </Grid>\n");
        s
    }

    /// The whole `fields.xdmf`: [`XDMF_HEAD`], the temporal collection of every step (or the
    /// bare mesh before the first), [`XDMF_TAIL`].
    fn xdmf_text(&self) -> String {
        let mut s = String::from(XDMF_HEAD);
        if self.steps.is_empty() {
            // No snapshot yet: the bare mesh, no time collection (ParaView 5.11's XDMFReader
            // crashes on an empty temporal collection).
            self.fluid_grid(&mut s, "    ", None);
            s.push_str("  </Domain>\n");
            s.push_str("</Xdmf>\n");
            return s;
        }
        s.push_str("    <Grid Name=\"fields\" GridType=\"Collection\" CollectionType=\"Temporal\">\n");
        for st in &self.steps {
            s.push_str(&self.step_text(st));
        }
        s.push_str(XDMF_TAIL);
        s
    }

    /// Write `fields.xdmf` whole through `fields.xdmf.tmp` + rename, so it is never
    /// half-written.
    fn write_xdmf(&mut self) -> Result<(), OutputError> {
        let text = self.xdmf_text();
        self.tail_at = None;
        let tmp = self.xdmf_path.with_file_name(format!("{XDMF_NAME}.tmp"));
        let r = (|| -> std::io::Result<()> {
            let mut f = fs::File::create(&tmp)?;
            f.write_all(text.as_bytes())?;
            f.sync_data()?;
            drop(f);
            fs::rename(&tmp, &self.xdmf_path)
        })();
        if let Err(e) = r {
            let _ = fs::remove_file(&tmp);
            return Err(OutputError::at(&self.xdmf_path, e));
        }
        if !self.steps.is_empty() {
            self.tail_at = Some((text.len() - XDMF_TAIL.len()) as u64);
        }
        Ok(())
    }

    /// Add the last step to `fields.xdmf`: overwrite [`XDMF_TAIL`] at `tail_at` by the step's
    /// grid and the tail (one write; the file only grows). The whole file is written instead
    /// when there is no temporal collection yet or the file does not end in the tail where
    /// this writer left it.
    fn append_xdmf(&mut self) -> Result<(), OutputError> {
        let (Some(at), Some(last)) = (self.tail_at, self.steps.last()) else {
            return self.write_xdmf();
        };
        let step = self.step_text(last);
        let mut f = match fs::OpenOptions::new().read(true).write(true).open(&self.xdmf_path) {
            Ok(f) if Self::ends_in_tail(&f, at) => f,
            _ => return self.write_xdmf(),
        };
        self.tail_at = None;
        let r = (|| -> std::io::Result<()> {
            use std::io::{Seek, SeekFrom};
            f.seek(SeekFrom::Start(at))?;
            f.write_all(format!("{step}{XDMF_TAIL}").as_bytes())?;
            f.sync_data()
        })();
        r.map_err(|e| OutputError::at(&self.xdmf_path, e))?;
        self.tail_at = Some(at + step.len() as u64);
        Ok(())
    }

    /// Whether file `f` is exactly `at` bytes followed by [`XDMF_TAIL`].
    fn ends_in_tail(f: &fs::File, at: u64) -> bool {
        use std::io::{Read, Seek, SeekFrom};
        let mut f = f;
        let mut buf = vec![0u8; XDMF_TAIL.len()];
        f.metadata().map_or(false, |m| m.len() == at + XDMF_TAIL.len() as u64)
            && f.seek(SeekFrom::Start(at)).is_ok()
            && f.read_exact(&mut buf).is_ok()
            && buf == XDMF_TAIL.as_bytes()
    }
}

impl std::fmt::Debug for FieldWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FieldWriter")
            .field("h5_path", &self.h5_path)
            .field("nodes", &self.n_nodes)
            .field("cells", &self.n_cells)
            .field("snapshots", &self.steps.len())
            .field("open", &self.file.is_some())
            .finish()
    }
}

impl Drop for FieldWriter {
    fn drop(&mut self) {
        let _ = self.close_inner();
    }
}

/// The membrane of a stored snapshot group, checked (None where it has none).
fn stored_membrane(g: &hdf5::Group, bad: &dyn Fn(String) -> OutputError) -> Result<Option<MembraneInfo>, OutputError> {
    if !g.link_exists("membrane") {
        return Ok(None);
    }
    let mg = g.group("membrane").map_err(|e| bad(format!("membrane: {e}")))?;
    let pts = mg.dataset("points").map(|d| d.shape()).map_err(|e| bad(format!("membrane/points: {e}")))?;
    let conn = mg
        .dataset("connectivity")
        .map(|d| d.shape())
        .map_err(|e| bad(format!("membrane/connectivity: {e}")))?;
    if pts.len() != 2 || pts[1] != 3 || conn.len() != 2 || conn[1] != 2 {
        return Err(bad(format!("membrane shapes points {pts:?}, connectivity {conn:?}")));
    }
    let mut fields = Vec::new();
    for f in mg.member_names().map_err(|e| bad(format!("membrane: {e}")))? {
        if RESERVED_MEMBRANE_NAMES.contains(&f.as_str()) {
            continue;
        }
        let sh = mg.dataset(&f).map(|d| d.shape()).map_err(|e| bad(format!("membrane/{f}: {e}")))?;
        if !valid_name(&f) {
            return Err(bad(format!("membrane point-data name {f:?} is not allowed")));
        }
        if sh != [pts[0]] {
            return Err(bad(format!("membrane/{f} has shape {sh:?}, expected [{}]", pts[0])));
        }
        fields.push(f);
    }
    Ok(Some(MembraneInfo { n_points: pts[0], n_segments: conn[0], fields }))
}

/// A membrane polyline checked for a snapshot: its points (xyz), connectivity, point-data
/// names, segment and point counts.
fn checked_membrane(p: &Path, poly: &Polyline) -> Result<(Vec<f64>, Vec<i64>, Vec<String>, usize, usize), OutputError> {
    let k = poly.points.len();
    if k < 2 {
        return Err(OutputError::at(p, format!("membrane polyline has {k} points (need >= 2)")));
    }
    let pts = xyz(poly.points);
    check_finite(p, "membrane/points", &pts, 3)?;
    let mut names: Vec<String> = Vec::new();
    for (name, data) in &poly.point_data {
        if !valid_name(name) {
            return Err(OutputError::at(
                p,
                format!("membrane point-data name {name:?} is not allowed (use [A-Za-z0-9_-], not 'points'/'connectivity')"),
            ));
        }
        if names.iter().any(|s| s == name) {
            return Err(OutputError::at(p, format!("duplicate membrane point-data name {name:?}")));
        }
        let label = format!("membrane/{name}");
        check_len(p, &label, data.len(), k)?;
        check_finite(p, &label, data, 1)?;
        names.push(name.to_string());
    }
    let nseg = if poly.closed { k } else { k - 1 };
    let mut conn = Vec::with_capacity(2 * nseg);
    for s in 0..nseg {
        conn.push(s as i64);
        conn.push(((s + 1) % k) as i64);
    }
    Ok((pts, conn, names, nseg, k))
}

/// Test fixtures shared with the render check: a curved channel of nex×ney Q2 elements passed
/// as 4 sub-quads each, an analytic field on it and a circle polyline.

/// The stored mesh of a fields.h5 being resumed has N×3 nodes and M×4 cells with `n`, `m`
/// those of the given mesh.
fn check_stored_mesh(file: &hdf5::File, p: &Path, n: usize, m: usize) -> Result<(), OutputError> {
    let shape = |name: &str| -> Result<Vec<usize>, OutputError> {
        file.dataset(name)
            .map(|d| d.shape())
            .map_err(|e| OutputError::at(p, format!("no dataset /{name} ({e}); not a fields.h5?")))
    };
    let (ns, cs) = (shape("mesh/nodes")?, shape("mesh/cells")?);
    if ns.len() != 2 || ns[1] != 3 || cs.len() != 2 || cs[1] != 4 {
        return Err(OutputError::at(p, format!("stored mesh has shapes nodes {ns:?}, cells {cs:?} (expected N×3, M×4)")));
    }
    if ns[0] != n || cs[0] != m {
        return Err(OutputError::at(
            p,
            format!("stored mesh has {} nodes and {} cells, the given mesh {n} nodes and {m} cells; cannot resume", ns[0], cs[0]),
        ));
    }
    Ok(())
}

/// The snapshot groups `/step_NNNNNN` of a fields.h5 as (number, name, time), in number order.
fn snapshot_groups(file: &hdf5::File, p: &Path) -> Result<Vec<(usize, String, f64)>, OutputError> {
    let mut groups = Vec::new();
    for name in file.member_names().at(p)? {
        let Some(num) = name.strip_prefix("step_") else { continue };
        let Ok(idx) = num.parse::<usize>() else { continue };
        let t = file
            .group(&name)
            .and_then(|g| g.attr("time"))
            .and_then(|a| a.read_scalar::<f64>())
            .map_err(|e| OutputError::at(p, format!("/{name}: no readable time attribute ({e})")))?;
        groups.push((idx, name, t));
    }
    groups.sort_by_key(|g| g.0);
    Ok(groups)
}

/// The step list rebuilt from the kept groups: strictly increasing times, the three fluid
/// datasets with the mesh's sizes, a readable membrane (Err naming the group otherwise).
fn kept_steps(file: &hdf5::File, p: &Path, kept: &[(usize, String, f64)], n: usize, m: usize) -> Result<Vec<StepInfo>, OutputError> {
    let mut steps: Vec<StepInfo> = Vec::with_capacity(kept.len());
    for (_, name, t) in kept {
        let bad = |msg: String| OutputError::at(p, format!("/{name}: {msg}; cannot resume"));
        if let Some(prev) = steps.last() {
            if *t <= prev.t {
                return Err(bad(format!("time {t:e} does not increase (/{} has {:e})", prev.group, prev.t)));
            }
        }
        let g = file.group(name).map_err(|e| bad(e.to_string()))?;
        for (ds, want) in [("velocity", vec![n, 3]), ("pressure", vec![n]), ("cell_pressure", vec![m])] {
            match g.dataset(ds) {
                Ok(d) if d.shape() == want => {}
                Ok(d) => return Err(bad(format!("dataset {ds} has shape {:?}, expected {want:?}", d.shape()))),
                Err(e) => return Err(bad(format!("no dataset {ds} ({e})"))),
            }
        }
        let membrane = stored_membrane(&g, &bad)?;
        steps.push(StepInfo { t: *t, group: name.clone(), membrane });
    }
    Ok(steps)
}

#[cfg(test)]
pub(crate) mod fixture {
    use super::*;

    /// Lower/upper walls y = ±h(x), h(x) = 1 - 0.4 exp(-((x-2)/0.6)^2), x in [0, 4].
    pub fn half_height(x: f64) -> f64 {
        1.0 - 0.4 * (-((x - 2.0) / 0.6).powi(2)).exp()
    }

    /// Q2 grid of nex×ney elements → (2nex+1)×(2ney+1) nodes, 4 sub-quads per element.
    pub fn channel_mesh(nex: usize, ney: usize) -> FieldMesh {
        let (nx, ny) = (2 * nex + 1, 2 * ney + 1);
        let mut nodes = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let x = 4.0 * i as f64 / (nx - 1) as f64;
                let s = -1.0 + 2.0 * j as f64 / (ny - 1) as f64;
                nodes.push([x, s * half_height(x)]);
            }
        }
        let id = |i: usize, j: usize| j * nx + i;
        let mut cells = Vec::new();
        for ey in 0..ney {
            for ex in 0..nex {
                for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (i, j) = (2 * ex + di, 2 * ey + dj);
                    cells.push([id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
                }
            }
        }
        FieldMesh { nodes, cells }
    }

    /// Flow-rate-conserving Poiseuille-like velocity and a linear-ish pressure, scaled by `a`.
    pub fn fields(mesh: &FieldMesh, a: f64) -> (Vec<[f64; 2]>, Vec<f64>, Vec<f64>) {
        let vel: Vec<[f64; 2]> = mesh
            .nodes
            .iter()
            .map(|&[x, y]| {
                let h = half_height(x);
                let s = y / h;
                [a * 1.5 / h * (1.0 - s * s), 0.1 * a * s * (1.0 - s * s)]
            })
            .collect();
        let p: Vec<f64> = mesh.nodes.iter().map(|&[x, _]| a * (4.0 - x)).collect();
        let pc: Vec<f64> = mesh
            .cells
            .iter()
            .map(|c| c.iter().map(|&k| p[k]).sum::<f64>() / 4.0)
            .collect();
        (vel, p, pc)
    }

    pub fn circle(k: usize, cx: f64, r: f64) -> (Vec<[f64; 2]>, Vec<f64>) {
        let pts: Vec<[f64; 2]> = (0..k)
            .map(|i| {
                let th = 2.0 * std::f64::consts::PI * i as f64 / k as f64;
                [cx + r * th.cos(), r * th.sin()]
            })
            .collect();
        let t1: Vec<f64> = (0..k)
            .map(|i| (2.0 * std::f64::consts::PI * i as f64 / k as f64).cos())
            .collect();
        (pts, t1)
    }
}

#[cfg(test)]
mod tests {
    use super::fixture::*;
    use super::*;
    use crate::output::test_util::temp_dir;

    fn count(s: &str, pat: &str) -> usize {
        s.matches(pat).count()
    }

    /// Minimal XML well-formedness check: balanced, properly nested tags.
    fn assert_well_formed(xml: &str) {
        let mut stack: Vec<String> = Vec::new();
        let mut rest = xml;
        while let Some(i) = rest.find('<') {
            let j = rest[i..].find('>').expect("unterminated tag") + i;
            let tag = &rest[i + 1..j];
            rest = &rest[j + 1..];
            if tag.starts_with('?') || tag.starts_with('!') {
                continue;
            }
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(stack.pop().as_deref(), Some(name.trim()), "mismatched </{name}>");
            } else if !tag.ends_with('/') {
                stack.push(tag.split_whitespace().next().unwrap().to_string());
            }
        }
        assert!(stack.is_empty(), "unclosed tags {stack:?}");
    }

    /// Write the demo output used by the ParaView check: 4×20 curved channel, 3 snapshots,
    /// the last two with a circle membrane.
    fn write_demo(dir: &Path) -> (FieldMesh, Vec<Vec<[f64; 2]>>) {
        let mesh = channel_mesh(20, 4);
        let mut w = FieldWriter::create(dir, &mesh).unwrap();
        let mut vels = Vec::new();
        for s in 0..3 {
            let (v, p, pc) = fields(&mesh, 1.0 + s as f64);
            let (pts, t1) = circle(64, 1.0 + 0.4 * s as f64, 0.3);
            let poly = Polyline { points: &pts, closed: true, point_data: vec![("T1", &t1[..])] };
            let m = if s == 0 { None } else { Some(&poly) };
            w.write_snapshot(0.5 * s as f64, &v, &p, &pc, m).unwrap();
            vels.push(v);
        }
        assert_eq!(w.snapshots(), 3);
        w.close().unwrap();
        (mesh, vels)
    }

    #[test]
    fn h5_round_trip_and_xdmf() {
        let d = temp_dir("fields");
        let (mesh, vels) = write_demo(&d);
        let (n, m) = (mesh.nodes.len(), mesh.cells.len());
        assert_eq!((n, m), (41 * 9, 20 * 4 * 4));

        let f = hdf5::File::open(d.join("fields.h5")).unwrap();
        let nodes = f.dataset("mesh/nodes").unwrap();
        assert_eq!(nodes.shape(), vec![n, 3]);
        let nd: Vec<f64> = nodes.read_raw().unwrap();
        for (k, p) in mesh.nodes.iter().enumerate() {
            assert_eq!([nd[3 * k], nd[3 * k + 1], nd[3 * k + 2]], [p[0], p[1], 0.0]);
        }
        let cells = f.dataset("mesh/cells").unwrap();
        assert_eq!(cells.shape(), vec![m, 4]);
        let cd: Vec<i64> = cells.read_raw().unwrap();
        assert_eq!(cd[4 * 7 + 2] as usize, mesh.cells[7][2]);
        for (s, v) in vels.iter().enumerate() {
            let g = f.group(&format!("step_{s:06}")).unwrap();
            assert_eq!(g.attr("time").unwrap().read_scalar::<f64>().unwrap(), 0.5 * s as f64);
            let ds = g.dataset("velocity").unwrap();
            assert_eq!(ds.shape(), vec![n, 3]);
            let vd: Vec<f64> = ds.read_raw().unwrap();
            for k in 0..n {
                assert_eq!([vd[3 * k], vd[3 * k + 1], vd[3 * k + 2]], [v[k][0], v[k][1], 0.0]);
            }
            assert_eq!(g.dataset("pressure").unwrap().shape(), vec![n]);
            assert_eq!(g.dataset("cell_pressure").unwrap().shape(), vec![m]);
            assert_eq!(g.link_exists("membrane"), s > 0);
        }
        let conn: Vec<i64> = f.dataset("step_000001/membrane/connectivity").unwrap().read_raw().unwrap();
        assert_eq!(conn.len(), 128);
        assert_eq!(&conn[126..], &[63, 0]);
        drop(f);

        let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
        assert_well_formed(&x);
        assert_eq!(count(&x, "CollectionType=\"Temporal\""), 1);
        assert_eq!(count(&x, "CollectionType=\"Spatial\""), 3);
        assert_eq!(count(&x, "<Time "), 3);
        assert_eq!(count(&x, "<Grid Name=\"fluid\""), 3);
        assert_eq!(count(&x, "<Grid Name=\"membrane\""), 2);
        assert_eq!(count(&x, "<Time Value=\"1e0\"/>"), 1);
        assert_eq!(count(&x, &format!("Dimensions=\"{n} 3\"")), 6); // nodes + velocity per step
        assert_eq!(count(&x, &format!("Dimensions=\"{m} 4\"")), 3);
        assert_eq!(count(&x, &format!("NumberOfElements=\"{m}\"")), 3);
        assert_eq!(count(&x, &format!("Dimensions=\"{m}\"")), 3);
        assert_eq!(count(&x, "Dimensions=\"64 3\""), 2);
        assert_eq!(count(&x, "Dimensions=\"64 2\""), 2);
        assert_eq!(count(&x, "fields.h5:/step_000002/membrane/T1"), 1);
        assert!(!x.contains(&d.display().to_string()), "paths must be relative");
        assert!(!d.join("fields.xdmf.tmp").exists());
        if let Ok(keep) = std::env::var("CAPFLOW_KEEP_DEMO") {
            // For the ParaView check: copy the pair to a fixed place.
            let k = PathBuf::from(keep);
            fs::create_dir_all(&k).unwrap();
            fs::copy(d.join("fields.h5"), k.join("fields.h5")).unwrap();
            fs::copy(d.join("fields.xdmf"), k.join("fields.xdmf")).unwrap();
        }
        let _ = fs::remove_dir_all(&d);
    }

    #[test]
    fn xdmf_valid_after_each_snapshot() {
        let d = temp_dir("fields_inc");
        let mesh = channel_mesh(2, 1);
        let mut w = FieldWriter::create(&d, &mesh).unwrap();
        let x0 = fs::read_to_string(d.join("fields.xdmf")).unwrap();
        assert_well_formed(&x0);
        assert_eq!(count(&x0, "<Time "), 0);
        assert_eq!(count(&x0, "Temporal"), 0);
        assert_eq!(count(&x0, "<Grid Name=\"fluid\" GridType=\"Uniform\">"), 1);
        assert_eq!(count(&x0, "<Attribute"), 0);
        if let Ok(keep) = std::env::var("CAPFLOW_KEEP_DEMO") {
            let k = PathBuf::from(keep).join("empty");
            fs::create_dir_all(&k).unwrap();
            w.file.as_ref().unwrap().flush().unwrap();
            fs::copy(d.join("fields.h5"), k.join("fields.h5")).unwrap();
            fs::copy(d.join("fields.xdmf"), k.join("fields.xdmf")).unwrap();
        }
        for s in 0..4 {
            let (v, p, pc) = fields(&mesh, 1.0);
            w.write_snapshot(s as f64 * 1e-4, &v, &p, &pc, None).unwrap();
            let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
            assert_well_formed(&x);
            assert_eq!(count(&x, "<Time "), s + 1);
            assert_eq!(count(&x, "membrane"), 0);
            // the h5 is readable by another handle while the writer is still open
            let f = hdf5::File::open(d.join("fields.h5")).unwrap();
            assert!(f.link_exists(&format!("step_{s:06}")));
        }
        drop(w); // Drop closes
        assert!(hdf5::File::open(d.join("fields.h5")).unwrap().link_exists("step_000003"));
        let _ = fs::remove_dir_all(&d);
    }

    /// Each snapshot after the first only replaces the closing tags: the file after k
    /// snapshots starts with the file after k − 1 less its tail, and equals the whole text
    /// the writer would generate; a file that no longer ends as the writer left it (edited,
    /// cut short) is rewritten whole at the next snapshot.
    #[test]
    fn xdmf_append_only_changes_the_tail() {
        let d = temp_dir("fields_append");
        let mesh = channel_mesh(3, 2);
        let mut w = FieldWriter::create(&d, &mesh).unwrap();
        let (pts, t1) = circle(12, 1.0, 0.3);
        let poly = Polyline { points: &pts, closed: true, point_data: vec![("T1", &t1[..])] };
        let mut before = String::new();
        for s in 0..6 {
            let (v, p, pc) = fields(&mesh, 1.0 + s as f64);
            let m = if s % 2 == 1 { Some(&poly) } else { None };
            w.write_snapshot(0.1 * s as f64, &v, &p, &pc, m).unwrap();
            let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
            assert_eq!(x, w.xdmf_text(), "snapshot {s}");
            assert!(x.ends_with(XDMF_TAIL));
            if s > 0 {
                assert!(x.starts_with(&before[..before.len() - XDMF_TAIL.len()]), "snapshot {s} rewrote earlier steps");
                assert_eq!(w.tail_at, Some((x.len() - XDMF_TAIL.len()) as u64));
            }
            before = x;
        }
        // cut short (a kill inside the write): the next snapshot writes the whole file
        fs::write(d.join("fields.xdmf"), &before[..before.len() - 10]).unwrap();
        let (v, p, pc) = fields(&mesh, 9.0);
        w.write_snapshot(1.0, &v, &p, &pc, None).unwrap();
        let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
        assert_well_formed(&x);
        assert_eq!(x, w.xdmf_text());
        assert_eq!(count(&x, "<Time "), 7);
        // edited elsewhere, same length: also rewritten
        fs::write(d.join("fields.xdmf"), x.replace("</Xdmf>", "</XDMF>")).unwrap();
        w.write_snapshot(1.1, &v, &p, &pc, None).unwrap();
        let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
        assert_eq!(x, w.xdmf_text());
        assert_eq!(count(&x, "<Time "), 8);
        drop(w);
        // a resumed writer appends to the file it rewrote
        let mut w = FieldWriter::resume(&d, &mesh, 0.35).unwrap();
        assert_eq!(w.snapshots(), 4);
        w.write_snapshot(0.4, &v, &p, &pc, Some(&poly)).unwrap();
        let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
        assert_well_formed(&x);
        assert_eq!(x, w.xdmf_text());
        assert_eq!(count(&x, "<Time "), 5);
        assert_eq!(count(&x, "<Grid Name=\"membrane\""), 3);
        let _ = fs::remove_dir_all(&d);
    }

    #[test]
    fn refuses_non_finite_and_bad_lengths() {
        let d = temp_dir("fields_nan");
        let mesh = channel_mesh(2, 1);
        let mut w = FieldWriter::create(&d, &mesh).unwrap();
        let (v, p, pc) = fields(&mesh, 1.0);

        let mut bv = v.clone();
        bv[5][1] = f64::NAN;
        let e = w.write_snapshot(0.0, &bv, &p, &pc, None).unwrap_err();
        assert!(e.0.contains("velocity") && e.0.contains("index 5") && e.0.contains("fields.h5"), "{e}");

        let mut bp = p.clone();
        bp[3] = f64::INFINITY;
        let e = w.write_snapshot(0.0, &v, &bp, &pc, None).unwrap_err();
        assert!(e.0.contains("'pressure'") && e.0.contains("index 3"), "{e}");

        let mut bpc = pc.clone();
        bpc[2] = f64::NAN;
        let e = w.write_snapshot(0.0, &v, &p, &bpc, None).unwrap_err();
        assert!(e.0.contains("cell_pressure") && e.0.contains("index 2"), "{e}");

        let (pts, mut t1) = circle(8, 1.0, 0.3);
        t1[4] = f64::NAN;
        let poly = Polyline { points: &pts, closed: true, point_data: vec![("T1", &t1[..])] };
        let e = w.write_snapshot(0.0, &v, &p, &pc, Some(&poly)).unwrap_err();
        assert!(e.0.contains("membrane/T1") && e.0.contains("index 4"), "{e}");

        assert!(w.write_snapshot(0.0, &v[1..], &p, &pc, None).is_err());
        assert!(w.write_snapshot(f64::NAN, &v, &p, &pc, None).is_err());
        assert_eq!(w.snapshots(), 0);

        // a refused snapshot wrote nothing: the next good one is step_000000
        w.write_snapshot(0.0, &v, &p, &pc, None).unwrap();
        assert!(w.write_snapshot(0.0, &v, &p, &pc, None).is_err(), "time must increase");
        assert_eq!(w.snapshots(), 1);
        w.close().unwrap();
        let f = hdf5::File::open(d.join("fields.h5")).unwrap();
        assert!(f.link_exists("step_000000") && !f.link_exists("step_000001"));

        let bad = FieldMesh { nodes: vec![[0.0, 0.0]; 3], cells: vec![[0, 1, 2, 3]] };
        assert!(FieldWriter::create(&d, &bad).unwrap_err().0.contains("node 3"));
        let _ = fs::remove_dir_all(&d);
    }

    fn times(f: &hdf5::File) -> Vec<(String, f64)> {
        let mut v: Vec<(String, f64)> = f
            .member_names()
            .unwrap()
            .into_iter()
            .filter(|n| n.starts_with("step_"))
            .map(|n| {
                let t = f.group(&n).unwrap().attr("time").unwrap().read_scalar::<f64>().unwrap();
                (n, t)
            })
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    #[test]
    fn resume_keeps_first_two_then_appends() {
        let d = temp_dir("fields_resume");
        let (mesh, _) = write_demo(&d); // t = 0, 0.5 (membrane), 1.0 (membrane)
        // a t_keep a hair below 0.5 (round-off in the caller) still keeps the 0.5 snapshot
        let mut w = FieldWriter::resume(&d, &mesh, 0.5 * (1.0 - 1e-13)).unwrap();
        assert_eq!(w.snapshots(), 2);
        {
            let f = hdf5::File::open(d.join("fields.h5")).unwrap();
            assert_eq!(times(&f), vec![("step_000000".into(), 0.0), ("step_000001".into(), 0.5)]);
        }
        let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
        assert_well_formed(&x);
        assert_eq!(count(&x, "<Time "), 2);
        assert_eq!(count(&x, "<Grid Name=\"membrane\""), 1);
        assert!(!x.contains("step_000002"));

        // time must still increase past the last kept snapshot
        let (v, p, pc) = fields(&mesh, 7.0);
        assert!(w.write_snapshot(0.5, &v, &p, &pc, None).is_err());
        let (pts, t1) = circle(32, 2.0, 0.2);
        let kappa: Vec<f64> = t1.iter().map(|x| 2.0 * x).collect();
        let poly = Polyline {
            points: &pts[..31],
            closed: false,
            point_data: vec![("T1", &t1[..31]), ("kappa", &kappa[..31])],
        };
        w.write_snapshot(0.75, &v, &p, &pc, Some(&poly)).unwrap();
        assert_eq!(w.snapshots(), 3);
        w.close().unwrap();

        let f = hdf5::File::open(d.join("fields.h5")).unwrap();
        assert_eq!(
            times(&f),
            vec![("step_000000".into(), 0.0), ("step_000001".into(), 0.5), ("step_000002".into(), 0.75)]
        );
        let vd: Vec<f64> = f.dataset("step_000002/velocity").unwrap().read_raw().unwrap();
        assert_eq!(vd[0], v[0][0]);
        assert_eq!(f.dataset("step_000002/membrane/connectivity").unwrap().shape(), vec![30, 2]);
        drop(f);
        let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
        assert_well_formed(&x);
        assert_eq!(count(&x, "CollectionType=\"Temporal\""), 1);
        assert_eq!(count(&x, "<Time "), 3);
        assert_eq!(count(&x, "<Time Value=\"7.5e-1\"/>"), 1);
        assert_eq!(count(&x, "<Grid Name=\"fluid\""), 3);
        assert_eq!(count(&x, "<Grid Name=\"membrane\""), 2);
        assert_eq!(count(&x, "fields.h5:/step_000001/membrane/T1"), 1);
        assert_eq!(count(&x, "fields.h5:/step_000002/membrane/kappa"), 1);
        assert_eq!(count(&x, "Dimensions=\"64 3\""), 1);
        assert_eq!(count(&x, "Dimensions=\"31 3\""), 1);
        assert_eq!(count(&x, "NumberOfElements=\"30\""), 1);
        assert!(!d.join("fields.xdmf.tmp").exists());
        let _ = fs::remove_dir_all(&d);
    }

    #[test]
    fn resume_with_membrane_rebuilds_the_same_xdmf() {
        let d = temp_dir("fields_resume_mem");
        let mesh = channel_mesh(3, 2);
        let (pts, t1) = circle(16, 1.0, 0.3);
        let kappa: Vec<f64> = t1.iter().map(|x| x - 1.0).collect();
        // names in byte order: the order a resumed writer lists them in
        let poly = Polyline { points: &pts, closed: true, point_data: vec![("T1", &t1[..]), ("kappa", &kappa[..])] };
        {
            let mut w = FieldWriter::create(&d, &mesh).unwrap();
            for s in 0..3 {
                let (v, p, pc) = fields(&mesh, 1.0 + s as f64);
                w.write_snapshot(0.1 * s as f64, &v, &p, &pc, Some(&poly)).unwrap();
            }
        }
        let before = fs::read_to_string(d.join("fields.xdmf")).unwrap();

        // keep everything: the rebuilt step list gives the identical xdmf
        let w = FieldWriter::resume(&d, &mesh, 0.2).unwrap();
        assert_eq!(w.snapshots(), 3);
        assert_eq!(fs::read_to_string(d.join("fields.xdmf")).unwrap(), before);
        drop(w);

        // keep the first (membrane) snapshot, continue with another membrane snapshot
        let mut w = FieldWriter::resume(&d, &mesh, 0.05).unwrap();
        assert_eq!(w.snapshots(), 1);
        let (v, p, pc) = fields(&mesh, 9.0);
        w.write_snapshot(0.15, &v, &p, &pc, Some(&poly)).unwrap();
        drop(w);
        let f = hdf5::File::open(d.join("fields.h5")).unwrap();
        assert_eq!(times(&f), vec![("step_000000".into(), 0.0), ("step_000001".into(), 0.15)]);
        drop(f);
        let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
        assert_well_formed(&x);
        assert_eq!(count(&x, "<Time "), 2);
        assert_eq!(count(&x, "<Grid Name=\"membrane\""), 2);
        assert_eq!(count(&x, "/membrane/kappa</DataItem>"), 2);

        // keep nothing: the bare-mesh xdmf, numbering restarts at 0
        let mut w = FieldWriter::resume(&d, &mesh, -1.0).unwrap();
        assert_eq!(w.snapshots(), 0);
        let x = fs::read_to_string(d.join("fields.xdmf")).unwrap();
        assert_well_formed(&x);
        assert_eq!(count(&x, "Temporal"), 0);
        w.write_snapshot(0.0, &v, &p, &pc, None).unwrap();
        drop(w);
        let f = hdf5::File::open(d.join("fields.h5")).unwrap();
        assert_eq!(times(&f), vec![("step_000000".into(), 0.0)]);
        assert!(!f.link_exists("step_000000/membrane"));
        let _ = fs::remove_dir_all(&d);
    }

    #[test]
    fn resume_refuses_other_mesh_and_creates_when_missing() {
        let d = temp_dir("fields_resume_err");
        let mesh = channel_mesh(2, 1);
        // no fields.h5 yet: same as create
        let mut w = FieldWriter::resume(&d, &mesh, 1.0).unwrap();
        assert_eq!(w.snapshots(), 0);
        let (v, p, pc) = fields(&mesh, 1.0);
        w.write_snapshot(0.0, &v, &p, &pc, None).unwrap();
        drop(w);
        let other = channel_mesh(3, 1);
        let e = FieldWriter::resume(&d, &other, 1.0).unwrap_err();
        assert!(e.0.contains("fields.h5") && e.0.contains("nodes") && e.0.contains("cells"), "{e}");
        assert!(e.0.contains(&format!("{} nodes", mesh.nodes.len())), "{e}");
        assert!(FieldWriter::resume(&d, &mesh, f64::NAN).is_err());
        // the refused resumes changed nothing
        let f = hdf5::File::open(d.join("fields.h5")).unwrap();
        assert!(f.link_exists("step_000000"));
        let _ = fs::remove_dir_all(&d);
    }
}
