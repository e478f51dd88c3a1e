//! [`TrialFile`]: a trial file opened through its summary, so one topic is read by reading
//! only the chunks that hold it (the chunk indexes say which), each chunk checked against its
//! declared size and CRC and the messages read against the summary's counts; a file without a
//! summary it can trust is read linearly, up to its first damaged record.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use prost::Message;
use softspin_schemas::softspin::TrialMetadata;
use softspin_schemas::topics::{self, Topic};

use crate::error::{Damage, ReadError};
use crate::records::{self, MAGIC, op};
use crate::scan::{self, ChunkCheck, FramePairs};
use crate::summary::{self, Summary};

/// One message as stored: its channel's topic, schema name and encoding, and its payload.
#[derive(Debug, Clone, Copy)]
pub struct RawMessage<'a> {
    /// Channel topic.
    pub topic: &'a str,
    /// Schema name (`foxglove.RawImage`), empty when the channel has none.
    pub schema: &'a str,
    /// Message encoding (`protobuf`).
    pub message_encoding: &'a str,
    /// Per-channel sequence number.
    pub sequence: u32,
    /// Log time, nanoseconds.
    pub log_time_ns: u64,
    /// Publish time, nanoseconds.
    pub publish_time_ns: u64,
    /// Serialized payload.
    pub data: &'a [u8],
}

/// A channel in the file's summary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Channel topic.
    pub topic: String,
    /// Schema name.
    pub schema: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Messages on it (from the summary's statistics; 0 when absent).
    pub message_count: u64,
}

/// What a verified read of a whole trial file found ([`TrialFile::verify`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Verification {
    /// Every chunk of the data section, in file order, with why it fails if it does.
    pub chunks: Vec<ChunkCheck>,
    /// Every problem found, in file order: cuts, chunks that fail their CRC or size, the data
    /// section's CRC, counts that are not the summary's or the metadata's.
    pub problems: Vec<Damage>,
    /// The data section is all there (its data end record was reached).
    pub data_section_complete: bool,
    /// Why the file has no summary that can be trusted (`None`: it has one).
    pub summary_problem: Option<Damage>,
    /// Topics and message counts as read (not as the summary says), sorted by topic.
    pub topics: Vec<TopicInfo>,
    /// First and last message log times as read, nanoseconds.
    pub time_range_ns: Option<(u64, u64)>,
    /// The last `/trial/metadata` message read.
    pub metadata: Option<TrialMetadata>,
}

impl Verification {
    /// Nothing is wrong with the data section, the summary's counts or the metadata's.
    pub fn is_intact(&self) -> bool {
        self.problems.is_empty()
    }
}

/// A trial file opened for reading, over any seekable source (a file, or a wrapper that
/// counts what is read).
pub struct TrialFile<R = BufReader<File>> {
    path: PathBuf,
    reader: R,
    len_bytes: u64,
    summary: Result<Summary, Damage>,
    truncation: Option<Damage>,
}

impl TrialFile<BufReader<File>> {
    /// Opens `path`: checks the MCAP magic and reads the summary from the end of the file
    /// (none for a cut file).
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let file = File::open(path).map_err(|source| ReadError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_reader(path, BufReader::with_capacity(64 * 1024, file))
    }
}

impl<R: Read + Seek> TrialFile<R> {
    /// Opens a trial from `reader`; `path` names it in errors.
    pub fn from_reader(path: &Path, mut reader: R) -> Result<Self, ReadError> {
        let io = |source| ReadError::Io {
            path: path.into(),
            source,
        };
        let len_bytes = reader.seek(SeekFrom::End(0)).map_err(io)?;
        reader.seek(SeekFrom::Start(0)).map_err(io)?;
        let mut magic = [0u8; 8];
        if len_bytes < magic.len() as u64 {
            return Err(ReadError::NotMcap { path: path.into() });
        }
        reader.read_exact(&mut magic).map_err(io)?;
        if magic != *MAGIC {
            return Err(ReadError::NotMcap { path: path.into() });
        }
        // A file without a footer and a summary that passes its CRC (cut while recording, or
        // damaged at its end) is read linearly.
        let summary = summary::read_summary(&mut reader, len_bytes).map_err(io)?;
        Ok(TrialFile {
            path: path.into(),
            reader,
            len_bytes,
            summary,
            truncation: None,
        })
    }

    /// The trial's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Size of the file, bytes.
    pub fn len_bytes(&self) -> u64 {
        self.len_bytes
    }

    /// The file has a summary that passes its CRC: its recording finished and it can be read
    /// by index.
    pub fn has_summary(&self) -> bool {
        self.summary.is_ok()
    }

    /// Why the file has no summary that can be trusted (`None` when it has one).
    pub fn summary_problem(&self) -> Option<&Damage> {
        self.summary.as_ref().err()
    }

    /// First and last message log times from the summary's statistics, nanoseconds.
    pub fn time_range_ns(&self) -> Option<(u64, u64)> {
        let stats = self.summary.as_ref().ok()?.stats.as_ref()?;
        Some((stats.message_start_time, stats.message_end_time))
    }

    /// Where and why the last linear read of a file without a summary stopped before the
    /// file's data end record (the cut or damaged record), `None` when it read it all.
    pub fn truncation(&self) -> Option<&Damage> {
        self.truncation.as_ref()
    }

    /// Channels listed in the summary, by topic (`None` for a file without one).
    pub fn topics(&self) -> Option<Vec<TopicInfo>> {
        let summary = self.summary.as_ref().ok()?;
        let counts = summary.stats.as_ref().map(|s| &s.channel_message_counts);
        let mut out: Vec<TopicInfo> = summary
            .channels
            .iter()
            .map(|(id, c)| TopicInfo {
                topic: c.topic.clone(),
                schema: c.schema.clone(),
                message_encoding: c.message_encoding.clone(),
                message_count: counts.and_then(|m| m.get(id).copied()).unwrap_or(0),
            })
            .collect();
        out.sort_by(|a, b| a.topic.cmp(&b.topic));
        Some(out)
    }

    /// Calls `on_message` for every message on `topics` (every topic when `None`), in file
    /// order. With a summary only the chunks holding those topics are read, each checked
    /// against its declared size and CRC, and the messages read against the summary's
    /// counts: a chunk that fails is a [`ReadError::Damaged`]. Without one the file is read
    /// linearly and reading stops at the first damaged record (what was flushed before a cut
    /// is still read; [`TrialFile::truncation`] says where it stopped).
    pub fn for_each_message<E: From<ReadError>>(
        &mut self,
        topics: Option<&[&str]>,
        on_message: &mut dyn FnMut(RawMessage<'_>) -> Result<(), E>,
    ) -> Result<(), E> {
        match &self.summary {
            Ok(summary) => read_indexed(
                &self.path,
                &mut self.reader,
                self.len_bytes,
                summary,
                topics,
                on_message,
            ),
            Err(_) => {
                let bytes = self.read_all_bytes()?;
                let scanned = scan::scan(&self.path, &bytes, None, topics, false, on_message)?;
                self.truncation = scanned.damage.into_iter().next();
                Ok(())
            }
        }
    }

    fn read_all_bytes(&mut self) -> Result<Vec<u8>, ReadError> {
        let io = |source| ReadError::Io {
            path: self.path.clone(),
            source,
        };
        self.reader.seek(SeekFrom::Start(0)).map_err(io)?;
        let mut bytes = Vec::new();
        self.reader.read_to_end(&mut bytes).map_err(io)?;
        Ok(bytes)
    }

    /// Reads the whole file and checks all of it: every chunk (listing each one that fails
    /// its CRC or declared size, and reading on past it), the data section's CRC, the
    /// summary's message and chunk counts, and the trial's last metadata (it completed, with
    /// as many colour and depth frames as the file holds).
    pub fn verify(&mut self) -> Result<Verification, ReadError> {
        let bytes = self.read_all_bytes()?;
        let known = self.summary.as_ref().ok().map(|s| &s.channels);
        let mut pairs = FramePairs::default();
        let mut metadata: Option<TrialMetadata> = None;
        let mut metadata_error = None;
        let scanned = scan::scan(&self.path, &bytes, known, None, true, &mut |m| {
            if m.topic == topics::COLOR.name {
                pairs.color(m.log_time_ns);
            } else if m.topic == topics::DEPTH.name {
                pairs.depth(m.log_time_ns);
            } else if m.topic == topics::METADATA.name {
                match TrialMetadata::decode(m.data) {
                    Ok(meta) => metadata = Some(meta),
                    Err(e) => metadata_error = Some(e.to_string()),
                }
            }
            Ok::<(), ReadError>(())
        })?;
        let mut problems = scanned.damage.clone();
        if let Ok(summary) = &self.summary {
            problems.extend(scan::against_summary(&scanned, summary));
        }
        if let Some(e) = metadata_error {
            problems.push(Damage::of(
                topics::METADATA.name,
                format!("does not decode: {e}"),
            ));
        }
        // A cut data section is its cut: the metadata read before it is the first one.
        if scanned.data_end.is_some()
            && let Some(meta) = &metadata
            && let Some(d) = scan::against_metadata(meta, pairs.frames)
        {
            problems.push(d);
        }
        let mut topics: Vec<TopicInfo> = scanned
            .channels
            .iter()
            .filter_map(|(id, c)| {
                let n = scanned.counts.get(id).copied()?;
                Some(TopicInfo {
                    topic: c.topic.clone(),
                    schema: c.schema.clone(),
                    message_encoding: c.message_encoding.clone(),
                    message_count: n,
                })
            })
            .collect();
        topics.sort_by(|a, b| a.topic.cmp(&b.topic));
        Ok(Verification {
            chunks: scanned.chunks,
            problems,
            data_section_complete: scanned.data_end.is_some(),
            summary_problem: self.summary.as_ref().err().cloned(),
            topics,
            time_range_ns: scanned.time_range,
            metadata,
        })
    }

    /// The last message on `topic` decoded as `M`, with its log time; `None` when the topic
    /// has no messages.
    pub fn read_last<M: Message + Default>(
        &mut self,
        topic: Topic,
    ) -> Result<Option<(u64, M)>, ReadError> {
        let mut last: Option<(u64, Vec<u8>)> = None;
        self.for_each_message(Some(&[topic.name]), &mut |m| {
            last = Some((m.log_time_ns, m.data.to_vec()));
            Ok::<(), ReadError>(())
        })?;
        last.map(|(t, data)| {
            M::decode(data.as_slice())
                .map(|m| (t, m))
                .map_err(|source| ReadError::Decode {
                    path: self.path.clone(),
                    topic: topic.name,
                    source,
                })
        })
        .transpose()
    }

    /// Every message on `topic` decoded as `M`, with its log time.
    pub fn read_all<M: Message + Default>(
        &mut self,
        topic: Topic,
    ) -> Result<Vec<(u64, M)>, ReadError> {
        let path = self.path.clone();
        let mut out = Vec::new();
        self.for_each_message(Some(&[topic.name]), &mut |m| {
            let msg = M::decode(m.data).map_err(|source| ReadError::Decode {
                path: path.clone(),
                topic: topic.name,
                source,
            })?;
            out.push((m.log_time_ns, msg));
            Ok::<(), ReadError>(())
        })?;
        Ok(out)
    }
}

/// Reads the chunks of `summary` that hold `topics` (all when `None`), in file order, each
/// checked, and holds the messages read against the summary's per-channel counts.
pub(crate) fn read_indexed<R: Read + Seek, E: From<ReadError>>(
    path: &Path,
    reader: &mut R,
    len_bytes: u64,
    summary: &Summary,
    topics: Option<&[&str]>,
    on_message: &mut dyn FnMut(RawMessage<'_>) -> Result<(), E>,
) -> Result<(), E> {
    let damaged = |damage| ReadError::Damaged {
        path: path.into(),
        damage: Box::new(damage),
    };
    let io = |source| ReadError::Io {
        path: path.into(),
        source,
    };
    let wanted: Option<Vec<u16>> = topics.map(|t| summary.channel_ids(t));
    let mut counts: std::collections::BTreeMap<u16, u64> = Default::default();
    let total = summary.chunk_indexes.len();
    let mut buf = Vec::new();
    for (i, ci) in summary.chunk_indexes.iter().enumerate() {
        // A chunk without message indexes may hold anything: read it.
        if let Some(ids) = &wanted
            && !ci.channels.is_empty()
            && !ci.channels.iter().any(|c| ids.contains(c))
        {
            continue;
        }
        let name = format!("chunk {} of {total}", i + 1);
        let offset = ci.chunk_start_offset;
        let fits = offset
            .checked_add(ci.chunk_length)
            .is_some_and(|end| end <= summary.start.min(len_bytes));
        if !fits || ci.chunk_length < records::PREFIX as u64 {
            return Err(damaged(Damage::at(
                name,
                offset,
                format!(
                    "the summary's chunk index gives it {} bytes, outside the data section's {}",
                    ci.chunk_length, summary.start
                ),
            ))
            .into());
        }
        reader.seek(SeekFrom::Start(offset)).map_err(io)?;
        buf.resize(ci.chunk_length as usize, 0);
        reader.read_exact(&mut buf).map_err(io)?;
        let record = match records::record_at(&buf, 0) {
            Ok(r) if r.opcode == op::CHUNK && r.end() == buf.len() => r,
            Ok(r) => {
                return Err(damaged(Damage::at(
                    name,
                    offset,
                    format!(
                        "the summary's chunk index points at a {} of {} bytes, not a chunk of {}",
                        records::kind(r.opcode),
                        r.end(),
                        buf.len()
                    ),
                ))
                .into());
            }
            Err(e) => return Err(damaged(Damage::at(name, offset, e)).into()),
        };
        let inner = records::chunk(record.body)
            .and_then(|c| records::chunk_records(&c))
            .map_err(|e| damaged(Damage::at(name.clone(), offset, e)))?;
        let mut at = 0;
        while at < inner.len() {
            let r = records::record_at(&inner, at)
                .map_err(|e| damaged(Damage::at(name.clone(), offset, e)))?;
            at = r.end();
            if r.opcode != op::MESSAGE {
                continue; // schemas and channels: the summary's are used
            }
            let m = records::message(r.body)
                .map_err(|e| damaged(Damage::at(name.clone(), offset, e)))?;
            let Some(channel) = summary.channels.get(&m.channel_id) else {
                return Err(damaged(Damage::at(
                    name,
                    offset,
                    format!(
                        "a message on channel {}, which the summary does not list",
                        m.channel_id
                    ),
                ))
                .into());
            };
            if wanted.as_ref().is_some_and(|w| !w.contains(&m.channel_id)) {
                continue;
            }
            *counts.entry(m.channel_id).or_insert(0) += 1;
            on_message(RawMessage {
                topic: &channel.topic,
                schema: &channel.schema,
                message_encoding: &channel.message_encoding,
                sequence: m.sequence,
                log_time_ns: m.log_time,
                publish_time_ns: m.publish_time,
                data: m.data,
            })?;
        }
    }
    if let Some(stats) = &summary.stats {
        let ids: Vec<u16> = match &wanted {
            Some(w) => w.clone(),
            None => summary.channels.keys().copied().collect(),
        };
        for id in ids {
            let listed = stats.channel_message_counts.get(&id).copied().unwrap_or(0);
            let read = counts.get(&id).copied().unwrap_or(0);
            if listed != read {
                let topic = summary.channels.get(&id).map_or("?", |c| c.topic.as_str());
                return Err(damaged(Damage::of(
                    "summary",
                    format!("lists {listed} messages on {topic}, its chunks hold {read}"),
                ))
                .into());
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use std::collections::BTreeMap;
    use std::io::Cursor;

    use super::*;

    /// A small file of two topics in several zstd chunks, as the recorder writes trials.
    fn small_file() -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(600))
            .create(&mut out)
            .unwrap();
        let schema = w
            .add_schema("test.Blob", "protobuf", b"descriptor")
            .unwrap();
        let a = w
            .add_channel(schema, "/a", "protobuf", &BTreeMap::new())
            .unwrap();
        let b = w
            .add_channel(schema, "/b", "protobuf", &BTreeMap::new())
            .unwrap();
        for i in 0..40u32 {
            let channel_id = if i % 3 == 0 { b } else { a };
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: i,
                log_time: u64::from(i) * 1000,
                publish_time: u64::from(i) * 1000,
            };
            let data: Vec<u8> = (0..(20 + i * 7)).map(|k| (k * 31 + i) as u8).collect();
            w.write_to_known_channel(&header, &data).unwrap();
        }
        w.finish().unwrap();
        drop(w);
        out.into_inner()
    }

    fn open(bytes: &[u8]) -> Result<TrialFile<Cursor<&[u8]>>, ReadError> {
        TrialFile::from_reader(Path::new("t.mcap"), Cursor::new(bytes))
    }

    type Messages = Vec<(String, u64, Vec<u8>)>;

    fn messages(f: &mut TrialFile<Cursor<&[u8]>>) -> Result<Messages, ReadError> {
        let mut out = Vec::new();
        f.for_each_message(None, &mut |m| {
            out.push((m.topic.to_string(), m.log_time_ns, m.data.to_vec()));
            Ok::<(), ReadError>(())
        })?;
        Ok(out)
    }

    #[test]
    fn the_index_and_a_linear_read_give_the_same_messages() {
        let bytes = small_file();
        let mut f = open(&bytes).unwrap();
        assert!(f.has_summary());
        let indexed = messages(&mut f).unwrap();
        assert_eq!(indexed.len(), 40);
        let v = f.verify().unwrap();
        assert!(v.is_intact(), "{:?}", v.problems);
        assert!(v.chunks.len() > 3, "{} chunks", v.chunks.len());
        // A summary that fails its CRC is not used: the file is read linearly, all of it.
        let footer_crc = bytes.len() - 8 - 4;
        let mut no_summary = bytes.clone();
        no_summary[footer_crc] ^= 0x01;
        let mut f = open(&no_summary).unwrap();
        assert!(!f.has_summary());
        assert!(f.summary_problem().unwrap().reason.contains("CRC"));
        assert_eq!(messages(&mut f).unwrap(), indexed);
        assert!(f.truncation().is_none());
        assert!(f.verify().unwrap().is_intact());
    }

    #[test]
    fn every_flipped_bit_is_reported_or_changes_nothing_read() {
        let bytes = small_file();
        let clean = messages(&mut open(&bytes).unwrap()).unwrap();
        let data_end = {
            let f = open(&bytes).unwrap();
            f.summary.as_ref().unwrap().start as usize
        };
        for at in 0..bytes.len() {
            for bit in [0x01u8, 0x80] {
                let mut b = bytes.clone();
                b[at] ^= bit;
                let Ok(mut f) = open(&b) else {
                    assert!(at < 8, "byte {at}: refused to open");
                    continue;
                };
                let v = f.verify().unwrap();
                if at < data_end {
                    assert!(!v.is_intact(), "byte {at} bit {bit:#x}: damage not found");
                } else {
                    assert!(v.is_intact(), "byte {at}: {:?}", v.problems);
                }
                // Through the index (or linearly when the summary fails): an error, or the
                // messages as written.
                if let Ok(got) = messages(&mut f)
                    && f.truncation().is_none()
                {
                    assert_eq!(got, clean, "byte {at} bit {bit:#x}: other messages read");
                }
            }
        }
    }

    #[test]
    fn every_cut_is_a_truncation_or_the_whole_data_section() {
        let bytes = small_file();
        let data_end = open(&bytes).unwrap().summary.unwrap().start as usize;
        for cut in 8..bytes.len() {
            let mut f = open(&bytes[..cut]).unwrap();
            assert!(!f.has_summary(), "cut at {cut}");
            let v = f.verify().unwrap();
            assert_eq!(
                v.is_intact(),
                cut >= data_end,
                "cut at {cut}: {:?}",
                v.problems
            );
            messages(&mut f).unwrap();
            assert_eq!(f.truncation().is_none(), cut >= data_end, "cut at {cut}");
        }
    }
}
