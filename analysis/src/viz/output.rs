//! Where a recording goes: the default file next to the input, the check that an existing
//! file is a recording of ours before it is replaced, and the atomic write.

use std::io::Read;
use std::path::{Path, PathBuf};

use super::VizError;

/// Application ids of the recordings written here; an existing `.rrd` that names one of them
/// near its start was written by `softspin viz` and may be replaced.
pub const APP_ID_PREFIX: &str = "softspin_";

/// The default output: `TRIAL.rrd` beside `TRIAL.mcap` (or `TRIAL.mcap.partial`), or
/// `CAMPAIGN/campaign.rrd`.
pub fn default_path(input: &Path, campaign: bool) -> PathBuf {
    if campaign {
        return input.join("campaign.rrd");
    }
    let name = input
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.strip_suffix(".partial").unwrap_or(&name);
    let stem = stem.strip_suffix(".mcap").unwrap_or(stem);
    input.with_file_name(format!("{stem}.rrd"))
}

/// True when `path` starts like an RRD file that one of our recordings wrote.
pub fn is_ours(path: &Path) -> std::io::Result<bool> {
    let mut head = Vec::with_capacity(64 * 1024);
    std::fs::File::open(path)?
        .take(64 * 1024)
        .read_to_end(&mut head)?;
    let rrd = head.starts_with(b"RRF");
    let ours = head
        .windows(APP_ID_PREFIX.len())
        .any(|w| w == APP_ID_PREFIX.as_bytes());
    Ok(rrd && ours)
}

/// Refuses an output that cannot or must not be written, before any work is done: a name not
/// ending in `.rrd`, a missing folder, a folder in the way, or an existing file that is not
/// one of our recordings (unless `force`).
pub fn check_target(path: &Path, force: bool) -> Result<(), VizError> {
    let refuse = |message: String| VizError::Output {
        path: path.into(),
        message,
    };
    if path.extension().is_none_or(|e| e != "rrd") {
        return Err(refuse(
            "the output must end in .rrd (the Rerun viewer opens files by that extension)".into(),
        ));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(refuse(format!(
            "folder {} does not exist; create it or pass another --out",
            dir.display()
        )));
    }
    if path.is_dir() {
        return Err(refuse("is a folder; pass a file name with --out".into()));
    }
    if path.exists() && !force {
        let ours = is_ours(path).map_err(|e| refuse(format!("cannot read it: {e}")))?;
        if !ours {
            return Err(refuse(
                "exists and is not a recording softspin wrote; pass another --out, or --force \
                 to replace it"
                    .into(),
            ));
        }
    }
    Ok(())
}

/// Writes the encoded recording through a temporary file and a rename.
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), VizError> {
    softspin_recorder::atomic_file::write_atomically(path, bytes).map_err(|e| VizError::Output {
        path: path.into(),
        message: format!("cannot write: {e} (is the folder writable, the disk full?)"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_our_recordings_are_replaced_without_force() {
        let dir = std::env::temp_dir().join(format!("softspin-viz-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ours = dir.join("ours.rrd");
        std::fs::write(&ours, b"RRF2\0\0\0\0...softspin_trial...").unwrap();
        let theirs = dir.join("theirs.rrd");
        std::fs::write(&theirs, b"RRF2\0\0\0\0...another app...").unwrap();
        assert!(check_target(&dir.join("new.rrd"), false).is_ok());
        assert!(check_target(&ours, false).is_ok());
        let e = check_target(&theirs, false).unwrap_err().to_string();
        assert!(e.contains("theirs.rrd") && e.contains("--force"), "{e}");
        assert!(check_target(&theirs, true).is_ok());
        assert!(check_target(&dir.join("x.txt"), true).is_err());
        assert!(check_target(&dir.join("missing/x.rrd"), false).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn default_outputs_sit_next_to_the_input() {
        assert_eq!(
            default_path(Path::new("a/trials/t000.mcap"), false),
            Path::new("a/trials/t000.rrd")
        );
        assert_eq!(
            default_path(Path::new("t001.mcap.partial"), false),
            Path::new("t001.rrd")
        );
        assert_eq!(
            default_path(Path::new("camps/pen1"), true),
            Path::new("camps/pen1/campaign.rrd")
        );
    }
}
