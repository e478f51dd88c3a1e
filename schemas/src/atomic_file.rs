//! Atomic file writes: a temporary file in the same folder, fsync, then rename.
//!
//! The temporary file's name is unique to the writer (process id, a per-process counter and
//! the clock), so writers of the same path at once, threads of one process or processes on
//! several machines sharing a filesystem, never write into each other's temporary file: each
//! renames a whole file into place and the last rename wins.

use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// Temporary files of this process so far.
static TEMPORARIES: AtomicU64 = AtomicU64::new(0);

/// The marker in a temporary file's name: `.NAME.tmp-...` is never a finished file.
pub const TEMPORARY_MARKER: &str = ".tmp-";

/// Writes `bytes` to `path` so that a crash leaves either the old file or the new one.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let tmp = dir.join(format!(
        ".{name}{TEMPORARY_MARKER}{}-{}-{nanos:09}",
        std::process::id(),
        TEMPORARIES.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        sync_dir(dir);
        Ok(())
    })();
    if result.is_err() {
        // Cleanup of our own temporary file; the error returned is the write's.
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Best-effort fsync of a folder so a rename inside it is durable.
pub fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        // Best effort: some filesystems refuse to fsync a folder; the rename has happened.
        let _ = d.sync_all();
    }
}
