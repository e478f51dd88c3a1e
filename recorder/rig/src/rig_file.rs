//! `RIG.toml`, the one place a lab describes its rig. This module reads its `[hand]` table; the
//! `[arm]` and `[camera]` tables are kept as they are here and typed by the arm's and the
//! camera's code (`arm::config`, `camera::config`), so a whole rig file parses here. The commented
//! example is `RIG.example.toml` beside this
//! crate's `Cargo.toml`; every key, its unit and its default are documented there.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use softspin_schemas::action::SERVO_COUNT;

use crate::hand::control_table::{TICKS_PER_TURN, TickScale};

/// Default baud rate of the hand's bus (the MOE hand's public code runs at 57600).
pub const DEFAULT_BAUD: u32 = 57_600;
/// Default servo ids, in the action's order: m1 (0, 1), m2 (2, 3), m3 (4, 5).
pub const DEFAULT_IDS: [u8; SERVO_COUNT] = [0, 1, 2, 3, 4, 5];
/// Default neutral tick: the middle of a turn.
pub const DEFAULT_NEUTRAL_TICK: i32 = 2048;
/// Default travel each side of neutral, degrees.
pub const DEFAULT_LIMIT_DEG: f64 = 20.0;
/// Default servo-state rate, reads per second (one state read of six servos takes about
/// 25 ms at 57600 baud, so about 30 per second leaves room for the goals).
pub const DEFAULT_STATE_RATE_HZ: f64 = 30.0;

/// A rig file that could not be read or does not describe a usable rig.
#[derive(Debug, thiserror::Error)]
pub enum RigFileError {
    /// The file could not be read.
    #[error("cannot read rig file {}: {source}", path.display())]
    Read {
        /// The rig file.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML or a key has the wrong type or name (the message names the
    /// key and its line).
    #[error("rig file {}: {source}", path.display())]
    Parse {
        /// The rig file.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: toml::de::Error,
    },
    /// A key has a value the rig cannot use.
    #[error("rig file {}: `{key}` {problem}", path.display())]
    Invalid {
        /// The rig file.
        path: PathBuf,
        /// Dotted key, e.g. `hand.max_deg`.
        key: String,
        /// What is wrong with it.
        problem: String,
    },
}

/// A parsed, validated rig file.
#[derive(Debug, Clone, PartialEq)]
pub struct RigFile {
    /// Where it was read from (for messages).
    pub path: PathBuf,
    /// The rig's name, written into each trial's metadata.
    pub name: String,
    /// The soft hand's bus and servos.
    pub hand: HandConfig,
    /// The arm's table, typed by [`crate::arm::ArmConfig`].
    pub arm: Option<toml::Table>,
    /// The camera's table, typed by [`crate::full_rig::CameraConfig`].
    pub camera: Option<toml::Table>,
}

/// One servo as the rig file describes it, in the action's order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoConfig {
    /// Bus id.
    pub id: u8,
    /// Tick at 0 degrees (the pre-spin pose).
    pub neutral_tick: i32,
    /// +1 or -1: which way a positive action angle turns the servo.
    pub direction: i32,
    /// Lowest allowed target, degrees from neutral (in the action's sign).
    pub min_deg: f64,
    /// Highest allowed target, degrees from neutral (in the action's sign).
    pub max_deg: f64,
}

impl ServoConfig {
    /// The servo's tick conversion.
    pub fn scale(&self) -> TickScale {
        TickScale {
            neutral_tick: self.neutral_tick,
            direction: self.direction,
        }
    }

    /// The servo's limits in ticks, lowest first (direction applied).
    pub fn limit_ticks(&self) -> (i32, i32) {
        let a = self.scale().ticks_from_deg(self.min_deg);
        let b = self.scale().ticks_from_deg(self.max_deg);
        (a.min(b), a.max(b))
    }
}

/// The communication watchdog's thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WatchdogConfig {
    /// A servo that misses this many reads in a row stops the trial (a state read, then
    /// reads of that servo alone, made at once to confirm).
    pub silent_reads: u32,
    /// This many replies in a row from one servo with a bad CRC stop the trial.
    pub crc_error_streak: u32,
    /// This many replies in a row from one servo with an error number in its status stop the
    /// trial.
    pub error_reply_streak: u32,
    /// How long past the expected wire time a state read waits for missing replies,
    /// milliseconds (the ROBOTIS SDK waits 34 ms; shorter here so that at 57600 baud a silent
    /// servo is caught within 100 ms: up to one state period until the next read starts, then
    /// a read of about 28 ms plus this margin).
    pub reply_margin_ms: u64,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        WatchdogConfig {
            silent_reads: 1,
            crc_error_streak: 2,
            error_reply_streak: 2,
            reply_margin_ms: 20,
        }
    }
}

/// The `[hand]` table: the bus, the servos and the safety settings.
#[derive(Debug, Clone, PartialEq)]
pub struct HandConfig {
    /// Serial device of the USB adapter (U2D2), or an emulator's pseudo-terminal.
    pub port: PathBuf,
    /// Baud rate, bits per second.
    pub baud: u32,
    /// The six servos, in the action's order.
    pub servos: [ServoConfig; SERVO_COUNT],
    /// Profile velocity written at start-up, rev/min (None: leave the servo's value).
    pub profile_velocity_rpm: Option<f64>,
    /// Profile acceleration written at start-up, rev/min^2 (None: leave the servo's value).
    pub profile_acceleration_rev_per_min2: Option<f64>,
    /// Write each servo's limits into its position limits (48/52, EEPROM, with torque off,
    /// only when they differ) so the servo refuses goals beyond them itself in mode 3.
    pub write_position_limits: bool,
    /// Servo-state reads per second at most.
    pub state_rate_hz: f64,
    /// Watchdog thresholds.
    pub watchdog: WatchdogConfig,
}

impl HandConfig {
    /// The defaults of every key for a bus on `port`: ids 0..5, neutral 2048, +1,
    /// +-20 degrees, no profile, limits written, 30 reads per second.
    pub fn with_defaults(port: impl Into<PathBuf>, baud: u32) -> Self {
        let servo = |id: u8| ServoConfig {
            id,
            neutral_tick: DEFAULT_NEUTRAL_TICK,
            direction: 1,
            min_deg: -DEFAULT_LIMIT_DEG,
            max_deg: DEFAULT_LIMIT_DEG,
        };
        HandConfig {
            port: port.into(),
            baud,
            servos: DEFAULT_IDS.map(servo),
            profile_velocity_rpm: None,
            profile_acceleration_rev_per_min2: None,
            write_position_limits: true,
            state_rate_hz: DEFAULT_STATE_RATE_HZ,
            watchdog: WatchdogConfig::default(),
        }
    }

    /// The bus ids, in the action's order.
    pub fn ids(&self) -> [u8; SERVO_COUNT] {
        self.servos.map(|s| s.id)
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRigFile {
    name: String,
    hand: RawHand,
    arm: Option<toml::Table>,
    camera: Option<toml::Table>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHand {
    port: PathBuf,
    baud: Option<u32>,
    ids: Option<Vec<i64>>,
    neutral_ticks: Option<Vec<i64>>,
    directions: Option<Vec<i64>>,
    min_deg: Option<Vec<f64>>,
    max_deg: Option<Vec<f64>>,
    profile_velocity_rpm: Option<f64>,
    profile_acceleration_rev_per_min2: Option<f64>,
    write_position_limits: Option<bool>,
    state_rate_hz: Option<f64>,
    watchdog: Option<RawWatchdog>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWatchdog {
    silent_reads: Option<u32>,
    crc_error_streak: Option<u32>,
    error_reply_streak: Option<u32>,
    reply_margin_ms: Option<u64>,
}

impl RigFile {
    /// Reads and validates a rig file.
    pub fn load(path: &Path) -> Result<RigFile, RigFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| RigFileError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates rig-file text; `path` is only used in messages.
    pub fn parse(text: &str, path: &Path) -> Result<RigFile, RigFileError> {
        let raw: RawRigFile = toml::from_str(text).map_err(|source| RigFileError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        let invalid = |key: &str, problem: String| RigFileError::Invalid {
            path: path.to_path_buf(),
            key: key.to_string(),
            problem,
        };
        if raw.name.trim().is_empty() {
            return Err(invalid("name", "is empty".into()));
        }
        let hand = hand_config(raw.hand, &invalid)?;
        Ok(RigFile {
            path: path.to_path_buf(),
            name: raw.name,
            hand,
            arm: raw.arm,
            camera: raw.camera,
        })
    }
}

fn six<T: Copy>(
    key: &str,
    values: Option<Vec<T>>,
    default: T,
    invalid: &dyn Fn(&str, String) -> RigFileError,
) -> Result<[T; SERVO_COUNT], RigFileError> {
    match values {
        None => Ok([default; SERVO_COUNT]),
        Some(v) => <[T; SERVO_COUNT]>::try_from(v.as_slice()).map_err(|_| {
            invalid(
                key,
                format!(
                    "has {} entries; it needs {SERVO_COUNT}, one per servo in the action's order",
                    v.len()
                ),
            )
        }),
    }
}

fn hand_config(
    raw: RawHand,
    invalid: &dyn Fn(&str, String) -> RigFileError,
) -> Result<HandConfig, RigFileError> {
    let baud = raw.baud.unwrap_or(DEFAULT_BAUD);
    if baud == 0 {
        return Err(invalid("hand.baud", "must be positive".into()));
    }
    if raw.port.as_os_str().is_empty() {
        return Err(invalid("hand.port", "is empty".into()));
    }
    let ids = match raw.ids {
        None => DEFAULT_IDS.map(i64::from),
        given => six("hand.ids", given, 0, invalid)?,
    };
    let neutral = six(
        "hand.neutral_ticks",
        raw.neutral_ticks,
        i64::from(DEFAULT_NEUTRAL_TICK),
        invalid,
    )?;
    let directions = six("hand.directions", raw.directions, 1, invalid)?;
    let min_deg = six("hand.min_deg", raw.min_deg, -DEFAULT_LIMIT_DEG, invalid)?;
    let max_deg = six("hand.max_deg", raw.max_deg, DEFAULT_LIMIT_DEG, invalid)?;

    let mut servos = HandConfig::with_defaults("", baud).servos;
    for i in 0..SERVO_COUNT {
        let id = u8::try_from(ids[i])
            .ok()
            .filter(|id| *id <= 252)
            .ok_or_else(|| {
                invalid(
                    "hand.ids",
                    format!("entry {i} = {} is not a servo id (0..252)", ids[i]),
                )
            })?;
        if ids[..i].contains(&ids[i]) {
            return Err(invalid("hand.ids", format!("lists id {id} twice")));
        }
        let max_tick = TICKS_PER_TURN as i64 - 1;
        if !(0..=max_tick).contains(&neutral[i]) {
            return Err(invalid(
                "hand.neutral_ticks",
                format!("entry {i} = {} is outside 0..{max_tick}", neutral[i]),
            ));
        }
        if directions[i] != 1 && directions[i] != -1 {
            return Err(invalid(
                "hand.directions",
                format!("entry {i} = {} must be 1 or -1", directions[i]),
            ));
        }
        let (lo, hi) = (min_deg[i], max_deg[i]);
        if !(lo.is_finite() && hi.is_finite() && lo <= 0.0 && hi >= 0.0 && lo < hi) {
            return Err(invalid(
                "hand.min_deg/max_deg",
                format!(
                    "entry {i} = [{lo}, {hi}] must be finite with min < max and 0 (neutral) between them"
                ),
            ));
        }
        let servo = ServoConfig {
            id,
            neutral_tick: neutral[i] as i32,
            direction: directions[i] as i32,
            min_deg: lo,
            max_deg: hi,
        };
        let (tick_lo, tick_hi) = servo.limit_ticks();
        if tick_lo < 0 || tick_hi > max_tick as i32 {
            return Err(invalid(
                "hand.min_deg/max_deg",
                format!(
                    "entry {i}: the limits reach ticks {tick_lo}..{tick_hi}, outside one turn 0..{max_tick}"
                ),
            ));
        }
        servos[i] = servo;
    }
    let positive = |key: &str, v: Option<f64>| -> Result<Option<f64>, RigFileError> {
        match v {
            Some(x) if !(x.is_finite() && x >= 0.0) => {
                Err(invalid(key, format!("= {x} must be a finite value >= 0")))
            }
            other => Ok(other),
        }
    };
    let state_rate_hz = raw.state_rate_hz.unwrap_or(DEFAULT_STATE_RATE_HZ);
    if !(state_rate_hz.is_finite() && state_rate_hz > 0.0 && state_rate_hz <= 1000.0) {
        return Err(invalid(
            "hand.state_rate_hz",
            format!("= {state_rate_hz} must be in (0, 1000] reads per second"),
        ));
    }
    let defaults = WatchdogConfig::default();
    let watchdog = match raw.watchdog {
        None => defaults,
        Some(w) => WatchdogConfig {
            silent_reads: w.silent_reads.unwrap_or(defaults.silent_reads),
            crc_error_streak: w.crc_error_streak.unwrap_or(defaults.crc_error_streak),
            error_reply_streak: w.error_reply_streak.unwrap_or(defaults.error_reply_streak),
            reply_margin_ms: w.reply_margin_ms.unwrap_or(defaults.reply_margin_ms),
        },
    };
    for (key, v) in [
        ("hand.watchdog.silent_reads", watchdog.silent_reads),
        ("hand.watchdog.crc_error_streak", watchdog.crc_error_streak),
        (
            "hand.watchdog.error_reply_streak",
            watchdog.error_reply_streak,
        ),
    ] {
        if v == 0 {
            return Err(invalid(key, "must be at least 1".into()));
        }
    }
    Ok(HandConfig {
        port: raw.port,
        baud,
        servos,
        profile_velocity_rpm: positive("hand.profile_velocity_rpm", raw.profile_velocity_rpm)?,
        profile_acceleration_rev_per_min2: positive(
            "hand.profile_acceleration_rev_per_min2",
            raw.profile_acceleration_rev_per_min2,
        )?,
        write_position_limits: raw.write_position_limits.unwrap_or(true),
        state_rate_hz,
        watchdog,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<RigFile, RigFileError> {
        RigFile::parse(text, Path::new("RIG.toml"))
    }

    #[test]
    fn the_shipped_example_parses_with_every_key() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("RIG.example.toml");
        let rig = RigFile::load(&path).unwrap();
        assert_eq!(rig.name, "moe-lab");
        assert_eq!(rig.hand.port, Path::new("/dev/ttyUSB0"));
        assert_eq!(rig.hand.baud, 57_600);
        assert_eq!(rig.hand.ids(), [0, 1, 2, 3, 4, 5]);
        assert_eq!(rig.hand.servos[0].neutral_tick, 2048);
        assert_eq!(rig.hand.servos[0].direction, 1);
        assert_eq!(rig.hand.servos[5].max_deg, 20.0);
        assert_eq!(rig.hand.profile_velocity_rpm, Some(50.0));
        assert_eq!(rig.hand.watchdog, WatchdogConfig::default());
        assert!(rig.arm.is_some() && rig.camera.is_some());
    }

    #[test]
    fn the_minimal_file_takes_the_defaults() {
        let rig = parse(
            "name = \"moe-lab\"\n[hand]\nport = \"/dev/ttyUSB0\"\nbaud = 57600\nids = [0, 1, 2, 3, 4, 5]\n",
        )
        .unwrap();
        assert_eq!(rig.hand, HandConfig::with_defaults("/dev/ttyUSB0", 57_600));
        let no_baud = parse("name = \"x\"\n[hand]\nport = \"/dev/ttyUSB0\"\n").unwrap();
        assert_eq!(no_baud.hand.baud, 57_600);
        assert_eq!(no_baud.hand.ids(), DEFAULT_IDS);
    }

    #[test]
    fn errors_name_the_file_and_the_key() {
        let base = "name = \"x\"\n[hand]\nport = \"/dev/ttyUSB0\"\n";
        let cases = [
            ("ids = [0, 1, 2]", "`hand.ids` has 3 entries"),
            ("ids = [0, 1, 2, 3, 4, 4]", "`hand.ids` lists id 4 twice"),
            ("ids = [0, 1, 2, 3, 4, 300]", "`hand.ids` entry 5 = 300"),
            (
                "directions = [1, 1, 0, 1, 1, 1]",
                "`hand.directions` entry 2",
            ),
            (
                "max_deg = [20.0, 20.0, 20.0, -1.0, 20.0, 20.0]",
                "`hand.min_deg/max_deg` entry 3",
            ),
            (
                "neutral_ticks = [2048, 2048, 2048, 2048, 2048, 5000]",
                "`hand.neutral_ticks` entry 5",
            ),
            ("state_rate_hz = 0.0", "`hand.state_rate_hz`"),
            (
                "[hand.watchdog]\nsilent_reads = 0",
                "`hand.watchdog.silent_reads`",
            ),
        ];
        for (extra, want) in cases {
            let err = parse(&format!("{base}{extra}\n")).unwrap_err().to_string();
            assert!(err.starts_with("rig file RIG.toml: "), "{err}");
            assert!(err.contains(want), "{extra}: {err}");
        }
        let typo = parse(&format!("{base}bauds = 1\n"))
            .unwrap_err()
            .to_string();
        assert!(
            typo.contains("RIG.toml") && typo.contains("bauds"),
            "{typo}"
        );
        let wrong_type = parse("name = \"x\"\n[hand]\nport = \"p\"\nbaud = \"fast\"\n")
            .unwrap_err()
            .to_string();
        assert!(wrong_type.contains("baud"), "{wrong_type}");
        let missing = parse("name = \"x\"\n").unwrap_err().to_string();
        assert!(missing.contains("hand"), "{missing}");
    }
}
