//! [`ArmConfig`]: the rig file's `[arm]` table, typed.
//!
//! ```toml
//! [arm]
//! host = "xarm.local"     # or an address
//! port = 502              # command port
//! report_port = 30003     # the real report stream (87-byte frames)
//! speed_mm_s = 100.0      # linear moves' speed limit
//! acc_mm_s2 = 2000.0      # linear moves' acceleration limit
//! # The procedure's poses, [x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg] as the xArm uses them
//! above_slot = [300, 0, 250, 180, 0, 0]  # above the object in its slot
//! grasp = [300, 0, 150, 180, 0, 0]       # the object's centre at grasp height
//! pre_spin = [300, 200, 300, 180, 0, 0]  # where the fingers spin
//! home = [300, 0, 300, 180, 0, 0]        # the start, where the object drops into the cage
//! object_axis_deg = 0.0   # the object's axis in the slot (base xy plane, towards green)
//! ```
//!
//! Keys not named here are refused (a misspelt limit must not fall back to a default). The
//! poses are all given or all left out ([`ArmConfig::poses`] is `None`: the client alone, e.g.
//! for the doctor); the rig's [`crate::full_rig::XArm`] needs them.

use std::path::Path;

use crate::arm::Pose;
use crate::rig_file::{RigFile, RigFileError};

/// Default linear speed limit, mm/s.
pub const DEFAULT_SPEED_MM_S: f64 = 100.0;
/// Default linear acceleration limit, mm/s^2.
pub const DEFAULT_ACC_MM_S2: f64 = 2000.0;
/// The highest linear speed accepted, mm/s (the xArm's documented TCP maximum is 1000).
pub const MAX_SPEED_MM_S: f64 = 1000.0;
/// The highest linear acceleration accepted, mm/s^2 (the SDK's default TCP limit is 50000).
pub const MAX_ACC_MM_S2: f64 = 50_000.0;

/// The arm's connection and motion limits.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmConfig {
    /// Host name or address of the controller.
    pub host: String,
    /// Command port.
    pub port: u16,
    /// Real report port.
    pub report_port: u16,
    /// Linear speed limit, mm/s.
    pub speed_mm_s: f64,
    /// Linear acceleration limit, mm/s^2.
    pub acc_mm_s2: f64,
    /// How long the report stream may stay silent before the connection counts as lost, ms
    /// (`report_silence_ms`; default 100, for a stream of one report every 10 ms or so:
    /// `doctor` prints the rate a controller sends at).
    pub report_silence_ms: f64,
    /// The procedure's poses; `None` when the table gives none.
    pub poses: Option<ProcedurePoses>,
}

/// The poses of the paper's procedure, in the xArm's base frame (mm and degrees).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcedurePoses {
    /// Above the object in its slot (`above_slot`).
    pub above_slot: Pose,
    /// The object's centre at grasp height (`grasp`); the grasp offset g is applied along
    /// the object's axis from here.
    pub grasp: Pose,
    /// Where the fingers spin (`pre_spin`).
    pub pre_spin: Pose,
    /// The start pose the arm returns to, dropping the object into the cage (`home`).
    pub home: Pose,
    /// The direction of the object's axis in the base's xy plane, towards the green marker,
    /// degrees from +x towards +y (`object_axis_deg`).
    pub object_axis_deg: f64,
}

impl ProcedurePoses {
    /// The grasp pose offset by `grasp_offset_mm` along the object's axis.
    pub fn grasp_at(&self, grasp_offset_mm: f64) -> Pose {
        let a = self.object_axis_deg.to_radians();
        Pose {
            x_mm: self.grasp.x_mm + grasp_offset_mm * a.cos(),
            y_mm: self.grasp.y_mm + grasp_offset_mm * a.sin(),
            ..self.grasp
        }
    }
}

/// The keys of the procedure's poses.
const POSE_KEYS: [&str; 4] = ["above_slot", "grasp", "pre_spin", "home"];

impl ArmConfig {
    /// Parses an `[arm]` table; `path` names the rig file in errors, which name the key.
    pub fn from_table(table: &toml::Table, path: &Path) -> Result<Self, RigFileError> {
        let invalid = |key: &str, problem: String| RigFileError::Invalid {
            path: path.to_path_buf(),
            key: format!("arm.{key}"),
            problem,
        };
        const KEYS: [&str; 11] = [
            "host",
            "report_silence_ms",
            "port",
            "report_port",
            "speed_mm_s",
            "acc_mm_s2",
            "above_slot",
            "grasp",
            "pre_spin",
            "home",
            "object_axis_deg",
        ];
        if let Some(key) = table.keys().find(|k| !KEYS.contains(&k.as_str())) {
            return Err(invalid(
                key,
                format!("is not a key of [arm] (known: {})", KEYS.join(", ")),
            ));
        }
        let host = match table.get("host") {
            Some(toml::Value::String(s)) if !s.trim().is_empty() => s.trim().to_owned(),
            Some(toml::Value::String(_)) => return Err(invalid("host", "is empty".into())),
            Some(v) => return Err(invalid("host", format!("must be a string, not {v}"))),
            None => return Err(invalid("host", "is missing".into())),
        };
        let port_key = |key: &str, default: u16| -> Result<u16, RigFileError> {
            match table.get(key) {
                None => Ok(default),
                Some(toml::Value::Integer(i)) => u16::try_from(*i)
                    .ok()
                    .filter(|p| *p > 0)
                    .ok_or_else(|| invalid(key, format!("= {i} is not a TCP port (1..=65535)"))),
                Some(v) => Err(invalid(key, format!("must be an integer, not {v}"))),
            }
        };
        let limit = |key: &str, default: f64, max: f64| -> Result<f64, RigFileError> {
            let v = match table.get(key) {
                None => return Ok(default),
                Some(toml::Value::Float(f)) => *f,
                Some(toml::Value::Integer(i)) => *i as f64,
                Some(v) => return Err(invalid(key, format!("must be a number, not {v}"))),
            };
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(invalid(key, format!("= {v} is outside (0, {max}]")));
            }
            Ok(v)
        };
        let pose = |key: &str| -> Result<Pose, RigFileError> {
            let values = match table.get(key) {
                Some(toml::Value::Array(a)) => a,
                Some(v) => {
                    return Err(invalid(
                        key,
                        format!("must be an array of 6 numbers, not {v}"),
                    ));
                }
                None => {
                    return Err(invalid(
                        key,
                        "is missing (the poses are given together)".into(),
                    ));
                }
            };
            let mut out = [0.0; 6];
            if values.len() != 6 {
                return Err(invalid(
                    key,
                    format!(
                        "has {} values; it is [x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg]",
                        values.len()
                    ),
                ));
            }
            for (o, v) in out.iter_mut().zip(values) {
                *o = match v {
                    toml::Value::Float(f) if f.is_finite() => *f,
                    toml::Value::Integer(i) => *i as f64,
                    v => return Err(invalid(key, format!("holds {v}, not a finite number"))),
                };
            }
            Ok(Pose {
                x_mm: out[0],
                y_mm: out[1],
                z_mm: out[2],
                roll_deg: out[3],
                pitch_deg: out[4],
                yaw_deg: out[5],
            })
        };
        let any_pose = POSE_KEYS
            .iter()
            .chain(["object_axis_deg"].iter())
            .any(|k| table.contains_key(*k));
        let poses = if any_pose {
            let object_axis_deg = match table.get("object_axis_deg") {
                Some(toml::Value::Float(f)) if f.is_finite() => *f,
                Some(toml::Value::Integer(i)) => *i as f64,
                Some(v) => {
                    return Err(invalid(
                        "object_axis_deg",
                        format!("must be a finite number, not {v}"),
                    ));
                }
                None => {
                    return Err(invalid(
                        "object_axis_deg",
                        "is missing (the poses are given together)".into(),
                    ));
                }
            };
            Some(ProcedurePoses {
                above_slot: pose("above_slot")?,
                grasp: pose("grasp")?,
                pre_spin: pose("pre_spin")?,
                home: pose("home")?,
                object_axis_deg,
            })
        } else {
            None
        };
        Ok(Self {
            poses,
            host,
            port: port_key("port", 502)?,
            report_port: port_key("report_port", 30003)?,
            speed_mm_s: limit("speed_mm_s", DEFAULT_SPEED_MM_S, MAX_SPEED_MM_S)?,
            acc_mm_s2: limit("acc_mm_s2", DEFAULT_ACC_MM_S2, MAX_ACC_MM_S2)?,
            report_silence_ms: limit("report_silence_ms", 100.0, 5000.0)?,
        })
    }

    /// The `[arm]` table of a parsed rig file, typed; `None` when the file has none.
    pub fn from_rig_file(rig: &RigFile) -> Result<Option<Self>, RigFileError> {
        rig.arm
            .as_ref()
            .map(|t| Self::from_table(t, &rig.path))
            .transpose()
    }

    /// The client settings for this arm (timeouts and heartbeat at their defaults).
    pub fn client_config(&self) -> super::ClientConfig {
        let mut c = super::ClientConfig::new(self.host.clone());
        c.port = self.port;
        c.report_port = self.report_port;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ArmConfig, RigFileError> {
        let table: toml::Table = toml::from_str(text).unwrap();
        ArmConfig::from_table(&table, Path::new("RIG.toml"))
    }

    #[test]
    fn defaults_and_every_key() {
        let c = parse("host = \"xarm.local\"").unwrap();
        assert_eq!(
            (c.port, c.report_port, c.speed_mm_s, c.acc_mm_s2),
            (502, 30003, DEFAULT_SPEED_MM_S, DEFAULT_ACC_MM_S2)
        );
        let c = parse(
            "host = \"10.0.0.2\"\nport = 1502\nreport_port = 31003\nspeed_mm_s = 50\nacc_mm_s2 = 500.5",
        )
        .unwrap();
        assert_eq!(c.host, "10.0.0.2");
        assert_eq!((c.port, c.report_port), (1502, 31003));
        assert_eq!((c.speed_mm_s, c.acc_mm_s2), (50.0, 500.5));
    }

    #[test]
    fn errors_name_the_key() {
        for (text, key) in [
            ("port = 502", "arm.host"),
            ("host = \"\"", "arm.host"),
            ("host = 3", "arm.host"),
            ("host = \"a\"\nport = 70000", "arm.port"),
            ("host = \"a\"\nreport_port = \"x\"", "arm.report_port"),
            ("host = \"a\"\nspeed_mm_s = 0", "arm.speed_mm_s"),
            ("host = \"a\"\nspeed_mm_s = 5000", "arm.speed_mm_s"),
            ("host = \"a\"\nacc_mm_s2 = -1", "arm.acc_mm_s2"),
            ("host = \"a\"\nspeed = 10", "arm.speed"),
        ] {
            let err = parse(text).unwrap_err();
            let msg = err.to_string();
            assert!(msg.contains(&format!("`{key}`")), "{text}: {msg}");
            assert!(msg.contains("RIG.toml"), "{msg}");
        }
    }

    #[test]
    fn poses_parse_and_g_goes_along_the_axis() {
        let c = parse(
            "host = \"a\"\nabove_slot = [300, 0, 250, 180, 0, 0]\ngrasp = [310.5, -20, 150, 180, 0, 90]\n\
             pre_spin = [300, 200, 300, 180, 0, 0]\nhome = [250, 0, 300, 180, 0, 0]\nobject_axis_deg = 90",
        )
        .unwrap();
        let p = c.poses.unwrap();
        assert_eq!(p.grasp.x_mm, 310.5);
        assert_eq!(p.grasp.yaw_deg, 90.0);
        let g = p.grasp_at(12.0);
        assert!((g.x_mm - 310.5).abs() < 1e-9 && (g.y_mm - (-8.0)).abs() < 1e-9);
        assert_eq!((g.z_mm, g.yaw_deg), (150.0, 90.0));
        assert!(parse("host = \"a\"").unwrap().poses.is_none());
        for (text, key) in [
            (
                "host = \"a\"\ngrasp = [1, 2, 3, 4, 5, 6]",
                "arm.object_axis_deg",
            ),
            ("host = \"a\"\nobject_axis_deg = 0", "arm.above_slot"),
            (
                "host = \"a\"\nobject_axis_deg = 0\nabove_slot = [1, 2, 3]",
                "arm.above_slot",
            ),
            (
                "host = \"a\"\nobject_axis_deg = 0\nabove_slot = [1, 2, 3, 4, 5, \"x\"]",
                "arm.above_slot",
            ),
        ] {
            let msg = parse(text).unwrap_err().to_string();
            assert!(msg.contains(&format!("`{key}`")), "{text}: {msg}");
        }
    }

    #[test]
    fn the_shipped_example_has_an_arm_table_that_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("RIG.example.toml");
        let rig = RigFile::load(&path).unwrap();
        let arm = ArmConfig::from_rig_file(&rig).unwrap().unwrap();
        assert_eq!(arm.host, "xarm.local");
        assert_eq!(arm.client_config().report_port, 30003);
    }
}
