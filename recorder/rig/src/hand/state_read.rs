//! One state read of the whole hand: a single Sync Read of present current, velocity and
//! position (addresses 126..136, 10 bytes per servo) instead of one Sync Read of position and
//! one of current: one instruction packet and one round trip instead of two, 146 bytes on the
//! wire instead of 208 (about 25 ms instead of 36 ms at 57600 baud).
//!
//! Replies are read with one deadline for the whole read (their wire time, the servos' return
//! delays and a margin), so a silent servo costs one margin, not one timeout per servo. The
//! `dynamixel2` crate reports a reply with a bad CRC or an error number without its id, so
//! replies are matched to servos by order: servos answer a Sync Read in the order of the
//! ids in it, so every reply that cannot name itself belongs to the next servo not yet
//! accounted for before the next reply that does name itself. A servo whose part went wrong
//! is then read alone ([`read_one`]) to confirm or clear the streak quickly.

use std::time::{Duration, Instant};

use dynamixel2::{InvalidMessage, ReadError};

use crate::hand::control_table::STATE_SPAN;

/// How one servo's part of a state read went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ReplyOutcome {
    /// A valid reply: the alert bit and the 10 bytes from address 126.
    Data {
        /// The alert bit of its error byte.
        alert: bool,
        /// Present current (2), velocity (4) and position (4), little-endian.
        bytes: Vec<u8>,
    },
    /// No reply before the deadline.
    Silent,
    /// A reply whose CRC was wrong (or that was otherwise garbled).
    BadCrc,
    /// A reply whose status carried an error number (`raw` is the whole error byte).
    StatusError {
        /// The error byte, alert bit included.
        raw: u8,
    },
}

/// One reply as the bus delivered it, before it is matched to a servo.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RawReply {
    /// A valid status packet from `id`.
    Data {
        /// Its id.
        id: u8,
        /// Its alert bit.
        alert: bool,
        /// Its parameters.
        bytes: Vec<u8>,
    },
    /// A packet with a bad CRC, wrong instruction or wrong length.
    Garbled,
    /// A status packet with an error number.
    StatusError {
        /// The error byte.
        raw: u8,
    },
}

/// Matches replies to servos by order (see the module doc).
pub fn attribute(ids: &[u8], replies: &[RawReply]) -> Vec<ReplyOutcome> {
    let mut outcomes = vec![ReplyOutcome::Silent; ids.len()];
    let mut next = 0;
    let mut pending: Vec<ReplyOutcome> = Vec::new();
    let place = |outcomes: &mut Vec<ReplyOutcome>, from: usize, to: usize, pending: &mut Vec<_>| {
        for (slot, outcome) in outcomes[from..to].iter_mut().zip(pending.drain(..)) {
            *slot = outcome;
        }
        pending.clear();
    };
    for reply in replies {
        match reply {
            RawReply::Data { id, alert, bytes } => {
                match ids[next..].iter().position(|x| x == id) {
                    Some(offset) => {
                        let at = next + offset;
                        place(&mut outcomes, next, at, &mut pending);
                        outcomes[at] = if bytes.len() == usize::from(STATE_SPAN.size_bytes) {
                            ReplyOutcome::Data {
                                alert: *alert,
                                bytes: bytes.clone(),
                            }
                        } else {
                            ReplyOutcome::BadCrc
                        };
                        next = at + 1;
                    }
                    // A reply from an id not (or no longer) expected: garbled.
                    None => pending.push(ReplyOutcome::BadCrc),
                }
            }
            RawReply::Garbled => pending.push(ReplyOutcome::BadCrc),
            RawReply::StatusError { raw } => pending.push(ReplyOutcome::StatusError { raw: *raw }),
        }
    }
    let end = ids.len();
    place(&mut outcomes, next, end, &mut pending);
    outcomes
}

/// Wire bytes of the Sync Read instruction for `servos` servos.
pub fn instruction_bytes(servos: usize) -> usize {
    // header 4, id, length 2, instruction, address 2, length 2, ids, CRC 2
    14 + servos
}

/// Wire bytes of one servo's reply to it.
pub fn reply_bytes() -> usize {
    // header 4, id, length 2, instruction, error, 10 data bytes, CRC 2
    11 + usize::from(STATE_SPAN.size_bytes)
}

/// Expected time of a healthy state read: its wire time plus the servos' return delays.
pub fn expected_duration(servos: usize, baud: u32, return_delay_us: u64) -> Duration {
    let bytes = instruction_bytes(servos) + servos * reply_bytes();
    Duration::from_secs_f64(bytes as f64 * 10.0 / f64::from(baud.max(1)))
        + Duration::from_micros(return_delay_us * servos as u64)
}

/// Sends one Sync Read of [`STATE_SPAN`] to `ids` and collects the replies until all came or
/// `deadline` passed. An I/O error other than a timeout is returned as such.
pub fn sync_read_state<R, W>(
    bus: &mut dynamixel2::Bus<R, W>,
    ids: &[u8],
    deadline_after_send: Duration,
) -> Result<Vec<RawReply>, StateReadError>
where
    R: AsRef<[u8]> + AsMut<[u8]>,
    W: AsRef<[u8]> + AsMut<[u8]>,
{
    bus.write_instruction(
        dynamixel2::instructions::packet_id::BROADCAST,
        dynamixel2::instructions::instruction_id::SYNC_READ,
        4 + ids.len(),
        |buffer| {
            buffer[0..2].copy_from_slice(&STATE_SPAN.address.to_le_bytes());
            buffer[2..4].copy_from_slice(&STATE_SPAN.size_bytes.to_le_bytes());
            buffer[4..].copy_from_slice(ids);
        },
    )
    .map_err(StateReadError::Write)?;
    let deadline = Instant::now() + deadline_after_send;
    let mut replies = Vec::with_capacity(ids.len());
    while replies.len() < ids.len() {
        match bus.read_status_response_deadline(deadline) {
            Ok(packet) => replies.push(RawReply::Data {
                id: packet.packet_id(),
                alert: packet.alert(),
                bytes: packet.parameters().to_vec(),
            }),
            Err(ReadError::Io(e)) if e.kind() == std::io::ErrorKind::TimedOut => break,
            // A signal (the emergency stop's) interrupted the wait: the bus is fine.
            Err(ReadError::Io(e)) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(ReadError::Io(e)) => return Err(StateReadError::Io(e)),
            Err(ReadError::MotorError(e)) => replies.push(RawReply::StatusError { raw: e.raw }),
            Err(ReadError::InvalidMessage(InvalidMessage::InvalidChecksum(_)))
            | Err(ReadError::InvalidMessage(_))
            | Err(ReadError::BufferFull(_)) => replies.push(RawReply::Garbled),
        }
    }
    Ok(replies)
}

/// Reads the same 10 bytes from one servo alone (a Read instruction, 35 bytes on the wire
/// with its reply: about 6 ms at 57600 baud against 28 ms for a whole state read), to confirm
/// or clear a streak the watchdog has open for it.
pub fn read_one<R, W>(
    bus: &mut dynamixel2::Bus<R, W>,
    id: u8,
    deadline_after_send: Duration,
) -> Result<ReplyOutcome, StateReadError>
where
    R: AsRef<[u8]> + AsMut<[u8]>,
    W: AsRef<[u8]> + AsMut<[u8]>,
{
    bus.write_instruction(
        id,
        dynamixel2::instructions::instruction_id::READ,
        4,
        |buffer| {
            buffer[0..2].copy_from_slice(&STATE_SPAN.address.to_le_bytes());
            buffer[2..4].copy_from_slice(&STATE_SPAN.size_bytes.to_le_bytes());
        },
    )
    .map_err(StateReadError::Write)?;
    let deadline = Instant::now() + deadline_after_send;
    let response = loop {
        match bus.read_status_response_deadline(deadline) {
            // A signal interrupted the wait: the bus is fine.
            Err(ReadError::Io(e)) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            other => break other,
        }
    };
    let raw = match response {
        Ok(packet) => RawReply::Data {
            id: packet.packet_id(),
            alert: packet.alert(),
            bytes: packet.parameters().to_vec(),
        },
        Err(ReadError::Io(e)) if e.kind() == std::io::ErrorKind::TimedOut => {
            return Ok(ReplyOutcome::Silent);
        }
        Err(ReadError::Io(e)) => return Err(StateReadError::Io(e)),
        Err(ReadError::MotorError(e)) => RawReply::StatusError { raw: e.raw },
        Err(_) => RawReply::Garbled,
    };
    Ok(attribute(&[id], &[raw]).remove(0))
}

/// Wire bytes of a [`read_one`] instruction and its reply.
pub fn read_one_bytes() -> usize {
    14 + reply_bytes()
}

/// A state read that failed as a whole.
#[derive(Debug, thiserror::Error)]
pub enum StateReadError {
    /// The instruction could not be written.
    #[error("cannot send the state read: {0}")]
    Write(#[source] dynamixel2::WriteError),
    /// The port failed while reading.
    #[error("cannot read the state replies: {0}")]
    Io(#[source] std::io::Error),
}

/// Present current raw (signed), present position ticks (signed) from a reply's 10 bytes.
pub fn decode(bytes: &[u8]) -> (i16, i32) {
    let current = i16::from_le_bytes([bytes[0], bytes[1]]);
    let position = i32::from_le_bytes([bytes[6], bytes[7], bytes[8], bytes[9]]);
    (current, position)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(id: u8) -> RawReply {
        RawReply::Data {
            id,
            alert: false,
            bytes: vec![0; 10],
        }
    }

    fn ok() -> ReplyOutcome {
        ReplyOutcome::Data {
            alert: false,
            bytes: vec![0; 10],
        }
    }

    #[test]
    fn replies_that_cannot_name_themselves_go_to_the_next_servo_in_order() {
        let ids = [0, 1, 2, 3];
        // Servo 1 silent, servo 2 garbled: the garbled reply comes after 0's and before 3's.
        let got = attribute(&ids, &[data(0), RawReply::Garbled, data(3)]);
        assert_eq!(
            got,
            vec![ok(), ReplyOutcome::BadCrc, ReplyOutcome::Silent, ok()]
        );
        // Servo 3 gives an error number, at the end.
        let got = attribute(
            &ids,
            &[data(0), data(1), data(2), RawReply::StatusError { raw: 1 }],
        );
        assert_eq!(got[3], ReplyOutcome::StatusError { raw: 1 });
        // Servo 2 silent, nothing else wrong.
        let got = attribute(&ids, &[data(0), data(1), data(3)]);
        assert_eq!(got, vec![ok(), ok(), ReplyOutcome::Silent, ok()]);
        // The last servo silent.
        let got = attribute(&ids, &[data(0), data(1), data(2)]);
        assert_eq!(got[3], ReplyOutcome::Silent);
    }

    #[test]
    fn state_read_wire_time_at_57600() {
        // 20 + 6 * 21 = 146 bytes = 25.3 ms, plus 6 return delays of 500 us.
        let d = expected_duration(6, 57_600, 500);
        assert!((d.as_secs_f64() - (0.025347 + 0.003)).abs() < 1e-4, "{d:?}");
    }
}
