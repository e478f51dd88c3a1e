//! The full rig's cameras.
//!
//! - [`config`]: [`CameraConfig`], the rig file's `[camera]` table typed.
//! - [`realsense`]: librealsense2 loaded at run time (API version, cameras attached, why a
//!   camera does not start); [`realsense_stream`]: [`RealSenseCamera`], colour and aligned
//!   depth through its pipeline (a camera, or a recording played from its start each trial).
//!   The crate's only `unsafe` modules (FFI).
//! - [`replay`]: [`ReplayCamera`], a recorded trial's frames at its frame rate.
//! - [`source`]: [`CameraSource`], whichever of them the rig file names.

pub mod config;
pub mod realsense;
pub mod realsense_stream;
pub mod replay;
pub mod source;

pub use config::CameraConfig;
pub use realsense_stream::RealSenseCamera;
pub use replay::ReplayCamera;
pub use source::CameraSource;
