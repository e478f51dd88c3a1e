//! The emulator checked against the official UFactory client (`xarm-python-sdk`, pinned in
//! `scripts/requirements.txt`), so it is not only agreeing with our own client: the script
//! `tests/python/xarm_sdk_check.py` drives the emulator with `XArmAPI` and prints what the SDK
//! saw; this compares it with the emulator's state and command log.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde_json::Value;
use softspin_emulators::xarm::{ArmCommand, XArmEmulator, XArmEmulatorConfig};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The venv's Python (or `SOFTSPIN_PYTHON`); fails, never skips, when it or the SDK is missing.
/// Checked once per test binary, before any script runs: the SDK's first import creates its
/// log folder (`~/.UFACTORY/log/xarm/sdk`) with an exists-then-create race, so two tests
/// importing it at once on a fresh machine made one fail with `FileExistsError`.
fn python() -> PathBuf {
    static CHECKED: std::sync::Mutex<Option<PathBuf>> = std::sync::Mutex::new(None);
    let mut checked = CHECKED.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(python) = checked.as_ref() {
        return python.clone();
    }
    let python = std::env::var_os("SOFTSPIN_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"));
    let ok = Command::new(&python)
        .args(["-c", "import xarm.wrapper"])
        .stdout(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    assert!(
        ok,
        "{} cannot import xarm (xarm-python-sdk): run scripts/setup.sh (it installs \
         scripts/requirements.txt into .venv), or point SOFTSPIN_PYTHON at a Python that has it",
        python.display()
    );
    *checked = Some(python.clone());
    python
}

fn script(emulator: &XArmEmulator, mode: &str) -> Command {
    let mut c = Command::new(python());
    c.arg(repo_root().join("tests/python/xarm_sdk_check.py"))
        .args(["--port", &emulator.port().to_string()])
        .args(["--report-port", &emulator.report_port().to_string()])
        .args(["--mode", mode]);
    c
}

fn last_json(stdout: &str) -> Value {
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no JSON from the SDK script:\n{stdout}"));
    serde_json::from_str(line).unwrap()
}

fn int(v: &Value) -> i64 {
    v.as_i64().unwrap_or_else(|| panic!("not an integer: {v}"))
}

#[test]
fn the_official_sdk_enables_moves_with_wait_and_reads_the_pose() {
    let emulator = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let out = script(&emulator, "basic").output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the SDK script failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = last_json(&stdout);
    assert_eq!(r["connected"], Value::Bool(true), "{r}");
    // The SDK parsed the emulator's 87-byte report frames (report_type='real'): the start
    // pose, x y z in mm and roll in degrees, and state 4.
    let first = &r["first_report_position"];
    for (i, w) in [300.0, 0.0, 300.0].iter().enumerate() {
        assert!((first[i].as_f64().unwrap() - w).abs() < 1e-3, "{r}");
    }
    assert!(
        (first[3].as_f64().unwrap().abs() - 180.0).abs() < 1e-3,
        "{r}"
    );
    assert_eq!(int(&r["report_state"]), 4, "{r}");
    assert_eq!(r["version_number"], serde_json::json!([1, 10, 0]), "{r}");
    // get_state: (code, state); a fresh controller is stopped, motors off.
    assert_eq!(r["initial_state"], serde_json::json!([0, 4]), "{r}");
    assert_eq!(
        r["get_err_warn_code_initial"],
        serde_json::json!([0, [0, 0]])
    );
    for k in ["motion_enable", "set_mode", "set_state"] {
        assert_eq!(int(&r[k]), 0, "{k}: {r}");
    }
    assert_eq!(r["state_after_set_state"], serde_json::json!([0, 0]), "{r}");
    // set_position(wait=True) returned 0 after the move took its time: 50 mm in y and 50 mm
    // down from (300, 0, 300) at 250 mm/s is about 0.28 s.
    assert_eq!(int(&r["set_position"]), 0, "{r}");
    let took = r["set_position_s"].as_f64().unwrap();
    assert!(
        took >= 0.25,
        "set_position(wait=True) returned after {took} s"
    );
    let pos = &r["get_position"];
    assert_eq!(int(&pos[0]), 0, "{r}");
    let want = [300.0, 50.0, 250.0, 180.0, 0.0, 0.0];
    for (i, w) in want.iter().enumerate() {
        let got = pos[1][i].as_f64().unwrap();
        let err = if i < 3 {
            (got - w).abs()
        } else {
            // The SDK may report roll as -180.
            let d = (got - w).rem_euclid(360.0);
            d.min(360.0 - d)
        };
        assert!(err < 0.01, "get_position[{i}] = {got}, want {w}: {r}");
    }
    // The report stream's pose (what the SDK's own wait and `position` read) is there too.
    for (i, w) in want.iter().take(3).enumerate() {
        assert!(
            (r["report_position"][i].as_f64().unwrap() - w).abs() < 0.01,
            "{r}"
        );
    }
    assert_eq!(r["state_after_move"], serde_json::json!([0, 2]), "{r}");
    assert_eq!(int(&r["set_state_stop"]), 0);
    assert_eq!(r["state_after_stop"], serde_json::json!([0, 4]), "{r}");
    // The emulator's side: where the arm is, and what the SDK sent.
    let p = emulator.pose_mm_rad();
    assert!(
        (p[0] - 300.0).abs() < 1e-3 && (p[1] - 50.0).abs() < 1e-3 && (p[2] - 250.0).abs() < 1e-3
    );
    assert_eq!(emulator.state(), 4);
    let log = emulator.log();
    let moves: Vec<_> = log
        .iter()
        .filter_map(|r| match &r.command {
            ArmCommand::MoveLine {
                pose_mm_rad,
                speed_mm_s,
                acc_mm_s2,
            } => Some((*pose_mm_rad, *speed_mm_s, *acc_mm_s2)),
            _ => None,
        })
        .collect();
    assert_eq!(moves.len(), 1, "{log:?}");
    assert!(
        (moves[0].0[3].abs() - std::f32::consts::PI).abs() < 1e-4,
        "radians on the wire"
    );
    assert_eq!((moves[0].1, moves[0].2), (250.0, 2000.0));
    assert!(log.iter().any(|r| r.command
        == ArmCommand::MotionEnable {
            axis: 8,
            enable: true
        }));
    assert!(log.iter().any(|r| r.command == ArmCommand::SetMode(0)));
    assert!(log.iter().any(|r| r.command == ArmCommand::SetState(0)));
    assert!(log.iter().any(|r| r.command == ArmCommand::SetState(4)));
    // Everything the SDK sent over this connection is a register the emulator models.
    let unknown: Vec<_> = log
        .iter()
        .filter(|r| matches!(r.command, ArmCommand::Unknown(_)))
        .collect();
    assert!(
        unknown.is_empty(),
        "registers the emulator does not model: {unknown:?}"
    );
}

#[test]
fn the_official_sdk_reads_and_cleans_an_injected_error() {
    let emulator = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let mut child = script(&emulator, "error")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut seen = String::new();
    loop {
        let mut line = String::new();
        assert!(
            stdout.read_line(&mut line).unwrap() > 0,
            "script ended: {seen}"
        );
        seen.push_str(&line);
        if line.trim() == "READY" {
            break;
        }
    }
    emulator.inject_error(22);
    child.stdin.take().unwrap().write_all(b"go\n").unwrap();
    let out = child.wait_with_output().unwrap();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stdout, &mut rest).unwrap();
    assert!(
        out.status.success(),
        "the SDK script failed: {seen}{rest}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = last_json(&rest);
    assert_eq!(r["state_after_set_state"], serde_json::json!([0, 0]), "{r}");
    assert_eq!(
        r["get_err_warn_code_error"],
        serde_json::json!([0, [22, 0]]),
        "{r}"
    );
    assert_eq!(int(&r["error_code_property"]), 22);
    assert_eq!(r["has_err_warn"], Value::Bool(true));
    assert_eq!(int(&r["clean_error"]), 0, "{r}");
    assert_eq!(
        r["get_err_warn_code_cleaned"],
        serde_json::json!([0, [0, 0]]),
        "{r}"
    );
    assert_eq!(int(&r["motion_enable_again"]), 0, "{r}");
    assert_eq!(int(&r["set_state_again"]), 0, "{r}");
    assert_eq!(r["state_recovered"], serde_json::json!([0, 0]), "{r}");
    assert_eq!(emulator.error_warning(), (0, 0));
    assert!(
        emulator
            .log()
            .iter()
            .any(|r| r.command == ArmCommand::CleanError)
    );
}
