//! [`TrialFile`]: a trial file opened through its summary, so one topic is read by reading
//! only the chunks that hold it (the chunk indexes say which); a cut file is scanned linearly.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::sans_io::indexed_reader::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, ReadOrder,
};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
use prost::Message;
use softspin_schemas::topics::Topic;

use crate::error::ReadError;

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

/// A trial file opened for reading, over any seekable source (a file, or a wrapper that
/// counts what is read).
pub struct TrialFile<R = BufReader<File>> {
    path: PathBuf,
    reader: R,
    len_bytes: u64,
    summary: Option<mcap::Summary>,
    truncation: Option<String>,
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
        if magic != *mcap::MAGIC {
            return Err(ReadError::NotMcap { path: path.into() });
        }
        // A file without a readable footer and summary (cut while recording) is read linearly.
        let summary = read_summary(&mut reader, len_bytes).ok().flatten();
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

    /// The file has a summary: its recording finished and it can be read by index.
    pub fn has_summary(&self) -> bool {
        self.summary.is_some()
    }

    /// First and last message log times from the summary's statistics, nanoseconds.
    pub fn time_range_ns(&self) -> Option<(u64, u64)> {
        let stats = self.summary.as_ref()?.stats.as_ref()?;
        Some((stats.message_start_time, stats.message_end_time))
    }

    /// Why the last linear scan of a file without a summary stopped before its end (the
    /// damaged or cut record), `None` when it read to the end.
    pub fn truncation(&self) -> Option<&str> {
        self.truncation.as_deref()
    }

    /// Channels listed in the summary, by topic (`None` for a file without one).
    pub fn topics(&self) -> Option<Vec<TopicInfo>> {
        let summary = self.summary.as_ref()?;
        let counts = summary.stats.as_ref().map(|s| &s.channel_message_counts);
        let mut out: Vec<TopicInfo> = summary
            .channels
            .iter()
            .map(|(id, c)| TopicInfo {
                topic: c.topic.clone(),
                schema: c
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                message_encoding: c.message_encoding.clone(),
                message_count: counts.and_then(|m| m.get(id).copied()).unwrap_or(0),
            })
            .collect();
        out.sort_by(|a, b| a.topic.cmp(&b.topic));
        Some(out)
    }

    /// Calls `on_message` for every message on `topics` (every topic when `None`), in file
    /// order. With a summary only the chunks holding those topics are read; without one the
    /// file is scanned and reading stops at the first damaged record (what was flushed before
    /// a cut is still read).
    pub fn for_each_message<E: From<ReadError>>(
        &mut self,
        topics: Option<&[&str]>,
        on_message: &mut dyn FnMut(RawMessage<'_>) -> Result<(), E>,
    ) -> Result<(), E> {
        match &self.summary {
            Some(summary) => {
                read_indexed(&self.path, &mut self.reader, summary, topics, on_message)
            }
            None => {
                self.truncation = read_linear(&self.path, &mut self.reader, topics, on_message)?;
                Ok(())
            }
        }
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

fn read_summary<R: Read + Seek>(
    reader: &mut R,
    len_bytes: u64,
) -> Result<Option<mcap::Summary>, mcap::McapError> {
    let mut sr =
        SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(len_bytes));
    while let Some(event) = sr.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = reader.read(sr.insert(need))?;
                sr.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = reader.seek(to)?;
                sr.notify_seeked(pos);
            }
        }
    }
    Ok(sr.finish())
}

fn read_indexed<R: Read + Seek, E: From<ReadError>>(
    path: &Path,
    reader: &mut R,
    summary: &mcap::Summary,
    topics: Option<&[&str]>,
    on_message: &mut dyn FnMut(RawMessage<'_>) -> Result<(), E>,
) -> Result<(), E> {
    let mcap_err = |source| ReadError::Mcap {
        path: path.into(),
        source,
    };
    let mut options = IndexedReaderOptions::new().with_order(ReadOrder::File);
    if let Some(t) = topics {
        options = options.include_topics(t.iter().map(|s| s.to_string()));
    }
    let mut ir = IndexedReader::new_with_options(summary, options).map_err(mcap_err)?;
    let mut buf = Vec::new();
    while let Some(event) = ir.next_event() {
        match event.map_err(mcap_err)? {
            IndexedReadEvent::ReadChunkRequest { offset, length } => {
                let io = |source| ReadError::Io {
                    path: path.into(),
                    source,
                };
                reader.seek(SeekFrom::Start(offset)).map_err(io)?;
                buf.resize(length, 0);
                reader.read_exact(&mut buf).map_err(io)?;
                ir.insert_chunk_record_data(offset, &buf)
                    .map_err(mcap_err)?;
            }
            IndexedReadEvent::Message { header, data } => {
                let Some(channel) = summary.channels.get(&header.channel_id) else {
                    continue; // a message on a channel the summary does not list
                };
                if topics.is_some_and(|t| !t.contains(&channel.topic.as_str())) {
                    continue;
                }
                on_message(RawMessage {
                    topic: &channel.topic,
                    schema: channel
                        .schema
                        .as_ref()
                        .map(|s| s.name.as_str())
                        .unwrap_or(""),
                    message_encoding: &channel.message_encoding,
                    sequence: header.sequence,
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    data,
                })?;
            }
        }
    }
    Ok(())
}

fn read_linear<R: Read + Seek, E: From<ReadError>>(
    path: &Path,
    reader: &mut R,
    topics: Option<&[&str]>,
    on_message: &mut dyn FnMut(RawMessage<'_>) -> Result<(), E>,
) -> Result<Option<String>, E> {
    let io = |source| ReadError::Io {
        path: path.into(),
        source,
    };
    reader.seek(SeekFrom::Start(0)).map_err(io)?;
    let mut bytes = Vec::new();
    reader.read_to_end(&mut bytes).map_err(io)?;
    for_each_in_bytes(path, &bytes, topics, on_message)
}

/// Scans `bytes` (a whole trial file) in file order, stopping at the first damaged record;
/// returns why it stopped early, if it did.
pub(crate) fn for_each_in_bytes<E: From<ReadError>>(
    path: &Path,
    bytes: &[u8],
    topics: Option<&[&str]>,
    on_message: &mut dyn FnMut(RawMessage<'_>) -> Result<(), E>,
) -> Result<Option<String>, E> {
    let stream = mcap::MessageStream::new(bytes).map_err(|source| ReadError::Mcap {
        path: path.into(),
        source,
    })?;
    for m in stream {
        // A cut file ends in a partial record: what came before it is the readable trial.
        let m = match m {
            Ok(m) => m,
            Err(e) => return Ok(Some(e.to_string())),
        };
        if topics.is_some_and(|t| !t.contains(&m.channel.topic.as_str())) {
            continue;
        }
        on_message(RawMessage {
            topic: &m.channel.topic,
            schema: m
                .channel
                .schema
                .as_ref()
                .map(|s| s.name.as_str())
                .unwrap_or(""),
            message_encoding: &m.channel.message_encoding,
            sequence: m.sequence,
            log_time_ns: m.log_time,
            publish_time_ns: m.publish_time,
            data: &m.data,
        })?;
    }
    Ok(None)
}
