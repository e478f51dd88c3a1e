//! Why a trial could not be read, and where a damaged one is damaged.

use std::fmt;
use std::path::PathBuf;

/// Where a trial file is damaged and how: the record (`chunk 3 of 51`, `data end`,
/// `summary`, `/trial/metadata`), its offset in the file when the damage has one, and the
/// reason (a cut, a CRC that does not match, a size that is not the declared one, a count
/// that is not the summary's or the metadata's).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The record, e.g. `chunk 3 of 51` or `data end`.
    pub record: String,
    /// Byte offset of the record in the file (none for a count that does not match).
    pub offset: Option<u64>,
    /// What is wrong.
    pub reason: String,
}

impl Damage {
    /// Damage at a record that starts at `offset`.
    pub fn at(record: impl Into<String>, offset: u64, reason: impl Into<String>) -> Damage {
        Damage {
            record: record.into(),
            offset: Some(offset),
            reason: reason.into(),
        }
    }

    /// Damage that has no one offset (a count held against the summary or the metadata).
    pub fn of(record: impl Into<String>, reason: impl Into<String>) -> Damage {
        Damage {
            record: record.into(),
            offset: None,
            reason: reason.into(),
        }
    }
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.offset {
            Some(o) => write!(f, "{} at offset {o}: {}", self.record, self.reason),
            None => write!(f, "{}: {}", self.record, self.reason),
        }
    }
}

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
    /// The file does not start with the MCAP magic.
    #[error("{path} is not an MCAP file (no MCAP magic at the start)")]
    NotMcap {
        /// Trial file.
        path: PathBuf,
    },
    /// The file is cut, fails a CRC, holds a chunk of another size than it declares, or holds
    /// other message or frame counts than its summary and metadata say.
    #[error("{path} is damaged: {damage}")]
    Damaged {
        /// Trial file.
        path: PathBuf,
        /// Where and how (boxed: the error stays small for the results that carry it).
        damage: Box<Damage>,
    },
    /// A topic the caller needs is absent from a file that is otherwise intact.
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
    /// A ROS 2 bag that lacks what scoring needs (a colour, aligned depth or camera info
    /// topic, or messages on it).
    #[error("{path} is not an RGB-D recording softspin can score: {missing}")]
    NotATrial {
        /// Bag file.
        path: PathBuf,
        /// What is missing, and the names looked for.
        missing: String,
    },
    /// A ROS 2 message that does not decode, or holds an encoding or size softspin does not
    /// read.
    #[error("{path}: {topic}: {problem}")]
    BadMessage {
        /// Bag file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// What is wrong (an unsupported encoding is named).
        problem: String,
    },
    /// Colour and depth frames none of which are within half a frame of each other.
    #[error(
        "{path}: colour and depth have no matching stamps: {color} colour and {depth} depth frame(s), {detail}"
    )]
    NoMatchingStamps {
        /// Bag file.
        path: PathBuf,
        /// Colour frames.
        color: u64,
        /// Depth frames.
        depth: u64,
        /// The nearest pair and the tolerance.
        detail: String,
    },
}

impl ReadError {
    /// The damage, when this error is a damaged file.
    pub fn damage(&self) -> Option<&Damage> {
        match self {
            ReadError::Damaged { damage, .. } => Some(damage),
            _ => None,
        }
    }
}
