//! `softspin convert`: re-encodes recorded trials' frames (`raw`, `png`, `jpeg`) into another
//! folder. Every other message is copied byte for byte with its log and publish times, in file
//! order; each output is written through the recorder's trial writer (`NAME.mcap.partial`,
//! fsynced, renamed when complete), so an interrupted run leaves no half file under a
//! trial's name, and a run again skips the trials already converted.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use prost::Message;
use softspin_schemas::foxglove::RawImage;
use softspin_schemas::softspin::TrialMetadata;
use softspin_schemas::{timestamp_from_ns, topics};
use softspin_trial::image_encoding::{self, ImageFormat};
use softspin_trial::writer::{TrialWriter, WriteError};
use softspin_trial::{ReadError, Trial, TrialFile};

/// What became of one trial.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Converted {
    /// Written to this file.
    Written(PathBuf),
    /// This file was already there (an earlier run converted it).
    Skipped(PathBuf),
}

/// Why a trial could not be converted (the others go on).
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// The trial could not be read, or is damaged.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The trial is damaged: converting it would pass the damage on as an intact file.
    #[error(
        "{path} is damaged ({problems}); `softspin inspect` lists what is wrong, nothing was written"
    )]
    Damaged {
        /// The trial.
        path: PathBuf,
        /// Each problem found.
        problems: String,
    },
    /// Not a trial softspin recorded (a ROS 2 bag, or no final metadata).
    #[error("{path}: {problem}")]
    NotATrial {
        /// The file.
        path: PathBuf,
        /// What is missing.
        problem: String,
    },
    /// The output could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// A frame could not be encoded.
    #[error("{path}: {source}")]
    Encode {
        /// The trial.
        path: PathBuf,
        /// What the encoder said.
        #[source]
        source: image_encoding::EncodeError,
    },
}

/// Converts `src` into `out_dir` (same file name) with frames stored as `images`; a file
/// already at the destination is skipped.
pub fn convert_trial(
    src: &Path,
    out_dir: &Path,
    images: ImageFormat,
) -> Result<Converted, ConvertError> {
    let name = src.file_name().ok_or_else(|| ConvertError::NotATrial {
        path: src.into(),
        problem: "no file name".into(),
    })?;
    let dst = out_dir.join(name);
    if dst.exists() {
        return Ok(Converted::Skipped(dst));
    }
    let trial = Trial::open(src)?;
    if trial.is_ros2_bag() {
        return Err(ConvertError::NotATrial {
            path: src.into(),
            problem: "a ROS 2 bag, not a trial softspin recorded: score it as it is".into(),
        });
    }
    let size = (trial.calibration.width, trial.calibration.height);
    let mut file = TrialFile::from_reader(src, Cursor::new(trial.bytes()))?;
    let v = file.verify()?;
    if !v.is_intact() {
        return Err(ConvertError::Damaged {
            path: src.into(),
            problems: v
                .problems
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("; "),
        });
    }
    let Some((end_ns, last_meta)) = file.read_last::<TrialMetadata>(topics::METADATA)? else {
        return Err(ConvertError::NotATrial {
            path: src.into(),
            problem: format!("no {} message", topics::METADATA.name),
        });
    };
    let metadata_count = v
        .topics
        .iter()
        .find(|t| t.topic == topics::METADATA.name)
        .map_or(0, |t| t.message_count);
    let sim = v.topics.iter().any(|t| t.topic.starts_with("/sim/"));
    std::fs::create_dir_all(out_dir).map_err(|source| WriteError::Io {
        path: out_dir.into(),
        source,
    })?;
    let mut w = TrialWriter::create_with_images(&dst, sim, images)?;
    let mut seen_metadata = 0u64;
    let mut failure: Option<ConvertError> = None;
    let encode_err = |source| ConvertError::Encode {
        path: src.into(),
        source,
    };
    file.for_each_message(None, &mut |m| -> Result<(), ReadError> {
        if failure.is_some() {
            return Ok(());
        }
        let done: Result<(), ConvertError> = (|| {
            if m.topic == topics::COLOR.name {
                let rgb = softspin_trial::color_pixels(src, &m, size)?;
                match image_encoding::encode_color(images, &rgb, size.0, size.1)
                    .map_err(encode_err)?
                {
                    Some((format, data)) => w.write_encoded_color(m.log_time_ns, format, data)?,
                    None => w.write_payload(
                        m.topic,
                        m.log_time_ns,
                        m.publish_time_ns,
                        &raw(m.log_time_ns, size, "rgb8", 3, rgb),
                    )?,
                }
            } else if m.topic == topics::DEPTH.name {
                let mm = softspin_trial::depth_pixels(src, &m, size)?;
                if images.is_compressed() {
                    let png = image_encoding::depth_png(&mm, size.0, size.1).map_err(encode_err)?;
                    w.write_encoded_depth(m.log_time_ns, "png", png)?;
                } else {
                    let bytes = mm.iter().flat_map(|d| d.to_le_bytes()).collect();
                    w.write_payload(
                        m.topic,
                        m.log_time_ns,
                        m.publish_time_ns,
                        &raw(m.log_time_ns, size, "16UC1", 2, bytes),
                    )?;
                }
            } else if m.topic == topics::METADATA.name {
                seen_metadata += 1;
                // The last one is written by `finish`, with the file's metadata record.
                if seen_metadata < metadata_count {
                    w.write_payload(m.topic, m.log_time_ns, m.publish_time_ns, m.data)?;
                }
            } else {
                if m.topic == topics::SIM_OUTCOME.name {
                    // The end-of-trial messages in a chunk of their own, as the recorder does.
                    w.flush_chunk()?;
                }
                w.write_payload(m.topic, m.log_time_ns, m.publish_time_ns, m.data)?;
            }
            Ok(())
        })();
        if let Err(e) = done {
            failure = Some(e);
        }
        Ok(())
    })?;
    if let Some(e) = failure {
        // The partial output is left to be replaced by the next run.
        return Err(e);
    }
    if !sim {
        w.flush_chunk()?;
    }
    let written = w.finish(end_ns, &last_meta)?;
    Ok(Converted::Written(written))
}

/// A `foxglove.RawImage` of the recorder's layout (what a raw trial holds).
fn raw(time_ns: u64, (w, h): (u32, u32), encoding: &str, bpp: u32, data: Vec<u8>) -> Vec<u8> {
    RawImage {
        timestamp: Some(timestamp_from_ns(time_ns)),
        frame_id: softspin_trial::writer::CAMERA_FRAME.into(),
        width: w,
        height: h,
        encoding: encoding.into(),
        step: w * bpp,
        data,
    }
    .encode_to_vec()
}
