//! One trial's MCAP file: protobuf channels, zstd chunks with a full index and summary,
//! flushed at least every 0.5 s of recorded time, written to `NAME.mcap.partial` and renamed
//! to `NAME.mcap` only once complete.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use prost::Message;
use softspin_schemas::foxglove::{
    CameraCalibration, CompressedImage, FrameTransform, Quaternion, RawImage, Vector3,
};
use softspin_schemas::softspin::TrialMetadata;
use softspin_schemas::topics::{self, Topic};
use softspin_schemas::{DESCRIPTOR_SET, timestamp_from_ns};

use crate::image_encoding::{self, EncodeError, ImageFormat};
use softspin_schemas::atomic_file::sync_dir;
use softspin_schemas::camera::{Intrinsics, RgbdFrame, Transform};

/// Longest stretch of recorded time between two flushes of the file, nanoseconds.
pub const FLUSH_INTERVAL_NS: u64 = 500_000_000;

/// Optical frame of the aligned colour and depth images.
pub const CAMERA_FRAME: &str = "camera_color_optical_frame";

/// Why writing a trial failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The finished trial already exists; it is never overwritten.
    #[error("{path} already exists; refusing to overwrite a recorded trial")]
    Exists {
        /// Existing file.
        path: PathBuf,
    },
    /// Another live process is writing this trial's partial file.
    #[error("{path} is being written by another live process; refusing to write it too")]
    InUse {
        /// The partial file.
        path: PathBuf,
    },
    /// A file-system operation failed (unwritable folder, disk full...).
    #[error("cannot write {path}: {source}")]
    Io {
        /// File being written.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// A frame could not be encoded (`--images png|jpeg`).
    #[error("cannot write {path}: {source}")]
    Encode {
        /// File being written.
        path: PathBuf,
        /// What the encoder said.
        #[source]
        source: EncodeError,
    },
    /// The MCAP writer failed.
    #[error("cannot write MCAP {path}: {source}")]
    Mcap {
        /// File being written.
        path: PathBuf,
        /// Underlying error.
        source: mcap::McapError,
    },
}

/// The `.partial` path a trial is written to before it is complete.
pub fn partial_path(final_path: &Path) -> PathBuf {
    let mut s = final_path.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// Writes one trial.
pub struct TrialWriter {
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    sequences: BTreeMap<u16, u32>,
    final_path: PathBuf,
    partial_path: PathBuf,
    last_flush_ns: u64,
    buf: Vec<u8>,
    images: ImageFormat,
}

impl TrialWriter {
    /// Creates `final_path.partial` (replacing a stale partial from a killed run) with every
    /// topic's schema and channel. Fails if `final_path` exists.
    pub fn create(final_path: &Path, sim_topics: bool) -> Result<TrialWriter, WriteError> {
        Self::create_with_threads(final_path, sim_topics, 0, ImageFormat::Raw)
    }

    /// Like [`TrialWriter::create`], storing frames as `images` says.
    pub fn create_with_images(
        final_path: &Path,
        sim_topics: bool,
        images: ImageFormat,
    ) -> Result<TrialWriter, WriteError> {
        Self::create_with_threads(final_path, sim_topics, 0, images)
    }

    /// Like [`TrialWriter::create`] with all topics and compression on the calling thread only
    /// (for the one-core write benchmark).
    pub fn create_single_threaded(final_path: &Path) -> Result<TrialWriter, WriteError> {
        Self::create_with_threads(final_path, true, 1, ImageFormat::Raw)
    }

    /// [`TrialWriter::create_single_threaded`] storing frames as `images` says.
    pub fn create_single_threaded_with_images(
        final_path: &Path,
        images: ImageFormat,
    ) -> Result<TrialWriter, WriteError> {
        Self::create_with_threads(final_path, true, 1, images)
    }

    /// `compression_threads = 0` uses zstd's own worker threads (one per physical core).
    fn create_with_threads(
        final_path: &Path,
        sim_topics: bool,
        compression_threads: u32,
        images: ImageFormat,
    ) -> Result<TrialWriter, WriteError> {
        if final_path.exists() {
            return Err(WriteError::Exists {
                path: final_path.to_owned(),
            });
        }
        let partial = partial_path(final_path);
        let io = |source| WriteError::Io {
            path: partial.clone(),
            source,
        };
        // One writer per trial file: the partial file is locked while it is written (released
        // when it is closed, or when the process ends however it ends), and one that another
        // live process holds is neither truncated nor written.
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&partial)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(WriteError::InUse { path: partial });
            }
            Err(std::fs::TryLockError::Error(source)) => return Err(io(source)),
        }
        file.set_len(0).map_err(io)?;
        let mcap_err = |source| WriteError::Mcap {
            path: partial.clone(),
            source,
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(if compression_threads == 0 {
                std::thread::available_parallelism()
                    .map(|n| n.get() as u32)
                    .unwrap_or(1)
            } else {
                compression_threads.saturating_sub(1)
            })
            .chunk_size(Some(4 * 1024 * 1024))
            .profile("")
            .library(format!("softspin-recorder {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mcap_err)?;
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels = BTreeMap::new();
        for topic in topics::ALL {
            if topic.name.starts_with("/sim/") && !sim_topics {
                continue;
            }
            let schema = if images.is_compressed()
                && (topic.name == topics::COLOR.name || topic.name == topics::DEPTH.name)
            {
                topics::COMPRESSED_IMAGE_SCHEMA
            } else {
                topic.schema
            };
            let schema_id = match schemas.get(schema) {
                Some(id) => *id,
                None => {
                    let id = writer
                        .add_schema(schema, "protobuf", DESCRIPTOR_SET)
                        .map_err(mcap_err)?;
                    schemas.insert(schema, id);
                    id
                }
            };
            let id = writer
                .add_channel(schema_id, topic.name, "protobuf", &BTreeMap::new())
                .map_err(mcap_err)?;
            channels.insert(topic.name, id);
        }
        Ok(TrialWriter {
            writer,
            channels,
            sequences: BTreeMap::new(),
            final_path: final_path.to_owned(),
            partial_path: partial,
            last_flush_ns: 0,
            buf: Vec::with_capacity(1 << 20),
            images,
        })
    }

    fn mcap_err(&self, source: mcap::McapError) -> WriteError {
        WriteError::Mcap {
            path: self.partial_path.clone(),
            source,
        }
    }

    /// Writes one protobuf message on `topic`, stamped `time_ns` (log and publish time).
    pub fn write<M: Message>(
        &mut self,
        topic: Topic,
        time_ns: u64,
        message: &M,
    ) -> Result<(), WriteError> {
        let Some(&channel_id) = self.channels.get(topic.name) else {
            return Ok(()); // e.g. ground truth on a real rig: not recorded
        };
        self.buf.clear();
        // Encoding into a Vec cannot fail: it grows as needed.
        let _ = message.encode(&mut self.buf);
        let seq = self.sequences.entry(channel_id).or_insert(0);
        *seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: time_ns,
            publish_time: time_ns,
        };
        let result = self.writer.write_to_known_channel(&header, &self.buf);
        result.map_err(|e| self.mcap_err(e))?;
        self.maybe_flush(time_ns)
    }

    /// Writes a message's payload as it is (already serialized) on the channel of `topic`,
    /// with its log and publish times (`softspin convert` keeps every message it does not
    /// re-encode byte for byte); a topic this trial has no channel for is refused.
    pub fn write_payload(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let Some(&channel_id) = self.channels.get(topic) else {
            return Err(WriteError::Io {
                path: self.partial_path.clone(),
                source: std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    format!("{topic} is not a topic of a softspin trial"),
                ),
            });
        };
        let seq = self.sequences.entry(channel_id).or_insert(0);
        *seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        let result = self.writer.write_to_known_channel(&header, data);
        result.map_err(|e| self.mcap_err(e))?;
        self.maybe_flush(log_time_ns)
    }

    /// Ends the current chunk and hands everything to the OS when 0.5 s of recorded time have
    /// passed since the last flush, so a crash loses at most that much.
    /// Ends the current chunk now, so the messages that follow start a new one. The recorder
    /// does this before the end-of-trial messages (`/sim/outcome`, the final metadata), so a
    /// reader finds them by index in a chunk of a few kilobytes instead of decompressing
    /// megabytes of images.
    pub fn flush_chunk(&mut self) -> Result<(), WriteError> {
        let result = self.writer.flush();
        result.map_err(|e| self.mcap_err(e))
    }

    fn maybe_flush(&mut self, time_ns: u64) -> Result<(), WriteError> {
        if time_ns >= self.last_flush_ns + FLUSH_INTERVAL_NS {
            self.last_flush_ns = time_ns;
            let result = self.writer.flush();
            result.map_err(|e| self.mcap_err(e))?;
        }
        Ok(())
    }

    /// How this trial stores its frames.
    pub fn images(&self) -> ImageFormat {
        self.images
    }

    fn encode_err(&self, source: EncodeError) -> WriteError {
        WriteError::Encode {
            path: self.partial_path.clone(),
            source,
        }
    }

    /// Writes the colour and depth images of one frame (raw, or encoded as the writer's
    /// [`ImageFormat`] says).
    pub fn write_frame(&mut self, frame: RgbdFrame, k: &Intrinsics) -> Result<(), WriteError> {
        if self.images.is_compressed() {
            return self.write_compressed_frame(&frame, k);
        }
        let t = frame.time_ns;
        let depth_bytes: Vec<u8> = frame
            .depth_mm
            .iter()
            .flat_map(|d| d.to_le_bytes())
            .collect();
        let color = RawImage {
            timestamp: Some(timestamp_from_ns(t)),
            frame_id: CAMERA_FRAME.into(),
            width: k.width,
            height: k.height,
            encoding: "rgb8".into(),
            step: k.width * 3,
            data: frame.rgb,
        };
        self.write(topics::COLOR, t, &color)?;
        let depth = RawImage {
            timestamp: Some(timestamp_from_ns(t)),
            frame_id: CAMERA_FRAME.into(),
            width: k.width,
            height: k.height,
            encoding: "16UC1".into(),
            step: k.width * 2,
            data: depth_bytes,
        };
        self.write(topics::DEPTH, t, &depth)
    }

    /// A frame as `foxglove.CompressedImage`: colour `png` or `jpeg`, depth `png`.
    fn write_compressed_frame(
        &mut self,
        frame: &RgbdFrame,
        k: &Intrinsics,
    ) -> Result<(), WriteError> {
        let t = frame.time_ns;
        let color = image_encoding::encode_color(self.images, &frame.rgb, k.width, k.height)
            .map_err(|e| self.encode_err(e))?;
        let depth = image_encoding::depth_png(&frame.depth_mm, k.width, k.height)
            .map_err(|e| self.encode_err(e))?;
        if let Some((format, data)) = color {
            self.write_encoded_color(t, format, data)?;
        }
        self.write_encoded_depth(t, "png", depth)
    }

    /// Writes an already encoded colour frame (`format` `png` or `jpeg`) stamped `time_ns`,
    /// for a trial of compressed frames (`softspin convert`).
    pub fn write_encoded_color(
        &mut self,
        time_ns: u64,
        format: &str,
        data: Vec<u8>,
    ) -> Result<(), WriteError> {
        self.write_compressed(topics::COLOR, time_ns, format, data)
    }

    /// Writes an already encoded depth frame (`png`, 16-bit millimetres) stamped `time_ns`.
    pub fn write_encoded_depth(
        &mut self,
        time_ns: u64,
        format: &str,
        data: Vec<u8>,
    ) -> Result<(), WriteError> {
        self.write_compressed(topics::DEPTH, time_ns, format, data)
    }

    /// One `foxglove.CompressedImage` in the camera frame on `topic`.
    fn write_compressed(
        &mut self,
        topic: Topic,
        time_ns: u64,
        format: &str,
        data: Vec<u8>,
    ) -> Result<(), WriteError> {
        let msg = CompressedImage {
            timestamp: Some(timestamp_from_ns(time_ns)),
            frame_id: CAMERA_FRAME.into(),
            data,
            format: format.into(),
        };
        self.write(topic, time_ns, &msg)
    }

    /// Writes the camera calibration (pinhole, no distortion).
    pub fn write_calibration(&mut self, time_ns: u64, k: &Intrinsics) -> Result<(), WriteError> {
        let msg = CameraCalibration {
            timestamp: Some(timestamp_from_ns(time_ns)),
            frame_id: CAMERA_FRAME.into(),
            width: k.width,
            height: k.height,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![
                k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        };
        self.write(topics::CALIBRATION, time_ns, &msg)
    }

    /// Writes a `parent_from_child` transform on `/tf`.
    pub fn write_transform(
        &mut self,
        time_ns: u64,
        parent: &str,
        child: &str,
        t: &Transform,
    ) -> Result<(), WriteError> {
        let msg = FrameTransform {
            timestamp: Some(timestamp_from_ns(time_ns)),
            parent_frame_id: parent.into(),
            child_frame_id: child.into(),
            translation: Some(vector3(t.translation_m)),
            rotation: Some(quaternion(t.rotation_xyzw)),
        };
        self.write(topics::TF, time_ns, &msg)
    }

    /// Writes the complete metadata message and MCAP metadata record, finishes the summary,
    /// fsyncs, and renames the partial file into place.
    pub fn finish(self, time_ns: u64, metadata: &TrialMetadata) -> Result<PathBuf, WriteError> {
        let map = metadata_map(metadata);
        let (partial, final_path) = self.close(time_ns, metadata, map)?;
        if final_path.exists() {
            return Err(WriteError::Exists { path: final_path });
        }
        std::fs::rename(&partial, &final_path).map_err(|source| WriteError::Io {
            path: partial.clone(),
            source,
        })?;
        if let Some(dir) = final_path.parent() {
            sync_dir(dir);
        }
        Ok(final_path)
    }

    /// Closes an unfinished trial (a rig fault stopped it): writes `metadata` (its `complete`
    /// false, its `fault` the reason) as the last message and in the MCAP metadata record,
    /// finishes the summary so the file reads by index, fsyncs, and leaves the file at its
    /// `.partial` path, which it returns.
    pub fn abandon(self, time_ns: u64, metadata: &TrialMetadata) -> Result<PathBuf, WriteError> {
        let mut map = metadata_map(metadata);
        map.insert("complete".into(), metadata.complete.to_string());
        map.insert("fault".into(), metadata.fault.clone());
        let (partial, _) = self.close(time_ns, metadata, map)?;
        if let Some(dir) = partial.parent() {
            sync_dir(dir);
        }
        Ok(partial)
    }

    /// Writes the last metadata message and the metadata record, finishes the MCAP and
    /// fsyncs the file; returns the partial and final paths.
    fn close(
        mut self,
        time_ns: u64,
        metadata: &TrialMetadata,
        map: BTreeMap<String, String>,
    ) -> Result<(PathBuf, PathBuf), WriteError> {
        self.write(topics::METADATA, time_ns, metadata)?;
        let record = mcap::records::Metadata {
            name: "softspin.trial".into(),
            metadata: map,
        };
        let r = self.writer.write_metadata(&record);
        r.map_err(|e| self.mcap_err(e))?;
        let r = self.writer.finish();
        r.map_err(|e| self.mcap_err(e))?;
        let partial = self.partial_path.clone();
        let io = |source| WriteError::Io {
            path: partial.clone(),
            source,
        };
        let file = self
            .writer
            .into_inner()
            .into_inner()
            .map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        drop(file);
        Ok((self.partial_path, self.final_path))
    }
}

/// The metadata as a flat string map (the MCAP metadata record, readable without protobuf).
pub fn metadata_map(m: &TrialMetadata) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    map.insert("trial_id".into(), m.trial_id.clone());
    map.insert("object".into(), m.object.clone());
    map.insert("campaign".into(), m.campaign.clone());
    map.insert("generation".into(), m.generation.to_string());
    map.insert("candidate_id".into(), m.candidate_id.clone());
    map.insert("seed".into(), m.seed.to_string());
    map.insert("rig".into(), m.rig.clone());
    map.insert("software_version".into(), m.software_version.clone());
    map.insert("frame_count".into(), m.frame_count.to_string());
    map.insert("dropped_frames".into(), m.dropped_frames.to_string());
    map.insert("fps".into(), m.fps.to_string());
    if m.warmup_frames_dropped > 0 {
        map.insert(
            "warmup_frames_dropped".into(),
            m.warmup_frames_dropped.to_string(),
        );
    }
    if let Some(a) = &m.action {
        let s: Vec<String> = a.servo_deltas_deg.iter().map(|v| v.to_string()).collect();
        map.insert("servo_deltas_deg".into(), s.join(","));
        map.insert("catch_delay_secs".into(), a.catch_delay_secs.to_string());
        map.insert("grasp_offset_mm".into(), a.grasp_offset_mm.to_string());
    }
    map
}

/// A schema vector from an array.
pub fn vector3(v: [f64; 3]) -> Vector3 {
    Vector3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

/// A schema quaternion from `[x, y, z, w]`.
pub fn quaternion(q: [f64; 4]) -> Quaternion {
    Quaternion {
        x: q[0],
        y: q[1],
        z: q[2],
        w: q[3],
    }
}
