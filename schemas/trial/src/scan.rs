//! The verified linear read of a whole trial file held in memory: every record framed within
//! the file, every chunk decompressed to exactly its declared size and checked against its
//! CRC, the data section against its CRC; then what was read held against the summary's
//! counts and the trial's own metadata.

use std::collections::BTreeMap;
use std::path::Path;

use softspin_schemas::softspin::TrialMetadata;

use crate::error::{Damage, ReadError};
use crate::file::RawMessage;
use crate::records::{self, MAGIC, op};
use crate::summary::{ChannelInfo, Summary};

/// One chunk of the data section, as a verified read found it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkCheck {
    /// Its place among the file's chunks, from 1.
    pub number: usize,
    /// Offset of the chunk record in the file.
    pub offset: u64,
    /// Bytes of the chunk record (compressed).
    pub record_bytes: u64,
    /// Why it fails (its CRC, its declared size, its data not decompressing), `None` when it
    /// checks out.
    pub problem: Option<String>,
}

/// What a linear read found.
pub(crate) struct Scanned {
    /// Messages per channel id.
    pub(crate) counts: BTreeMap<u16, u64>,
    /// Channels declared in the data section (and those the caller knew of).
    pub(crate) channels: BTreeMap<u16, ChannelInfo>,
    pub(crate) chunks: Vec<ChunkCheck>,
    /// Every problem, in file order; a read that does not keep going stops at the first.
    pub(crate) damage: Vec<Damage>,
    /// The data end record was reached (the data section is all there): its offset and where
    /// it ends.
    pub(crate) data_end: Option<(u64, u64)>,
    pub(crate) time_range: Option<(u64, u64)>,
}

struct Scanner<'p> {
    path: &'p Path,
    schemas: BTreeMap<u16, String>,
    out: Scanned,
}

impl Scanner<'_> {
    fn schema(&mut self, body: &[u8]) -> Result<(), String> {
        let s = records::schema(body)?;
        self.schemas.insert(s.id, s.name);
        Ok(())
    }

    fn channel(&mut self, body: &[u8]) -> Result<(), String> {
        let c = records::channel(body)?;
        let schema =
            match c.schema_id {
                0 => String::new(),
                id => self.schemas.get(&id).cloned().ok_or_else(|| {
                    format!("{} names schema {id}, not declared before it", c.topic)
                })?,
            };
        let info = ChannelInfo {
            topic: c.topic,
            schema,
            message_encoding: c.message_encoding,
        };
        match self.out.channels.get(&c.id) {
            Some(known) if known.topic != info.topic => Err(format!(
                "channel {} is {} here and {} elsewhere",
                c.id, info.topic, known.topic
            )),
            Some(_) => Ok(()),
            None => {
                self.out.channels.insert(c.id, info);
                Ok(())
            }
        }
    }

    /// Counts and hands on one message; `Ok(Err(problem))` when it cannot be read.
    fn message<E: From<ReadError>>(
        &mut self,
        body: &[u8],
        topics: Option<&[&str]>,
        on_message: &mut dyn FnMut(RawMessage<'_>) -> Result<(), E>,
    ) -> Result<Result<(), String>, E> {
        let m = match records::message(body) {
            Ok(m) => m,
            Err(e) => return Ok(Err(e)),
        };
        let Some(channel) = self.out.channels.get(&m.channel_id) else {
            return Ok(Err(format!(
                "a message on channel {}, which no channel record declares",
                m.channel_id
            )));
        };
        *self.out.counts.entry(m.channel_id).or_insert(0) += 1;
        let t = m.log_time;
        self.out.time_range = Some(match self.out.time_range {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
        if topics.is_some_and(|w| !w.contains(&channel.topic.as_str())) {
            return Ok(Ok(()));
        }
        on_message(RawMessage {
            topic: &channel.topic,
            schema: &channel.schema,
            message_encoding: &channel.message_encoding,
            sequence: m.sequence,
            log_time_ns: m.log_time,
            publish_time_ns: m.publish_time,
            data: m.data,
        })?;
        Ok(Ok(()))
    }

    /// Reads one chunk record: `Ok(Err(problem))` when it fails its checks.
    fn chunk<E: From<ReadError>>(
        &mut self,
        body: &[u8],
        topics: Option<&[&str]>,
        on_message: &mut dyn FnMut(RawMessage<'_>) -> Result<(), E>,
    ) -> Result<Result<(), String>, E> {
        let inner = match records::chunk(body).and_then(|c| records::chunk_records(&c)) {
            Ok(r) => r,
            Err(e) => return Ok(Err(e)),
        };
        let mut at = 0;
        while at < inner.len() {
            let r = match records::record_at(&inner, at) {
                Ok(r) => r,
                Err(e) => return Ok(Err(format!("its records, {at} bytes in: {e}"))),
            };
            let done = match r.opcode {
                op::SCHEMA => self.schema(r.body),
                op::CHANNEL => self.channel(r.body),
                op::MESSAGE => self.message(r.body, topics, on_message)?,
                o => Err(format!("a {} has no place in a chunk", records::kind(o))),
            };
            if let Err(e) = done {
                return Ok(Err(format!("its records, {at} bytes in: {e}")));
            }
            at = r.end();
        }
        Ok(Ok(()))
    }
}

/// Reads `bytes` (a whole trial file) in file order, handing the messages on `topics` (all
/// when `None`) to `on_message`. Every problem becomes a [`Damage`]; the read stops at the
/// first unless `keep_going`, which reads on past chunks that fail their checks (the record
/// around them is intact) to list every one. `known` are channels the summary declared.
pub(crate) fn scan<E: From<ReadError>>(
    path: &Path,
    bytes: &[u8],
    known: Option<&BTreeMap<u16, ChannelInfo>>,
    topics: Option<&[&str]>,
    keep_going: bool,
    on_message: &mut dyn FnMut(RawMessage<'_>) -> Result<(), E>,
) -> Result<Scanned, E> {
    let mut s = Scanner {
        path,
        schemas: BTreeMap::new(),
        out: Scanned {
            counts: BTreeMap::new(),
            channels: known.cloned().unwrap_or_default(),
            chunks: Vec::new(),
            damage: Vec::new(),
            data_end: None,
            time_range: None,
        },
    };
    if !bytes.starts_with(MAGIC) {
        return Err(ReadError::NotMcap {
            path: s.path.into(),
        }
        .into());
    }
    let mut at = MAGIC.len();
    loop {
        if at == bytes.len() {
            s.out.damage.push(Damage::at(
                "data section",
                at as u64,
                "the file ends here, without a data end record (cut before the recording finished?)",
            ));
            break;
        }
        let r = match records::record_at(bytes, at) {
            Ok(r) => r,
            Err(e) => {
                s.out
                    .damage
                    .push(Damage::at(records::kind_at(bytes, at), at as u64, e));
                break;
            }
        };
        let offset = at as u64;
        let kind = records::kind(r.opcode);
        let problem = match r.opcode {
            op::HEADER if at == MAGIC.len() => Ok(()),
            op::HEADER => Err("a second header".to_string()),
            _ if at == MAGIC.len() => Err(format!("a {kind} where the header should be")),
            op::SCHEMA => s.schema(r.body),
            op::CHANNEL => s.channel(r.body),
            op::MESSAGE => s.message(r.body, topics, on_message)?,
            op::CHUNK => {
                let number = s.out.chunks.len() + 1;
                let problem = s.chunk(r.body, topics, on_message)?;
                s.out.chunks.push(ChunkCheck {
                    number,
                    offset,
                    record_bytes: (records::PREFIX + r.body.len()) as u64,
                    problem: problem.as_ref().err().cloned(),
                });
                if let Err(e) = problem {
                    s.out
                        .damage
                        .push(Damage::at(format!("chunk {number}"), offset, e));
                    if !keep_going {
                        break;
                    }
                }
                Ok(())
            }
            op::DATA_END => {
                match records::data_end(r.body) {
                    Ok(0) => {}
                    Ok(stored) => {
                        let computed = crc32fast::hash(&bytes[..at]);
                        if computed != stored {
                            s.out.damage.push(Damage::at(
                                "data end",
                                offset,
                                format!(
                                    "the data section fails its CRC (stored {stored:08x}, computed {computed:08x})"
                                ),
                            ));
                        }
                    }
                    Err(e) => s.out.damage.push(Damage::at("data end", offset, e)),
                }
                s.out.data_end = Some((offset, r.end() as u64));
                break;
            }
            op::MESSAGE_INDEX | op::ATTACHMENT | op::METADATA => Ok(()),
            o if o >= 0x80 => Ok(()), // an application's own record
            op::FOOTER => {
                s.out.damage.push(Damage::at(
                    kind,
                    offset,
                    "a footer before the data end record",
                ));
                break;
            }
            _ => Err(format!("a {kind} has no place in the data section")),
        };
        if let Err(e) = problem {
            s.out.damage.push(Damage::at(kind, offset, e));
            if !keep_going {
                break;
            }
        }
        at = r.end();
    }
    Ok(s.out)
}

/// What the summary says that the data section does not bear out: message counts per
/// channel, the chunk count, and chunk indexes that point at no chunk.
pub(crate) fn against_summary(scanned: &Scanned, summary: &Summary) -> Vec<Damage> {
    let mut out = Vec::new();
    let topic = |id: &u16| {
        summary
            .channels
            .get(id)
            .or_else(|| scanned.channels.get(id))
            .map_or_else(|| format!("channel {id}"), |c| c.topic.clone())
    };
    if let Some(stats) = &summary.stats {
        let mut ids: Vec<u16> = stats.channel_message_counts.keys().copied().collect();
        ids.extend(scanned.counts.keys());
        ids.sort_unstable();
        ids.dedup();
        for id in ids {
            let listed = stats.channel_message_counts.get(&id).copied().unwrap_or(0);
            let read = scanned.counts.get(&id).copied().unwrap_or(0);
            if listed != read {
                out.push(Damage::of(
                    "summary",
                    format!(
                        "lists {listed} messages on {}, the data section holds {read}",
                        topic(&id)
                    ),
                ));
            }
        }
        let read: u64 = scanned.counts.values().sum();
        if stats.message_count != read && out.is_empty() {
            out.push(Damage::of(
                "summary",
                format!(
                    "lists {} messages, the data section holds {read}",
                    stats.message_count
                ),
            ));
        }
        if u64::from(stats.chunk_count) != scanned.chunks.len() as u64 {
            out.push(Damage::of(
                "summary",
                format!(
                    "lists {} chunks, the data section holds {}",
                    stats.chunk_count,
                    scanned.chunks.len()
                ),
            ));
        }
    }
    // The data end record's own length is covered by no CRC: it must end where the summary
    // starts.
    if let Some((offset, end)) = scanned.data_end
        && end != summary.start
    {
        out.push(Damage::at(
            "data end",
            offset,
            format!(
                "it ends at offset {end}, the footer says the summary starts at {}",
                summary.start
            ),
        ));
    }
    for ci in &summary.chunk_indexes {
        if !scanned
            .chunks
            .iter()
            .any(|c| c.offset == ci.chunk_start_offset && c.record_bytes == ci.chunk_length)
        {
            out.push(Damage::at(
                "chunk index",
                ci.chunk_start_offset,
                format!(
                    "lists a chunk of {} bytes there, which the data section does not hold",
                    ci.chunk_length
                ),
            ));
        }
    }
    out
}

/// What the trial's own last `/trial/metadata` says that the file does not bear out: that
/// the recording completed, and with `frames` frames.
pub(crate) fn against_metadata(meta: &TrialMetadata, frames: u64) -> Option<Damage> {
    if !meta.complete {
        return Some(Damage::of(
            "/trial/metadata",
            "its last message says the recording did not complete",
        ));
    }
    if u64::from(meta.frame_count) != frames {
        return Some(Damage::of(
            "/trial/metadata",
            format!(
                "says the trial has {} frames, the file holds {frames}",
                meta.frame_count
            ),
        ));
    }
    None
}

/// Counts colour and depth pairs (the same log time) as [`crate::Trial`] yields them.
#[derive(Default)]
pub(crate) struct FramePairs {
    color: Option<u64>,
    depth: Option<u64>,
    pub(crate) frames: u64,
}

impl FramePairs {
    pub(crate) fn color(&mut self, t: u64) {
        self.color = Some(t);
        self.pair();
    }

    pub(crate) fn depth(&mut self, t: u64) {
        self.depth = Some(t);
        self.pair();
    }

    fn pair(&mut self) {
        if let (Some(c), Some(d)) = (self.color, self.depth)
            && c == d
        {
            self.frames += 1;
            self.color = None;
            self.depth = None;
        }
    }
}
