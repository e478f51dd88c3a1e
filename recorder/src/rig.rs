//! Rig traits: what the trial procedure needs from a camera, a hand, an arm and a clock.
//! Real drivers implement these; so does the simulated rig ([`crate::sim`]).

use softspin_schemas::action::SERVO_COUNT;
pub use softspin_schemas::camera::{Intrinsics, RgbdFrame, Transform};

use crate::schedule::Step;

/// A failure reported by a rig component.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// A device did not answer or reported a fault.
    #[error("{device}: {message}")]
    Device {
        /// Which component (`camera`, `hand`, `arm`).
        device: &'static str,
        /// What happened, whole (the driver's error and its causes included), for the
        /// operator and the trial's `fault`.
        message: String,
        /// The driver's own typed error, when one is behind it (downcast it to the driver's
        /// error type, e.g. `softspin_rig::HandError`, to tell faults apart).
        #[source]
        source: Option<DriverError>,
    },
}

/// A driver's typed error, kept whole behind [`RigError::Device`].
pub type DriverError = Box<dyn std::error::Error + Send + Sync + 'static>;

impl RigError {
    /// A device's fault told in words, with no typed error behind it.
    pub fn device(device: &'static str, message: impl Into<String>) -> RigError {
        RigError::Device {
            device,
            message: message.into(),
            source: None,
        }
    }
}

/// One servo's measured state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoSample {
    /// Present position relative to neutral, degrees.
    pub position_deg: f64,
    /// Present current, milliamperes.
    pub current_ma: f64,
}

/// One state reading of the hand, as the trial logs it on `/hand/servo_state`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandState {
    /// When the reading was taken, nanoseconds on the rig clock.
    pub time_ns: u64,
    /// Each servo's sample, in the action's order; `None` for a servo this reading has no
    /// fresh sample of (it is left out of the logged message).
    pub samples: [Option<ServoSample>; SERVO_COUNT],
}

/// The time base every message is stamped with.
pub trait Clock {
    /// Current time, nanoseconds since the trial's epoch.
    fn now_ns(&self) -> u64;
    /// Blocks (real rig) or simulates (sim rig) until `time_ns`.
    fn sleep_until_ns(&mut self, time_ns: u64) -> Result<(), RigError>;
}

/// The RGB-D camera.
pub trait Camera {
    /// Intrinsics of the aligned images.
    fn intrinsics(&self) -> Intrinsics;
    /// `world_from_camera` (the camera's optical frame).
    fn world_from_camera(&self) -> Transform;
    /// Frames captured since the last call, oldest first.
    fn poll_frames(&mut self) -> Result<Vec<RgbdFrame>, RigError>;
    /// Nominal frame rate, frames per second.
    fn fps(&self) -> f64;
    /// Frames dropped before the current trial's first while the camera's auto exposure
    /// settled (a camera that needs none: 0).
    fn warmup_frames_dropped(&self) -> u32 {
        0
    }
    /// The camera model a simulated camera renders with (`ideal`, `d435`), written into each
    /// trial's metadata; empty for a real camera.
    fn model(&self) -> String {
        String::new()
    }
    /// The colour sensor's rolling-shutter readout, first row to last, milliseconds, written
    /// into each trial's metadata for scoring; 0 for a global shutter or when it is unknown.
    fn color_readout_ms(&self) -> f64 {
        0.0
    }
}

/// The soft hand's six servos.
pub trait Hand {
    /// Sends goal angles (degrees relative to neutral) for servo ids 0..5 in one Sync Write.
    fn command(&mut self, targets_deg: &[f64; SERVO_COUNT]) -> Result<(), RigError>;
    /// Reads present positions and currents of servo ids 0..5.
    fn read_state(&mut self) -> Result<[ServoSample; SERVO_COUNT], RigError>;
    /// The state reading the trial logs at the control tick `tick_ns`, or `None` when the hand
    /// has no fresh one (a real bus is read at its own servo-state rate, slower than the
    /// ticks). The default reads [`Hand::read_state`] and stamps it with the tick.
    fn poll_state(&mut self, tick_ns: u64) -> Result<Option<HandState>, RigError> {
        let samples = self.read_state()?;
        Ok(Some(HandState {
            time_ns: tick_ns,
            samples: samples.map(Some),
        }))
    }
}

/// The arm that carries the hand.
pub trait Arm {
    /// Resets the object into its slot and grasps it with the hand offset by `grasp_offset_mm`
    /// along the object's axis from its centre (positive towards the green marker).
    fn grasp(&mut self, grasp_offset_mm: f64) -> Result<(), RigError>;
    /// Carries the grasped object to the pre-spin pose.
    fn move_to_pre_spin(&mut self) -> Result<(), RigError>;
    /// Opens the hand and returns to the initial joint configuration.
    fn release(&mut self) -> Result<(), RigError>;
    /// `world_from_hand`: the hand base's pose.
    fn world_from_hand(&mut self) -> Result<Transform, RigError>;
}

/// Ground truth a simulated rig can report; real rigs report none.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTruth {
    /// Frame capture time, nanoseconds.
    pub time_ns: u64,
    /// Frame counter.
    pub sequence: u32,
    /// `camera_from_object`.
    pub camera_from_object: Transform,
    /// Unwrapped rotation about the camera z axis since the first frame, radians.
    pub theta_z_unwrapped_rad: f64,
    /// Still on the fingers.
    pub supported: bool,
    /// Red marker centre in the image, pixels.
    pub red_px: [f64; 2],
    /// Green marker centre in the image, pixels.
    pub green_px: [f64; 2],
    /// Object pixel mask, run-length encoded (alternating background/object, from background).
    pub mask_runs: Vec<u32>,
    /// Object pixels hidden behind something nearer (fingers, the hand).
    pub occluded_pixels: u32,
    /// When the frame's depth was seen (its mid-exposure), nanoseconds: `time_ns` for a
    /// camera whose colour and depth are simultaneous.
    pub depth_time_ns: u64,
    /// `camera_from_object` at `depth_time_ns`.
    pub depth_camera_from_object: Transform,
    /// `theta_z_unwrapped_rad` at `depth_time_ns`.
    pub depth_theta_z_unwrapped_rad: f64,
}

/// A trial's true outcome (simulated rig only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Signed rotation about the camera z axis, turns.
    pub total_rotation_turns: f64,
    /// Signed rotation while the object was still held (up to the drop), turns.
    pub held_rotation_turns: f64,
    /// The object fell off the fingers.
    pub dropped: bool,
    /// When it fell, seconds from the trial start.
    pub drop_time_secs: Option<f64>,
    /// At least one full turn and still held at the end.
    pub success: bool,
}

/// A whole rig: the four components, and ground truth when simulated.
pub trait Rig: Camera + Hand + Arm + Clock {
    /// Name written into the trial metadata (`sim`, or the real rig's name).
    fn name(&self) -> String;
    /// Called once just before a trial's first control tick with the trial's timeline (step
    /// times from the trial start). A real rig starts its clock at 0 here, checks the goals
    /// against its limits and may keep its bus free for the goals' times. Default: nothing.
    fn prepare_trial(&mut self, _steps: &[Step]) -> Result<(), RigError> {
        Ok(())
    }
    /// Ground truth of the frames returned by the last [`Camera::poll_frames`] (sim only).
    fn take_frame_truth(&mut self) -> Vec<FrameTruth> {
        Vec::new()
    }
    /// The trial's true outcome, once it is over (sim only).
    fn outcome(&mut self) -> Option<Outcome> {
        None
    }
}
