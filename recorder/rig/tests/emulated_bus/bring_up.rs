//! Bring-up: a move by deltas and back, and the emulator served on a link path for other
//! tools.

use std::time::Duration;

use softspin_emulators::dynamixel::{Emulator, EmulatorConfig, EmulatorError};
use softspin_rig::hand::control_table as ct;
use softspin_rig::{DynamixelHand, HandConfig, check, move_and_return};

use crate::common::{BAUD, eventually, hand_bus, torque_off_on, writes_of};

#[test]
fn a_bring_up_move_goes_there_and_back_and_ends_with_torque_off() {
    let (emulator, config) = hand_bus();
    let mut hand = DynamixelHand::open(&config).unwrap();
    emulator.clear_wire_log();
    let deltas = [10.0, -10.0, 5.0, 0.0, 0.0, -5.0];
    let report = move_and_return(
        &mut hand,
        &deltas,
        Duration::from_millis(250),
        Duration::from_millis(250),
    )
    .unwrap();
    for (i, want) in deltas.iter().enumerate() {
        assert!((report.reached_deg[i] - want).abs() <= 0.1, "{report:?}");
        assert!(report.returned_deg[i].abs() <= 0.1, "{report:?}");
    }
    assert!(report.reads >= 8, "{report:?}");
    assert_eq!(report.lines(&config.ids()).len(), 6);
    let log = emulator.wire_log();
    let goals: Vec<_> = log
        .iter()
        .filter(|r| !r.register_writes(ct::GOAL_POSITION).is_empty())
        .collect();
    assert_eq!(goals.len(), 2);
    assert_eq!(goals[1].register_writes(ct::GOAL_POSITION)[0], (0, 2048));
    assert!(eventually(Duration::from_millis(100), || torque_off_on(
        &emulator,
        &config.ids()
    )));
    assert!(!writes_of(&emulator.wire_log(), ct::TORQUE_ENABLE, 0).is_empty());
    // Beyond a limit: nothing moves.
    emulator.clear_wire_log();
    let mut hand = DynamixelHand::open(&config).unwrap();
    emulator.clear_wire_log();
    let err = move_and_return(
        &mut hand,
        &[30.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        Duration::ZERO,
        Duration::ZERO,
    )
    .unwrap_err();
    assert!(err.to_string().contains("servo 0"), "{err}");
    assert!(emulator.wire_log().is_empty());
}

#[test]
fn the_emulator_serves_on_a_link_that_goes_with_it() {
    let dir = std::env::temp_dir().join(format!("softspin-rig-link-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("hand");
    let emulator = Emulator::serve_on_link(EmulatorConfig::moe_hand(BAUD), &link).unwrap();
    assert_eq!(std::fs::read_link(&link).unwrap(), emulator.port_path());
    let report = check(&HandConfig::with_defaults(&link, BAUD));
    assert!(report.healthy(), "{:?}", report.problems());
    // A second emulator replaces a stale link, never a file.
    let second = Emulator::serve_on_link(EmulatorConfig::moe_hand(BAUD), &link).unwrap();
    assert_eq!(std::fs::read_link(&link).unwrap(), second.port_path());
    drop(second);
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "the link outlived its emulator"
    );
    drop(emulator);
    let file = dir.join("not-a-link");
    std::fs::write(&file, "keep me").unwrap();
    let err = Emulator::serve_on_link(EmulatorConfig::moe_hand(BAUD), &file).unwrap_err();
    assert!(matches!(err, EmulatorError::LinkInTheWay { .. }), "{err}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
    std::fs::remove_dir_all(&dir).unwrap();
}
