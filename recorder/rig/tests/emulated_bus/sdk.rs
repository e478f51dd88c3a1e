//! The emulator checked against the official ROBOTIS Python SDK (`dynamixel-sdk`, pinned in
//! `scripts/requirements.txt`), so it is not only agreeing with our own driver: the script
//! `tests/python/dynamixel_sdk_check.py` talks to the emulator's pty and prints what the SDK
//! saw; this compares it with the emulator's table and wire log.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use softspin_emulators::Fault;
use softspin_emulators::dynamixel::{Emulator, EmulatorConfig, Instruction};
use softspin_rig::hand::control_table::{self as ct, HardwareErrors};

use crate::common::timing;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The venv's Python (or `SOFTSPIN_PYTHON`); fails, never skips, when it or the SDK is missing.
fn python() -> PathBuf {
    let python = std::env::var_os("SOFTSPIN_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"));
    let ok = Command::new(&python)
        .args(["-c", "import dynamixel_sdk"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    assert!(
        ok,
        "{} cannot import dynamixel_sdk: run scripts/setup.sh (it installs scripts/requirements.txt \
         into .venv), or point SOFTSPIN_PYTHON at a Python that has dynamixel-sdk",
        python.display()
    );
    python
}

fn run_sdk(emulator: &Emulator, mode: &str) -> Value {
    let out = Command::new(python())
        .arg(repo_root().join("tests/python/dynamixel_sdk_check.py"))
        .arg(emulator.port_path())
        .args([
            "--baud",
            &emulator.baud().to_string(),
            "--ids",
            "0,1,2,3,4,5",
            "--mode",
            mode,
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the SDK script failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn int(v: &Value) -> i64 {
    v.as_i64().unwrap_or_else(|| panic!("not an integer: {v}"))
}

#[test]
fn the_official_sdk_pings_reads_writes_and_sync_reads_the_emulator() {
    let _serial = timing();
    let emulator = Emulator::start(EmulatorConfig::moe_hand(57_600)).unwrap();
    emulator.set_register(2, ct::PRESENT_POSITION, 2100);
    emulator.set_register(3, ct::PRESENT_TEMPERATURE, 41);
    let r = run_sdk(&emulator, "healthy");
    let c = &r["constants"];
    let success = int(&c["COMM_SUCCESS"]);
    for id in 0..6u8 {
        let k = id.to_string();
        let ping = &r["ping"][&k];
        assert_eq!(int(&ping["result"]), success, "{ping}");
        assert_eq!(int(&ping["value"]), 1200);
        assert_eq!(int(&ping["error"]), 0);
        let read = &r["read"][&k];
        for (name, register) in [
            ("model_number", ct::MODEL_NUMBER),
            ("firmware", ct::FIRMWARE_VERSION),
            ("operating_mode", ct::OPERATING_MODE),
            ("input_voltage", ct::PRESENT_INPUT_VOLTAGE),
            ("temperature", ct::PRESENT_TEMPERATURE),
        ] {
            assert_eq!(
                int(&read[name]["result"]),
                success,
                "{name}: {}",
                read[name]
            );
            assert_eq!(
                int(&read[name]["value"]),
                emulator.register(id, register).unwrap(),
                "servo {id} {name}"
            );
        }
        let want_position = if id == 2 { 2100 } else { 2048 };
        assert_eq!(int(&read["present_position"]["value"]), want_position);
        let write = &r["write"][&k];
        for name in ["led", "profile_velocity", "torque_on"] {
            assert_eq!(int(&write[name]["result"]), success);
            assert_eq!(int(&write[name]["error"]), 0, "{name}: {}", write[name]);
        }
        // The EEPROM write with torque on: the access error, as the SDK names it.
        let eeprom = &write["eeprom_with_torque_on"];
        assert_eq!(int(&eeprom["result"]), success);
        assert_eq!(int(&eeprom["error"]), 7, "{eeprom}");
        assert!(
            eeprom["error_text"]
                .as_str()
                .unwrap()
                .contains("not available")
        );
        assert_eq!(emulator.register(id, ct::OPERATING_MODE), Some(3));
        assert_eq!(emulator.register(id, ct::LED), Some(1));
    }
    for id in 1..6u8 {
        assert_eq!(
            emulator.register(id, ct::PROFILE_VELOCITY),
            Some(100 + i64::from(id))
        );
    }
    // Byte stuffing both ways: 0x00FDFFFF is FF FF FD 00 on the wire.
    assert_eq!(int(&r["stuffing"]["write"]["result"]), success);
    assert_eq!(int(&r["stuffing"]["read"]["value"]), 0x00FD_FFFF);
    assert_eq!(
        emulator.register(0, ct::PROFILE_VELOCITY),
        Some(0x00FD_FFFF)
    );
    let stuffed = emulator
        .wire_log()
        .into_iter()
        .find(|w| {
            w.instruction
                == Instruction::Write {
                    address: 112,
                    data: vec![0xFF, 0xFF, 0xFD, 0x00],
                }
        })
        .expect("the stuffed write in the log");
    // dynamixel-sdk 4.1.0 sends it unstuffed (16 bytes, not 17): its `txPacket` drops the
    // list `addStuffing` returns when stuffing lengthens the packet. The emulator takes an
    // `FF FF FD` not followed by `FD` as data, so the write still lands; the reply, which the
    // emulator does stuff, is unstuffed by the SDK's `removeStuffing` (the value read back).
    assert_eq!(stuffed.wire_bytes, 16);
    // Sync write: one packet on the wire, goals in the table; sync reads see them reached.
    assert_eq!(int(&r["sync_write"]["result"]), success);
    let log = emulator.wire_log();
    let sync_writes: Vec<_> = log
        .iter()
        .filter(|w| !w.register_writes(ct::GOAL_POSITION).is_empty())
        .collect();
    assert_eq!(sync_writes.len(), 1);
    assert!(sync_writes[0].is_sync_write());
    assert_eq!(int(&r["sync_read_position"]["result"]), success);
    assert_eq!(int(&r["sync_read_span"]["result"]), success);
    for id in 0..6u8 {
        let k = id.to_string();
        let goal = 2048 + 10 * i64::from(id) + 1;
        if id < 5 {
            assert_eq!(emulator.register(id, ct::GOAL_POSITION), Some(goal));
        }
        assert_eq!(int(&r["sync_write"]["goals"][&k]), goal);
        assert_eq!(
            int(&r["sync_read_position"]["values"][&k]),
            goal,
            "servo {id}"
        );
        assert_eq!(
            int(&r["sync_read_span"]["position"][&k]),
            goal,
            "servo {id}"
        );
        assert_eq!(
            int(&r["sync_read_span"]["current"][&k]),
            0,
            "at rest: no current"
        );
    }
    // Reboot (of servo 5) answers and leaves torque off.
    assert_eq!(int(&r["reboot"]["reboot"]["result"]), success);
    assert_eq!(int(&r["reboot"]["torque_after"]["value"]), 0);
    assert!(!emulator.servo(5).unwrap().torque_on);
    assert!(emulator.servo(4).unwrap().torque_on);
}

#[test]
fn the_official_sdk_sees_the_injected_faults() {
    let _serial = timing();
    let emulator = Emulator::start(EmulatorConfig::moe_hand(57_600)).unwrap();
    emulator.inject(1, Fault::ErrorByte(1));
    emulator.raise_hardware_error(2, HardwareErrors::OVERLOAD);
    emulator.inject(3, Fault::Silent);
    emulator.inject(4, Fault::CorruptCrc);
    let r = run_sdk(&emulator, "faults");
    let c = &r["constants"];
    let (success, timeout, corrupt) = (
        int(&c["COMM_SUCCESS"]),
        int(&c["COMM_RX_TIMEOUT"]),
        int(&c["COMM_RX_CORRUPT"]),
    );
    let alert = int(&c["ERRBIT_ALERT"]);
    let ping = |id: u8| &r["ping"][id.to_string()];
    let hw = |id: u8| &r["hardware_error"][id.to_string()];
    for id in [0u8, 5] {
        assert_eq!(int(&ping(id)["result"]), success);
        assert_eq!(int(&ping(id)["error"]), 0);
        assert_eq!(int(&hw(id)["value"]), 0);
    }
    // An error byte: delivered, with the error the SDK names.
    assert_eq!(int(&ping(1)["result"]), success);
    assert_eq!(int(&ping(1)["error"]), 1);
    assert!(
        ping(1)["error_text"]
            .as_str()
            .unwrap()
            .contains("Failed to process")
    );
    // A hardware error: the alert bit on every status, and address 70 holds the bits.
    assert_eq!(int(&ping(2)["result"]), success);
    assert_eq!(int(&ping(2)["error"]), alert);
    assert!(
        ping(2)["error_text"]
            .as_str()
            .unwrap()
            .contains("Hardware error")
    );
    assert_eq!(int(&hw(2)["value"]), i64::from(HardwareErrors::OVERLOAD));
    assert_eq!(int(&hw(2)["error"]), alert);
    // A silent id: no status packet. Corrupted CRCs: an incorrect status packet.
    assert_eq!(int(&ping(3)["result"]), timeout, "{}", ping(3));
    assert_eq!(int(&hw(3)["result"]), timeout);
    assert_eq!(int(&ping(4)["result"]), corrupt, "{}", ping(4));
    assert_eq!(int(&hw(4)["result"]), corrupt);
    // Group sync reads: fine with an error byte or an alert, a timeout with a silent id, corrupt
    // with a bad CRC; reply by reply the alert bit shows.
    let sync = |id: u8| &r["sync_read"][id.to_string()];
    assert_eq!(int(&sync(1)["result"]), success);
    assert_eq!(int(&sync(2)["result"]), success);
    assert_eq!(int(&sync(3)["result"]), timeout);
    assert_eq!(int(&sync(4)["result"]), corrupt);
    assert_eq!(int(&sync(5)["result"]), success);
    let replies = sync(2)["replies"].as_array().unwrap();
    assert_eq!(int(&replies[0]["error"]), 0);
    assert_eq!(int(&replies[1]["error"]), alert);
    let replies = sync(1)["replies"].as_array().unwrap();
    assert_eq!(int(&replies[1]["error"]), 1);
    // What the emulator received from the SDK decodes as the instructions the SDK sends.
    let log = emulator.wire_log();
    assert!(log.iter().all(|w| w.crc_ok));
    assert!(log.iter().any(|w| w.instruction
        == Instruction::SyncRead {
            address: 132,
            length: 4,
            ids: vec![0, 3]
        }));
}
