//! Why a trial could not be read.

use std::path::PathBuf;

/// Why a trial could not be read; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// Trial file.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Not an MCAP file, or its structure is damaged.
    #[error("{path} is not a readable MCAP file: {source}")]
    Mcap {
        /// Trial file.
        path: PathBuf,
        /// What the MCAP reader said.
        #[source]
        source: mcap::McapError,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path} is not an MCAP file (no MCAP magic at the start)")]
    NotMcap {
        /// Trial file.
        path: PathBuf,
    },
    /// A topic the caller needs is absent.
    #[error(
        "{path} has no {topic} messages; record it with softspin-record (or check the rig's camera driver)"
    )]
    MissingTopic {
        /// Trial file.
        path: PathBuf,
        /// The topic.
        topic: &'static str,
    },
    /// A message does not decode as its schema.
    #[error("{path}: bad {topic} message: {source}")]
    Decode {
        /// Trial file.
        path: PathBuf,
        /// The topic.
        topic: &'static str,
        /// What protobuf said.
        #[source]
        source: prost::DecodeError,
    },
    /// A message decodes but has the wrong layout (image size, calibration matrix).
    #[error("{path}: bad {topic} message: {problem}")]
    Layout {
        /// Trial file.
        path: PathBuf,
        /// The topic.
        topic: &'static str,
        /// What is wrong.
        problem: String,
    },
}
