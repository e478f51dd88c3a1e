//! Protocol 2.0 framing on the servo side, written independently of the driver's `dynamixel2`
//! so the two do not agree by sharing code. It follows the ROBOTIS Python SDK
//! (`dynamixel_sdk/protocol2_packet_handler.py`, 4.1.0): the header `FF FF FD 00`, the length
//! counting instruction, parameters and CRC, the CRC-16 of `updateCRC` (polynomial 0x8005,
//! initial 0, not reflected) over the stuffed packet up to the CRC, and byte stuffing as in
//! `addStuffing`/`removeStuffing`: from the instruction byte on, `FF FF FD` is followed by an
//! extra `FD`.

/// The packet header every Protocol 2.0 packet starts with.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The instruction byte of a status packet.
pub const STATUS_INSTRUCTION: u8 = 0x55;
/// The broadcast id.
pub const BROADCAST_ID: u8 = 0xFE;

/// The CRC-16 of the ROBOTIS SDK (its `updateCRC` table, computed bit by bit here).
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &byte in bytes {
        crc ^= u16::from(byte) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Stuffs a body (instruction byte onwards, no CRC): `FF FF FD` becomes `FF FF FD FD`.
pub fn stuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + 4);
    for &b in body {
        out.push(b);
        let n = out.len();
        if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] {
            out.push(0xFD);
        }
    }
    out
}

/// Undoes [`stuff`].
pub fn unstuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        out.push(body[i]);
        if i >= 2 && body[i - 2..=i] == [0xFF, 0xFF, 0xFD] && body.get(i + 1) == Some(&0xFD) {
            i += 1; // skip the stuffed FD
        }
        i += 1;
    }
    out
}

/// A complete instruction packet as received, byte stuffing undone.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InstructionPacket {
    /// Addressed id (0xFE broadcast).
    pub id: u8,
    /// Instruction code.
    pub instruction: u8,
    /// Parameters, unstuffed.
    pub params: Vec<u8>,
    /// Whether the CRC matched.
    pub crc_ok: bool,
    /// Bytes the packet took on the wire (stuffed, with header and CRC).
    pub wire_bytes: usize,
}

/// Takes the next complete packet off the front of `buffer`, dropping leading garbage.
/// Returns `None` while no complete packet is there yet.
pub fn take_packet(buffer: &mut Vec<u8>) -> Option<InstructionPacket> {
    loop {
        let start = find_header(buffer);
        buffer.drain(..start);
        if buffer.len() < 7 {
            return None;
        }
        let length = usize::from(u16::from_le_bytes([buffer[5], buffer[6]]));
        if length < 3 {
            // Not a packet: skip this header and look for the next one.
            buffer.drain(..1);
            continue;
        }
        let total = 7 + length;
        if buffer.len() < total {
            return None;
        }
        let packet: Vec<u8> = buffer.drain(..total).collect();
        let crc = u16::from_le_bytes([packet[total - 2], packet[total - 1]]);
        let crc_ok = crc16(&packet[..total - 2]) == crc;
        let body = unstuff(&packet[7..total - 2]);
        return Some(InstructionPacket {
            id: packet[4],
            instruction: body.first().copied().unwrap_or(0),
            params: body.get(1..).map(<[u8]>::to_vec).unwrap_or_default(),
            crc_ok,
            wire_bytes: total,
        });
    }
}

fn find_header(buffer: &[u8]) -> usize {
    (0..buffer.len())
        .find(|&i| {
            let n = HEADER.len().min(buffer.len() - i);
            buffer[i..i + n] == HEADER[..n]
        })
        .unwrap_or(buffer.len())
}

/// Encodes a status packet: `FF FF FD 00 id len 55 error params crc`, stuffed.
pub fn status_packet(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(2 + params.len());
    body.push(STATUS_INSTRUCTION);
    body.push(error);
    body.extend_from_slice(params);
    let body = stuff(&body);
    let length = (body.len() + 2) as u16;
    let mut out = Vec::with_capacity(7 + body.len() + 2);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&length.to_le_bytes());
    out.extend_from_slice(&body);
    let crc = crc16(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Encodes an instruction packet (used by tests and by bring-up tools that talk to the
/// emulator without the driver).
pub fn instruction_packet(id: u8, instruction: u8, params: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(1 + params.len());
    body.push(instruction);
    body.extend_from_slice(params);
    let body = stuff(&body);
    let length = (body.len() + 2) as u16;
    let mut out = Vec::with_capacity(7 + body.len() + 2);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&length.to_le_bytes());
    out.extend_from_slice(&body);
    let crc = crc16(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_sdk_reference_vector() {
        // FF FF FD 00 01 03 00 01 (ping id 1) carries CRC 0x4E19 (e-manual and the SDK table).
        assert_eq!(
            crc16(&[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01]),
            0x4E19
        );
        assert_eq!(
            instruction_packet(1, 1, &[]),
            vec![0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E]
        );
    }

    #[test]
    fn stuffing_round_trips_and_framing_skips_garbage() {
        let body = [0x03, 0xFF, 0xFF, 0xFD, 0x01, 0xFF, 0xFF, 0xFD];
        let stuffed = stuff(&body);
        assert_eq!(
            stuffed,
            vec![0x03, 0xFF, 0xFF, 0xFD, 0xFD, 0x01, 0xFF, 0xFF, 0xFD, 0xFD]
        );
        assert_eq!(unstuff(&stuffed), body.to_vec());

        let packet = instruction_packet(3, 0x03, &[0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00]);
        let mut buffer = vec![0x00, 0xFF, 0x12];
        buffer.extend_from_slice(&packet);
        buffer.extend_from_slice(&packet[..5]);
        let got = take_packet(&mut buffer).unwrap();
        assert!(got.crc_ok);
        assert_eq!(got.id, 3);
        assert_eq!(got.instruction, 0x03);
        assert_eq!(got.params, vec![0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00]);
        assert_eq!(got.wire_bytes, packet.len());
        assert!(take_packet(&mut buffer).is_none());
        assert_eq!(buffer.len(), 5);
    }

    #[test]
    fn a_bad_crc_is_reported() {
        let mut packet = instruction_packet(1, 1, &[]);
        *packet.last_mut().unwrap() ^= 0xFF;
        let got = take_packet(&mut packet.clone()).unwrap();
        assert!(!got.crc_ok);
    }
}
