//! The hand driver, the doctor and the emulator against an emulated Protocol 2.0 bus. Every
//! assertion reads the emulator's wire log or control table, not the driver's own belief.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod bring_up;
mod common;
mod doctor;
mod framing;
mod schedule;
mod sdk;
mod signals;
mod start_up;
mod targets;
mod torque_off;
mod watchdog;
