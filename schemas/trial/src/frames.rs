//! [`Trial`]: the scoring view of a trial file: calibration, metadata, and the colour and
//! depth frames paired by time, streamed one at a time, and the whole file verified as they
//! stream (chunk sizes and CRCs, the data section's CRC, the summary's counts, the trial's own
//! metadata). A damaged trial is an error unless it is opened to read what survived.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use prost::Message;
use softspin_schemas::camera::Intrinsics;
use softspin_schemas::foxglove::{CameraCalibration, CompressedImage};
use softspin_schemas::softspin::TrialMetadata;
use softspin_schemas::topics;

use crate::bag;
use crate::error::{Damage, ReadError};
use crate::file::read_indexed;
use crate::image_decode;
use crate::input::{BagTopics, InputTopics};
use crate::raw_image;
use crate::records::MAGIC;
use crate::scan;
use crate::summary::{self, Summary};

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

/// What to do with a damaged trial (cut, failing a CRC or a declared size, holding fewer
/// frames or messages than its metadata or summary say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DamagePolicy {
    /// A damaged trial is a [`ReadError::Damaged`].
    #[default]
    Refuse,
    /// Read what survived: the frames up to the first damaged record, with the damage
    /// reported beside them ([`FrameScan::damage`]).
    ReadWhatSurvived,
}

/// What [`Trial::for_each_frame`] read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameScan {
    /// Frames yielded.
    pub frames: u32,
    /// Where the trial is damaged (only with [`DamagePolicy::ReadWhatSurvived`]; with
    /// [`DamagePolicy::Refuse`] damage is an error).
    pub damage: Option<Damage>,
    /// Colour frames without a depth frame to pair with (a ROS 2 bag: none within half a
    /// frame; softspin's trials: none at the same time), not yielded.
    pub unpaired_color: u32,
    /// Depth frames without a colour frame to pair with, not yielded.
    pub unpaired_depth: u32,
    /// A ROS 2 bag's frame times count from this header stamp (nanoseconds since the
    /// epoch, the first paired colour frame's): what other topics' stamps are put on the
    /// frames' time base with. `None` for softspin's trials (times from the trial start).
    pub time_origin_ns: Option<i64>,
}

/// A trial file's bytes: a finished trial (`.mcap`) mapped read-only, anything else (a
/// `.partial` file, still growing while it is recorded) read into memory.
enum FileBytes {
    Read(Vec<u8>),
    Mapped(memmap2::Mmap),
}

impl std::ops::Deref for FileBytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            FileBytes::Read(v) => v,
            FileBytes::Mapped(m) => m,
        }
    }
}

impl FileBytes {
    #[allow(unsafe_code)]
    fn open(path: &Path) -> std::io::Result<FileBytes> {
        if path.extension().is_some_and(|e| e == "mcap") {
            let file = std::fs::File::open(path)?;
            if file.metadata()?.len() > 0 {
                // SAFETY: the map is only read, and softspin's writers never change a finished
                // `.mcap` in place (a trial is written as `.partial` and renamed; `convert`
                // writes a new file and renames it). Another program truncating the file while
                // it is scored would end this process with SIGBUS, as it would any reader that
                // maps files (ripgrep, polars).
                let map = unsafe { memmap2::Mmap::map(&file)? };
                let _ = map.advise(memmap2::Advice::Sequential);
                return Ok(FileBytes::Mapped(map));
            }
        }
        std::fs::read(path).map(FileBytes::Read)
    }
}

/// A trial opened for scoring: the whole file is held (its content hash keys the segment
/// cache), frames are decoded one at a time.
pub struct Trial {
    path: PathBuf,
    bytes: FileBytes,
    policy: DamagePolicy,
    summary: Option<Summary>,
    /// Damage found while opening (only when reading what survived).
    opened_damage: Option<Damage>,
    /// Camera intrinsics.
    pub calibration: Intrinsics,
    /// The last metadata message (the complete one in a finished trial).
    pub metadata: Option<TrialMetadata>,
    /// The file has a summary that passes its CRC (the recording finished).
    pub complete: bool,
    source: Source,
}

/// Where a trial's frames come from.
enum Source {
    /// softspin's own topics (protobuf).
    Softspin,
    /// A ROS 2 bag's topics.
    Bag(BagTopics),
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

/// Reads a `RawImage` in place and checks its encoding and size against the calibration.
fn decode_image<'a>(
    path: &Path,
    topic: &'static str,
    data: &'a [u8],
    encoding: &str,
    bytes_per_pixel: u32,
    (w, h): (u32, u32),
) -> Result<raw_image::RawImageView<'a>, ReadError> {
    let img = raw_image::parse(data).map_err(|source| ReadError::Decode {
        path: path.into(),
        topic,
        source,
    })?;
    let expected = u64::from(w) * u64::from(h) * u64::from(bytes_per_pixel);
    if img.encoding != encoding.as_bytes()
        || img.width != w
        || img.height != h
        || img.data.len() as u64 != expected
    {
        return Err(ReadError::Layout {
            path: path.into(),
            topic,
            problem: format!(
                "{}x{} {} with {} bytes, calibration says {w}x{h} {encoding}",
                img.width,
                img.height,
                String::from_utf8_lossy(img.encoding),
                img.data.len()
            ),
        });
    }
    Ok(img)
}

/// A softspin colour message's RGB pixels (`/camera/color/image_raw`): `foxglove.RawImage`
/// `rgb8`, or `foxglove.CompressedImage` `png`/`jpeg` (`softspin-record run --images`),
/// checked against the calibration's `size`.
pub fn color_pixels(
    path: &Path,
    m: &crate::file::RawMessage<'_>,
    size: (u32, u32),
) -> Result<Vec<u8>, ReadError> {
    let topic = topics::COLOR.name;
    if m.schema == topics::COMPRESSED_IMAGE_SCHEMA {
        let img: CompressedImage = decode(path, topic, m.data)?;
        return image_decode::compressed_rgb(&img.format, &img.data, size).map_err(|problem| {
            ReadError::Layout {
                path: path.into(),
                topic,
                problem,
            }
        });
    }
    Ok(decode_image(path, topic, m.data, "rgb8", 3, size)?
        .data
        .to_vec())
}

/// A softspin depth message in millimetres (`/camera/depth/image_raw`): `foxglove.RawImage`
/// `16UC1` (little-endian), or `foxglove.CompressedImage` `png` (16-bit greyscale), checked
/// against the calibration's `size`.
pub fn depth_pixels(
    path: &Path,
    m: &crate::file::RawMessage<'_>,
    size: (u32, u32),
) -> Result<Vec<u16>, ReadError> {
    let topic = topics::DEPTH.name;
    if m.schema == topics::COMPRESSED_IMAGE_SCHEMA {
        let img: CompressedImage = decode(path, topic, m.data)?;
        return image_decode::compressed_depth(&img.format, &img.data, size).map_err(|problem| {
            ReadError::Layout {
                path: path.into(),
                topic,
                problem,
            }
        });
    }
    let img = decode_image(path, topic, m.data, "16UC1", 2, size)?;
    // Written into a zeroed buffer rather than collected: LLVM turns this loop into vector
    // shuffles (the collect was 4% of scoring's time).
    let mut depth_mm = vec![0_u16; img.data.len() / 2];
    for (d, b) in depth_mm.iter_mut().zip(img.data.chunks_exact(2)) {
        *d = u16::from_le_bytes([b[0], b[1]]);
    }
    Ok(depth_mm)
}

/// The calibration (the first) and metadata (the last) messages of a trial.
#[derive(Default)]
struct Header {
    calibration: Option<Intrinsics>,
    metadata: Option<TrialMetadata>,
}

impl Header {
    fn take(&mut self, path: &Path, m: crate::file::RawMessage<'_>) -> Result<(), ReadError> {
        if m.topic == topics::CALIBRATION.name {
            if self.calibration.is_none() {
                self.calibration = Some(decode_calibration(path, m.data)?);
            }
        } else {
            self.metadata = Some(decode(path, topics::METADATA.name, m.data)?);
        }
        Ok(())
    }
}

/// Reads the messages on `wanted` for a trial's header: through the summary's index when it
/// has one, else (or, reading what survived, past a damaged chunk) linearly; returns the damage
/// a linear read found (refused unless reading what survived).
fn read_header(
    path: &Path,
    bytes: &[u8],
    summary: Option<&Summary>,
    wanted: &[&str],
    policy: DamagePolicy,
    take: &mut dyn FnMut(crate::file::RawMessage<'_>) -> Result<(), ReadError>,
) -> Result<Option<Damage>, ReadError> {
    let len = bytes.len() as u64;
    let indexed = summary.map(|s| {
        read_indexed(
            path,
            &mut Cursor::new(bytes),
            len,
            s,
            Some(wanted),
            &mut *take,
        )
    });
    match indexed {
        Some(Ok(())) => Ok(None),
        Some(Err(e)) if policy == DamagePolicy::Refuse || e.damage().is_none() => Err(e),
        // Without a summary, or reading what survived a damaged chunk: read linearly.
        _ => {
            let scanned = scan::scan(path, bytes, None, Some(wanted), false, take)?;
            match scanned.damage.into_iter().next() {
                Some(d) if policy == DamagePolicy::Refuse => Err(ReadError::Damaged {
                    path: path.into(),
                    damage: Box::new(d),
                }),
                d => Ok(d),
            }
        }
    }
}

impl Trial {
    /// Opens a trial, refusing a damaged one: checks it is MCAP and reads its calibration and
    /// metadata (through the summary's index when it has one).
    pub fn open(path: &Path) -> Result<Trial, ReadError> {
        Self::open_with(path, DamagePolicy::Refuse)
    }

    /// Opens a trial with `policy` for damage (a ROS 2 bag's topics by realsense-ros's names).
    pub fn open_with(path: &Path, policy: DamagePolicy) -> Result<Trial, ReadError> {
        Self::open_input(path, policy, &InputTopics::default())
    }

    /// Opens a softspin trial, or a ROS 2 bag (rosbag2, MCAP storage, CDR messages: any
    /// channel with the `cdr` message encoding) with its topics chosen by `input`, with
    /// `policy` for damage.
    pub fn open_input(
        path: &Path,
        policy: DamagePolicy,
        input: &InputTopics,
    ) -> Result<Trial, ReadError> {
        let bytes = FileBytes::open(path).map_err(|source| ReadError::Io {
            path: path.into(),
            source,
        })?;
        if !bytes.starts_with(MAGIC) {
            return Err(ReadError::NotMcap { path: path.into() });
        }
        let len = bytes.len() as u64;
        let summary = summary::read_summary(&mut Cursor::new(&bytes[..]), len)
            .map_err(|source| ReadError::Io {
                path: path.into(),
                source,
            })?
            .ok();
        let wanted = [topics::CALIBRATION.name, topics::METADATA.name];
        let mut header = Header::default();
        // Without a summary the header is read by the same linear pass that finds the
        // channels (a file whose channels are CDR is a ROS 2 bag, and its header is not
        // softspin's: a decoding error is kept until the format is known).
        let mut header_error: Option<ReadError> = None;
        let (channels, linear_damage) = match &summary {
            Some(s) => (s.channels.clone(), None),
            None => {
                let scanned = scan::scan(path, &bytes, None, Some(&wanted), false, &mut |m| {
                    if header_error.is_none()
                        && let Err(e) = header.take(path, m)
                    {
                        header_error = Some(e);
                    }
                    Ok::<(), ReadError>(())
                })?;
                (scanned.channels, Some(scanned.damage.into_iter().next()))
            }
        };
        if bag::is_ros2(&channels) {
            let opened = bag::open(path, &bytes, summary.as_ref(), &channels, input, policy)?;
            return Ok(Trial {
                path: path.into(),
                complete: summary.is_some(),
                bytes,
                policy,
                summary,
                opened_damage: opened.damage,
                calibration: opened.calibration,
                metadata: None,
                source: Source::Bag(opened.topics),
            });
        }
        if let Some(e) = header_error {
            return Err(e);
        }
        let opened_damage = match linear_damage {
            Some(Some(d)) if policy == DamagePolicy::Refuse => {
                return Err(ReadError::Damaged {
                    path: path.into(),
                    damage: Box::new(d),
                });
            }
            Some(d) => d,
            None => read_header(path, &bytes, summary.as_ref(), &wanted, policy, &mut |m| {
                header.take(path, m)
            })?,
        };
        let Header {
            calibration,
            metadata,
        } = header;
        let Some(calibration) = calibration else {
            // A damaged header is its damage, not a missing topic to record again.
            return Err(match opened_damage {
                Some(damage) => ReadError::Damaged {
                    path: path.into(),
                    damage: Box::new(damage),
                },
                None => ReadError::MissingTopic {
                    path: path.into(),
                    topic: topics::CALIBRATION.name,
                },
            });
        };
        Ok(Trial {
            path: path.into(),
            bytes,
            policy,
            complete: summary.is_some(),
            summary,
            opened_damage,
            calibration,
            metadata,
            source: Source::Softspin,
        })
    }

    /// The file is a ROS 2 bag (CDR messages), not a trial softspin recorded.
    pub fn is_ros2_bag(&self) -> bool {
        matches!(self.source, Source::Bag(_))
    }

    /// The file's bytes (for its content hash).
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Drops the pages of a mapped file that were read from this process's memory (they stay
    /// in the page cache and are read again if touched): a reader that goes through the file
    /// once, beside other work, then holds a few chunks of it rather than all of it.
    pub fn release_read_pages(&self) {
        if let FileBytes::Mapped(map) = &self.bytes {
            // SAFETY: the map is private, read-only and of a file that is never changed in
            // place (see `FileBytes::open`): dropped pages read back with the same bytes, so
            // slices borrowed from the map stay valid. Failure only keeps the pages.
            #[allow(unsafe_code)]
            let _ = unsafe { map.unchecked_advise(memmap2::UncheckedAdvice::DontNeed) };
        }
    }

    /// The colour camera's rolling-shutter readout its metadata gives, milliseconds (0: a
    /// global shutter, a camera that does not say, or a trial recorded before it was kept).
    pub fn color_readout_ms(&self) -> f64 {
        self.metadata.as_ref().map_or(0.0, |m| m.color_readout_ms)
    }

    /// The trial file's path.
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
    /// memory at a time, while checking the whole file: every chunk's size and CRC, the data
    /// section's CRC, the summary's message and chunk counts, and the last metadata (the
    /// recording completed, with as many frames as were yielded). Damage is then a
    /// [`ReadError::Damaged`] (frames already handed on are to be dropped), or, reading what
    /// survived, ends the stream at the first damaged record and is reported in the
    /// [`FrameScan`]. `on_frame` may stop the stream with its own error.
    pub fn for_each_frame<E: From<ReadError>>(
        &self,
        on_frame: &mut dyn FnMut(Frame) -> Result<(), E>,
    ) -> Result<FrameScan, E> {
        if let Source::Bag(bag_topics) = &self.source {
            return bag::for_each_frame(
                &bag::Opened {
                    path: &self.path,
                    bytes: &self.bytes,
                    summary: self.summary.as_ref(),
                    policy: self.policy,
                    opened_damage: self.opened_damage.as_ref(),
                    calibration: &self.calibration,
                    topics: bag_topics,
                },
                on_frame,
            );
        }
        let path = self.path.as_path();
        let size = (self.calibration.width, self.calibration.height);
        let mut count = 0_u32;
        let mut color: Option<(u64, Vec<u8>)> = None;
        let mut depth: Option<(u64, Vec<u16>)> = None;
        let mut color_messages = 0_u32;
        let mut depth_messages = 0_u32;
        let mut metadata: Option<TrialMetadata> = None;
        let wanted = [
            topics::COLOR.name,
            topics::DEPTH.name,
            topics::METADATA.name,
        ];
        let known = self.summary.as_ref().map(|s| &s.channels);
        let scanned = scan::scan(
            path,
            &self.bytes,
            known,
            Some(&wanted),
            false,
            &mut |m| -> Result<(), E> {
                if m.topic == topics::METADATA.name {
                    metadata = Some(decode(path, topics::METADATA.name, m.data)?);
                    return Ok(());
                }
                if m.topic == topics::COLOR.name {
                    color_messages += 1;
                    color = Some((m.log_time_ns, color_pixels(path, &m, size)?));
                } else {
                    depth_messages += 1;
                    depth = Some((m.log_time_ns, depth_pixels(path, &m, size)?));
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
        // The first damage: a damaged record, then counts the summary and metadata disagree
        // with (checked only when the data section read cleanly).
        let mut damage = self
            .opened_damage
            .clone()
            .or_else(|| scanned.damage.first().cloned());
        if damage.is_none()
            && let Some(s) = &self.summary
        {
            damage = scan::against_summary(&scanned, s).into_iter().next();
        }
        let missing = |topic| -> Result<FrameScan, E> {
            Err(ReadError::MissingTopic {
                path: path.into(),
                topic,
            }
            .into())
        };
        let (saw_color, saw_depth) = (color_messages > 0, depth_messages > 0);
        match (&damage, saw_color, saw_depth) {
            // Intact but without images: a recording problem, not damage.
            (None, false, _) => return missing(topics::COLOR.name),
            (None, _, false) => return missing(topics::DEPTH.name),
            _ => {}
        }
        if damage.is_none()
            && let Some(meta) = &metadata
        {
            damage = scan::against_metadata(meta, u64::from(count));
        }
        match damage {
            Some(damage) if self.policy == DamagePolicy::Refuse || count == 0 => {
                Err(ReadError::Damaged {
                    path: path.into(),
                    damage: Box::new(damage),
                }
                .into())
            }
            damage => Ok(FrameScan {
                time_origin_ns: None,
                frames: count,
                damage,
                unpaired_color: color_messages - count,
                unpaired_depth: depth_messages - count,
            }),
        }
    }
}
