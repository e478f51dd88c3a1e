//! The doctor: checks the rig's devices without moving anything.
//!
//! - [`hand`]: every servo of the hand pinged and read ([`check`], [`HandReport`]).
//! - [`arm_camera`]: the arm (reads only: version, state, codes, pose) and the camera
//!   (library, device, streams).

pub mod arm_camera;
pub mod hand;

pub use arm_camera::{DeviceReport, check_arm, check_camera};
pub use hand::{HandReport, ServoHealth, check};
