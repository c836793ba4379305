//! Field, time-series and summary output (rank 0 only; no MPI in here).
//!
//! - [`FieldWriter`]: `fields.h5` + `fields.xdmf` (ParaView), one snapshot per call.
//! - [`SeriesWriter`]: `series.csv`, one flushed row per call; [`SeriesRow`] its columns.
//! - [`Summary`]: the keys of `summary.json`.
//! - [`write_json_atomic`]: `summary.json`, written atomically, finite numbers only.
//! - [`write_checkpoint`] / [`read_checkpoint`]: an HDF5 restart point (JSON metadata plus named
//!   f64 arrays), written atomically.
//!
//! Restart: [`FieldWriter::resume`] and [`SeriesWriter::resume`] reopen the outputs of an earlier
//! run, drop whatever lies beyond the restart point and carry on appending.

pub mod checkpoint;
pub mod fields;
pub mod row;
pub mod series;
pub mod summary;

pub use checkpoint::{read_checkpoint, write_checkpoint, Checkpoint};
pub use fields::{FieldMesh, FieldWriter, Polyline};
pub use row::SeriesRow;
pub use series::SeriesWriter;
pub use summary::{write_json_atomic, Summary};

use std::fmt;
use std::path::{Path, PathBuf};

/// Any output failure. The message names the file (and the field/column/key where relevant).
#[derive(Debug)]
pub struct OutputError(pub String);

impl OutputError {
    /// An error about `path`: "`path`: msg".
    pub(crate) fn at(path: &Path, msg: impl fmt::Display) -> OutputError {
        OutputError(format!("{}: {}", path.display(), msg))
    }
}

impl fmt::Display for OutputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for OutputError {}

impl From<std::io::Error> for OutputError {
    fn from(e: std::io::Error) -> Self {
        OutputError(format!("I/O error: {e}"))
    }
}

impl From<hdf5::Error> for OutputError {
    fn from(e: hdf5::Error) -> Self {
        OutputError(format!("HDF5 error: {e}"))
    }
}

/// Extension to attach the file name to any error convertible into `OutputError`.
pub(crate) trait Context<T> {
    fn at(self, path: &Path) -> Result<T, OutputError>;
}

impl<T, E: fmt::Display> Context<T> for Result<T, E> {
    fn at(self, path: &Path) -> Result<T, OutputError> {
        self.map_err(|e| OutputError::at(path, e))
    }
}

/// `path` with ".tmp" appended to its file name (`a/b.h5` -> `a/b.h5.tmp`).
pub(crate) fn tmp_path(path: &Path) -> Result<PathBuf, OutputError> {
    let name = path
        .file_name()
        .ok_or_else(|| OutputError::at(path, "not a file path"))?;
    let mut tmp = name.to_os_string();
    tmp.push(".tmp");
    Ok(path.with_file_name(tmp))
}

/// fsync the directory holding `path`, making a rename into it durable (best effort: not every
/// platform can open a directory).
pub(crate) fn sync_parent_dir(path: &Path) {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if let Ok(d) = std::fs::File::open(&dir) {
        let _ = d.sync_all();
    }
}

#[cfg(test)]
pub(crate) mod test_util {
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A fresh, empty directory under the system temp dir, unique per test and process.
    pub fn temp_dir(tag: &str) -> PathBuf {
        static N: AtomicUsize = AtomicUsize::new(0);
        let n = N.fetch_add(1, Ordering::SeqCst);
        let d = std::env::temp_dir().join(format!(
            "capflow_output_{}_{}_{}",
            tag,
            std::process::id(),
            n
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }
}
