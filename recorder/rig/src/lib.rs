//! The real rig, by device: the MOE hand's six DYNAMIXEL servos, the xArm that carries it and
//! its RGB-D camera, each behind the recorder's traits, with the safety rules of a run.
//!
//! - [`rig_file`]: `RIG.toml`, where a lab describes its rig (`[hand]`, `[arm]`, `[camera]`).
//! - [`hand`]: the Dynamixel driver ([`DynamixelHand`]), its watchdog, torque off from any
//!   thread ([`TorqueOff`]) and the bring-up move.
//! - [`arm`]: the xArm client ([`arm::XArmClient`]) and the xArm as the procedure's arm
//!   ([`XArm`]).
//! - [`camera`]: the RealSense (librealsense2 loaded at run time) and the replay camera.
//! - [`estop`]: [`EmergencyStop`] (the arm, then torque off) on every way out: end, error,
//!   SIGINT/SIGTERM, panic.
//! - [`doctor`]: checks of hand, arm and camera that move nothing.
//! - [`device_lock`]: one driver per device ([`RigLocks`]): a second program on a held bus or
//!   arm is refused, naming the holder, before it sends a byte.
//! - [`hand_rig`]: [`HandOnlyRig`], the hand alone (bring-up), and the whole-plan limit check;
//!   [`full_rig`]: [`RealRig`], hand, arm, camera and a real-time clock.
//!
//! The emulators these drivers are tested against live in `softspin-emulators`, which this
//! crate does not depend on.

pub mod arm;
pub mod camera;
pub mod device_lock;
pub mod doctor;
pub mod estop;
pub mod full_rig;
pub mod hand;
pub mod hand_rig;
pub mod rig_file;
mod trial_clock;

pub use arm::XArm;
pub use camera::{CameraConfig, CameraSource, ReplayCamera};
pub use device_lock::{DeviceLockError, RigLocks};
pub use doctor::{HandReport, ServoHealth, check};
pub use estop::{
    AfterStop, EmergencyStop, ParentGone, SignalStop, StopRequest, StopSignals, blame_stop,
    check_stop_request, end_by_stop_signal, install_stop_on_panic, install_stop_on_signals,
    stop_request, stop_when_parent_dies,
};
pub use full_rig::{RealRig, RealRigError, RigKind, rig_kind};
pub use hand::{
    BringUpReport, DynamixelHand, HandError, HandFault, ServoIdentity, StateReading, TorqueOff,
    check_targets, move_and_return,
};
pub use hand_rig::{HandOnlyRig, HandRigError, check_plan, refuse_missing_drivers};
pub use rig_file::{HandConfig, RigFile, RigFileError, ServoConfig, WatchdogConfig};
