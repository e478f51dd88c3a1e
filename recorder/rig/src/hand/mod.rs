//! The MOE hand: six DYNAMIXEL X-series servos on one Protocol 2.0 bus.
//!
//! - [`driver`]: [`DynamixelHand`], the recorder's `Hand` over the `dynamixel2` crate, with
//!   start-up checks, limit checks, one Sync Write of goals and one Sync Read of state.
//! - [`watchdog`]: the stop when the bus or the servos go wrong mid-trial.
//! - [`torque_off`]: [`TorqueOff`], torque off from any thread, signal or panic.
//! - [`bring_up`]: the bring-up move (by deltas, then back).
//! - [`control_table`], [`state_read`], [`error`]: the registers, the state reading and the
//!   hand's errors, shared by the parts above (and by the emulators, from the other side).

pub mod bring_up;
pub mod control_table;
pub mod driver;
pub mod error;
pub mod state_read;
pub mod torque_off;
pub mod watchdog;

pub use bring_up::{BringUpReport, move_and_return};
pub use driver::{DynamixelHand, ServoIdentity, StateReading, check_targets};
pub use error::{HandError, HandFault};
pub use torque_off::TorqueOff;
