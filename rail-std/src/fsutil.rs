//! Crash-safe file replacement: the one way the workspace writes a whole file (models,
//! configuration files, run configs, checkpoints, reports).
//!
//! [`write_atomic`] writes a temporary file in the target's directory, fsyncs it, renames
//! it over the target and fsyncs the directory, so a reader (or a restart after a crash)
//! sees either the old file or the complete new one, never a mix or a truncated file.
//! [`rename_durable`] is the last two steps for a whole directory written under a
//! temporary name (a checkpoint). Append-only logs (audit logs, recordings, training
//! progress) are not replaced and do not go through here.

use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A failed [`write_atomic`] or [`rename_durable`]: the target, the step that failed and
/// the operating system's reason.
#[derive(Debug, thiserror::Error)]
#[error("{}: {step}: {source}", path.display())]
pub struct AtomicWriteError {
    /// The file (or directory) being replaced.
    pub path: PathBuf,
    /// What was being done: `create temporary file`, `write`, `sync`, `rename`.
    pub step: &'static str,
    /// Why it failed.
    #[source]
    pub source: io::Error,
}

impl AtomicWriteError {
    fn new(path: &Path, step: &'static str, source: io::Error) -> Self {
        Self { path: path.to_path_buf(), step, source }
    }

    /// As an [`io::Error`] of the same kind whose message says the step and the reason
    /// (for error types that add the path themselves).
    pub fn into_io(self) -> io::Error {
        io::Error::new(self.source.kind(), format!("{}: {}", self.step, self.source))
    }
}

/// The directory `path` lives in (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Make a rename in `dir` durable. Not every platform lets a directory be opened for
/// syncing, and the data itself is already on disk, so a failure here is not an error.
fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// Replace `path` with `bytes` so that a reader sees either the old file or the complete
/// new one: write a temporary file (`.NAME.XXXXXX.tmp`) in the same directory, fsync it,
/// rename it over `path`, fsync the directory. On any error the temporary file is
/// removed and an existing `path` is untouched; the error names `path` and the step.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), AtomicWriteError> {
    let dir = parent_dir(path);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let err = |step| move |e| AtomicWriteError::new(path, step, e);
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(err("create temporary file"))?;
    tmp.write_all(bytes).map_err(err("write"))?;
    tmp.as_file().sync_all().map_err(err("sync"))?;
    // On failure the returned handle is dropped here, which deletes the temporary file.
    tmp.persist(path).map_err(|e| AtomicWriteError::new(path, "rename", e.error))?;
    sync_dir(dir);
    Ok(())
}

/// Rename `from` to `to` (a file or a directory whose contents are already synced, e.g.
/// each written with [`write_atomic`]) and fsync the directory of `to`, so the new name
/// survives a crash. The error names `to`.
pub fn rename_durable(from: &Path, to: &Path) -> Result<(), AtomicWriteError> {
    std::fs::rename(from, to).map_err(|e| {
        let why = io::Error::new(e.kind(), format!("from {}: {e}", from.display()));
        AtomicWriteError::new(to, "rename", why)
    })?;
    sync_dir(parent_dir(to));
    if parent_dir(from) != parent_dir(to) {
        sync_dir(parent_dir(from));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        v.sort();
        v
    }

    #[test]
    fn creates_then_replaces_and_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("model.bin");
        write_atomic(&p, b"first").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"first");
        write_atomic(&p, b"second, longer").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second, longer");
        write_atomic(&p, b"").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"");
        assert_eq!(names(dir.path()), ["model.bin"]);
    }

    #[test]
    fn a_bare_file_name_is_written_in_the_current_directory() {
        assert_eq!(parent_dir(Path::new("x.json")), Path::new("."));
        assert_eq!(parent_dir(Path::new("a/x.json")), Path::new("a"));
    }

    #[test]
    fn a_missing_directory_is_an_error_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("missing").join("cfg.toml");
        let e = write_atomic(&p, b"x").unwrap_err();
        assert_eq!(e.step, "create temporary file");
        assert_eq!(e.source.kind(), io::ErrorKind::NotFound);
        let msg = e.to_string();
        assert!(msg.contains("missing") && msg.contains("cfg.toml") && msg.contains("create temporary file"), "{msg}");
        assert!(e.into_io().to_string().starts_with("create temporary file: "));
    }

    #[test]
    fn a_failed_rename_keeps_the_target_and_removes_the_temporary_file() {
        // A non-empty directory cannot be replaced by a file.
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("latest");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("keep"), b"old").unwrap();
        let e = write_atomic(&target, b"new").unwrap_err();
        assert_eq!(e.step, "rename");
        assert!(e.to_string().contains("latest"), "{e}");
        assert_eq!(std::fs::read(target.join("keep")).unwrap(), b"old");
        assert_eq!(names(dir.path()), ["latest"], "the temporary file is gone");
    }

    #[test]
    fn a_reader_sees_the_old_or_the_new_file_never_a_mix() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("state.bin");
        let (a, b) = (vec![b'a'; 1 << 16], vec![b'b'; 3 << 15]);
        write_atomic(&p, &a).unwrap();
        let done = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            let reader = s.spawn(|| {
                let mut reads = 0u32;
                while !done.load(std::sync::atomic::Ordering::Relaxed) || reads == 0 {
                    let got = std::fs::read(&p).unwrap();
                    assert!(got == a || got == b, "a torn read of {} bytes", got.len());
                    reads += 1;
                }
                reads
            });
            for i in 0..40 {
                write_atomic(&p, if i % 2 == 0 { &b } else { &a }).unwrap();
            }
            done.store(true, std::sync::atomic::Ordering::Relaxed);
            assert!(reader.join().unwrap() > 0);
        });
        assert_eq!(names(dir.path()), ["state.bin"]);
    }

    #[test]
    fn rename_durable_moves_a_directory_and_names_the_target_on_error() {
        let dir = tempfile::tempdir().unwrap();
        let tmp = dir.path().join("step-1.tmp");
        std::fs::create_dir(&tmp).unwrap();
        write_atomic(&tmp.join("a.json"), b"{}").unwrap();
        let done = dir.path().join("step-1");
        rename_durable(&tmp, &done).unwrap();
        assert_eq!(std::fs::read(done.join("a.json")).unwrap(), b"{}");
        assert_eq!(names(dir.path()), ["step-1"]);
        let e = rename_durable(&tmp, &dir.path().join("step-2")).unwrap_err();
        assert!(e.to_string().contains("step-2") && e.to_string().contains("step-1.tmp"), "{e}");
    }
}
