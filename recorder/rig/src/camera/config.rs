//! The rig file's `[camera]` table, typed: a replayed trial or a RealSense (a device or a
//! recording).

use std::path::{Path, PathBuf};

use softspin_recorder::rig::Transform;

use crate::arm::Pose;
use crate::arm::rig_arm::transform_from_pose;
use crate::camera::realsense_stream::{SettleSettings, StreamSettings};
use crate::rig_file::RigFileError;

/// Frame rates a RealSense D400 streams colour and depth at (`[camera] fps`).
pub const FRAME_RATES: [u32; 5] = [6, 15, 30, 60, 90];

/// The rig file's `[camera]` table, typed.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraConfig {
    /// `kind = "replay"`: the trial whose frames are played (relative to the rig file's folder).
    Replay {
        /// The trial file.
        file: PathBuf,
        /// `stop_after_frames`: play only this many frames of each trial, then go silent, as
        /// a camera that stops does (a rehearsal of the fault path).
        stop_after_frames: Option<usize>,
    },
    /// `kind = "realsense"`.
    RealSense {
        /// The serial number; empty = the only one attached.
        serial: String,
        /// `library`: the path of `librealsense2.so`, when given.
        library: Option<PathBuf>,
        /// `file`: a RealSense recording (`.bag`, `.db3`) played back as the camera, on
        /// repeat, instead of an attached one.
        recording: Option<PathBuf>,
        /// `settle_min_frames`, `settle_max_frames`: the frames dropped while the auto
        /// exposure settles, before anything is kept.
        settle: SettleSettings,
        /// `width`, `height`, `fps`: the colour and depth streams' mode (default 640x480 at
        /// 30 fps).
        stream: StreamSettings,
    },
}

/// `[camera] camera_from_base`: the camera's pose in the arm's base frame,
/// `[x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg]` as the arm's poses are given (the
/// optical frame: x right, y down, z forward), as the trial's `world_from_camera` (`/tf`);
/// `None` when the table does not give it (the camera is then logged at the base's origin).
pub fn camera_from_base(
    table: &toml::Table,
    path: &Path,
) -> Result<Option<Transform>, RigFileError> {
    let invalid = |problem: String| RigFileError::Invalid {
        path: path.to_path_buf(),
        key: "camera.camera_from_base".into(),
        problem,
    };
    let Some(value) = table.get("camera_from_base") else {
        return Ok(None);
    };
    let toml::Value::Array(a) = value else {
        return Err(invalid(format!(
            "must be an array of 6 numbers [x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg], \
             not {value}"
        )));
    };
    let numbers: Vec<f64> = a
        .iter()
        .filter_map(|v| match v {
            toml::Value::Float(f) if f.is_finite() => Some(*f),
            toml::Value::Integer(i) => Some(*i as f64),
            _ => None,
        })
        .collect();
    let [x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg] = numbers[..] else {
        return Err(invalid(format!(
            "must be 6 finite numbers [x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg], not {value}"
        )));
    };
    if a.len() != 6 {
        return Err(invalid(format!("must be 6 numbers, not {}", a.len())));
    }
    Ok(Some(transform_from_pose(&Pose {
        x_mm,
        y_mm,
        z_mm,
        roll_deg,
        pitch_deg,
        yaw_deg,
    })))
}

/// `[camera] color_readout_ms`: the colour sensor's rolling-shutter readout, first row to
/// last, milliseconds, written into each trial's metadata so scoring turns a spinning
/// object's mask back to mid-exposure; 0 (no correction) when the table does not give it.
pub fn color_readout_ms(table: &toml::Table, path: &Path) -> Result<f64, RigFileError> {
    let value = match table.get("color_readout_ms") {
        None => return Ok(0.0),
        Some(toml::Value::Float(f)) => *f,
        Some(toml::Value::Integer(i)) => *i as f64,
        Some(_) => f64::NAN,
    };
    if value.is_finite() && (0.0..=1000.0).contains(&value) {
        Ok(value)
    } else {
        Err(RigFileError::Invalid {
            path: path.to_path_buf(),
            key: "camera.color_readout_ms".into(),
            problem: format!(
                "must be a number of milliseconds from 0 to 1000 (the colour sensor's \
                 rolling-shutter readout, first row to last), not {}",
                table
                    .get("color_readout_ms")
                    .map_or(String::new(), ToString::to_string)
            ),
        })
    }
}

impl CameraConfig {
    /// Parses a `[camera]` table; errors name the key.
    pub fn from_table(table: &toml::Table, path: &Path) -> Result<Self, RigFileError> {
        let invalid = |key: &str, problem: String| RigFileError::Invalid {
            path: path.to_path_buf(),
            key: format!("camera.{key}"),
            problem,
        };
        const KEYS: [&str; 12] = [
            "kind",
            "serial",
            "file",
            "library",
            "stop_after_frames",
            "settle_min_frames",
            "settle_max_frames",
            "width",
            "height",
            "fps",
            "camera_from_base",
            "color_readout_ms",
        ];
        if let Some(key) = table.keys().find(|k| !KEYS.contains(&k.as_str())) {
            return Err(invalid(
                key,
                format!("is not a key of [camera] (known: {})", KEYS.join(", ")),
            ));
        }
        let string = |key: &str| -> Result<Option<String>, RigFileError> {
            match table.get(key) {
                None => Ok(None),
                Some(toml::Value::String(s)) => Ok(Some(s.trim().to_owned())),
                Some(v) => Err(invalid(key, format!("must be a string, not {v}"))),
            }
        };
        let base = path.parent().unwrap_or(Path::new("."));
        // Checked here so a bad pose is refused with the rest of the table.
        camera_from_base(table, path)?;
        color_readout_ms(table, path)?;
        let whole =
            |key: &str, default: u32, range: std::ops::RangeInclusive<i64>| match table.get(key) {
                None => Ok(default),
                Some(toml::Value::Integer(n)) if range.contains(n) => {
                    Ok(u32::try_from(*n).unwrap_or(default))
                }
                Some(v) => Err(invalid(
                    key,
                    format!(
                        "must be a whole number from {} to {}, not {v}",
                        range.start(),
                        range.end()
                    ),
                )),
            };
        let d = StreamSettings::default();
        let stream = StreamSettings {
            width: whole("width", d.width, 16..=4096)?,
            height: whole("height", d.height, 16..=4096)?,
            fps: whole("fps", d.fps, 1..=300)?,
        };
        if !FRAME_RATES.contains(&stream.fps) {
            return Err(invalid(
                "fps",
                format!(
                    "= {} is not a RealSense frame rate ({})",
                    stream.fps,
                    FRAME_RATES.map(|f| f.to_string()).join(", ")
                ),
            ));
        }
        let kind = string("kind")?;
        if kind.as_deref() == Some("replay")
            && let Some(key) = ["width", "height", "fps"]
                .into_iter()
                .find(|k| table.contains_key(*k))
        {
            return Err(invalid(
                key,
                "is a RealSense stream setting: a replay camera plays its trial's own size and \
                 rate"
                    .into(),
            ));
        }
        match kind.as_deref() {
            Some("replay") => match string("file")? {
                Some(f) if !f.is_empty() => Ok(CameraConfig::Replay {
                    file: base.join(f),
                    stop_after_frames: match table.get("stop_after_frames") {
                        None => None,
                        Some(toml::Value::Integer(n)) if *n >= 0 => usize::try_from(*n).ok(),
                        Some(v) => {
                            return Err(invalid(
                                "stop_after_frames",
                                format!("must be a whole number of frames, not {v}"),
                            ));
                        }
                    },
                }),
                _ => Err(invalid(
                    "file",
                    "is missing: kind = \"replay\" plays the frames of this trial file".into(),
                )),
            },
            Some("realsense") => Ok(CameraConfig::RealSense {
                settle: {
                    let frames = |key: &str, default: u32| match table.get(key) {
                        None => Ok(default),
                        Some(toml::Value::Integer(n)) if (0..=600).contains(n) => {
                            Ok(u32::try_from(*n).unwrap_or(default))
                        }
                        Some(v) => Err(invalid(
                            key,
                            format!("must be a whole number of frames from 0 to 600, not {v}"),
                        )),
                    };
                    let d = SettleSettings::default();
                    let settle = SettleSettings {
                        min_frames: frames("settle_min_frames", d.min_frames)?,
                        max_frames: frames("settle_max_frames", d.max_frames)?,
                    };
                    if settle.min_frames > settle.max_frames {
                        return Err(invalid(
                            "settle_min_frames",
                            format!(
                                "= {} is above settle_max_frames = {}",
                                settle.min_frames, settle.max_frames
                            ),
                        ));
                    }
                    settle
                },
                stream,
                serial: string("serial")?.unwrap_or_default(),
                library: string("library")?
                    .filter(|l| !l.is_empty())
                    .map(|l| base.join(l)),
                recording: string("file")?
                    .filter(|f| !f.is_empty())
                    .map(|f| base.join(f)),
            }),
            Some(other) => Err(invalid(
                "kind",
                format!("= {other:?} is not a camera kind (\"realsense\" or \"replay\")"),
            )),
            None => Err(invalid(
                "kind",
                "is missing (\"realsense\" or \"replay\")".into(),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_tables_parse_and_errors_name_the_key() {
        let parse = |text: &str| {
            let table: toml::Table = toml::from_str(text).unwrap();
            CameraConfig::from_table(&table, Path::new("/lab/RIG.toml"))
        };
        assert_eq!(
            parse("kind = \"replay\"\nfile = \"t.mcap\"").unwrap(),
            CameraConfig::Replay {
                file: PathBuf::from("/lab/t.mcap"),
                stop_after_frames: None,
            }
        );
        assert_eq!(
            parse("kind = \"realsense\"\nserial = \"\"").unwrap(),
            CameraConfig::RealSense {
                serial: String::new(),
                library: None,
                recording: None,
                settle: SettleSettings::default(),
                stream: StreamSettings::default(),
            }
        );
        assert_eq!(
            parse("kind = \"realsense\"\nwidth = 848\nheight = 480\nfps = 30").unwrap(),
            CameraConfig::RealSense {
                serial: String::new(),
                library: None,
                recording: None,
                settle: SettleSettings::default(),
                stream: StreamSettings {
                    width: 848,
                    height: 480,
                    fps: 30,
                },
            }
        );
        let table: toml::Table = toml::from_str(
            "kind = \"replay\"\nfile = \"t.mcap\"\ncamera_from_base = [100, 0, 500, 180, 0, 90]",
        )
        .unwrap();
        let t = camera_from_base(&table, Path::new("/lab/RIG.toml"))
            .unwrap()
            .unwrap();
        assert_eq!(t.translation_m, [0.1, 0.0, 0.5]);
        let readout = |text: &str| {
            let table: toml::Table = toml::from_str(text).unwrap();
            color_readout_ms(&table, Path::new("/lab/RIG.toml"))
        };
        assert_eq!(readout("kind = \"replay\"").unwrap(), 0.0);
        assert_eq!(readout("color_readout_ms = 9.5").unwrap(), 9.5);
        assert_eq!(readout("color_readout_ms = 10").unwrap(), 10.0);
        for text in ["color_readout_ms = -1", "color_readout_ms = \"fast\""] {
            let e = readout(text).unwrap_err().to_string();
            assert!(
                e.contains("camera.color_readout_ms") && e.contains("RIG.toml"),
                "{e}"
            );
        }
        for (text, key) in [
            ("serial = \"\"", "camera.kind"),
            ("kind = \"webcam\"", "camera.kind"),
            ("kind = \"replay\"", "camera.file"),
            ("kind = \"replay\"\nfile = 3", "camera.file"),
            ("kind = \"replay\"\nfps = 3", "camera.fps"),
            (
                "kind = \"realsense\"\nsettle_min_frames = 9\nsettle_max_frames = 4",
                "camera.settle_min_frames",
            ),
            (
                "kind = \"realsense\"\nsettle_max_frames = -1",
                "camera.settle_max_frames",
            ),
            ("kind = \"realsense\"\nfps = 25", "camera.fps"),
            ("kind = \"realsense\"\nwidth = 0", "camera.width"),
            (
                "kind = \"replay\"\nfile = \"t.mcap\"\nwidth = 848",
                "camera.width",
            ),
            (
                "kind = \"replay\"\nfile = \"t.mcap\"\ncamera_from_base = [1, 2, 3]",
                "camera.camera_from_base",
            ),
            (
                "kind = \"replay\"\nfile = \"t.mcap\"\ncamera_from_base = \"up\"",
                "camera.camera_from_base",
            ),
        ] {
            let msg = parse(text).unwrap_err().to_string();
            assert!(msg.contains(&format!("`{key}`")), "{text}: {msg}");
        }
    }
}
