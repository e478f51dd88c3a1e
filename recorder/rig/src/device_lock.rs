//! One driver per device: a lock per rig device, held by whoever drives it (`softspin-record
//! run`, `doctor`, `hand`, the emulators serving it) for as long as it runs. A second program
//! on a held device is refused at once, naming the device and the process that holds it,
//! before it sends one byte; a lock left by a process that died (SIGKILL, a crash) is released
//! by the operating system and taken over.
//!
//! The locks are files in `$SOFTSPIN_LOCK_DIR` (default `/tmp/softspin-locks`), one per device:
//! the hand's bus by its port's real path (a symlink such as an emulator's link or
//! `/dev/serial/by-id/...` resolved), the arm by its controller's address.

use std::path::{Path, PathBuf};

use softspin_schemas::held_lock::{HeldLock, LockError, try_hold};

use crate::arm::ArmConfig;
use crate::rig_file::{RigFile, RigFileError};

/// Where the device locks live.
pub fn lock_dir() -> PathBuf {
    std::env::var_os("SOFTSPIN_LOCK_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/tmp/softspin-locks"))
}

/// A lock file's name for a device key (its path or address, made a file name).
fn lock_file(kind: &str, key: &str) -> PathBuf {
    let name: String = key
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    lock_dir().join(format!("{kind}-{name}.lock"))
}

/// The hand's bus `port` as its lock knows it: its real path when it exists.
pub fn bus_key(port: &Path) -> PathBuf {
    std::fs::canonicalize(port).unwrap_or_else(|_| port.to_path_buf())
}

/// Takes the lock of the hand's bus on `port`.
pub fn hold_bus(port: &Path) -> Result<HeldLock, DeviceLockError> {
    let key = bus_key(port);
    let what = if key == port {
        format!("the hand's bus {}", port.display())
    } else {
        format!("the hand's bus {} ({})", port.display(), key.display())
    };
    Ok(try_hold(&lock_file("bus", &key.to_string_lossy()), &what)?)
}

/// Takes the lock of the xArm controller at `host:port`.
pub fn hold_arm(host: &str, port: u16) -> Result<HeldLock, DeviceLockError> {
    let address = format!("{host}:{port}");
    Ok(try_hold(
        &lock_file("arm", &address),
        &format!("the xArm at {address}"),
    )?)
}

/// Why a device could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum DeviceLockError {
    /// Another process drives it, or its lock could not be made.
    #[error(
        "{source}; nothing was sent to it. Wait for that process to end (or stop it), then run this again"
    )]
    Lock {
        /// The lock's refusal, naming the device and its holder.
        #[from]
        source: LockError,
    },
    /// The rig file's `[arm]` table is wrong.
    #[error(transparent)]
    RigFile(#[from] RigFileError),
}

/// The locks of every device a rig file names, held together.
#[derive(Debug)]
pub struct RigLocks {
    _held: Vec<HeldLock>,
}

impl RigLocks {
    /// Takes the lock of the hand's bus and, with `[arm]`, of the arm, or none of them.
    pub fn take(rig: &RigFile) -> Result<RigLocks, DeviceLockError> {
        let mut held = vec![hold_bus(&rig.hand.port)?];
        if let Some(arm) = ArmConfig::from_rig_file(rig)? {
            held.push(hold_arm(&arm.host, arm.port)?);
        }
        Ok(RigLocks { _held: held })
    }
}
