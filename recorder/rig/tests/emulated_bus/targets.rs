//! Goals: one Sync Write with the expected ticks; targets beyond a limit never reach the wire.

use std::time::Duration;

use softspin_emulators::dynamixel::Instruction;
use softspin_recorder::rig::Hand;
use softspin_recorder::schedule::{Timeline, schedule};
use softspin_rig::hand::control_table as ct;
use softspin_rig::{DynamixelHand, HandError};
use softspin_schemas::action::Action;

use crate::common::{eventually, expected_tick, hand_bus};

#[test]
fn command_sends_one_sync_write_of_the_expected_ticks() {
    let (emulator, mut config) = hand_bus();
    config.servos[3].neutral_tick = 2000;
    config.servos[4].direction = -1;
    config.servos[5].neutral_tick = 2100;
    config.servos[5].direction = -1;
    let mut hand = DynamixelHand::open(&config).unwrap();
    emulator.clear_wire_log();
    let targets = [-12.0, 0.0, 12.3, 19.9, 5.5, -20.0];
    hand.command(&targets).unwrap();
    assert!(eventually(Duration::from_millis(200), || !emulator
        .wire_log()
        .is_empty()));
    std::thread::sleep(Duration::from_millis(20));
    let log = emulator.wire_log();
    assert_eq!(log.len(), 1, "{log:#?}");
    let Instruction::SyncWrite {
        address,
        length,
        entries,
    } = &log[0].instruction
    else {
        panic!("not a sync write: {:?}", log[0]);
    };
    assert_eq!((log[0].id, *address, *length), (0xFE, 116, 4));
    assert_eq!(entries.len(), 6);
    for (i, (id, data)) in entries.iter().enumerate() {
        let s = &config.servos[i];
        assert_eq!(*id, s.id);
        let got = i32::from_le_bytes([data[0], data[1], data[2], data[3]]);
        let want = expected_tick(s.neutral_tick, s.direction, targets[i]);
        assert!(
            (f64::from(got) - want).abs() <= 1.0,
            "servo {id}: {got} vs {want}"
        );
        // The emulated servo took it as its goal.
        assert_eq!(
            emulator.register(*id, ct::GOAL_POSITION),
            Some(i64::from(got))
        );
    }
}

#[test]
fn a_target_beyond_a_limit_is_refused_with_nothing_on_the_wire() {
    let (emulator, mut config) = hand_bus();
    config.servos[2].max_deg = 15.0;
    let mut hand = DynamixelHand::open(&config).unwrap();
    emulator.clear_wire_log();
    let goals_before: Vec<i32> = emulator.servos().iter().map(|s| s.goal_ticks).collect();
    for bad in [
        [0.0, 0.0, 15.5, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, -20.01],
        [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
    ] {
        let err = hand.check_targets(&bad).unwrap_err();
        assert!(matches!(err, HandError::TargetOutOfLimits { .. }), "{err}");
        let err = hand.command(&bad).unwrap_err().to_string();
        assert!(err.starts_with("hand: servo "), "{err}");
        assert!(
            err.contains("outside its limits") && err.contains("nothing was sent"),
            "{err}"
        );
    }
    std::thread::sleep(Duration::from_millis(30));
    assert!(emulator.wire_log().is_empty(), "{:#?}", emulator.wire_log());
    let goals_after: Vec<i32> = emulator.servos().iter().map(|s| s.goal_ticks).collect();
    assert_eq!(goals_before, goals_after);
    // A whole plan is checked before anything moves.
    let mut action = Action::INITIAL;
    action.servo_deltas_deg[2] = 18.0;
    let steps = schedule(&action, &Timeline::default());
    let err = hand.check_steps(&steps).unwrap_err().to_string();
    assert!(
        err.contains("servo 2 (action index 2): target 18 deg"),
        "{err}"
    );
    assert!(
        hand.check_steps(&schedule(&Action::INITIAL, &Timeline::default()))
            .is_ok()
    );
}
