//! The watchdog: each injected fault stops the hand within 100 ms, names the servo and the
//! fault, and leaves torque off on every servo that still listens.

use std::time::{Duration, Instant};

use softspin_emulators::{Emulator, Fault};
use softspin_recorder::rig::Hand;
use softspin_rig::DynamixelHand;
use softspin_rig::hand::control_table::HardwareErrors;

use crate::common::{eventually, hand_bus, timing, torque_off_on};

/// Runs state reads as a control loop would (asking every millisecond; the driver reads at
/// the servo-state rate), and injects the fault from another thread 1 ms after a state read
/// went out: the worst moment, since that read is already answered and the next one starts a
/// whole state period later. Returns the error and how long after the injection it came.
fn fault_after(
    inject: impl FnOnce(&Emulator) + Send,
) -> (Emulator, DynamixelHand, String, Duration) {
    fault_after_with(|_| {}, inject)
}

fn fault_after_with(
    configure: impl FnOnce(&mut softspin_rig::HandConfig),
    inject: impl FnOnce(&Emulator) + Send,
) -> (Emulator, DynamixelHand, String, Duration) {
    let (emulator, mut config) = hand_bus();
    configure(&mut config);
    let mut hand = DynamixelHand::open(&config).unwrap();
    let injected_at = std::sync::Mutex::new(None::<Instant>);
    let (message, failed_at) = std::thread::scope(|scope| {
        scope.spawn(|| {
            std::thread::sleep(Duration::from_millis(150));
            let reads = || {
                emulator
                    .wire_log()
                    .iter()
                    .filter(|r| r.is_sync_read())
                    .count()
            };
            let before = reads();
            while reads() == before {
                std::thread::sleep(Duration::from_micros(200));
            }
            std::thread::sleep(Duration::from_millis(1));
            *injected_at.lock().unwrap() = Some(Instant::now());
            inject(&emulator);
        });
        let started = Instant::now();
        loop {
            if let Err(e) = hand.read_state() {
                break (e.to_string(), Instant::now());
            }
            assert!(started.elapsed() < Duration::from_secs(3), "no fault seen");
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let injected = injected_at.lock().unwrap().expect("the fault was injected");
    let elapsed = failed_at.duration_since(injected);
    eprintln!("{message} ({elapsed:?} after the injection)");
    (emulator, hand, message, elapsed)
}

fn assert_stopped(emulator: &Emulator, hand: &mut DynamixelHand, message: &str, listening: &[u8]) {
    assert!(message.starts_with("hand: "), "{message}");
    assert!(
        message.contains("torque turned off on every servo"),
        "{message}"
    );
    assert!(
        eventually(Duration::from_millis(100), || torque_off_on(
            emulator, listening
        )),
        "torque still on: {:?}",
        emulator.servos()
    );
    // The fault is latched: nothing more goes out.
    emulator.clear_wire_log();
    let again = hand.command(&[0.0; 6]).unwrap_err().to_string();
    assert_eq!(again, message);
    assert!(hand.read_state().is_err());
    std::thread::sleep(Duration::from_millis(20));
    assert!(emulator.wire_log().is_empty());
}

#[test]
fn a_silent_servo_stops_the_hand_within_100_ms() {
    let _serial = timing();
    let (emulator, mut hand, message, elapsed) = fault_after(|e| {
        e.inject(3, Fault::Silent);
    });
    assert!(
        message.contains("servo 3: no reply to a state read (silent)"),
        "{message}"
    );
    assert!(elapsed < Duration::from_millis(100), "{elapsed:?}");
    assert_stopped(&emulator, &mut hand, &message, &[0, 1, 2, 4, 5]);
    // The silent servo heard nothing: its torque is still on in the emulator.
    assert!(emulator.servo(3).unwrap().torque_on);
}

#[test]
fn a_longer_silence_streak_is_confirmed_by_reading_the_servo_alone() {
    let _serial = timing();
    let (emulator, mut hand, message, elapsed) = fault_after_with(
        |c| c.watchdog.silent_reads = 2,
        |e| {
            e.inject(0, Fault::Silent);
        },
    );
    assert!(
        message.contains("servo 0: silent for 2 reads in a row"),
        "{message}"
    );
    // Two margins of 20 ms on top of the state read: about 105 ms at 57600 baud, which is why
    // the default is one read.
    assert!(elapsed < Duration::from_millis(150), "{elapsed:?}");
    // The confirming read went to servo 0 alone.
    assert!(emulator.wire_log().iter().any(|r| r.id == 0
        && matches!(
            r.instruction,
            softspin_emulators::dynamixel::Instruction::Read {
                address: 126,
                length: 10
            }
        )));
    assert_stopped(&emulator, &mut hand, &message, &[1, 2, 3, 4, 5]);
}

#[test]
fn a_crc_error_streak_stops_the_hand_within_100_ms() {
    let _serial = timing();
    let (emulator, mut hand, message, elapsed) = fault_after(|e| {
        e.inject(1, Fault::CorruptCrc);
    });
    assert!(
        message.contains("servo 1: 2 replies in a row with a bad CRC"),
        "{message}"
    );
    assert!(elapsed < Duration::from_millis(100), "{elapsed:?}");
    assert_stopped(&emulator, &mut hand, &message, &[0, 1, 2, 3, 4, 5]);
}

#[test]
fn a_hardware_error_alert_stops_the_hand_within_100_ms_naming_the_error() {
    let _serial = timing();
    let (emulator, mut hand, message, elapsed) = fault_after(|e| {
        e.raise_hardware_error(5, HardwareErrors::OVERLOAD | HardwareErrors::OVERHEATING);
    });
    assert!(
        message.contains("servo 5: hardware error alert: overheating, overload (0x24)"),
        "{message}"
    );
    assert!(elapsed < Duration::from_millis(100), "{elapsed:?}");
    assert_stopped(&emulator, &mut hand, &message, &[0, 1, 2, 3, 4, 5]);
}

#[test]
fn an_error_byte_streak_stops_the_hand_within_100_ms() {
    let _serial = timing();
    let (emulator, mut hand, message, elapsed) = fault_after(|e| {
        e.inject(2, Fault::ErrorByte(1));
    });
    assert!(
        message.contains("servo 2: 2 replies in a row with status error 1 (result fail)"),
        "{message}"
    );
    assert!(elapsed < Duration::from_millis(100), "{elapsed:?}");
    assert_stopped(&emulator, &mut hand, &message, &[0, 1, 2, 3, 4, 5]);
}

#[test]
fn the_bus_vanishing_stops_the_hand_naming_the_port() {
    let _serial = timing();
    let (mut emulator, config) = hand_bus();
    let mut hand = DynamixelHand::open(&config).unwrap();
    hand.read_state().unwrap();
    let vanished = Instant::now();
    emulator.vanish();
    let message = loop {
        if let Err(e) = hand.read_state() {
            break e.to_string();
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let elapsed = vanished.elapsed();
    let port = config.port.display().to_string();
    assert!(message.contains(&format!("bus {port} lost")), "{message}");
    assert!(elapsed < Duration::from_millis(100), "{elapsed:?}");
    assert!(hand.command(&[0.0; 6]).is_err());
}
