//! Where a recording goes: the default file next to the input, the check that an existing
//! file is a recording of ours before it is replaced, and the streaming atomic writer.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rerun::external::re_log_encoding;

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

type Encoder = re_log_encoding::Encoder<std::io::BufWriter<std::fs::File>>;

struct WriterState {
    encoder: Option<Encoder>,
    error: Option<String>,
}

/// An `.rrd` file written as the recordings are logged: a Rerun sink that encodes each
/// message (on the SDK's sink thread) into a temporary file beside the target, keeps the first
/// error so a full disk is reported, and on [`RrdWriter::finish`] writes the footer, fsyncs
/// and renames the file into place. Several recordings may share one writer (one file).
#[derive(Clone)]
pub struct RrdWriter {
    path: PathBuf,
    tmp: PathBuf,
    state: Arc<Mutex<WriterState>>,
}

impl RrdWriter {
    /// Starts `.NAME.tmp-PID` beside `path`.
    pub fn create(path: &Path) -> Result<RrdWriter, VizError> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
        let fail = |e: &dyn std::fmt::Display| VizError::Output {
            path: path.into(),
            message: format!(
                "cannot write {}: {e}; pass --out to write elsewhere",
                tmp.display()
            ),
        };
        let file = std::fs::File::create(&tmp).map_err(|e| fail(&e))?;
        let encoder = Encoder::new_eager(
            rerun::build_info().version,
            re_log_encoding::EncodingOptions::PROTOBUF_COMPRESSED,
            std::io::BufWriter::with_capacity(1 << 20, file),
        )
        .map_err(|e| {
            // Cleanup of our own temporary file; the error reported is the write's.
            let _ = std::fs::remove_file(&tmp);
            fail(&e)
        })?;
        Ok(RrdWriter {
            path: path.into(),
            tmp,
            state: Arc::new(Mutex::new(WriterState {
                encoder: Some(encoder),
                error: None,
            })),
        })
    }

    fn failed(&self, e: impl std::fmt::Display) -> VizError {
        // Cleanup of our own temporary file; the error reported is `e`.
        let _ = std::fs::remove_file(&self.tmp);
        VizError::Output {
            path: self.path.clone(),
            message: format!("cannot write: {e} (is the folder writable, the disk full?)"),
        }
    }

    /// Ends the file (footer), fsyncs it and renames it over the target. Call once every
    /// recording writing to it has been flushed and dropped.
    pub fn finish(self) -> Result<PathBuf, VizError> {
        let (encoder, error) = match self.state.lock() {
            Ok(mut s) => (s.encoder.take(), s.error.take()),
            Err(_) => (None, Some("a logging thread panicked".into())),
        };
        if let Some(e) = error {
            return Err(self.failed(e));
        }
        let Some(mut encoder) = encoder else {
            return Err(self.failed("the file was already finished"));
        };
        let file = (|| -> Result<std::fs::File, String> {
            encoder.finish().map_err(|e| e.to_string())?;
            let buf = encoder.into_inner().map_err(|e| e.to_string())?;
            let file = buf.into_inner().map_err(|e| e.error().to_string())?;
            file.sync_all().map_err(|e| e.to_string())?;
            Ok(file)
        })()
        .map_err(|e| self.failed(e))?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| self.failed(e))?;
        if let Some(dir) = self.path.parent() {
            softspin_schemas::atomic_file::sync_dir(if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            });
        }
        Ok(self.path)
    }

    /// Removes the temporary file (the run failed).
    pub fn abandon(self) {
        if let Ok(mut s) = self.state.lock() {
            s.encoder = None;
        }
        // An abandoned temporary file of ours; nothing else depends on its removal.
        let _ = std::fs::remove_file(&self.tmp);
    }
}

impl rerun::sink::LogSink for RrdWriter {
    fn send(&self, msg: rerun::log::LogMsg) {
        let Ok(mut s) = self.state.lock() else { return };
        if s.error.is_some() {
            return;
        }
        if let Some(e) = s.encoder.as_mut().and_then(|enc| enc.append(&msg).err()) {
            s.error = Some(e.to_string());
        }
    }

    fn flush_blocking(&self, _timeout: Duration) -> Result<(), rerun::sink::SinkFlushError> {
        let Ok(mut s) = self.state.lock() else {
            return Err(rerun::sink::SinkFlushError::failed(
                "a logging thread panicked",
            ));
        };
        if let Some(e) = &s.error {
            return Err(rerun::sink::SinkFlushError::failed(e.clone()));
        }
        match s.encoder.as_mut().map(|enc| enc.flush_blocking()) {
            Some(Err(e)) => Err(rerun::sink::SinkFlushError::failed(e.to_string())),
            _ => Ok(()),
        }
    }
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
