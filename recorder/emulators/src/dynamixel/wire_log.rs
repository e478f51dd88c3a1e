//! The emulator's record of every instruction packet it received, decoded, with its arrival
//! time: what tests assert on (what was on the wire and when), not what the driver believes.

use std::time::Instant;

use softspin_rig::hand::control_table::Register;

/// An instruction packet, decoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Instruction {
    /// 0x01.
    Ping,
    /// 0x02.
    Read {
        /// First address.
        address: u16,
        /// Bytes asked for.
        length: u16,
    },
    /// 0x03.
    Write {
        /// First address.
        address: u16,
        /// Bytes written.
        data: Vec<u8>,
    },
    /// 0x08.
    Reboot,
    /// 0x82.
    SyncRead {
        /// First address.
        address: u16,
        /// Bytes asked of each servo.
        length: u16,
        /// Servos asked, in order.
        ids: Vec<u8>,
    },
    /// 0x83.
    SyncWrite {
        /// First address.
        address: u16,
        /// Bytes per servo.
        length: u16,
        /// `(id, data)` per servo, in order.
        entries: Vec<(u8, Vec<u8>)>,
    },
    /// Anything else, or a packet whose parameters do not fit its instruction.
    Other {
        /// Instruction code.
        code: u8,
        /// Raw parameters.
        params: Vec<u8>,
    },
}

impl Instruction {
    /// Decodes an instruction's parameters.
    pub fn decode(code: u8, params: &[u8]) -> Instruction {
        let word = |i: usize| u16::from_le_bytes([params[i], params[i + 1]]);
        match code {
            0x01 if params.is_empty() => Instruction::Ping,
            0x02 if params.len() == 4 => Instruction::Read {
                address: word(0),
                length: word(2),
            },
            0x03 if params.len() > 2 => Instruction::Write {
                address: word(0),
                data: params[2..].to_vec(),
            },
            0x08 if params.is_empty() => Instruction::Reboot,
            0x82 if params.len() >= 4 => Instruction::SyncRead {
                address: word(0),
                length: word(2),
                ids: params[4..].to_vec(),
            },
            0x83 if params.len() >= 4 => {
                let address = word(0);
                let length = word(2);
                let stride = 1 + usize::from(length);
                let rest = &params[4..];
                if length == 0 || !rest.len().is_multiple_of(stride) {
                    return Instruction::Other {
                        code,
                        params: params.to_vec(),
                    };
                }
                Instruction::SyncWrite {
                    address,
                    length,
                    entries: rest
                        .chunks(stride)
                        .map(|c| (c[0], c[1..].to_vec()))
                        .collect(),
                }
            }
            _ => Instruction::Other {
                code,
                params: params.to_vec(),
            },
        }
    }
}

/// One received instruction packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireRecord {
    /// When its last byte reached the emulator's end of the pseudo-terminal (that is, when the
    /// client wrote it: a pty carries bytes at once, and the emulator adds the wire time of
    /// the packet before it answers).
    pub at: Instant,
    /// When its last byte would have left a real bus at the baud rate, after the traffic
    /// before it (the time the servos act on it).
    pub on_wire: Instant,
    /// Addressed id (0xFE broadcast).
    pub id: u8,
    /// The decoded instruction.
    pub instruction: Instruction,
    /// Whether its CRC was right (a packet with a wrong CRC is logged and not executed).
    pub crc_ok: bool,
    /// Bytes on the wire, stuffed, with header and CRC.
    pub wire_bytes: usize,
    /// The status packets the servos answered it with, in the order they were sent.
    pub replies: Vec<StatusRecord>,
}

/// One status packet an emulated servo sent.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusRecord {
    /// The answering servo.
    pub id: u8,
    /// Its error byte (alert bit included).
    pub error: u8,
    /// Its parameters (a read's data).
    pub params: Vec<u8>,
    /// Whether its CRC was sent right (false under an injected corrupt-CRC fault).
    pub crc_ok: bool,
}

impl StatusRecord {
    /// The value of `register` in a reply to a read that started at `first_address`, when
    /// the reply carries it (signed when the register is 4 or 2 bytes).
    pub fn value(&self, first_address: u16, register: Register) -> Option<i64> {
        let at = usize::from(register.address.checked_sub(first_address)?);
        let bytes = self.params.get(at..at + usize::from(register.size_bytes))?;
        Some(match bytes.len() {
            1 => i64::from(bytes[0]),
            2 => i64::from(i16::from_le_bytes([bytes[0], bytes[1]])),
            _ => i64::from(i32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]])),
        })
    }
}

impl WireRecord {
    /// Every register write this packet carries, as `(servo id, address, data)`.
    pub fn writes(&self) -> Vec<(u8, u16, Vec<u8>)> {
        match &self.instruction {
            Instruction::Write { address, data } => vec![(self.id, *address, data.clone())],
            Instruction::SyncWrite {
                address, entries, ..
            } => entries
                .iter()
                .map(|(id, data)| (*id, *address, data.clone()))
                .collect(),
            _ => Vec::new(),
        }
    }

    /// The values this packet writes into `register`, as `(servo id, value)` (signed when
    /// the register is 4 bytes): e.g. the goals of a Sync Write of goal position.
    pub fn register_writes(&self, register: Register) -> Vec<(u8, i64)> {
        self.writes()
            .into_iter()
            .filter(|(_, address, data)| {
                *address == register.address && data.len() == usize::from(register.size_bytes)
            })
            .map(|(id, _, data)| {
                let value = match data.len() {
                    1 => i64::from(data[0]),
                    2 => i64::from(u16::from_le_bytes([data[0], data[1]])),
                    _ => i64::from(i32::from_le_bytes([data[0], data[1], data[2], data[3]])),
                };
                (id, value)
            })
            .collect()
    }

    /// Whether this is a Sync Write (0x83).
    pub fn is_sync_write(&self) -> bool {
        matches!(self.instruction, Instruction::SyncWrite { .. })
    }

    /// Whether this is a Sync Read (0x82).
    pub fn is_sync_read(&self) -> bool {
        matches!(self.instruction, Instruction::SyncRead { .. })
    }

    /// The values of `register` the servos reported in their replies to this read (a Read
    /// or a Sync Read whose span covers it), as `(servo id, value)` in reply order.
    pub fn reported(&self, register: Register) -> Vec<(u8, i64)> {
        let first = match &self.instruction {
            Instruction::Read { address, .. } | Instruction::SyncRead { address, .. } => *address,
            _ => return Vec::new(),
        };
        self.replies
            .iter()
            .filter_map(|r| r.value(first, register).map(|v| (r.id, v)))
            .collect()
    }
}
