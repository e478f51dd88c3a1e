//! The summary at the end of a trial file (channels, statistics, chunk indexes), found through
//! the footer and taken only when its CRC matches.

use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};

use crate::error::Damage;
use crate::records::{self, ChunkIndex, FOOTER_AND_MAGIC, MAGIC, PREFIX, Statistics, op};

/// A channel as the summary lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ChannelInfo {
    pub(crate) topic: String,
    /// Schema name, empty when the channel has none.
    pub(crate) schema: String,
    pub(crate) message_encoding: String,
}

/// A file's summary, CRC checked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Summary {
    pub(crate) channels: BTreeMap<u16, ChannelInfo>,
    pub(crate) stats: Option<Statistics>,
    /// Sorted by offset.
    pub(crate) chunk_indexes: Vec<ChunkIndex>,
    /// Where the summary section starts (the data section and its data end record end there).
    pub(crate) start: u64,
}

impl Summary {
    /// The ids of the channels on `topics`.
    pub(crate) fn channel_ids(&self, topics: &[&str]) -> Vec<u16> {
        self.channels
            .iter()
            .filter(|(_, c)| topics.contains(&c.topic.as_str()))
            .map(|(id, _)| *id)
            .collect()
    }
}

/// Reads the summary of a file of `len` bytes: `Ok(Err(damage))` says why it has none that
/// can be trusted (cut before the footer was written, a damaged footer, a summary that fails
/// its CRC or does not parse).
pub(crate) fn read_summary<R: Read + Seek>(
    reader: &mut R,
    len: u64,
) -> std::io::Result<Result<Summary, Damage>> {
    let min = (MAGIC.len() + FOOTER_AND_MAGIC) as u64;
    if len < min {
        return Ok(Err(Damage::at(
            "footer",
            0,
            format!("the file is {len} bytes, too short to end in a footer"),
        )));
    }
    let footer_offset = len - FOOTER_AND_MAGIC as u64;
    reader.seek(SeekFrom::Start(footer_offset))?;
    let mut tail = [0u8; FOOTER_AND_MAGIC];
    reader.read_exact(&mut tail)?;
    if &tail[FOOTER_AND_MAGIC - MAGIC.len()..] != MAGIC {
        return Ok(Err(Damage::at(
            "footer",
            len - MAGIC.len() as u64,
            "the file does not end in the MCAP magic (cut before its footer was written?)",
        )));
    }
    let footer = match records::record_at(&tail[..FOOTER_AND_MAGIC - MAGIC.len()], 0) {
        Ok(r) if r.opcode == op::FOOTER && r.body.len() == 20 => records::footer(r.body),
        Ok(r) => Err(format!(
            "a {} of {} bytes stands where the footer should",
            records::kind(r.opcode),
            r.body.len()
        )),
        Err(e) => Err(e),
    };
    let footer = match footer {
        Ok(f) => f,
        Err(reason) => return Ok(Err(Damage::at("footer", footer_offset, reason))),
    };
    let start = footer.summary_start;
    if start == 0 {
        return Ok(Err(Damage::at(
            "footer",
            footer_offset,
            "the footer says the file has no summary",
        )));
    }
    if start < MAGIC.len() as u64 || start > footer_offset {
        return Ok(Err(Damage::at(
            "footer",
            footer_offset,
            format!("its summary start {start} is outside the file's {len} bytes"),
        )));
    }
    // The summary CRC covers the summary and the footer up to the CRC itself.
    let crc_end = footer_offset + PREFIX as u64 + 16;
    reader.seek(SeekFrom::Start(start))?;
    let mut buf = vec![0u8; (crc_end - start) as usize];
    reader.read_exact(&mut buf)?;
    if footer.summary_crc != 0 {
        let computed = crc32fast::hash(&buf);
        if computed != footer.summary_crc {
            return Ok(Err(Damage::at(
                "summary",
                start,
                format!(
                    "fails its CRC (stored {:08x}, computed {computed:08x})",
                    footer.summary_crc
                ),
            )));
        }
    }
    let section = &buf[..(footer_offset - start) as usize];
    Ok(parse(section, start))
}

fn parse(section: &[u8], start: u64) -> Result<Summary, Damage> {
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut channels = Vec::new();
    let mut stats = None;
    let mut chunk_indexes = Vec::new();
    let mut at = 0;
    while at < section.len() {
        let offset = start + at as u64;
        let r = records::record_at(section, at).map_err(|e| {
            Damage::at(
                format!("summary's {}", records::kind_at(section, at)),
                offset,
                e,
            )
        })?;
        let bad = |e: String| Damage::at(records::kind(r.opcode), offset, e);
        match r.opcode {
            op::SCHEMA => {
                let s = records::schema(r.body).map_err(bad)?;
                schemas.insert(s.id, s.name);
            }
            op::CHANNEL => channels.push((offset, records::channel(r.body).map_err(bad)?)),
            op::CHUNK_INDEX => chunk_indexes.push(records::chunk_index(r.body).map_err(bad)?),
            op::STATISTICS => stats = Some(records::statistics(r.body).map_err(bad)?),
            op::ATTACHMENT_INDEX | op::METADATA_INDEX | op::SUMMARY_OFFSET => {}
            o if o >= 0x80 => {} // an application's own record
            o => {
                return Err(Damage::at(
                    "summary",
                    offset,
                    format!("a {} has no place in a summary", records::kind(o)),
                ));
            }
        }
        at = r.end();
    }
    let mut by_id = BTreeMap::new();
    for (offset, c) in channels {
        let schema = match c.schema_id {
            0 => String::new(),
            id => schemas.get(&id).cloned().ok_or_else(|| {
                Damage::at(
                    "channel",
                    offset,
                    format!("{} names schema {id}, which the summary lacks", c.topic),
                )
            })?,
        };
        by_id.insert(
            c.id,
            ChannelInfo {
                topic: c.topic,
                schema,
                message_encoding: c.message_encoding,
            },
        );
    }
    chunk_indexes.sort_by_key(|c: &ChunkIndex| c.chunk_start_offset);
    Ok(Summary {
        channels: by_id,
        stats,
        chunk_indexes,
        start,
    })
}
