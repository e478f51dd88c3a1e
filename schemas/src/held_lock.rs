//! A lock that names its holder: an advisory lock (`flock`) on a small file that also holds
//! the holder's pid and command line. The operating system releases it when the holder's
//! process ends however it ends (SIGKILL included), so a lock left by a dead process is simply
//! taken over; a live holder is named in the refusal. Used for a rig's devices (one driver per
//! device), a campaign's folder and a trial's `.partial` file (one writer).

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Who holds a lock, as the holder wrote it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Holder {
    /// Its process id (0 when the file did not say).
    pub pid: u32,
    /// Its command line (empty when the file did not say).
    pub command: String,
}

impl std::fmt::Display for Holder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.pid, self.command.is_empty()) {
            (0, _) => f.write_str("another process"),
            (pid, true) => write!(f, "process {pid}"),
            (pid, false) => write!(f, "process {pid} ({})", self.command),
        }
    }
}

/// Why a lock was not taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// A live process holds it.
    #[error("{what} is in use by {holder} (lock {})", path.display())]
    Held {
        /// What the lock stands for (`the hand's bus /dev/ttyUSB0`).
        what: String,
        /// The lock file.
        path: PathBuf,
        /// Who holds it.
        holder: Holder,
    },
    /// The lock file could not be made or locked.
    #[error("cannot lock {what} (lock {}): {source}", path.display())]
    Io {
        /// What the lock stands for.
        what: String,
        /// The lock file.
        path: PathBuf,
        /// What failed.
        #[source]
        source: std::io::Error,
    },
}

/// A held lock; released when dropped (or when the process ends).
#[derive(Debug)]
pub struct HeldLock {
    file: File,
    path: PathBuf,
}

impl HeldLock {
    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The open, locked file (a `.partial` trial holds its own data in it).
    pub fn file(&self) -> &File {
        &self.file
    }
}

/// This process's command line, as a holder writes it.
fn this_command() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// Reads the holder a lock file names.
pub fn read_holder(path: &Path) -> Holder {
    let mut text = String::new();
    let _ = File::open(path).and_then(|mut f| f.read_to_string(&mut text));
    let mut lines = text.lines();
    let pid = lines
        .next()
        .and_then(|l| l.trim().parse().ok())
        .unwrap_or(0);
    let command = lines.next().unwrap_or("").trim().to_owned();
    Holder { pid, command }
}

/// Takes the lock `path` (made if missing, with its folder) for `what`, at once or not at all,
/// and writes this process's pid and command line into it.
pub fn try_hold(path: &Path, what: &str) -> Result<HeldLock, LockError> {
    let io = |source| LockError::Io {
        what: what.to_owned(),
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let mut file = OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(path)
        .map_err(io)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            return Err(LockError::Held {
                what: what.to_owned(),
                path: path.to_path_buf(),
                holder: read_holder(path),
            });
        }
        Err(std::fs::TryLockError::Error(source)) => return Err(io(source)),
    }
    file.set_len(0).map_err(io)?;
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    writeln!(file, "{}\n{}", std::process::id(), this_command()).map_err(io)?;
    file.flush().map_err(io)?;
    Ok(HeldLock {
        file,
        path: path.to_path_buf(),
    })
}

/// Whether a live process holds the lock `path` now (a missing file: no), and who.
pub fn holder_of(path: &Path) -> Option<Holder> {
    let file = OpenOptions::new().read(true).write(true).open(path).ok()?;
    match file.try_lock() {
        Ok(()) => None,
        Err(std::fs::TryLockError::WouldBlock) => Some(read_holder(path)),
        Err(std::fs::TryLockError::Error(_)) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_refuses_a_second_taker_naming_the_holder_and_is_free_once_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("locks/hand.lock");
        let held = try_hold(&path, "the hand's bus /dev/ttyUSB0").unwrap();
        let again = try_hold(&path, "the hand's bus /dev/ttyUSB0").unwrap_err();
        let text = again.to_string();
        assert!(
            text.contains("the hand's bus /dev/ttyUSB0 is in use by process")
                && text.contains(&std::process::id().to_string()),
            "{text}"
        );
        assert_eq!(holder_of(&path).unwrap().pid, std::process::id());
        drop(held);
        assert_eq!(holder_of(&path), None);
        assert!(try_hold(&path, "the hand's bus").is_ok());
    }
}
