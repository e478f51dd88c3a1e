//! SIGTERM, SIGINT and a panic in a process holding the hand leave torque off on every servo.
//! The test binary re-runs itself as the child (the ignored test `child_holds_the_hand`),
//! pointed at this process's emulator.

use std::io::{BufRead, BufReader};
use std::os::unix::process::ExitStatusExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use softspin_recorder::rig::Hand;
use softspin_rig::hand::control_table as ct;
use softspin_rig::{
    AfterStop, DynamixelHand, HandConfig, install_stop_on_panic, install_stop_on_signals,
};

use crate::common::{eventually, hand_bus, torque_off_on, writes_of};

const ALL: [u8; 6] = [0, 1, 2, 3, 4, 5];

/// The child: opens the hand named by the environment, installs the stops, says READY and
/// moves the hand until it is killed (or panics when asked to).
#[test]
#[ignore = "run by the signal tests as a child process"]
fn child_holds_the_hand() {
    let Ok(port) = std::env::var("SOFTSPIN_CHILD_PORT") else {
        return;
    };
    let config = HandConfig::with_defaults(port, 57_600);
    let mut hand = DynamixelHand::open(&config).unwrap();
    let _signals = install_stop_on_signals(hand.torque_off_handle(), AfterStop::EndNow).unwrap();
    install_stop_on_panic(hand.torque_off_handle());
    println!("READY");
    let panic_after = std::env::var("SOFTSPIN_CHILD_PANIC").is_ok();
    let until = Instant::now() + Duration::from_secs(10);
    let mut k = 0.0;
    while Instant::now() < until {
        k += 1.0;
        hand.command(&[(k % 10.0), 0.0, -(k % 10.0), 0.0, 0.0, 0.0])
            .unwrap();
        hand.read_state().unwrap();
        if panic_after && k > 5.0 {
            // Keep the hand alive across the panic, as a bug elsewhere would.
            let hand = std::mem::ManuallyDrop::new(hand);
            let _ = &hand;
            panic!("a bug in the recorder");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn run_child(signal: Option<&str>) -> std::process::ExitStatus {
    let (emulator, _config) = hand_bus();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "signals::child_holds_the_hand",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("SOFTSPIN_CHILD_PORT", emulator.port_path())
        .envs(signal.is_none().then_some(("SOFTSPIN_CHILD_PANIC", "1")))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut lines = BufReader::new(stdout).lines();
    assert!(
        lines.any(|l| l.map(|l| l.contains("READY")).unwrap_or(false)),
        "the child did not start"
    );
    assert!(eventually(Duration::from_secs(2), || emulator
        .servos()
        .iter()
        .all(|s| s.torque_on)));
    if let Some(signal) = signal {
        std::thread::sleep(Duration::from_millis(100)); // mid-trial: goals are going out
        let killed = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
    }
    let status = child.wait().unwrap();
    assert!(
        eventually(Duration::from_millis(300), || torque_off_on(
            &emulator, &ALL
        )),
        "torque still on after the child ended ({status:?}): {:?}",
        emulator.servos()
    );
    // It was the stop's Sync Write of torque enable = 0, not a Drop (the process did not unwind).
    let log = emulator.wire_log();
    let off = writes_of(&log, ct::TORQUE_ENABLE, 0);
    assert!(off.len() >= 6 && log[off[0].0].is_sync_write(), "{log:#?}");
    status
}

#[test]
fn sigterm_mid_trial_leaves_torque_off() {
    let status = run_child(Some("-TERM"));
    assert_eq!(status.signal(), Some(15), "{status:?}");
}

#[test]
fn sigint_mid_trial_leaves_torque_off() {
    let status = run_child(Some("-INT"));
    assert_eq!(status.signal(), Some(2), "{status:?}");
}

#[test]
fn a_panic_leaves_torque_off() {
    let status = run_child(None);
    assert!(!status.success(), "{status:?}");
}
