//! The one reader of softspin trial files (MCAP, protobuf channels).
//!
//! - [`TrialFile`] opens a file through its summary and chunk indexes, so one topic (the
//!   metadata, the calibration, `/sim/outcome`) is read without reading the images; a cut file
//!   with no summary is scanned linearly instead.
//! - [`Trial`] is the scoring view: calibration, metadata and the colour and depth frames
//!   paired by time, streamed one at a time, with the file's bytes for its content hash.
//!
//! Every error names the file. The writer is the recorder's `trial_writer`.

mod error;
mod file;
mod frames;

pub use error::ReadError;
pub use file::{RawMessage, TopicInfo, TrialFile};
pub use frames::{Frame, Trial, decode_calibration};
