//! Start-up: pings, refusals, profile, limits, torque on last, EEPROM only with torque off.

use softspin_emulators::dynamixel::Instruction;
use softspin_rig::hand::control_table::{self as ct, HardwareErrors};
use softspin_rig::{DynamixelHand, HandError};

use crate::common::{hand_bus, torque_off_on, writes, writes_of};

#[test]
fn start_up_pings_every_id_first_and_turns_torque_on_last() {
    let (emulator, config) = hand_bus();
    let hand = DynamixelHand::open(&config).unwrap();
    let log = emulator.wire_log();
    // Every id is pinged, and the pings are the first six packets, in the action's order.
    let pinged: Vec<u8> = log
        .iter()
        .take(6)
        .filter(|r| r.instruction == Instruction::Ping)
        .map(|r| r.id)
        .collect();
    assert_eq!(pinged, vec![0, 1, 2, 3, 4, 5]);
    // Torque on for all six, and after every other write of the start-up.
    let torque_on = writes_of(&log, ct::TORQUE_ENABLE, 1);
    let mut on_ids: Vec<u8> = torque_on.iter().map(|(_, id)| *id).collect();
    on_ids.sort();
    assert_eq!(on_ids, vec![0, 1, 2, 3, 4, 5]);
    let first_on = torque_on.iter().map(|(i, _)| *i).min().unwrap();
    let last_other_write = writes(&log)
        .iter()
        .filter(|(_, _, a, _)| *a != ct::TORQUE_ENABLE.address)
        .map(|(i, ..)| *i)
        .max()
        .unwrap();
    assert!(
        last_other_write < first_on,
        "a write after torque on: {log:#?}"
    );
    for s in emulator.servos() {
        assert!(s.torque_on, "servo {} torque off", s.id);
        // The goal was set to where the servo rests, so torque on did not move it.
        assert_eq!(s.goal_ticks, 2048);
    }
    // The limits (+-20 degrees = 2048 -+ 228) were written into the position limits.
    for id in 0..6 {
        assert_eq!(emulator.register(id, ct::MAX_POSITION_LIMIT), Some(2276));
        assert_eq!(emulator.register(id, ct::MIN_POSITION_LIMIT), Some(1820));
    }
    assert_eq!(hand.servos().len(), 6);
    assert_eq!(hand.servos()[0].model.name, "XL330-M288");
}

#[test]
fn eeprom_is_written_only_with_torque_off_even_when_torque_was_left_on() {
    let (emulator, config) = hand_bus();
    for id in 0..6 {
        emulator.set_register(id, ct::TORQUE_ENABLE, 1);
    }
    let _hand = DynamixelHand::open(&config).unwrap();
    let log = emulator.wire_log();
    // Replay the log: torque state per id (all on at first), no EEPROM write while on.
    let mut on = [true; 6];
    let mut eeprom_writes = 0;
    for (_, id, address, data) in writes(&log) {
        let i = usize::from(id);
        if address == ct::TORQUE_ENABLE.address {
            on[i] = data[0] != 0;
        } else if ct::is_eeprom(address) {
            assert!(
                !on[i],
                "EEPROM write to {address} on servo {id} with torque on"
            );
            eeprom_writes += 1;
        }
    }
    assert_eq!(
        eeprom_writes, 12,
        "max and min position limit on six servos"
    );
    // The emulator refuses EEPROM writes with torque on: the limits it holds prove they landed.
    for id in 0..6 {
        assert_eq!(emulator.register(id, ct::MIN_POSITION_LIMIT), Some(1820));
    }
    assert!(emulator.servos().iter().all(|s| s.torque_on));
}

#[test]
fn profile_velocity_and_acceleration_are_written_when_asked() {
    let (emulator, mut config) = hand_bus();
    config.profile_velocity_rpm = Some(50.0);
    config.profile_acceleration_rev_per_min2 = Some(4000.0);
    let _hand = DynamixelHand::open(&config).unwrap();
    let log = emulator.wire_log();
    // 50 / 0.229 = 218.3 -> 218 units; 4000 / 214.577 = 18.6 -> 19 units.
    assert_eq!(writes_of(&log, ct::PROFILE_VELOCITY, 218).len(), 6);
    assert_eq!(writes_of(&log, ct::PROFILE_ACCELERATION, 19).len(), 6);
    for id in 0..6 {
        assert_eq!(emulator.register(id, ct::PROFILE_VELOCITY), Some(218));
        assert_eq!(emulator.register(id, ct::PROFILE_ACCELERATION), Some(19));
    }
}

#[test]
fn no_profile_is_written_unless_asked() {
    let (emulator, config) = hand_bus();
    let _hand = DynamixelHand::open(&config).unwrap();
    let log = emulator.wire_log();
    assert!(
        writes(&log)
            .iter()
            .all(|(_, _, a, _)| *a != ct::PROFILE_VELOCITY.address
                && *a != ct::PROFILE_ACCELERATION.address)
    );
}

fn refused(emulator: &softspin_emulators::Emulator, err: &HandError, want: &str) {
    assert!(err.to_string().contains(want), "{err}");
    let log = emulator.wire_log();
    assert!(
        writes_of(&log, ct::TORQUE_ENABLE, 1).is_empty(),
        "torque was turned on: {log:#?}"
    );
    assert!(torque_off_on(emulator, &[0, 1, 2, 3, 4, 5]));
}

#[test]
fn a_model_that_is_not_x_series_is_refused() {
    let (emulator, config) = hand_bus();
    emulator.set_register(3, ct::MODEL_NUMBER, 12); // AX-12A
    let err = DynamixelHand::open(&config).unwrap_err();
    assert!(
        matches!(err, HandError::NotXSeries { id: 3, model: 12 }),
        "{err}"
    );
    refused(&emulator, &err, "servo 3: model number 12");
}

#[test]
fn a_wrong_operating_mode_is_refused() {
    let (emulator, config) = hand_bus();
    emulator.set_register(2, ct::OPERATING_MODE, 1); // velocity
    let err = DynamixelHand::open(&config).unwrap_err();
    refused(&emulator, &err, "servo 2: operating mode velocity (1)");
}

#[test]
fn extended_and_current_based_position_modes_are_accepted() {
    let (emulator, config) = hand_bus();
    emulator.set_register(0, ct::OPERATING_MODE, 4);
    emulator.set_register(1, ct::OPERATING_MODE, 5);
    let _hand = DynamixelHand::open(&config).unwrap();
    assert!(emulator.servos().iter().all(|s| s.torque_on));
}

#[test]
fn a_hardware_error_at_start_up_is_refused() {
    let (emulator, config) = hand_bus();
    emulator.raise_hardware_error(4, HardwareErrors::OVERHEATING);
    let err = DynamixelHand::open(&config).unwrap_err();
    refused(
        &emulator,
        &err,
        "servo 4: hardware error status set: overheating",
    );
}

#[test]
fn a_missing_servo_is_refused_naming_it() {
    let (emulator, config) = hand_bus();
    emulator.inject(5, softspin_emulators::Fault::Silent);
    let err = DynamixelHand::open(&config).unwrap_err();
    refused(&emulator, &err, "servo 5: ping");
}

#[test]
fn a_servo_resting_outside_its_limits_is_refused() {
    let (emulator, config) = hand_bus();
    emulator.set_register(1, ct::PRESENT_POSITION, 2048 + 400); // +35 degrees
    let err = DynamixelHand::open(&config).unwrap_err();
    refused(&emulator, &err, "servo 1: present position 35.2 deg");
}
