//! Emulators of the real rig's wire protocols, for tests and rehearsals on a machine with no
//! hardware. Each speaks the device's side of the protocol the `softspin-rig` drivers speak,
//! and each is checked against the vendor's own client (`dynamixel-sdk`, `xarm-python-sdk`),
//! so a driver test against it shows agreement with the vendor, not only with our driver.
//!
//! - [`dynamixel`]: a Protocol 2.0 bus of X-series servos on a pseudo-terminal ([`Emulator`]),
//!   with fault injection and a wire log of every instruction and reply.
//! - [`xarm`]: an xArm controller on loopback ([`XArmEmulator`]): command and report ports,
//!   timed linear motion, error injection, dropped or cut connections, a command log.
//!
//! The driver crate does not depend on this one: only tests, benchmarks and the
//! `softspin-record emulate-*` subcommands do.

pub mod dynamixel;
pub mod xarm;

pub use dynamixel::{Emulator, EmulatorConfig, Fault, ServoSpec};
pub use xarm::{XArmEmulator, XArmEmulatorConfig};
