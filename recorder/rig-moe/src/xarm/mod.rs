//! A client of UFactory's xArm controller over its TCP protocol, on `std::net`.
//!
//! - [`frame`]: the command frame, registers, state bits, heartbeat and the real report
//!   frame (port 30003), with the facts taken from `xarm-python-sdk` 1.18.4.
//! - [`client`]: [`XArmClient`]: version, state, error and warning codes decoded into the
//!   SDK's messages ([`codes`]), clean error, motion enable, mode, state, stop, linear moves,
//!   the TCP pose and joints; the report stream read on a thread, and
//!   [`XArmClient::wait_until_reached`] waiting on it; heartbeats every second.
//! - [`config`]: [`ArmConfig`], the rig file's `[arm]` table typed (host, ports, limits).
//!
//! What is shown only against the emulator ([`crate::emulator::xarm`]) and the official SDK
//! talking to that emulator, never against a real controller: no test here has met one.

pub mod client;
pub mod codes;
pub mod config;
pub mod frame;

pub use client::{
    ArmReport, ArmStop, ClientConfig, ControllerCode, ErrorWarning, Pose, StopRoute, Tolerance,
    XArmClient, XArmError, error_message, warning_message,
};
pub use config::ArmConfig;
