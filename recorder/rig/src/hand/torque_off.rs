//! Torque off from anywhere: a cloneable, thread-safe handle that writes torque enable = 0 to
//! every servo of the hand in one Sync Write, for the watchdog, `Drop`, signal handlers and
//! panic hooks. `Drop` alone is not enough: SIGINT/SIGTERM end a process without unwinding.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard, TryLockError};
use std::time::{Duration, Instant};

use dynamixel2::instructions::SyncWriteData;
use serial2::SerialPort;

use crate::hand::control_table::TORQUE_ENABLE;
use crate::hand::error::HandError;

/// The driver's bus, shared with the torque-off handle.
pub type SharedBus = Arc<Mutex<dynamixel2::Bus<Vec<u8>, Vec<u8>>>>;

/// How long [`TorqueOff::engage`] waits for a transfer in flight before it writes on the
/// port directly (a state read with a silent servo lasts its wire time plus the margin).
pub const LOCK_WAIT: Duration = Duration::from_millis(150);

/// A handle that turns torque off on every servo of one hand.
#[derive(Clone)]
pub struct TorqueOff {
    bus: SharedBus,
    /// A second descriptor of the same port, for when the bus stays locked (a panic while a
    /// transfer held it on this very thread, or a stuck transfer).
    raw_port: Arc<SerialPort>,
    port: PathBuf,
    ids: Vec<u8>,
}

impl std::fmt::Debug for TorqueOff {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TorqueOff")
            .field("port", &self.port)
            .field("ids", &self.ids)
            .finish_non_exhaustive()
    }
}

fn lock_within(
    bus: &SharedBus,
    wait: Duration,
) -> Option<MutexGuard<'_, dynamixel2::Bus<Vec<u8>, Vec<u8>>>> {
    let until = Instant::now() + wait;
    loop {
        match bus.try_lock() {
            Ok(guard) => return Some(guard),
            Err(TryLockError::Poisoned(poisoned)) => return Some(poisoned.into_inner()),
            Err(TryLockError::WouldBlock) if Instant::now() < until => {
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(TryLockError::WouldBlock) => return None,
        }
    }
}

impl TorqueOff {
    pub(crate) fn new(bus: SharedBus, raw_port: SerialPort, port: PathBuf, ids: Vec<u8>) -> Self {
        TorqueOff {
            bus,
            raw_port: Arc::new(raw_port),
            port,
            ids,
        }
    }

    /// The servo ids it turns off.
    pub fn ids(&self) -> &[u8] {
        &self.ids
    }

    /// Writes torque enable = 0 to every servo in one Sync Write (one packet: a silent servo
    /// does not delay the others, and there is no reply to wait for). Waits up to
    /// [`LOCK_WAIT`] for a transfer in flight, then writes the same packet on the port
    /// directly.
    pub fn engage(&self) -> Result<(), HandError> {
        match lock_within(&self.bus, LOCK_WAIT) {
            Some(mut bus) => bus
                .sync_write_u8(
                    TORQUE_ENABLE.address,
                    self.ids.iter().map(|&motor_id| SyncWriteData {
                        motor_id,
                        data: 0u8,
                    }),
                )
                .map_err(|source| HandError::Write {
                    port: self.port.clone(),
                    during: "turning torque off".into(),
                    source,
                }),
            None => self
                .raw_port
                .write_all(&torque_off_packet(&self.ids))
                .map_err(|source| HandError::Write {
                    port: self.port.clone(),
                    during: "turning torque off (bus busy, written directly)".into(),
                    source: dynamixel2::WriteError::Write(source),
                }),
        }
    }
}

/// The Sync Write packet of torque enable = 0 for `ids` (no byte stuffing is ever needed:
/// ids are at most 252 and the data is 0).
pub fn torque_off_packet(ids: &[u8]) -> Vec<u8> {
    let params = 4 + 2 * ids.len();
    let length = (params + 3) as u16;
    let mut packet = vec![0xFF, 0xFF, 0xFD, 0x00, 0xFE];
    packet.extend_from_slice(&length.to_le_bytes());
    packet.push(dynamixel2::instructions::instruction_id::SYNC_WRITE);
    packet.extend_from_slice(&TORQUE_ENABLE.address.to_le_bytes());
    packet.extend_from_slice(&1u16.to_le_bytes());
    for &id in ids {
        packet.extend_from_slice(&[id, 0]);
    }
    let crc = dynamixel2::checksum::calculate_checksum(0, &packet);
    packet.extend_from_slice(&crc.to_le_bytes());
    packet
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_direct_packet_is_a_sync_write_of_zero_to_address_64() {
        let p = torque_off_packet(&[0, 1]);
        assert_eq!(
            &p[..p.len() - 2],
            &[
                0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x0B, 0x00, 0x83, 0x40, 0x00, 0x01, 0x00, 0, 0, 1, 0
            ]
        );
    }
}
