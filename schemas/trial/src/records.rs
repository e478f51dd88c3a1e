//! The MCAP records a trial is made of, parsed with every length checked against the bytes
//! that hold it, and chunks decompressed to at most their declared size with their CRC
//! checked. Nothing here trusts a length from the file before checking it, allocates more than
//! the file or the data really holds, or loops without consuming input, so a damaged file is
//! an error, never a panic or a hang.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Read;

/// The MCAP magic, at both ends of a file.
pub(crate) const MAGIC: &[u8] = mcap::MAGIC;

/// Record opcodes (the MCAP specification's).
pub(crate) mod op {
    pub(crate) const HEADER: u8 = 0x01;
    pub(crate) const FOOTER: u8 = 0x02;
    pub(crate) const SCHEMA: u8 = 0x03;
    pub(crate) const CHANNEL: u8 = 0x04;
    pub(crate) const MESSAGE: u8 = 0x05;
    pub(crate) const CHUNK: u8 = 0x06;
    pub(crate) const MESSAGE_INDEX: u8 = 0x07;
    pub(crate) const CHUNK_INDEX: u8 = 0x08;
    pub(crate) const ATTACHMENT: u8 = 0x09;
    pub(crate) const ATTACHMENT_INDEX: u8 = 0x0A;
    pub(crate) const STATISTICS: u8 = 0x0B;
    pub(crate) const METADATA: u8 = 0x0C;
    pub(crate) const METADATA_INDEX: u8 = 0x0D;
    pub(crate) const SUMMARY_OFFSET: u8 = 0x0E;
    pub(crate) const DATA_END: u8 = 0x0F;
}

/// A record's opcode and length prefix, bytes.
pub(crate) const PREFIX: usize = 1 + 8;

/// The footer record with its prefix, and the magic after it, bytes.
pub(crate) const FOOTER_AND_MAGIC: usize = PREFIX + 20 + 8;

/// The name of a record kind, for messages.
pub(crate) fn kind(opcode: u8) -> String {
    match opcode {
        op::HEADER => "header".into(),
        op::FOOTER => "footer".into(),
        op::SCHEMA => "schema".into(),
        op::CHANNEL => "channel".into(),
        op::MESSAGE => "message".into(),
        op::CHUNK => "chunk".into(),
        op::MESSAGE_INDEX => "message index".into(),
        op::CHUNK_INDEX => "chunk index".into(),
        op::ATTACHMENT => "attachment".into(),
        op::ATTACHMENT_INDEX => "attachment index".into(),
        op::STATISTICS => "statistics".into(),
        op::METADATA => "metadata".into(),
        op::METADATA_INDEX => "metadata index".into(),
        op::SUMMARY_OFFSET => "summary offset".into(),
        op::DATA_END => "data end".into(),
        other => format!("record of opcode 0x{other:02x}"),
    }
}

/// The kind of the record that starts at `offset`, as far as its opcode byte says.
pub(crate) fn kind_at(bytes: &[u8], offset: usize) -> String {
    bytes
        .get(offset)
        .map_or_else(|| "record".into(), |o| kind(*o))
}

/// One record of a buffer: its opcode, where it starts in the buffer, and its body.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Record<'a> {
    pub(crate) opcode: u8,
    pub(crate) offset: usize,
    pub(crate) body: &'a [u8],
}

impl Record<'_> {
    /// Where the next record starts.
    pub(crate) fn end(&self) -> usize {
        self.offset + PREFIX + self.body.len()
    }
}

/// The record at `offset` of `bytes`; the error says how the buffer ends inside it (name the
/// record with [`kind_at`]).
pub(crate) fn record_at(bytes: &[u8], offset: usize) -> Result<Record<'_>, String> {
    let left = bytes.len().saturating_sub(offset);
    let Some(prefix) = bytes.get(offset..offset + PREFIX) else {
        return Err(format!(
            "cut: {left} byte(s) left, fewer than a record's 9-byte opcode and length"
        ));
    };
    let opcode = prefix[0];
    let mut len = [0u8; 8];
    len.copy_from_slice(&prefix[1..]);
    let len = u64::from_le_bytes(len);
    let available = (left - PREFIX) as u64;
    if len > available {
        return Err(format!("cut: it declares {len} bytes, {available} follow"));
    }
    let start = offset + PREFIX;
    Ok(Record {
        opcode,
        offset,
        body: &bytes[start..start + len as usize],
    })
}

/// Little-endian fields read from a record's body, each checked against what is left.
pub(crate) struct Fields<'a> {
    buf: &'a [u8],
    what: &'static str,
}

impl<'a> Fields<'a> {
    pub(crate) fn new(buf: &'a [u8], what: &'static str) -> Fields<'a> {
        Fields { buf, what }
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], String> {
        if self.buf.len() < n {
            return Err(format!(
                "the {} record ends inside its {field} ({n} bytes needed, {} left)",
                self.what,
                self.buf.len()
            ));
        }
        let (a, b) = self.buf.split_at(n);
        self.buf = b;
        Ok(a)
    }

    pub(crate) fn u16(&mut self, field: &str) -> Result<u16, String> {
        let b = self.take(2, field)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    pub(crate) fn u32(&mut self, field: &str) -> Result<u32, String> {
        let b = self.take(4, field)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub(crate) fn u64(&mut self, field: &str) -> Result<u64, String> {
        let b = self.take(8, field)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    /// A `u32`-length-prefixed byte string.
    pub(crate) fn prefixed(&mut self, field: &str) -> Result<&'a [u8], String> {
        let n = self.u32(field)? as usize;
        self.take(n, field)
    }

    /// A `u32`-length-prefixed UTF-8 string.
    pub(crate) fn string(&mut self, field: &str) -> Result<&'a str, String> {
        let b = self.prefixed(field)?;
        std::str::from_utf8(b)
            .map_err(|_| format!("the {} record's {field} is not UTF-8", self.what))
    }

    /// A map of `u16` keys to `u64` values (a `u32` byte length, then pairs).
    pub(crate) fn u16_u64_map(&mut self, field: &str) -> Result<BTreeMap<u16, u64>, String> {
        let bytes = self.prefixed(field)?;
        if bytes.len() % 10 != 0 {
            return Err(format!(
                "the {} record's {field} is {} bytes, not a whole number of 10-byte entries",
                self.what,
                bytes.len()
            ));
        }
        let mut map = BTreeMap::new();
        for e in bytes.chunks_exact(10) {
            let mut v = [0u8; 8];
            v.copy_from_slice(&e[2..]);
            if map
                .insert(u16::from_le_bytes([e[0], e[1]]), u64::from_le_bytes(v))
                .is_some()
            {
                return Err(format!("the {} record's {field} repeats a key", self.what));
            }
        }
        Ok(map)
    }

    /// Whatever is left.
    pub(crate) fn rest(self) -> &'a [u8] {
        self.buf
    }
}

/// A schema record: its id and name (the data, a descriptor set, is not needed).
pub(crate) struct SchemaRecord {
    pub(crate) id: u16,
    pub(crate) name: String,
}

pub(crate) fn schema(body: &[u8]) -> Result<SchemaRecord, String> {
    let mut f = Fields::new(body, "schema");
    let id = f.u16("id")?;
    let name = f.string("name")?.to_string();
    f.string("encoding")?;
    f.prefixed("data")?;
    if id == 0 {
        return Err("a schema record has id 0, which MCAP reserves for no schema".into());
    }
    Ok(SchemaRecord { id, name })
}

/// A channel record.
pub(crate) struct ChannelRecord {
    pub(crate) id: u16,
    pub(crate) schema_id: u16,
    pub(crate) topic: String,
    pub(crate) message_encoding: String,
}

pub(crate) fn channel(body: &[u8]) -> Result<ChannelRecord, String> {
    let mut f = Fields::new(body, "channel");
    let id = f.u16("id")?;
    let schema_id = f.u16("schema id")?;
    let topic = f.string("topic")?.to_string();
    let message_encoding = f.string("message encoding")?.to_string();
    f.prefixed("metadata")?;
    Ok(ChannelRecord {
        id,
        schema_id,
        topic,
        message_encoding,
    })
}

/// A message record; `data` borrows from the record.
pub(crate) struct MessageRecord<'a> {
    pub(crate) channel_id: u16,
    pub(crate) sequence: u32,
    pub(crate) log_time: u64,
    pub(crate) publish_time: u64,
    pub(crate) data: &'a [u8],
}

pub(crate) fn message(body: &[u8]) -> Result<MessageRecord<'_>, String> {
    let mut f = Fields::new(body, "message");
    Ok(MessageRecord {
        channel_id: f.u16("channel id")?,
        sequence: f.u32("sequence")?,
        log_time: f.u64("log time")?,
        publish_time: f.u64("publish time")?,
        data: f.rest(),
    })
}

/// A chunk record: its header and its (compressed) records.
pub(crate) struct ChunkRecord<'a> {
    pub(crate) uncompressed_size: u64,
    pub(crate) uncompressed_crc: u32,
    pub(crate) compression: &'a str,
    pub(crate) records: &'a [u8],
}

pub(crate) fn chunk(body: &[u8]) -> Result<ChunkRecord<'_>, String> {
    let mut f = Fields::new(body, "chunk");
    f.u64("message start time")?;
    f.u64("message end time")?;
    let uncompressed_size = f.u64("uncompressed size")?;
    let uncompressed_crc = f.u32("uncompressed CRC")?;
    let compression = f.string("compression")?;
    let compressed_size = f.u64("compressed size")?;
    let rest = f.rest();
    if compressed_size > rest.len() as u64 {
        return Err(format!(
            "its header declares {compressed_size} bytes of records (compressed_size), the record holds {}",
            rest.len()
        ));
    }
    Ok(ChunkRecord {
        uncompressed_size,
        uncompressed_crc,
        compression,
        records: &rest[..compressed_size as usize],
    })
}

/// The records of a chunk, decompressed to at most its declared `uncompressed_size` and
/// checked against it and against its CRC.
pub(crate) fn chunk_records<'a>(c: &ChunkRecord<'a>) -> Result<Cow<'a, [u8]>, String> {
    let declared = c.uncompressed_size;
    let records: Cow<'a, [u8]> = match c.compression {
        "" => {
            if c.records.len() as u64 != declared {
                return Err(format!(
                    "it holds {} bytes of uncompressed records, its header declares {declared} (uncompressed_size)",
                    c.records.len()
                ));
            }
            Cow::Borrowed(c.records)
        }
        "zstd" => Cow::Owned(zstd_bounded(c.records, declared)?),
        other => {
            return Err(format!(
                "its compression {other:?} is not one softspin reads (zstd or none)"
            ));
        }
    };
    if c.uncompressed_crc != 0 {
        let computed = crc32fast::hash(&records);
        if computed != c.uncompressed_crc {
            return Err(format!(
                "fails its CRC (stored {:08x}, computed {computed:08x})",
                c.uncompressed_crc
            ));
        }
    }
    Ok(records)
}

/// Chunks declaring up to this many uncompressed bytes are decompressed in one call into a
/// buffer of that size (no copies through a stream's buffers); larger ones stream, so a
/// damaged header declaring a huge size costs no huge allocation.
const BULK_ZSTD_MAX_BYTES: u64 = 64 << 20;

/// zstd's largest block (`ZSTD_BLOCKSIZE_MAX`).
const ZSTD_BLOCK_MAX_BYTES: usize = 128 << 10;

/// Decompresses zstd frames into at most `declared + 1` bytes: the output is capped, so a
/// declared size smaller than the data ends the read instead of running on, and the buffer
/// grows with what really decompresses, not with what a damaged header declares (the
/// one-call path allocates the declared size only up to 64 MB).
fn zstd_bounded(src: &[u8], declared: u64) -> Result<Vec<u8>, String> {
    if declared <= BULK_ZSTD_MAX_BYTES {
        // zstd wants room for one more block than a frame holds when the frame does not
        // record its size (the mcap writer's streamed chunks do not). Anything but exactly
        // the declared size falls through to the stream, which says what is wrong.
        if let Ok(out) = zstd::bulk::decompress(src, declared as usize + ZSTD_BLOCK_MAX_BYTES)
            && out.len() as u64 == declared
        {
            return Ok(out);
        }
    }
    let fail = |e: std::io::Error| format!("its data does not decompress (zstd: {e})");
    let decoder = zstd::stream::read::Decoder::with_buffer(src).map_err(fail)?;
    let mut out = Vec::with_capacity(declared.min(64 << 20) as usize);
    decoder
        .take(declared.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(fail)?;
    let got = out.len() as u64;
    if got > declared {
        return Err(format!(
            "its data decompresses to more than the {declared} bytes its header declares (uncompressed_size)"
        ));
    }
    if got != declared {
        return Err(format!(
            "its data decompresses to {got} bytes, its header declares {declared} (uncompressed_size)"
        ));
    }
    Ok(out)
}

/// A data end record's CRC of the data section (0: not computed).
pub(crate) fn data_end(body: &[u8]) -> Result<u32, String> {
    Fields::new(body, "data end").u32("data section CRC")
}

/// A footer record.
pub(crate) struct FooterRecord {
    pub(crate) summary_start: u64,
    pub(crate) summary_crc: u32,
}

pub(crate) fn footer(body: &[u8]) -> Result<FooterRecord, String> {
    let mut f = Fields::new(body, "footer");
    let summary_start = f.u64("summary start")?;
    f.u64("summary offset start")?;
    let summary_crc = f.u32("summary CRC")?;
    Ok(FooterRecord {
        summary_start,
        summary_crc,
    })
}

/// A chunk index record (what the summary says of one chunk).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ChunkIndex {
    pub(crate) chunk_start_offset: u64,
    pub(crate) chunk_length: u64,
    /// Channels with messages in the chunk (the keys of its message index offsets).
    pub(crate) channels: Vec<u16>,
}

pub(crate) fn chunk_index(body: &[u8]) -> Result<ChunkIndex, String> {
    let mut f = Fields::new(body, "chunk index");
    f.u64("message start time")?;
    f.u64("message end time")?;
    let chunk_start_offset = f.u64("chunk start offset")?;
    let chunk_length = f.u64("chunk length")?;
    let channels = f
        .u16_u64_map("message index offsets")?
        .into_keys()
        .collect();
    f.u64("message index length")?;
    f.string("compression")?;
    f.u64("compressed size")?;
    f.u64("uncompressed size")?;
    Ok(ChunkIndex {
        chunk_start_offset,
        chunk_length,
        channels,
    })
}

/// A statistics record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Statistics {
    pub(crate) message_count: u64,
    pub(crate) chunk_count: u32,
    pub(crate) message_start_time: u64,
    pub(crate) message_end_time: u64,
    pub(crate) channel_message_counts: BTreeMap<u16, u64>,
}

pub(crate) fn statistics(body: &[u8]) -> Result<Statistics, String> {
    let mut f = Fields::new(body, "statistics");
    let message_count = f.u64("message count")?;
    f.u16("schema count")?;
    f.u32("channel count")?;
    f.u32("attachment count")?;
    f.u32("metadata count")?;
    let chunk_count = f.u32("chunk count")?;
    let message_start_time = f.u64("message start time")?;
    let message_end_time = f.u64("message end time")?;
    let channel_message_counts = f.u16_u64_map("channel message counts")?;
    Ok(Statistics {
        message_count,
        chunk_count,
        message_start_time,
        message_end_time,
        channel_message_counts,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    fn chunk_of(records: &[u8]) -> (Vec<u8>, u32) {
        let compressed = zstd::encode_all(records, 1).unwrap();
        (compressed, crc32fast::hash(records))
    }

    #[test]
    fn a_chunk_decompresses_to_its_declared_size_with_its_crc() {
        let data: Vec<u8> = (0..100_000u32).map(|i| (i % 251) as u8).collect();
        let (z, crc) = chunk_of(&data);
        let c = ChunkRecord {
            uncompressed_size: data.len() as u64,
            uncompressed_crc: crc,
            compression: "zstd",
            records: &z,
        };
        assert_eq!(&*chunk_records(&c).unwrap(), &data[..]);
    }

    #[test]
    fn a_declared_size_smaller_or_larger_than_the_data_is_an_error_not_a_hang() {
        let data = vec![7u8; 1 << 20];
        let (z, crc) = chunk_of(&data);
        for declared in [0, 1, 416_405, (1 << 20) - 1, (1 << 20) + 1, u64::MAX] {
            let c = ChunkRecord {
                uncompressed_size: declared,
                uncompressed_crc: crc,
                compression: "zstd",
                records: &z,
            };
            let e = chunk_records(&c).unwrap_err();
            assert!(e.contains("uncompressed_size"), "{declared}: {e}");
        }
    }

    #[test]
    fn cut_or_flipped_compressed_data_is_an_error() {
        let data: Vec<u8> = (0..200_000u32).map(|i| (i * 7 % 13) as u8).collect();
        let (z, crc) = chunk_of(&data);
        for cut in [0, 1, z.len() / 2, z.len() - 1] {
            let c = ChunkRecord {
                uncompressed_size: data.len() as u64,
                uncompressed_crc: crc,
                compression: "zstd",
                records: &z[..cut],
            };
            assert!(chunk_records(&c).is_err(), "cut at {cut}");
        }
        for at in (0..z.len()).step_by(z.len() / 17 + 1) {
            let mut flipped = z.clone();
            flipped[at] ^= 0x10;
            let c = ChunkRecord {
                uncompressed_size: data.len() as u64,
                uncompressed_crc: crc,
                compression: "zstd",
                records: &flipped,
            };
            // Never other data than was written: an error, or (a bit zstd ignores) the same.
            match chunk_records(&c) {
                Ok(got) => assert_eq!(&*got, &data[..], "flip at {at}"),
                Err(e) => assert!(!e.is_empty()),
            }
        }
    }

    #[test]
    fn records_that_run_past_their_buffer_are_cut_not_read() {
        let mut b = vec![op::MESSAGE];
        b.extend_from_slice(&100u64.to_le_bytes());
        b.extend_from_slice(&[0; 10]);
        assert!(record_at(&b, 0).unwrap_err().contains("cut"));
        assert!(record_at(&b, 500).unwrap_err().contains("cut"));
        let mut f = Fields::new(&[5, 0, 0, 0, 9], "schema");
        assert!(f.string("name").is_err());
    }
}
