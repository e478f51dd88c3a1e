//! The full rig from a rig file with `[hand]`, `[arm]` and `[camera]`: the Dynamixel hand, the
//! xArm ([`XArm`], the recorder's [`Arm`] on [`XArmClient`]), a camera and a real-time clock.
//!
//! - [`XArm`]: start-up (version, state, clean error and warning, motion enable, mode 0,
//!   state 0), the procedure's moves from the `[arm]` poses, each awaited on the report stream
//!   (`move_to_pre_spin` returns only once the arm reports the pre-spin pose reached, so the
//!   spin cannot start earlier), the hand's pose from the latest report; on any fault the arm
//!   is stopped (state 4) and the error names the arm and the controller's message.
//! - [`ReplayCamera`] (`[camera] kind = "replay"`): the colour and depth frames of an existing
//!   trial, played at its frame rate against the rig's clock, with its intrinsics.
//! - `[camera] kind = "realsense"`: [`RealSenseCamera`] through librealsense2 loaded at run
//!   time (a camera, or a RealSense recording with `file`); a missing library or camera is
//!   refused at start-up ([`RealRigError::RealSense`]) before anything moves.
//! - [`RealRig`]: the four together; [`rig_kind`] says which rig a rig file describes.

use std::path::{Path, PathBuf};
use std::time::Duration;

use softspin_recorder::rig::{
    Arm, Camera, Clock, Hand, HandState, Intrinsics, RgbdFrame, Rig, RigError, ServoSample,
    Transform,
};
use softspin_recorder::schedule::Step;
use softspin_schemas::action::SERVO_COUNT;
use softspin_trial::{Frame, ReadError, Trial};

use crate::driver::DynamixelHand;
use crate::hand_error::HandError;
use crate::hand_rig::FIXED_POSE;
use crate::realsense::{RealSense, find_device};
use crate::realsense_camera::{RealSenseCamera, Source};
use crate::rig_file::{RigFile, RigFileError};
use crate::torque_off::{EmergencyStop, TorqueOff};
use crate::trial_clock::TrialClock;
use crate::xarm::config::ProcedurePoses;
use crate::xarm::{ArmConfig, ArmStop, Pose, Tolerance, XArmClient, XArmError};

/// How close the arm must report the TCP to a target for the move to count as finished.
pub const ARRIVAL: Tolerance = Tolerance {
    position_mm: 1.0,
    angle_deg: 0.5,
};

/// Time allowed for a move beyond its length at the speed limit.
pub const MOVE_MARGIN: Duration = Duration::from_secs(5);

/// A camera that delivers no frame for this long (4.5 frame periods at 30 fps) has stopped:
/// the trial ends with the fault.
pub const CAMERA_SILENCE: Duration = Duration::from_millis(150);

/// How long start-up waits for the first report of the report stream.
pub const FIRST_REPORT_TIMEOUT: Duration = Duration::from_secs(2);

/// Why the full rig does not start.
#[derive(Debug, thiserror::Error)]
pub enum RealRigError {
    /// The rig file has one of `[arm]` and `[camera]` without the other.
    #[error(
        "rig file {}: it has {present} but no {missing} table; the full rig needs both (a \
         hand-only bring-up run needs neither); nothing was moved",
        path.display()
    )]
    Incomplete {
        /// The rig file.
        path: PathBuf,
        /// The table given, e.g. `[arm]`.
        present: &'static str,
        /// The table missing.
        missing: &'static str,
    },
    /// The rig file's name is the simulated rig's.
    #[error(
        "rig file {}: name \"sim\" is kept for the simulated rig (its trials carry ground truth); \
         give the real rig another name",
        path.display()
    )]
    ReservedName {
        /// The rig file.
        path: PathBuf,
    },
    /// A key of `[arm]` or `[camera]` is wrong (the message names it).
    #[error("{source}; nothing was moved")]
    Config {
        /// The rig file's error.
        #[source]
        source: RigFileError,
    },
    /// `[camera] kind = "realsense"`: the camera cannot be used (the library is missing, no
    /// camera is attached, another serial, or its streams would not start).
    #[error(
        "rig file {}: [camera] kind = \"realsense\": {reason}; nothing was moved. For a dry run \
         use kind = \"replay\" with file = \"TRIAL.mcap\"",
        path.display()
    )]
    RealSense {
        /// The rig file.
        path: PathBuf,
        /// What [`crate::realsense::find_device`] or the stream's start found.
        reason: String,
    },
    /// The replayed trial could not be read.
    #[error("rig file {}: [camera] file {}: {source}; nothing was moved", path.display(), file.display())]
    Replay {
        /// The rig file.
        path: PathBuf,
        /// The trial to replay.
        file: PathBuf,
        /// The reader's error.
        #[source]
        source: ReadError,
    },
    /// The replayed trial has no frames to play, or frames that do not fit its intrinsics.
    #[error("rig file {}: [camera] file {}: {problem}; nothing was moved", path.display(), file.display())]
    ReplayUnusable {
        /// The rig file.
        path: PathBuf,
        /// The trial to replay.
        file: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// The arm did not come up.
    #[error("the arm did not start: {source}")]
    Arm {
        /// The client's error.
        #[source]
        source: XArmError,
    },
    /// The arm still reports an error after clearing it.
    #[error("the arm did not start: xArm {arm}: controller error {code}: {message}")]
    ArmFault {
        /// host:port.
        arm: String,
        /// The error code.
        code: u8,
        /// The controller's text for it.
        message: String,
    },
    /// The hand did not come up.
    #[error("the hand did not start: {source}")]
    Hand {
        /// What the driver reported.
        #[source]
        source: HandError,
    },
}

/// Which rig a rig file describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigKind {
    /// `[hand]` only: the hand-only bring-up rig ([`crate::HandOnlyRig`]).
    HandOnly,
    /// `[hand]`, `[arm]` and `[camera]`: [`RealRig`].
    Full,
}

/// The rig a rig file describes; one of `[arm]` and `[camera]` without the other is refused.
pub fn rig_kind(rig: &RigFile) -> Result<RigKind, RealRigError> {
    match (rig.arm.is_some(), rig.camera.is_some()) {
        (false, false) => Ok(RigKind::HandOnly),
        (true, true) => Ok(RigKind::Full),
        (true, false) => Err(RealRigError::Incomplete {
            path: rig.path.clone(),
            present: "[arm]",
            missing: "[camera]",
        }),
        (false, true) => Err(RealRigError::Incomplete {
            path: rig.path.clone(),
            present: "[camera]",
            missing: "[arm]",
        }),
    }
}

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
    },
}

impl CameraConfig {
    /// Parses a `[camera]` table; errors name the key.
    pub fn from_table(table: &toml::Table, path: &Path) -> Result<Self, RigFileError> {
        let invalid = |key: &str, problem: String| RigFileError::Invalid {
            path: path.to_path_buf(),
            key: format!("camera.{key}"),
            problem,
        };
        const KEYS: [&str; 5] = ["kind", "serial", "file", "library", "stop_after_frames"];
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
        match string("kind")?.as_deref() {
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

/// The xArm as the procedure's [`Arm`].
pub struct XArm {
    client: XArmClient,
    config: ArmConfig,
    poses: ProcedurePoses,
    /// What start-up found (version, state, codes cleared), for the operator.
    start_up: String,
}

impl std::fmt::Debug for XArm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("XArm")
            .field("arm", &self.client.arm())
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl XArm {
    /// Connects and brings the arm up: version and state read, error and warning cleared,
    /// motion enabled, mode 0, state 0, then the first report awaited. Nothing moves.
    pub fn connect(config: &ArmConfig, path: &Path) -> Result<XArm, RealRigError> {
        let poses = config.poses.ok_or_else(|| RealRigError::Config {
            source: RigFileError::Invalid {
                path: path.to_path_buf(),
                key: "arm.above_slot".into(),
                problem: "is missing: the full rig needs the procedure's poses (above_slot, \
                          grasp, pre_spin, home, object_axis_deg)"
                    .into(),
            },
        })?;
        let arm_err = |source| RealRigError::Arm { source };
        let mut client = XArmClient::connect(&config.client_config()).map_err(arm_err)?;
        let version = client.version().map_err(arm_err)?;
        let state = client.state().map_err(arm_err)?;
        let before = client.error_warning().map_err(arm_err)?;
        client.clean_error().map_err(arm_err)?;
        client.clean_warning().map_err(arm_err)?;
        client.motion_enable(true).map_err(arm_err)?;
        client.set_mode(0).map_err(arm_err)?;
        client.set_state(0).map_err(arm_err)?;
        let after = client.error_warning().map_err(arm_err)?;
        if after.error.code != 0 {
            let _ = client.stop();
            return Err(RealRigError::ArmFault {
                arm: client.arm().to_owned(),
                code: after.error.code,
                message: after.error.message,
            });
        }
        client.next_report(FIRST_REPORT_TIMEOUT).map_err(arm_err)?;
        let cleared = if before.error.code != 0 || before.warning.code != 0 {
            format!(
                "; cleared error {} ({}) and warning {} ({})",
                before.error.code,
                before.error.message,
                before.warning.code,
                before.warning.message
            )
        } else {
            String::new()
        };
        let start_up = format!(
            "xArm {} version {version:?}, state {state} at start-up{cleared}; motion enabled, \
             mode 0, state 0",
            client.arm()
        );
        Ok(XArm {
            client,
            config: config.clone(),
            poses,
            start_up,
        })
    }

    /// What start-up found, one line.
    pub fn start_up(&self) -> &str {
        &self.start_up
    }

    /// The procedure's poses.
    pub fn poses(&self) -> &ProcedurePoses {
        &self.poses
    }

    /// Stops the arm (state 4); for the end of a failed run.
    pub fn stop(&mut self) -> Result<(), XArmError> {
        self.client.stop()
    }

    /// A handle that stops the arm from any thread (signals, panics).
    pub fn stop_handle(&self) -> ArmStop {
        self.client.stop_handle()
    }

    /// Stops the arm and turns `error` into the rig's error, naming the move. A lost
    /// connection is not tried again: the stop goes on a fresh one.
    fn fault(&mut self, what: &str, error: XArmError) -> RigError {
        let on_client = if matches!(error, XArmError::ConnectionLost { .. }) {
            None
        } else {
            Some(self.client.stop())
        };
        let stopped = match on_client {
            Some(Ok(())) => "arm stopped (state 4)".to_owned(),
            other => {
                let first = match other {
                    Some(Err(e)) => format!("stopping the arm failed ({e}); "),
                    _ => String::new(),
                };
                match self.client.stop_handle().engage_fresh() {
                    Ok(_) => format!("{first}arm stopped (state 4) on a new connection"),
                    Err(e) => format!(
                        "{first}the arm could not be reached to stop it ({e}): check it; it may \
                         finish its current move"
                    ),
                }
            }
        };
        RigError::Device {
            device: "arm",
            message: format!("{what}: {error}; {stopped}"),
        }
    }

    /// A linear move to `target` at the rig file's limits, awaited on the report stream.
    fn move_to(&mut self, target: Pose, what: &str) -> Result<(), RigError> {
        let from = self.client.latest_report().0.map(|r| r.pose);
        let distance_mm = from.map_or(0.0, |p| p.distance_mm(&target));
        let timeout = Duration::from_secs_f64(distance_mm / self.config.speed_mm_s) + MOVE_MARGIN;
        let result = self
            .client
            .move_line(&target, self.config.speed_mm_s, self.config.acc_mm_s2)
            .and_then(|()| self.client.wait_until_reached(&target, ARRIVAL, timeout));
        match result {
            Ok(_) => Ok(()),
            Err(e) => Err(self.fault(what, e)),
        }
    }
}

/// `world_from_hand` from a TCP pose in mm and degrees (roll, pitch, yaw about fixed x, y, z:
/// `R = Rz(yaw) Ry(pitch) Rx(roll)`, the xArm's convention): metres and a quaternion.
pub fn transform_from_pose(p: &Pose) -> Transform {
    let (r, pch, y) = (
        p.roll_deg.to_radians() / 2.0,
        p.pitch_deg.to_radians() / 2.0,
        p.yaw_deg.to_radians() / 2.0,
    );
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = pch.sin_cos();
    let (sy, cy) = y.sin_cos();
    Transform {
        translation_m: [p.x_mm / 1000.0, p.y_mm / 1000.0, p.z_mm / 1000.0],
        rotation_xyzw: [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
    }
}

impl Arm for XArm {
    /// Above the slot, then down to the grasp pose offset by `grasp_offset_mm` along the
    /// object's axis (the fingers close afterwards: the procedure sends their goals).
    fn grasp(&mut self, grasp_offset_mm: f64) -> Result<(), RigError> {
        self.move_to(self.poses.above_slot, "moving above the slot")?;
        let target = self.poses.grasp_at(grasp_offset_mm);
        self.move_to(
            target,
            &format!("moving to the grasp (g = {grasp_offset_mm} mm)"),
        )
    }

    /// To the pre-spin pose; returns once the arm reports it reached.
    fn move_to_pre_spin(&mut self) -> Result<(), RigError> {
        self.move_to(
            self.poses.pre_spin,
            "carrying the object to the pre-spin pose",
        )
    }

    /// Home, where the object drops into the cage.
    fn release(&mut self) -> Result<(), RigError> {
        self.move_to(self.poses.home, "returning home")
    }

    /// The latest report's TCP pose; a report in a stopped or error state stops the arm and
    /// ends the trial with the controller's message, and so does a report stream that closed
    /// or fell silent for `[arm] report_silence_ms` (the connection was lost; the procedure
    /// reads the pose every 30 ms, so with the default 100 ms a loss ends the trial within
    /// 200 ms).
    fn world_from_hand(&mut self) -> Result<Transform, RigError> {
        let silence = Duration::from_secs_f64(self.config.report_silence_ms / 1000.0);
        let report = match self.client.fresh_report(silence) {
            Ok(r) => r,
            Err(e) => return Err(self.fault("during the trial", e)),
        };
        if report.state >= 4 {
            let error = match self.client.error_warning() {
                Ok(ew) if ew.error.code != 0 => XArmError::Controller {
                    arm: self.client.arm().to_owned(),
                    code: ew.error.code,
                    message: ew.error.message,
                },
                Ok(_) => XArmError::Stopped {
                    arm: self.client.arm().to_owned(),
                    state: report.state,
                },
                Err(e) => e,
            };
            return Err(self.fault("between moves", error));
        }
        Ok(transform_from_pose(&report.pose))
    }
}

/// `[camera] kind = "replay"`: an existing trial's colour and depth frames played at its
/// frame rate against the rig's clock (frame `i` is due `i / fps` seconds after the trial
/// starts), numbered from 0 in each trial, with the trial's intrinsics.
#[derive(Debug)]
pub struct ReplayCamera {
    file: PathBuf,
    frames: Vec<Frame>,
    /// Frames played per trial (all, or `stop_after_frames`).
    plays: usize,
    intrinsics: Intrinsics,
    fps: f64,
    next: usize,
}

impl ReplayCamera {
    /// Reads every frame of `file` (checked as it is read); plays at most `stop_after_frames`
    /// of them per trial.
    pub fn open(
        file: &Path,
        stop_after_frames: Option<usize>,
        rig_path: &Path,
    ) -> Result<ReplayCamera, RealRigError> {
        let replay = |source| RealRigError::Replay {
            path: rig_path.to_path_buf(),
            file: file.to_path_buf(),
            source,
        };
        let unusable = |problem: String| RealRigError::ReplayUnusable {
            path: rig_path.to_path_buf(),
            file: file.to_path_buf(),
            problem,
        };
        let trial = Trial::open(file).map_err(replay)?;
        let frames = trial.frames().map_err(replay)?;
        let fps = trial.metadata.as_ref().map_or(0.0, |m| m.fps);
        if !(fps.is_finite() && fps > 0.0) {
            return Err(unusable(format!(
                "its metadata gives no frame rate (fps = {fps})"
            )));
        }
        if frames.is_empty() {
            return Err(unusable("it holds no frames".into()));
        }
        let k = trial.calibration;
        let pixels = k.width as usize * k.height as usize;
        if let Some(f) = frames
            .iter()
            .find(|f| f.rgb.len() != pixels * 3 || f.depth_mm.len() != pixels)
        {
            return Err(unusable(format!(
                "frame {} does not fit its {}x{} intrinsics",
                f.index, k.width, k.height
            )));
        }
        Ok(ReplayCamera {
            file: file.to_path_buf(),
            plays: stop_after_frames.map_or(frames.len(), |n| n.min(frames.len())),
            frames,
            intrinsics: k,
            fps,
            next: 0,
        })
    }

    /// The trial played.
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// How many frames it plays per trial.
    pub fn frame_count(&self) -> usize {
        self.plays
    }

    /// The replayed trial's intrinsics.
    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    /// The replayed trial's frame rate, frames per second.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Plays from the first frame again (a new trial).
    pub fn restart(&mut self) {
        self.next = 0;
    }

    /// Whether a frame is still to come at `now_ns`: the replayed trial lasts as long as its
    /// frames (a frame period past the last), and a camera that plays fewer
    /// (`stop_after_frames`) has stopped before that.
    pub fn streaming_at(&self, now_ns: u64) -> bool {
        now_ns < self.due_ns(self.frames.len())
    }

    /// When frame `i` is due, nanoseconds from the trial's start.
    fn due_ns(&self, i: usize) -> u64 {
        (i as f64 * 1e9 / self.fps).round() as u64
    }

    /// The frames due by `now_ns` not yet played, oldest first.
    pub fn frames_until(&mut self, now_ns: u64) -> Vec<RgbdFrame> {
        let mut out = Vec::new();
        while self.next < self.plays && self.due_ns(self.next) <= now_ns {
            let f = &self.frames[self.next];
            out.push(RgbdFrame {
                time_ns: self.due_ns(self.next),
                sequence: u32::try_from(self.next).unwrap_or(u32::MAX),
                rgb: f.rgb.clone(),
                depth_mm: f.depth_mm.clone(),
            });
            self.next += 1;
        }
        out
    }
}

/// The full rig's camera.
#[derive(Debug)]
pub enum CameraSource {
    /// `kind = "replay"`.
    Replay(ReplayCamera),
    /// `kind = "realsense"`: a camera or a RealSense recording through librealsense2.
    RealSense(Box<RealSenseCamera>),
}

impl CameraSource {
    /// Opens the camera `config` names; nothing on the rig moves.
    pub fn open(config: CameraConfig, rig_path: &Path) -> Result<CameraSource, RealRigError> {
        let fail = |reason: String| RealRigError::RealSense {
            path: rig_path.to_path_buf(),
            reason,
        };
        match config {
            CameraConfig::Replay {
                file,
                stop_after_frames,
            } => Ok(CameraSource::Replay(ReplayCamera::open(
                &file,
                stop_after_frames,
                rig_path,
            )?)),
            CameraConfig::RealSense {
                serial,
                library,
                recording,
            } => {
                let camera = match &recording {
                    Some(file) => {
                        let rs =
                            RealSense::load(library.as_deref()).map_err(|e| fail(e.to_string()))?;
                        RealSenseCamera::open(rs, Source::Recording { file })
                    }
                    None => {
                        let (rs, _) = find_device(&serial, library.as_deref()).map_err(fail)?;
                        RealSenseCamera::open(rs, Source::Device { serial: &serial })
                    }
                }
                .map_err(|e| fail(e.to_string()))?;
                Ok(CameraSource::RealSense(Box::new(camera)))
            }
        }
    }

    /// What it is, for the operator.
    pub fn describe(&self) -> String {
        match self {
            CameraSource::Replay(c) => format!(
                "replay camera playing {} ({} frames at {} fps)",
                c.file().display(),
                c.frame_count(),
                c.fps()
            ),
            CameraSource::RealSense(c) => {
                let k = c.intrinsics();
                format!(
                    "{}: colour and aligned depth at {}x{}, {} fps (fx {:.1}, fy {:.1})",
                    c.describe(),
                    k.width,
                    k.height,
                    c.fps(),
                    k.fx,
                    k.fy
                )
            }
        }
    }

    /// The aligned images' intrinsics.
    pub fn intrinsics(&self) -> Intrinsics {
        match self {
            CameraSource::Replay(c) => c.intrinsics(),
            CameraSource::RealSense(c) => c.intrinsics(),
        }
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        match self {
            CameraSource::Replay(c) => c.fps(),
            CameraSource::RealSense(c) => c.fps(),
        }
    }
}

/// The full rig (see the module doc).
#[derive(Debug)]
pub struct RealRig {
    name: String,
    hand: DynamixelHand,
    arm: XArm,
    camera: CameraSource,
    /// Time 0 of the current trial (of the rig's start before the first trial).
    clock: TrialClock,
    /// A RealSense frame's hardware time plus this is its time on the trial clock, ns (set
    /// by the trial's first frame: the hardware clock's spacing, anchored at its arrival).
    hardware_offset_ns: Option<i128>,
    /// The last frame's time and number in this trial (`None`: none yet; the trial's start
    /// counts as the time of the last frame).
    last_frame: Option<(u64, u32)>,
}

impl RealRig {
    /// Checks the rig file's `[arm]` and `[camera]` tables and reads the replayed trial (a
    /// RealSense camera is refused here), then brings up the arm and then the hand. Nothing
    /// moves before every check has passed.
    pub fn open(rig: &RigFile) -> Result<RealRig, RealRigError> {
        if rig.name == "sim" {
            return Err(RealRigError::ReservedName {
                path: rig.path.clone(),
            });
        }
        let (Some(arm_table), Some(camera_table)) = (&rig.arm, &rig.camera) else {
            return Err(rig_kind(rig).err().unwrap_or(RealRigError::Incomplete {
                path: rig.path.clone(),
                present: "[hand]",
                missing: "[arm] and [camera]",
            }));
        };
        let config = |source| RealRigError::Config { source };
        let arm_config = ArmConfig::from_table(arm_table, &rig.path).map_err(config)?;
        let camera_config = CameraConfig::from_table(camera_table, &rig.path).map_err(config)?;
        if arm_config.poses.is_none() {
            return Err(RealRigError::Config {
                source: RigFileError::Invalid {
                    path: rig.path.clone(),
                    key: "arm.above_slot".into(),
                    problem: "is missing: the full rig needs the procedure's poses \
                              (above_slot, grasp, pre_spin, home, object_axis_deg)"
                        .into(),
                },
            });
        }
        let camera = CameraSource::open(camera_config, &rig.path)?;
        if arm_config.poses.is_none() {
            return Err(RealRigError::Config {
                source: RigFileError::Invalid {
                    path: rig.path.clone(),
                    key: "arm.above_slot".into(),
                    problem: "is missing: the full rig needs the procedure's poses \
                              (above_slot, grasp, pre_spin, home, object_axis_deg)"
                        .into(),
                },
            });
        }
        let mut arm = XArm::connect(&arm_config, &rig.path)?;
        let hand = match DynamixelHand::open(&rig.hand) {
            Ok(h) => h,
            Err(source) => {
                let _ = arm.stop();
                return Err(RealRigError::Hand { source });
            }
        };
        Ok(RealRig {
            name: rig.name.clone(),
            hand,
            arm,
            camera,
            clock: TrialClock::new(),
            hardware_offset_ns: None,
            last_frame: None,
        })
    }

    /// What this rig is, for the operator (one paragraph).
    pub fn describe(&self) -> String {
        let config = self.hand.config();
        format!(
            "rig {:?}: the Dynamixel hand on {} at {} baud (ids {:?}); {}; {}",
            self.name,
            config.port.display(),
            config.baud,
            config.ids(),
            self.arm.start_up(),
            self.camera.describe(),
        )
    }

    /// The hand driver, mutably (torque off).
    pub fn hand_mut(&mut self) -> &mut DynamixelHand {
        &mut self.hand
    }

    /// The arm, mutably (stop).
    pub fn arm_mut(&mut self) -> &mut XArm {
        &mut self.arm
    }

    /// A handle that turns torque off on every servo from any thread (signals, panics).
    pub fn torque_off_handle(&self) -> TorqueOff {
        self.hand.torque_off_handle()
    }

    /// A handle that stops the arm and turns torque off from any thread (signals, panics).
    pub fn emergency_stop(&self) -> EmergencyStop {
        EmergencyStop::new(self.hand.torque_off_handle(), Some(self.arm.stop_handle()))
    }
}

impl Clock for RealRig {
    fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    fn sleep_until_ns(&mut self, time_ns: u64) -> Result<(), RigError> {
        self.clock.sleep_until_ns(time_ns);
        Ok(())
    }
}

impl Camera for RealRig {
    fn intrinsics(&self) -> Intrinsics {
        self.camera.intrinsics()
    }

    /// Not measured yet (no camera-to-world calibration in the rig file): the world origin.
    fn world_from_camera(&self) -> Transform {
        FIXED_POSE
    }

    /// The frames due; none for [`CAMERA_SILENCE`] while the camera should be streaming ends
    /// the trial (the camera stopped).
    fn poll_frames(&mut self) -> Result<Vec<RgbdFrame>, RigError> {
        let now_ns = self.now_ns();
        let (frames, streaming, what) = match &mut self.camera {
            CameraSource::Replay(c) => (
                c.frames_until(now_ns),
                c.streaming_at(now_ns),
                format!("replay camera ({})", c.file().display()),
            ),
            CameraSource::RealSense(c) => {
                let captured = c.poll().map_err(|e| RigError::Device {
                    device: "camera",
                    message: format!("{}: {e}", c.describe()),
                })?;
                let mut frames = Vec::with_capacity(captured.len());
                for f in captured {
                    let hardware_ns = (f.timestamp_ms * 1e6).round() as i128;
                    let offset = *self
                        .hardware_offset_ns
                        .get_or_insert(i128::from(now_ns) - hardware_ns);
                    let time_ns = (hardware_ns + offset).clamp(0, i128::from(now_ns));
                    frames.push(RgbdFrame {
                        time_ns: u64::try_from(time_ns).unwrap_or(now_ns),
                        sequence: f.frame_number as u32,
                        rgb: f.rgb,
                        depth_mm: f.depth_mm,
                    });
                }
                (frames, c.streaming_at(now_ns), c.describe().to_owned())
            }
        };
        if let Some(f) = frames.last() {
            self.last_frame = Some((f.time_ns, f.sequence));
            return Ok(frames);
        }
        let since_ns = self.last_frame.map_or(0, |(t, _)| t);
        let silent_ns = now_ns.saturating_sub(since_ns);
        if streaming && silent_ns > CAMERA_SILENCE.as_nanos() as u64 {
            let last = match self.last_frame {
                Some((t, n)) => format!("the last was frame {n} at {:.3} s", t as f64 * 1e-9),
                None => "none yet in this trial".to_owned(),
            };
            return Err(RigError::Device {
                device: "camera",
                message: format!(
                    "{what}: no frame for {} ms ({last}): the camera stopped",
                    silent_ns / 1_000_000
                ),
            });
        }
        Ok(frames)
    }

    fn fps(&self) -> f64 {
        self.camera.fps()
    }
}

impl Hand for RealRig {
    fn command(&mut self, targets_deg: &[f64; SERVO_COUNT]) -> Result<(), RigError> {
        self.hand.command(targets_deg)
    }

    fn read_state(&mut self) -> Result<[ServoSample; SERVO_COUNT], RigError> {
        self.hand.read_state()
    }

    /// As [`crate::HandOnlyRig`]: a bus read when one is due, stamped when it was sent.
    fn poll_state(&mut self, _tick_ns: u64) -> Result<Option<HandState>, RigError> {
        self.clock.poll_hand(&mut self.hand)
    }
}

impl Arm for RealRig {
    fn grasp(&mut self, grasp_offset_mm: f64) -> Result<(), RigError> {
        self.arm.grasp(grasp_offset_mm)
    }

    fn move_to_pre_spin(&mut self) -> Result<(), RigError> {
        self.arm.move_to_pre_spin()
    }

    fn release(&mut self) -> Result<(), RigError> {
        self.arm.release()
    }

    fn world_from_hand(&mut self) -> Result<Transform, RigError> {
        self.arm.world_from_hand()
    }
}

impl Rig for RealRig {
    fn name(&self) -> String {
        self.name.clone()
    }

    /// Checks the trial's goals, starts the trial clock at 0 now, keeps the bus free for the
    /// goals' times and plays the replayed frames from the first.
    fn prepare_trial(&mut self, steps: &[Step]) -> Result<(), RigError> {
        // The camera first: restarting a recording's playback takes a moment, which must not
        // come out of the trial's time.
        match &mut self.camera {
            CameraSource::Replay(c) => c.restart(),
            CameraSource::RealSense(c) => c.restart().map_err(|e| RigError::Device {
                device: "camera",
                message: format!("{}: {e}", c.describe()),
            })?,
        }
        self.clock.start_trial(&mut self.hand, steps)?;
        self.hardware_offset_ns = None;
        self.last_frame = None;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_becomes_metres_and_a_unit_quaternion() {
        let t = transform_from_pose(&Pose {
            x_mm: 300.0,
            y_mm: -20.0,
            z_mm: 150.0,
            roll_deg: 180.0,
            pitch_deg: 0.0,
            yaw_deg: 0.0,
        });
        assert_eq!(t.translation_m, [0.3, -0.02, 0.15]);
        let q = t.rotation_xyzw;
        assert!((q[0] - 1.0).abs() < 1e-12 && q[1].abs() < 1e-12 && q[3].abs() < 1e-12);
        let t = transform_from_pose(&Pose {
            yaw_deg: 90.0,
            ..Pose::default()
        });
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = t.rotation_xyzw;
        assert!((q[2] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12);
    }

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
            }
        );
        for (text, key) in [
            ("serial = \"\"", "camera.kind"),
            ("kind = \"webcam\"", "camera.kind"),
            ("kind = \"replay\"", "camera.file"),
            ("kind = \"replay\"\nfile = 3", "camera.file"),
            ("kind = \"replay\"\nfps = 3", "camera.fps"),
        ] {
            let msg = parse(text).unwrap_err().to_string();
            assert!(msg.contains(&format!("`{key}`")), "{text}: {msg}");
        }
    }
}
