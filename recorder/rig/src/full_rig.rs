//! The full rig from a rig file with `[hand]`, `[arm]` and `[camera]`: the Dynamixel hand
//! ([`crate::hand`]), the xArm ([`crate::arm::XArm`]), a camera ([`crate::camera`]) and a
//! real-time clock. [`RealRig`] puts the four together; [`rig_kind`] says which rig a rig file
//! describes. The arm's report stream silent for 100 ms or no frame for
//! [`CAMERA_SILENCE`] ends the trial with the fault.

use std::path::PathBuf;
use std::time::Duration;

use softspin_recorder::rig::{
    Arm, Camera, Clock, Hand, HandState, Intrinsics, RgbdFrame, Rig, RigError, ServoSample,
    Transform,
};
use softspin_recorder::schedule::Step;
use softspin_schemas::action::SERVO_COUNT;
use softspin_trial::ReadError;

use crate::arm::{ArmConfig, XArm, XArmError};
use crate::camera::{CameraConfig, CameraSource};
use crate::estop::EmergencyStop;
use crate::hand::{DynamixelHand, HandError, TorqueOff};
use crate::hand_rig::FIXED_POSE;
use crate::rig_file::{RigFile, RigFileError};
use crate::trial_clock::TrialClock;

/// A camera that delivers no frame for this long (4.5 frame periods at 30 fps) has stopped:
/// the trial ends with the fault.
pub const CAMERA_SILENCE: Duration = Duration::from_millis(150);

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
        /// What [`crate::camera::realsense::find_device`] or the stream's start found.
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
    /// The rig file's `[camera] camera_from_base` (the base's origin when not given).
    world_from_camera: Transform,
    /// The rig file's `[camera] color_readout_ms` (0 when not given).
    color_readout_ms: f64,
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
        let world_from_camera = crate::camera::config::camera_from_base(camera_table, &rig.path)
            .map_err(config)?
            .unwrap_or(FIXED_POSE);
        let color_readout_ms =
            crate::camera::config::color_readout_ms(camera_table, &rig.path).map_err(config)?;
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
            world_from_camera,
            color_readout_ms,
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

    /// Sleeps, then fails once a signal has stopped the rig (the trial closes naming it).
    fn sleep_until_ns(&mut self, time_ns: u64) -> Result<(), RigError> {
        self.clock.sleep_until_ns(time_ns);
        crate::estop::check_stop_request()
    }
}

impl RealRig {
    /// What [`Camera::poll_frames`] returns, before a stop is blamed.
    fn frames_due(&mut self) -> Result<Vec<RgbdFrame>, RigError> {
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
                    source: Some(Box::new(e)),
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
                source: None,
            });
        }
        Ok(frames)
    }
}

impl Camera for RealRig {
    fn intrinsics(&self) -> Intrinsics {
        self.camera.intrinsics()
    }

    /// The rig file's `[camera] camera_from_base`: the camera's pose in the arm's base frame
    /// (the trial's world); the base's origin when the rig file does not give it.
    fn world_from_camera(&self) -> Transform {
        self.world_from_camera
    }

    /// The frames due; none for [`CAMERA_SILENCE`] while the camera should be streaming ends
    /// the trial (the camera stopped).
    fn poll_frames(&mut self) -> Result<Vec<RgbdFrame>, RigError> {
        crate::estop::blame_stop(self.frames_due())
    }

    fn warmup_frames_dropped(&self) -> u32 {
        match &self.camera {
            CameraSource::Replay(_) => 0,
            CameraSource::RealSense(c) => c.settled().dropped,
        }
    }

    fn fps(&self) -> f64 {
        self.camera.fps()
    }

    /// The rig file's `[camera] color_readout_ms`: no source gives a D435's, so a lab
    /// that measured its own says it there.
    fn color_readout_ms(&self) -> f64 {
        self.color_readout_ms
    }
}

impl Hand for RealRig {
    fn command(&mut self, targets_deg: &[f64; SERVO_COUNT]) -> Result<(), RigError> {
        crate::estop::check_stop_request()?;
        crate::estop::blame_stop(self.hand.command(targets_deg))
    }

    fn read_state(&mut self) -> Result<[ServoSample; SERVO_COUNT], RigError> {
        crate::estop::blame_stop(self.hand.read_state())
    }

    /// As [`crate::HandOnlyRig`]: a bus read when one is due, stamped when it was sent.
    fn poll_state(&mut self, _tick_ns: u64) -> Result<Option<HandState>, RigError> {
        crate::estop::blame_stop(self.clock.poll_hand(&mut self.hand))
    }
}

impl Arm for RealRig {
    fn grasp(&mut self, grasp_offset_mm: f64) -> Result<(), RigError> {
        crate::estop::check_stop_request()?;
        crate::estop::blame_stop(self.arm.grasp(grasp_offset_mm))
    }

    fn move_to_pre_spin(&mut self) -> Result<(), RigError> {
        crate::estop::check_stop_request()?;
        crate::estop::blame_stop(self.arm.move_to_pre_spin())
    }

    fn release(&mut self) -> Result<(), RigError> {
        crate::estop::check_stop_request()?;
        crate::estop::blame_stop(self.arm.release())
    }

    fn world_from_hand(&mut self) -> Result<Transform, RigError> {
        crate::estop::blame_stop(self.arm.world_from_hand())
    }
}

impl Rig for RealRig {
    fn name(&self) -> String {
        self.name.clone()
    }

    /// Checks the trial's goals, starts the trial clock at 0 now, keeps the bus free for the
    /// goals' times and plays the replayed frames from the first.
    fn prepare_trial(&mut self, steps: &[Step]) -> Result<(), RigError> {
        crate::estop::check_stop_request()?;
        // The camera first: restarting a recording's playback takes a moment, which must not
        // come out of the trial's time.
        match &mut self.camera {
            CameraSource::Replay(c) => c.restart(),
            CameraSource::RealSense(c) => c.restart().map_err(|e| RigError::Device {
                device: "camera",
                message: format!("{}: {e}", c.describe()),
                source: Some(Box::new(e)),
            })?,
        }
        self.clock.start_trial(&mut self.hand, steps)?;
        self.hardware_offset_ns = None;
        self.last_frame = None;
        Ok(())
    }
}
