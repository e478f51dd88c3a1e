//! [`Trial`]: the scoring view of a trial file: calibration, metadata, and the colour and
//! depth frames paired by time, streamed one at a time from a finished file or from the
//! readable part of a cut one.

use std::path::{Path, PathBuf};

use prost::Message;
use softspin_schemas::camera::Intrinsics;
use softspin_schemas::foxglove::{CameraCalibration, RawImage};
use softspin_schemas::softspin::TrialMetadata;
use softspin_schemas::topics;

use crate::error::ReadError;
use crate::file::for_each_in_bytes;

/// One RGB-D frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Frame index in the trial, from 0.
    pub index: u32,
    /// Capture time, nanoseconds from the trial start.
    pub time_ns: u64,
    /// `rgb8` pixels.
    pub rgb: Vec<u8>,
    /// Depth, millimetres, 0 = invalid.
    pub depth_mm: Vec<u16>,
}

/// A trial opened for scoring: the whole file is held (its content hash keys the segment
/// cache), frames are decoded one at a time.
pub struct Trial {
    path: PathBuf,
    bytes: Vec<u8>,
    /// Camera intrinsics.
    pub calibration: Intrinsics,
    /// The last metadata message (the complete one in a finished trial).
    pub metadata: Option<TrialMetadata>,
    /// The file has a summary (the recording finished).
    pub complete: bool,
}

fn decode<M: Message + Default>(
    path: &Path,
    topic: &'static str,
    data: &[u8],
) -> Result<M, ReadError> {
    M::decode(data).map_err(|source| ReadError::Decode {
        path: path.into(),
        topic,
        source,
    })
}

/// The intrinsics of a `/camera/calibration` message, checked (a 3x3 `K`, a non-empty image).
pub fn decode_calibration(path: &Path, data: &[u8]) -> Result<Intrinsics, ReadError> {
    let c: CameraCalibration = decode(path, topics::CALIBRATION.name, data)?;
    if c.k.len() != 9 || c.width == 0 || c.height == 0 {
        return Err(ReadError::Layout {
            path: path.into(),
            topic: topics::CALIBRATION.name,
            problem: format!(
                "K has {} entries, image {}x{}",
                c.k.len(),
                c.width,
                c.height
            ),
        });
    }
    Ok(Intrinsics {
        width: c.width,
        height: c.height,
        fx: c.k[0],
        fy: c.k[4],
        cx: c.k[2],
        cy: c.k[5],
    })
}

/// Decodes a `RawImage` and checks its encoding and size against the calibration.
fn decode_image(
    path: &Path,
    topic: &'static str,
    data: &[u8],
    encoding: &str,
    bytes_per_pixel: u32,
    (w, h): (u32, u32),
) -> Result<RawImage, ReadError> {
    let img: RawImage = decode(path, topic, data)?;
    if img.encoding != encoding
        || img.width != w
        || img.height != h
        || img.data.len() != (w * h * bytes_per_pixel) as usize
    {
        return Err(ReadError::Layout {
            path: path.into(),
            topic,
            problem: format!(
                "{}x{} {} with {} bytes, calibration says {w}x{h} {encoding}",
                img.width,
                img.height,
                img.encoding,
                img.data.len()
            ),
        });
    }
    Ok(img)
}

impl Trial {
    /// Opens a trial: checks it is MCAP and reads its calibration and metadata.
    pub fn open(path: &Path) -> Result<Trial, ReadError> {
        let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.into(),
            source,
        })?;
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(ReadError::NotMcap { path: path.into() });
        }
        let complete = matches!(mcap::Summary::read(&bytes), Ok(Some(_)));
        let mut calibration = None;
        let mut metadata = None;
        let wanted = [topics::CALIBRATION.name, topics::METADATA.name];
        for_each_in_bytes(path, &bytes, Some(&wanted), &mut |m| {
            if m.topic == topics::CALIBRATION.name {
                if calibration.is_none() {
                    calibration = Some(decode_calibration(path, m.data)?);
                }
            } else {
                metadata = Some(decode(path, topics::METADATA.name, m.data)?);
            }
            Ok::<(), ReadError>(())
        })?;
        let calibration = calibration.ok_or(ReadError::MissingTopic {
            path: path.into(),
            topic: topics::CALIBRATION.name,
        })?;
        Ok(Trial {
            path: path.into(),
            bytes,
            calibration,
            metadata,
            complete,
        })
    }

    /// The file's bytes (for its content hash).
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The trial's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every complete colour and depth pair, in order (see [`Trial::for_each_frame`]).
    pub fn frames(&self) -> Result<Vec<Frame>, ReadError> {
        let mut frames = Vec::new();
        self.for_each_frame(&mut |f| {
            frames.push(f);
            Ok::<(), ReadError>(())
        })?;
        Ok(frames)
    }

    /// Streams the complete colour and depth pairs (same log time) in order, one frame in
    /// memory at a time; a cut file yields what was flushed. `on_frame` may stop the stream
    /// with its own error.
    pub fn for_each_frame<E: From<ReadError>>(
        &self,
        on_frame: &mut dyn FnMut(Frame) -> Result<(), E>,
    ) -> Result<(), E> {
        let path = self.path.as_path();
        let size = (self.calibration.width, self.calibration.height);
        let mut count = 0_u32;
        let mut color: Option<(u64, Vec<u8>)> = None;
        let mut depth: Option<(u64, Vec<u16>)> = None;
        let mut saw_color = false;
        let mut saw_depth = false;
        let wanted = [topics::COLOR.name, topics::DEPTH.name];
        for_each_in_bytes(
            path,
            &self.bytes,
            Some(&wanted),
            &mut |m| -> Result<(), E> {
                if m.topic == topics::COLOR.name {
                    saw_color = true;
                    let img = decode_image(path, topics::COLOR.name, m.data, "rgb8", 3, size)?;
                    color = Some((m.log_time_ns, img.data));
                } else {
                    saw_depth = true;
                    let img = decode_image(path, topics::DEPTH.name, m.data, "16UC1", 2, size)?;
                    let d = img
                        .data
                        .chunks_exact(2)
                        .map(|b| u16::from_le_bytes([b[0], b[1]]))
                        .collect();
                    depth = Some((m.log_time_ns, d));
                }
                if let (Some((tc, _)), Some((td, _))) = (&color, &depth)
                    && tc == td
                {
                    let (t, rgb) = color.take().unwrap_or_default();
                    let (_, depth_mm) = depth.take().unwrap_or_default();
                    on_frame(Frame {
                        index: count,
                        time_ns: t,
                        rgb,
                        depth_mm,
                    })?;
                    count += 1;
                }
                Ok(())
            },
        )?;
        if !saw_color {
            return Err(ReadError::MissingTopic {
                path: path.into(),
                topic: topics::COLOR.name,
            }
            .into());
        }
        if !saw_depth {
            return Err(ReadError::MissingTopic {
                path: path.into(),
                topic: topics::DEPTH.name,
            }
            .into());
        }
        Ok(())
    }
}
