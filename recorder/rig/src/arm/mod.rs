//! The arm: a client of UFactory's xArm controller over its TCP protocol, on `std::net`, and
//! the xArm as the procedure's arm.
//!
//! - [`frame`]: the command frame, registers, state bits, heartbeat and the real report
//!   frame (port 30003), with the facts taken from `xarm-python-sdk` 1.18.4.
//! - [`client`]: [`XArmClient`]: version, state, error and warning codes decoded into the
//!   SDK's messages ([`codes`]), clean error, motion enable, mode, state, stop, linear moves,
//!   the TCP pose and joints; the report stream read on a thread, and
//!   [`XArmClient::wait_until_reached`] waiting on it; heartbeats every second.
//! - [`config`]: [`ArmConfig`], the rig file's `[arm]` table typed (host, ports, limits).
//! - [`rig_arm`]: [`XArm`], the recorder's `Arm` on [`XArmClient`]: start-up, the
//!   procedure's moves, each awaited on the report stream, the stop on a fault.
//!
//! What is shown only against the emulator (`softspin_emulators::xarm`) and the official SDK
//! talking to that emulator, never against a real controller: no test here has met one.

pub mod client;
pub mod codes;
pub mod config;
pub mod frame;
pub mod rig_arm;

pub use client::{
    ArmReport, ArmStop, ClientConfig, ControllerCode, ErrorWarning, Pose, StopRoute, Tolerance,
    XArmClient, XArmError, error_message, stop_arm_at, warning_message,
};
pub use config::ArmConfig;
pub use rig_arm::{ARRIVAL, FIRST_REPORT_TIMEOUT, MOVE_MARGIN, XArm, transform_from_pose};
