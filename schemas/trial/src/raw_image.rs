//! `foxglove.RawImage` read in place: the header fields decoded and the pixels borrowed from
//! the message instead of copied (prost copies a `bytes` field twice, and a raw frame's colour
//! and depth are 1.5 MB).

use prost::encoding::{DecodeContext, WireType, decode_key, decode_varint, skip_field};

/// A `RawImage` whose `data` borrows from the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct RawImageView<'a> {
    pub width: u32,
    pub height: u32,
    pub encoding: &'a [u8],
    pub data: &'a [u8],
}

/// Parses a `RawImage` (field numbers of `schemas/proto/foxglove/RawImage.proto`; the last
/// occurrence of a field wins and unknown fields are skipped, as protobuf decoders do).
pub(crate) fn parse(mut buf: &[u8]) -> Result<RawImageView<'_>, prost::DecodeError> {
    let mut v = RawImageView::default();
    while !buf.is_empty() {
        let (tag, wire) = decode_key(&mut buf)?;
        match (tag, wire) {
            (2 | 3, WireType::ThirtyTwoBit) if buf.len() >= 4 => {
                let value = u32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]);
                buf = &buf[4..];
                if tag == 2 {
                    v.width = value;
                } else {
                    v.height = value;
                }
            }
            (4 | 6, WireType::LengthDelimited) => {
                let mut peek = buf;
                let len = decode_varint(&mut peek)?;
                if len > peek.len() as u64 {
                    // Let prost name the error (a length past the end).
                    skip_field(wire, tag, &mut buf, DecodeContext::default())?;
                }
                let (field, rest) = peek.split_at(len as usize);
                buf = rest;
                if tag == 4 {
                    v.encoding = field;
                } else {
                    v.data = field;
                }
            }
            _ => skip_field(wire, tag, &mut buf, DecodeContext::default())?,
        }
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use prost::Message;
    use softspin_schemas::foxglove::RawImage;

    fn image() -> RawImage {
        RawImage {
            timestamp: Some(prost_types::Timestamp {
                seconds: 3,
                nanos: 7,
            }),
            frame_id: "camera".into(),
            width: 4,
            height: 2,
            encoding: "rgb8".into(),
            step: 12,
            data: (0..24).collect(),
        }
    }

    #[test]
    fn the_view_holds_what_prost_decodes() {
        let bytes = image().encode_to_vec();
        let v = parse(&bytes).unwrap();
        let p = RawImage::decode(&bytes[..]).unwrap();
        assert_eq!((v.width, v.height), (p.width, p.height));
        assert_eq!(v.encoding, p.encoding.as_bytes());
        assert_eq!(v.data, &p.data[..]);
    }

    #[test]
    fn unknown_fields_are_skipped_and_the_last_occurrence_wins() {
        let mut bytes = image().encode_to_vec();
        // Field 9 (varint 5), then width again (field 2, fixed32 = 8).
        bytes.extend([9 << 3, 5, (2 << 3) | 5, 8, 0, 0, 0]);
        let v = parse(&bytes).unwrap();
        assert_eq!(v.width, 8);
        assert_eq!(RawImage::decode(&bytes[..]).unwrap().width, 8);
    }

    #[test]
    fn every_cut_is_an_error_or_a_prefix_prost_also_accepts() {
        let bytes = image().encode_to_vec();
        for n in 0..bytes.len() {
            let ours = parse(&bytes[..n]);
            let theirs = RawImage::decode(&bytes[..n]);
            assert_eq!(ours.is_ok(), theirs.is_ok(), "cut at {n}");
        }
    }
}
