//! Torque off on Drop and through the emergency-stop handle, read back from the emulator.

use std::time::Duration;

use softspin_recorder::rig::Hand;
use softspin_rig::DynamixelHand;
use softspin_rig::hand::control_table as ct;

use crate::common::{eventually, hand_bus, torque_off_on, writes_of};

const ALL: [u8; 6] = [0, 1, 2, 3, 4, 5];

#[test]
fn dropping_the_hand_turns_torque_off_on_every_servo() {
    let (emulator, config) = hand_bus();
    let mut hand = DynamixelHand::open(&config).unwrap();
    hand.command(&[5.0, 0.0, -5.0, 0.0, 0.0, 0.0]).unwrap();
    assert!(emulator.servos().iter().all(|s| s.torque_on));
    emulator.clear_wire_log();
    drop(hand);
    assert!(eventually(Duration::from_millis(200), || torque_off_on(
        &emulator, &ALL
    )));
    // One Sync Write of torque enable = 0 to all six.
    let log = emulator.wire_log();
    let off = writes_of(&log, ct::TORQUE_ENABLE, 0);
    assert_eq!(off.len(), 6, "{log:#?}");
    assert!(log[off[0].0].is_sync_write());
}

#[test]
fn the_emergency_stop_handle_turns_torque_off_from_another_thread_mid_reads() {
    let (emulator, config) = hand_bus();
    let mut hand = DynamixelHand::open(&config).unwrap();
    let stop = hand.torque_off_handle();
    let reader = std::thread::spawn(move || {
        // Reads go on (the stop handle takes the bus between two transfers).
        for _ in 0..20 {
            let _ = hand.read_state();
            std::thread::sleep(Duration::from_millis(5));
        }
        hand
    });
    std::thread::sleep(Duration::from_millis(40));
    let clone = stop.clone();
    std::thread::spawn(move || clone.engage().unwrap())
        .join()
        .unwrap();
    assert!(eventually(Duration::from_millis(200), || torque_off_on(
        &emulator, &ALL
    )));
    assert_eq!(stop.ids(), &ALL);
    let hand = reader.join().unwrap();
    drop(hand);
    assert!(torque_off_on(&emulator, &ALL));
}
