//! Crash-safe file replacement shared by the model, config and recording writers.

use std::io::{self, Write};
use std::path::Path;

/// Replace `path` with `bytes` so that a reader sees either the old file or the complete
/// new one, never a mix: write a temporary file in the same directory, fsync it, rename
/// it over `path`, fsync the directory. On any error the temporary file is removed and
/// an existing `path` is untouched.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut tmp = tempfile::Builder::new().prefix(&format!(".{name}.")).suffix(".tmp").tempfile_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    // The rename is only durable once the directory entry is; not every platform lets a
    // directory be opened for syncing, and the data itself is already safe, so a failure
    // here is not an error.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
