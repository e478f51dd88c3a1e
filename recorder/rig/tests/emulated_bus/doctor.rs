//! The doctor: a line per servo and no problem on a healthy bus, a named problem for each
//! injected fault, and nothing moved or written either way.

use softspin_emulators::dynamixel::Instruction;
use softspin_emulators::{Emulator, Fault};
use softspin_rig::hand::control_table::{self as ct, HardwareErrors};
use softspin_rig::{HandReport, check};

use crate::common::hand_bus;

fn doctor(set_up: impl FnOnce(&mut Emulator)) -> (Emulator, HandReport) {
    let (mut emulator, config) = hand_bus();
    set_up(&mut emulator);
    let report = check(&config);
    // The doctor only pings and reads.
    for r in emulator.wire_log() {
        assert!(
            matches!(r.instruction, Instruction::Ping | Instruction::Read { .. }),
            "the doctor sent {r:?}"
        );
    }
    (emulator, report)
}

fn assert_one_problem(report: &HandReport, want: &str) {
    let problems = report.problems();
    assert!(!problems.is_empty(), "{:#?}", report.lines());
    assert!(
        problems.iter().any(|p| p.contains(want)),
        "wanted {want:?} in {problems:#?}"
    );
    assert!(!report.healthy());
}

#[test]
fn a_healthy_bus_has_no_problems_and_one_line_per_servo() {
    let (emulator, report) = doctor(|e| {
        e.set_register(2, ct::PRESENT_POSITION, 2048 + 114); // +10 degrees
    });
    assert!(report.healthy(), "{:#?}", report.problems());
    let lines = report.lines();
    assert_eq!(lines.len(), 6);
    assert_eq!(
        lines[2],
        "servo 2: ping ok, XL330-M288 (1200), firmware 46, mode position (3), torque off, \
         position +10.0 deg, 30 C, 5.0 V, hardware errors none"
    );
    assert!(emulator.servos().iter().all(|s| !s.torque_on));
}

#[test]
fn doctor_names_a_silent_servo() {
    let (_e, report) = doctor(|e| {
        e.inject(4, Fault::Silent);
    });
    assert_one_problem(&report, "servo 4: ping: no reply");
    assert_eq!(report.lines()[4], "servo 4: no answer to ping");
}

#[test]
fn doctor_names_an_error_byte() {
    let (_e, report) = doctor(|e| {
        e.inject(1, Fault::ErrorByte(1));
    });
    assert_one_problem(&report, "servo 1: ping: status error 1 (result fail)");
}

#[test]
fn doctor_names_a_hardware_error() {
    let (_e, report) = doctor(|e| {
        e.raise_hardware_error(0, HardwareErrors::ELECTRICAL_SHOCK);
    });
    assert_one_problem(&report, "servo 0: hardware error: electrical shock (0x10)");
    assert!(report.lines()[0].contains("hardware errors electrical shock (0x10)"));
}

#[test]
fn doctor_names_corrupted_replies() {
    let (_e, report) = doctor(|e| {
        e.inject(5, Fault::CorruptCrc);
    });
    assert_one_problem(&report, "servo 5: ping: reply with a bad CRC");
}

#[test]
fn doctor_names_a_vanished_device() {
    let (_e, report) = doctor(Emulator::vanish);
    assert_one_problem(&report, "hand bus /dev/pts/");
    assert_eq!(report.lines().len(), 1);
}

#[test]
fn doctor_names_a_wrong_operating_mode_and_a_foreign_model() {
    let (_e, report) = doctor(|e| {
        e.set_register(3, ct::OPERATING_MODE, 16);
        e.set_register(2, ct::MODEL_NUMBER, 350);
    });
    assert_one_problem(&report, "servo 3: operating mode PWM (16)");
    assert_one_problem(
        &report,
        "servo 2: model number 350 is not an accepted X-series servo",
    );
}

#[test]
fn doctor_names_heat_low_voltage_and_a_position_beyond_the_limits() {
    let (_e, report) = doctor(|e| {
        e.set_register(0, ct::PRESENT_TEMPERATURE, 72);
        e.set_register(1, ct::PRESENT_INPUT_VOLTAGE, 31);
        e.set_register(2, ct::PRESENT_POSITION, 2048 - 300);
    });
    assert_one_problem(
        &report,
        "servo 0: temperature 72 C at or above its limit 70 C",
    );
    assert_one_problem(
        &report,
        "servo 1: input voltage 3.1 V outside its limits [3.5, 7.0] V",
    );
    assert_one_problem(
        &report,
        "servo 2: position -26.4 deg is outside its limits [-20, 20] deg",
    );
}
