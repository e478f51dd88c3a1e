//! Byte stuffing and CRC between the `dynamixel2` crate (the driver's framing) and the
//! emulator (its own framing), both ways.

use std::time::Duration;

use softspin_emulators::dynamixel::Instruction;
use softspin_rig::hand::control_table as ct;

use crate::common::hand_bus;

#[test]
fn data_that_looks_like_a_header_is_stuffed_both_ways() {
    let (emulator, config) = hand_bus();
    let mut bus = dynamixel2::Bus::open(&config.port, config.baud).unwrap();
    // 0x00FDFFFF is FF FF FD 00 little-endian.
    bus.write_u32(2, ct::PROFILE_VELOCITY.address, 0x00FD_FFFF)
        .unwrap();
    assert_eq!(
        emulator.register(2, ct::PROFILE_VELOCITY),
        Some(0x00FD_FFFF)
    );
    let log = emulator.wire_log();
    let write = log
        .iter()
        .find(|w| matches!(w.instruction, Instruction::Write { .. }))
        .unwrap();
    assert_eq!(write.wire_bytes, 17, "16 bytes and one stuffed FD");
    assert!(write.crc_ok);
    // The reply carries the same bytes, stuffed by the emulator, unstuffed by dynamixel2.
    let read = bus.read_u32(2, ct::PROFILE_VELOCITY.address).unwrap();
    assert_eq!(read.data, 0x00FD_FFFF);
    // A packet with a bad CRC is logged, not executed, and answered with the CRC error (3).
    let mut packet =
        softspin_emulators::dynamixel::packet::instruction_packet(2, 0x03, &[65, 0, 1]);
    *packet.last_mut().unwrap() ^= 0xFF;
    bus.serial_port().write_all(&packet).unwrap();
    std::thread::sleep(Duration::from_millis(30));
    let last = emulator.wire_log().pop().unwrap();
    assert!(!last.crc_ok);
    assert_eq!(emulator.register(2, ct::LED), Some(0));
}
