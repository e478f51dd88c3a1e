//! Minimal reading of a trial's images (for the contact sheet). The full reader with typed
//! streams lives in the analysis crate.

use std::path::{Path, PathBuf};

use prost::Message;
use softspin_schemas::foxglove::RawImage;
use softspin_schemas::topics;

/// Why a trial's frames could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened.
    #[error("cannot read {path}: {source}")]
    Io {
        /// Trial file.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// Not a readable MCAP file.
    #[error("{path} is not a readable MCAP trial: {message}")]
    Mcap {
        /// Trial file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// Colour and depth images of a trial, in time order.
pub struct TrialImages {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// `rgb8` frames.
    pub color: Vec<Vec<u8>>,
    /// Depth frames, millimetres.
    pub depth_mm: Vec<Vec<u16>>,
}

/// Reads every colour and depth frame of a trial file.
pub fn read_images(path: &Path) -> Result<TrialImages, ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.into(),
        source,
    })?;
    let bad = |message: String| ReadError::Mcap {
        path: path.into(),
        message,
    };
    let mut out = TrialImages {
        width: 0,
        height: 0,
        color: Vec::new(),
        depth_mm: Vec::new(),
    };
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| bad(e.to_string()))?;
    for msg in stream {
        let msg = msg.map_err(|e| bad(e.to_string()))?;
        let topic = msg.channel.topic.as_str();
        if topic != topics::COLOR.name && topic != topics::DEPTH.name {
            continue;
        }
        let img = RawImage::decode(&*msg.data).map_err(|e| bad(format!("{topic}: {e}")))?;
        out.width = img.width;
        out.height = img.height;
        if topic == topics::COLOR.name {
            out.color.push(img.data);
        } else {
            out.depth_mm.push(
                img.data
                    .chunks_exact(2)
                    .map(|b| u16::from_le_bytes([b[0], b[1]]))
                    .collect(),
            );
        }
    }
    Ok(out)
}
