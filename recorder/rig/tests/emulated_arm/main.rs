//! The xArm client against the emulated controller, and the emulator against the official
//! `xarm-python-sdk`. Assertions read the emulator's state and command log, not the client's
//! own belief.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod client;
mod sdk;

use std::time::Duration;

use softspin_emulators::xarm::{XArmEmulator, XArmEmulatorConfig};
use softspin_rig::arm::{ClientConfig, XArmClient};

pub fn start() -> (XArmEmulator, XArmClient) {
    let emulator = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let mut config = ClientConfig::new("127.0.0.1");
    config.port = emulator.port();
    config.report_port = emulator.report_port();
    config.timeout = Duration::from_secs(2);
    config.heartbeat_period = Duration::from_millis(100);
    let client = XArmClient::connect(&config).unwrap();
    (emulator, client)
}
