//! The real MOE hand: its six DYNAMIXEL X-series servos on one Protocol 2.0 bus.
//!
//! - [`rig_file`]: `RIG.toml`, where a lab describes its rig (the `[hand]` table here).
//! - [`driver`]: [`DynamixelHand`], the recorder's [`softspin_recorder::rig::Hand`] over the
//!   `dynamixel2` crate, with start-up checks, limit checks and the watchdog.
//! - [`torque_off`]: torque off from any thread, signal or panic.
//! - [`doctor`]: checks a hand without moving it; [`bring_up`]: moves it by deltas and back.
//! - [`hand_rig`]: [`HandOnlyRig`], the recorder's [`softspin_recorder::rig::Rig`] of the
//!   hand alone (no arm, no camera), and the whole-plan limit check.
//! - [`real_rig`]: [`RealRig`], the full rig: the hand, the xArm ([`XArm`], the recorder's
//!   [`softspin_recorder::rig::Arm`]), the replay camera and a real-time clock.
//! - [`realsense`]: librealsense2 loaded at run time (version, cameras attached);
//!   [`realsense_camera`]: colour and aligned depth streamed through its pipeline;
//!   [`rig_doctor`]: the doctor's checks of the arm and the camera.
//! - [`emulator`]: a Protocol 2.0 bus of X-series servos on a pseudo-terminal, with fault
//!   injection and a wire log, for tests and bring-up.
//! - [`xarm`]: a client of the UFactory xArm controller's TCP protocol (command port and
//!   report stream), checked against [`emulator::xarm`], an xArm controller on loopback.
//! - [`control_table`], [`state_read`], [`watchdog`], [`hand_error`]: the parts they share.

pub mod bring_up;
pub mod control_table;
pub mod doctor;
pub mod driver;
pub mod emulator;
pub mod hand_error;
pub mod hand_rig;
pub mod real_rig;
pub mod realsense;
pub mod realsense_camera;
pub mod rig_doctor;
pub mod rig_file;
pub mod state_read;
pub mod torque_off;
mod trial_clock;
pub mod watchdog;
pub mod xarm;

pub use bring_up::{BringUpReport, move_and_return};
pub use doctor::{HandReport, ServoHealth, check};
pub use driver::{DynamixelHand, ServoIdentity, StateReading, check_targets};
pub use emulator::{Emulator, EmulatorConfig, Fault, ServoSpec};
pub use hand_error::{HandError, HandFault};
pub use hand_rig::{HandOnlyRig, HandRigError, check_plan, refuse_missing_drivers};
pub use real_rig::{RealRig, RealRigError, ReplayCamera, RigKind, XArm, rig_kind};
pub use rig_file::{HandConfig, RigFile, RigFileError, ServoConfig, WatchdogConfig};
pub use torque_off::{
    EmergencyStop, SignalStop, StopSignals, TorqueOff, install_stop_on_panic,
    install_stop_on_signals,
};
