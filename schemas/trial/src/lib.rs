//! The softspin trial format: the one writer of trial files (MCAP, protobuf channels) and the
//! one reader, the one place that says whether a trial is intact.
//!
//! - [`writer`]: [`writer::TrialWriter`], one trial's crash-safe MCAP file (`.partial` until
//!   complete, flushed every 0.5 s, fsynced and renamed), frames raw, PNG or JPEG
//!   ([`image_encoding`]). The recorder writes with it; nothing else writes trials.
//!
//! - [`TrialFile`] opens a file through its summary and chunk indexes, so one topic (the
//!   metadata, the calibration, `/sim/outcome`) is read without reading the images; a file
//!   without a summary it can trust is read linearly instead. [`TrialFile::verify`] checks all
//!   of a file and lists what is wrong with it, chunk by chunk.
//! - [`Trial`] is the scoring view: calibration, metadata and the colour and depth frames
//!   paired by time, streamed one at a time, with the file's bytes for its content hash; the
//!   whole file is verified as the frames stream, and a damaged one is an error unless it is
//!   opened to read what survived ([`DamagePolicy`]).
//!
//! Damaged means: cut (no data end record), a chunk that fails its CRC, does not decompress,
//! or decompresses to another size than it declares, a data section that fails its CRC, a
//! summary whose message or chunk counts are not what the data section holds, or a trial whose
//! last metadata says it did not complete or had another number of frames. Damage confined to
//! the summary or the footer (the data section checks out) is not: such a file reads as a
//! whole. Chunks are decompressed here, bounded by their declared size (the `mcap` crate's
//! streaming decompression loops forever on a chunk that declares fewer bytes than it holds).
//!
//! ROS 2 bags (rosbag2 with MCAP storage: channels of message encoding `cdr`, schemas
//! `ros2msg`) read through the same [`Trial`]: `sensor_msgs/msg/Image` (`rgb8`, `bgr8`,
//! `16UC1` mm, `32FC1` m), `CompressedImage` (jpeg or png colour; `16UC1; compressedDepth png`
//! depth) and `CameraInfo`, on realsense-ros's topics or those an [`InputTopics`] names;
//! colour and depth paired by header stamp. softspin's own trials may hold
//! `foxglove.CompressedImage` frames (`png` depth, `png` or `jpeg` colour) as well as raw ones.
//!
//! Every error names the file.

mod bag;
mod error;
mod file;
mod frames;
mod image_decode;
pub mod image_encoding;
mod input;
mod raw_image;
mod records;
mod ros2_msgs;
mod scan;
mod summary;
pub mod writer;

pub use bag::{JOINT_STATE, JointStates, read_joint_states};
pub use error::{Damage, ReadError};
pub use file::{RawMessage, TopicInfo, TrialFile, Verification};
pub use frames::{
    DamagePolicy, Frame, FrameScan, Trial, color_pixels, decode_calibration, depth_pixels,
};
pub use input::{DEFAULT_CAMERA_INFO, DEFAULT_COLOR, DEFAULT_DEPTH, InputTopics};
pub use scan::ChunkCheck;
