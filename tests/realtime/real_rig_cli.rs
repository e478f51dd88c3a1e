//! `softspin-record run` on the full rig's code path: this test process hosts the Dynamixel
//! bus emulator, the xArm controller emulator (`XArmEmulator` on loopback) and a replay
//! camera's source trial (recorded first on the simulated rig), and runs the real binary with
//! a rig file naming all three. Assertions read what the emulators received (their command
//! and wire logs, with the `Instant`s they stamped them with: both live in this process) and
//! the trial the binary wrote.

use std::collections::BTreeSet;
use std::io::Read;
use std::path::Path;
use std::time::{Duration, Instant};

use softspin_emulators::xarm::{ArmCommand, ArmRecord, XArmEmulator, XArmEmulatorConfig};
use softspin_trial::{Trial, TrialFile};

use crate::common::*;
use crate::hand_rig_cli::{
    Bench, SPIN_B, TOLERANT, clear_wire_log_when_quiet, eventually, goal_writes, serial,
    torque_off_write_once_read,
};

/// Records the replay camera's source trial on the simulated rig; returns its folder and path.
fn source_trial() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let (s, d, g) = SPIN_B;
    write_plan(&plan, "pen1", &[("src", s, d, g)]);
    let out = dir.path().join("trials");
    record("pen1", &plan, &out, 7);
    let source = out.join("src.mcap");
    (dir, source)
}

/// Linear speed limit in the rig file, mm/s.
const SPEED_MM_S: f32 = 500.0;
/// The procedure's poses in the rig file, mm and degrees.
const ABOVE_SLOT: [f32; 6] = [300.0, 0.0, 280.0, 180.0, 0.0, 0.0];
const GRASP: [f32; 6] = [310.0, 0.0, 260.0, 180.0, 0.0, 0.0];
const PRE_SPIN: [f32; 6] = [300.0, 40.0, 300.0, 180.0, 0.0, 0.0];
const HOME: [f32; 6] = [300.0, 0.0, 300.0, 180.0, 0.0, 0.0];
/// The object's axis: along +y.
const AXIS_DEG: f32 = 90.0;

fn toml_pose(p: &[f32; 6]) -> String {
    format!(
        "[{}]",
        p.iter()
            .map(|v| format!("{v:.1}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// The `[arm]` and `[camera]` tables for `arm` and a camera table's body.
fn rig_tables(arm: &XArmEmulator, camera: &str) -> String {
    format!(
        "{TOLERANT}\n[arm]\nhost = \"127.0.0.1\"\nport = {}\nreport_port = {}\nspeed_mm_s = \
         {SPEED_MM_S}\nacc_mm_s2 = 20000\nabove_slot = {}\ngrasp = {}\npre_spin = {}\nhome = {}\n\
         object_axis_deg = {AXIS_DEG}\n[camera]\n{camera}\n",
        arm.port(),
        arm.report_port(),
        toml_pose(&ABOVE_SLOT),
        toml_pose(&GRASP),
        toml_pose(&PRE_SPIN),
        toml_pose(&HOME),
    )
}

/// The moves the emulator received, with their records.
fn moves(log: &[ArmRecord]) -> Vec<(&ArmRecord, [f32; 6])> {
    log.iter()
        .filter_map(|r| match r.command {
            ArmCommand::MoveLine { pose_mm_rad, .. } => Some((r, pose_mm_rad)),
            _ => None,
        })
        .collect()
}

/// A pose in mm and degrees on the wire: mm and radians.
fn wire(p: [f32; 6]) -> [f32; 6] {
    [
        p[0],
        p[1],
        p[2],
        p[3].to_radians(),
        p[4].to_radians(),
        p[5].to_radians(),
    ]
}

fn assert_pose(got: [f32; 6], want: [f32; 6], what: &str) {
    for i in 0..6 {
        assert!(
            (got[i] - want[i]).abs() < 1e-3,
            "{what}: got {got:?}, want {want:?}"
        );
    }
}

/// How long the emulator's move from `from` to `to` takes at the speed limit (its model:
/// distance over speed, at least 20 ms).
fn move_duration(from: [f32; 6], to: [f32; 6]) -> Duration {
    let d =
        ((to[0] - from[0]).powi(2) + (to[1] - from[1]).powi(2) + (to[2] - from[2]).powi(2)).sqrt();
    Duration::from_secs_f64(f64::from(d / SPEED_MM_S).max(0.02))
}

fn topic_set(path: &Path) -> BTreeSet<String> {
    TrialFile::open(path)
        .unwrap()
        .topics()
        .unwrap()
        .into_iter()
        .map(|t| t.topic)
        .collect()
}

#[test]
fn real_rig_records_a_trial_with_the_arm_and_the_replay_camera() {
    let _serial = serial();
    // The replay camera's source: one trial on the simulated rig.
    let (_source_dir, source) = source_trial();
    let g = SPIN_B.2;

    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B)]);
    let o = bench.run();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));

    // Every topic of a simulated trial but its ground truth.
    let trial = bench.trial("a");
    let want: BTreeSet<String> = topic_set(&source)
        .into_iter()
        .filter(|t| !t.starts_with("/sim/"))
        .collect();
    assert_eq!(topic_set(&trial), want);
    // The replayed frames, all of them, as recorded.
    let replayed = Trial::open(&trial).unwrap();
    let original = Trial::open(&source).unwrap();
    assert!(replayed.complete);
    assert_eq!(replayed.calibration, original.calibration);
    let (rf, of) = (replayed.frames().unwrap(), original.frames().unwrap());
    assert_eq!(rf.len(), of.len());
    assert!(!rf.is_empty());
    assert_eq!(rf[0].rgb, of[0].rgb);
    assert_eq!(rf[rf.len() - 1].depth_mm, of[of.len() - 1].depth_mm);
    // The Python `mcap` reader (with mcap-protobuf-support, no project code) decodes every
    // message of it: the simulated trial's topics but /sim/*.
    let py = std::process::Command::new(venv_python())
        .arg(workspace_root().join("tests/python/read_trial.py"))
        .arg("--real")
        .arg(&trial)
        .output()
        .unwrap();
    assert!(py.status.success(), "Python: {}", stderr(&py));
    let summary: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(summary["rig"], "test-lab");
    assert_eq!(summary["frame_count"], rf.len());
    assert_eq!(summary["dropped_frames"], 0);
    assert_eq!(summary["counts"]["/camera/color/image_raw"], rf.len());
    // The operator's line for the trial, and its outcome line.
    let e = stderr(&o);
    assert!(
        e.contains("place pen1 in the slot with the red marker to the left"),
        "{e}"
    );
    assert!(
        e.contains(&format!("{} frames, 0 dropped", rf.len())),
        "{e}"
    );

    // The arm: enabled, mode 0, state 0, then above the slot, the grasp offset by g along
    // the axis, the pre-spin pose and home, in that order.
    let log = arm.log();
    let setup: Vec<&ArmCommand> = log.iter().map(|r| &r.command).collect();
    let enable = setup
        .iter()
        .position(|c| {
            **c == ArmCommand::MotionEnable {
                axis: 8,
                enable: true,
            }
        })
        .expect("motion enable");
    let mode = setup
        .iter()
        .position(|c| **c == ArmCommand::SetMode(0))
        .expect("mode 0");
    let state = setup
        .iter()
        .position(|c| **c == ArmCommand::SetState(0))
        .expect("state 0");
    assert!(enable < mode && mode < state, "{setup:?}");
    let moves = moves(&log);
    assert_eq!(moves.len(), 4, "{moves:?}");
    let grasp_at = {
        let a = AXIS_DEG.to_radians();
        let g = g as f32;
        let mut p = GRASP;
        p[0] += g * a.cos();
        p[1] += g * a.sin();
        p
    };
    assert!((grasp_at[1] - 5.0).abs() < 1e-4 && (grasp_at[0] - 310.0).abs() < 1e-4);
    for (i, (want, what)) in [
        (ABOVE_SLOT, "above the slot"),
        (grasp_at, "the grasp offset by g"),
        (PRE_SPIN, "pre-spin"),
        (HOME, "home"),
    ]
    .into_iter()
    .enumerate()
    {
        assert_pose(moves[i].1, wire(want), what);
    }
    let state_zero_at = log
        .iter()
        .find(|r| r.command == ArmCommand::SetState(0))
        .unwrap()
        .at;
    assert!(moves[0].0.at > state_zero_at);

    // The hand: its fingers close after the grasp move finished, the spin goal comes only
    // after the pre-spin move finished, and the arm goes home after the catch.
    let wire_log = bench.emulator.wire_log();
    let goals = goal_writes(&wire_log);
    assert_eq!(goals.len(), 3, "grasp, spin, catch");
    let grasp_done = moves[1].0.at + move_duration(wire(ABOVE_SLOT), wire(grasp_at));
    let pre_spin_done = moves[2].0.at + move_duration(wire(grasp_at), wire(PRE_SPIN));
    assert!(
        goals[0].1.at >= grasp_done,
        "the fingers closed before the arm arrived"
    );
    // The fingers' goal is sent before the carry starts (the procedure's order); the pty's
    // arrival stamp of the goal can trail the loopback's stamp of the next move by the
    // emulator's read latency, so this is asserted against the pre-spin move's end.
    assert!(
        goals[0].1.at < pre_spin_done,
        "the fingers' goal came {:?} after the pre-spin move had finished",
        goals[0].1.at.saturating_duration_since(pre_spin_done)
    );
    assert!(
        goals[1].1.at >= pre_spin_done,
        "spin goal {:?} before the pre-spin move finished",
        pre_spin_done.saturating_duration_since(goals[1].1.at)
    );
    assert!(moves[3].0.at > goals[2].1.at, "home before the catch");
    // Each move was sent only after the one before had finished (waited for on the reports).
    for w in moves.windows(2) {
        assert!(w[1].0.at >= w[0].0.at + Duration::from_millis(20));
    }
}

#[test]
fn real_rig_a_realsense_camera_is_refused_at_start_up_naming_the_library() {
    let _serial = serial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let bench = Bench::new(
        &rig_tables(&arm, "kind = \"realsense\"\nserial = \"\""),
        &[("a", SPIN_B)],
    );
    bench.emulator.clear_wire_log();
    let o = bench.run();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("librealsense2.so"), "{e}");
    assert!(e.contains("not packaged in Debian"), "{e}");
    assert!(e.contains("[camera] library"), "{e}");
    assert!(e.contains("nothing was moved"), "{e}");
    std::thread::sleep(Duration::from_millis(50));
    assert!(bench.emulator.wire_log().is_empty());
    assert!(arm.log().is_empty(), "{:?}", arm.log());
    assert!(!arm.motors_on());
    assert!(!bench.out.exists());
}

#[test]
fn real_rig_an_arm_error_mid_trial_stops_the_arm_and_the_hand_and_names_the_fault() {
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B)]);
    let mut child = bench.spawn();
    // Wait for the spin goal on the hand's wire, then the arm's controller reports error 1
    // (its emergency stop) while the arm holds the pre-spin pose.
    let deadline = Instant::now() + Duration::from_secs(20);
    while goal_writes(&bench.emulator.wire_log()).len() < 2 {
        assert!(Instant::now() < deadline, "no spin goal");
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        std::thread::sleep(Duration::from_millis(2));
    }
    let spin_index = goal_writes(&bench.emulator.wire_log())[1].0;
    let injected = Instant::now();
    arm.inject_error(1);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > injected + Duration::from_secs(10) {
            let _ = child.kill();
            panic!("the run did not end after the arm's error");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("xArm 127.0.0.1:{}", arm.port())),
        "{err}"
    );
    assert!(err.contains("controller error 1"), "{err}");
    assert!(
        err.contains("The Emergency Stop Button on the xArm Controller"),
        "{err}"
    );
    assert!(err.contains("arm stopped (state 4)"), "{err}");
    // The arm was told to stop (state 4) and the hand's torque went off, both within 200 ms.
    let stop = arm
        .log()
        .into_iter()
        .find(|r| r.at > injected && r.command == ArmCommand::SetState(4))
        .expect("a stop after the error");
    let stop_after = stop.at - injected;
    assert!(stop_after < Duration::from_millis(200), "{stop_after:?}");
    let off = torque_off_write_once_read(&bench.emulator, spin_index).expect("torque off");
    let off_after = off.at.saturating_duration_since(injected);
    assert!(off_after < Duration::from_millis(200), "{off_after:?}");
    assert!(bench.partial("a").exists());
    assert!(!bench.trial("a").exists());
}

/// Waits for `child` to end within `limit`; kills it and fails otherwise. Returns its status
/// and standard error.
fn finish(child: &mut std::process::Child, limit: Duration) -> (std::process::ExitStatus, String) {
    let until = Instant::now() + limit;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > until {
            let _ = child.kill();
            panic!("the run did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    (status, err)
}

/// Waits until the hand's wire log holds `n` goal writes after `from` (the spin is the
/// second of a trial's three).
fn wait_for_goals(bench: &Bench, child: &mut std::process::Child, n: usize) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while goal_writes(&bench.emulator.wire_log()).len() < n {
        assert!(Instant::now() < deadline, "fewer than {n} goal writes");
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn real_rig_the_operator_is_told_at_each_reset_and_nothing_moves_before_enter() {
    use std::io::Write;
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B), ("b", SPIN_B)]);
    let mut child = bench.spawn_with(&["--operator", "prompt"]);
    let mut stdin = child.stdin.take().unwrap();
    // Before Enter: the arm is up (enabled, mode 0, state 0) but nothing has moved.
    std::thread::sleep(Duration::from_millis(1500));
    assert!(child.try_wait().unwrap().is_none(), "the run did not wait");
    assert!(moves(&arm.log()).is_empty(), "{:?}", arm.log());
    assert!(goal_writes(&bench.emulator.wire_log()).is_empty());
    stdin.write_all(b"\n").unwrap();
    // Trial a runs; then the recorder waits again before b.
    let deadline = Instant::now() + Duration::from_secs(20);
    while !bench.trial("a").exists() {
        assert!(Instant::now() < deadline, "trial a was not recorded");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(1000));
    assert_eq!(moves(&arm.log()).len(), 4, "trial b started before Enter");
    assert_eq!(goal_writes(&bench.emulator.wire_log()).len(), 3);
    stdin.write_all(b"\n").unwrap();
    let (status, err) = finish(&mut child, Duration::from_secs(30));
    assert!(status.success(), "{err}");
    assert_eq!(moves(&arm.log()).len(), 8);
    assert!(bench.trial("b").exists());
    assert_eq!(
        err.matches("with the red marker to the left, then press Enter")
            .count(),
        2,
        "{err}"
    );
    assert!(
        err.contains("trial a (1/2)") && err.contains("trial b (2/2)"),
        "{err}"
    );
}

#[test]
fn real_rig_an_operator_who_does_not_answer_stops_the_run_before_anything_moves() {
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B)]);
    let started = Instant::now();
    let mut child = bench.spawn_with(&["--operator", "prompt", "--operator-timeout-s", "0.5"]);
    // Standard input stays open with nothing typed: the wait times out.
    let _stdin = child.stdin.take().unwrap();
    let (status, err) = finish(&mut child, Duration::from_secs(15));
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("no answer within 0.5 s"), "{err}");
    assert!(err.contains("nothing moved for this trial"), "{err}");
    assert!(moves(&arm.log()).is_empty(), "{:?}", arm.log());
    assert!(goal_writes(&bench.emulator.wire_log()).is_empty());
    // The arm was told to stop and the hand's torque went off on the way out.
    assert!(
        arm.log()
            .iter()
            .any(|r| r.at > started && r.command == ArmCommand::SetState(4))
    );
    assert!(torque_off_write_once_read(&bench.emulator, 0).is_some());
    assert!(!bench.trial("a").exists() && !bench.partial("a").exists());
}

#[test]
fn real_rig_a_lost_arm_connection_mid_trial_stops_the_arm_and_the_hand_and_a_rerun_resumes() {
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B)]);
    let mut child = bench.spawn();
    wait_for_goals(&bench, &mut child, 2);
    let spin_index = goal_writes(&bench.emulator.wire_log())[1].0;
    // The controller drops its clients (and takes new ones): the recorder must notice on its
    // own, stop the arm on a fresh connection and turn torque off.
    let cut = Instant::now();
    arm.cut_connections();
    let (status, err) = finish(&mut child, Duration::from_secs(10));
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("connection was lost"), "{err}");
    assert!(
        err.contains(&format!("xArm 127.0.0.1:{}", arm.port())),
        "{err}"
    );
    assert!(
        err.contains("arm stopped (state 4) on a new connection"),
        "{err}"
    );
    let stop = arm
        .log()
        .into_iter()
        .find(|r| r.at > cut && r.command == ArmCommand::SetState(4))
        .expect("a stop after the connection was lost");
    assert!(
        stop.at - cut < Duration::from_millis(200),
        "{:?}",
        stop.at - cut
    );
    let off = torque_off_write_once_read(&bench.emulator, spin_index).expect("torque off");
    let off_after = off.at.saturating_duration_since(cut);
    assert!(off_after < Duration::from_millis(200), "{off_after:?}");
    assert!(bench.partial("a").exists());
    assert!(!bench.trial("a").exists());
    // Run again: the trial is recorded anew, the unfinished attempt kept aside.
    let o = bench.run();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(bench.trial("a").exists());
    assert!(bench.out.join("a.mcap.attempt-1.partial").exists());
}

#[test]
fn real_rig_a_camera_that_stops_mid_trial_ends_it_within_200_ms() {
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    // The replay camera plays 30 frames (0 to 29, the last due at 0.967 s) and falls silent.
    let camera = format!(
        "kind = \"replay\"\nfile = \"{}\"\nstop_after_frames = 30",
        source.display()
    );
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B)]);
    let started = Instant::now();
    let o = bench.run();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("camera: replay camera"), "{e}");
    assert!(e.contains("the camera stopped"), "{e}");
    assert!(e.contains("the last was frame 29"), "{e}");
    // The trial ended (its partial file closed) within 200 ms of frame 30's due time (1 s).
    let partial = bench.partial("a");
    let mut file = TrialFile::open(&partial).unwrap();
    let (end_ns, meta) = file
        .read_last::<softspin_schemas::softspin::TrialMetadata>(softspin_schemas::topics::METADATA)
        .unwrap()
        .unwrap();
    assert!(!meta.complete);
    assert_eq!(meta.frame_count, 30);
    assert!(meta.fault.contains("the camera stopped"), "{}", meta.fault);
    let late_ms = (end_ns as f64 - 1e9) / 1e6;
    assert!(
        (0.0..200.0).contains(&late_ms),
        "ended {late_ms} ms after the camera stopped"
    );
    // The arm was stopped and the hand's torque went off, close together.
    let stop = arm
        .log()
        .into_iter()
        .find(|r| r.at > started && r.command == ArmCommand::SetState(4))
        .expect("the arm stopped");
    let off = torque_off_write_once_read(&bench.emulator, 0).expect("torque off");
    let gap = if off.at > stop.at {
        off.at - stop.at
    } else {
        stop.at - off.at
    };
    assert!(gap < Duration::from_millis(200), "{gap:?}");
    assert!(!bench.trial("a").exists());
}

#[test]
fn real_rig_sigterm_mid_trial_stops_the_arm_and_the_hand_and_keeps_finished_trials() {
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B), ("b", SPIN_B)]);
    let mut child = bench.spawn();
    // Trial a finishes; during b's spin, SIGTERM.
    wait_for_goals(&bench, &mut child, 5);
    let a_bytes = std::fs::read(bench.trial("a")).unwrap();
    let spin_index = goal_writes(&bench.emulator.wire_log())[4].0;
    let sent = Instant::now();
    terminate(child.id());
    let (status, _err) = finish(&mut child, Duration::from_secs(10));
    assert!(!status.success());
    let stop = arm
        .log()
        .into_iter()
        .find(|r| r.at > sent && r.command == ArmCommand::SetState(4))
        .expect("the arm stopped on SIGTERM");
    assert!(
        stop.at - sent < Duration::from_millis(200),
        "{:?}",
        stop.at - sent
    );
    let off = torque_off_write_once_read(&bench.emulator, spin_index).expect("torque off");
    assert!(off.at.saturating_duration_since(sent) < Duration::from_millis(200));
    // Trial a is untouched; b is left unfinished, naming the signal.
    assert_eq!(std::fs::read(bench.trial("a")).unwrap(), a_bytes);
    assert!(bench.partial("b").exists());
    assert!(!bench.trial("b").exists());
    let meta = crate::hand_rig_cli::metadata(&bench.partial("b"));
    assert!(
        !meta.complete && meta.fault.contains("stopped by SIGTERM (signal 15)"),
        "{meta:?}"
    );
}

/// `softspin` with `args`, standard output and error piped.
fn spawn_softspin(args: &[&std::ffi::OsStr], stdin: std::process::Stdio) -> std::process::Child {
    std::process::Command::new(bin("softspin"))
        .args(args)
        .stdin(stdin)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// The child processes of `pid` (from /proc).
fn children(pid: u32) -> Vec<u32> {
    std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| p.parse().ok())
        .collect()
}

/// SIGTERM to one process (a positive pid only: never a process group).
fn terminate(pid: u32) {
    let status = std::process::Command::new("kill")
        .args(["-s", "TERM", &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success(), "kill {pid}");
}

#[test]
fn real_rig_campaign_records_scores_and_steps_two_generations_and_resumes_after_a_kill() {
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("unused", SPIN_B)]);
    let campaign = bench.out.with_file_name("lab-pen1");
    let args: Vec<std::ffi::OsString> = vec![
        "campaign".into(),
        "--rig".into(),
        bench.rig.clone().into(),
        "--object".into(),
        "pen1".into(),
        "--generations".into(),
        "2".into(),
        "--popsize".into(),
        "2".into(),
        "--jobs".into(),
        "1".into(),
        "--operator".into(),
        "auto".into(),
        "--out".into(),
        campaign.clone().into(),
    ];
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let gen0 = campaign.join("gen000");
    let gen1 = campaign.join("gen001");

    // First run: killed (SIGTERM to its process group) while it records generation 1.
    let mut child = spawn_softspin(&args, std::process::Stdio::null());
    let deadline = Instant::now() + Duration::from_secs(120);
    let recording_gen1 = || {
        std::fs::read_dir(gen1.join("trials")).is_ok_and(|d| {
            d.flatten()
                .any(|e| e.file_name().to_string_lossy().ends_with(".mcap.partial"))
        })
    };
    while !recording_gen1() {
        assert!(
            Instant::now() < deadline,
            "generation 1 never started recording"
        );
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            panic!("the campaign ended early ({status}): {err}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1500));
    // Ctrl-C at a terminal signals the campaign and the recorder it runs: here SIGTERM to
    // each, the recorder first.
    let recorders = children(child.id());
    assert_eq!(recorders.len(), 1, "one softspin-record running");
    terminate(recorders[0]);
    terminate(child.id());
    let (status, _) = finish(&mut child, Duration::from_secs(10));
    assert!(!status.success());
    // Generation 0 was recorded, scored and told; generation 1's plan is written.
    let gen0_trials: Vec<(std::path::PathBuf, Vec<u8>)> = ["g000-c00", "g000-c01"]
        .iter()
        .map(|c| {
            let p = gen0.join("trials").join(format!("{c}.mcap"));
            let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p, bytes)
        })
        .collect();
    assert!(gen0.join("scores.parquet").is_file());
    let plan1 = std::fs::read(gen1.join("plan.json")).unwrap();
    assert!(!campaign.join("gen002").exists());
    // The arm was stopped and torque turned off when the recorder was signalled.
    assert_eq!(arm.state(), 4);

    // Run again: it goes on from generation 1 and ends after generation 2's step.
    let mut child = spawn_softspin(&args, std::process::Stdio::null());
    let (status, err) = finish(&mut child, Duration::from_secs(120));
    assert!(status.success(), "{err}");
    for (p, bytes) in &gen0_trials {
        assert_eq!(
            &std::fs::read(p).unwrap(),
            bytes,
            "{} was recorded again",
            p.display()
        );
    }
    assert_eq!(std::fs::read(gen1.join("plan.json")).unwrap(), plan1);
    let kept_aside = std::fs::read_dir(gen1.join("trials"))
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .contains(".attempt-1.partial")
        })
        .count();
    assert_eq!(kept_aside, 1, "the killed attempt is kept aside");
    for (g, generation) in [(&gen0, 0), (&gen1, 1)] {
        let rows =
            softspin_analysis::score::tables::read_trial_rows(&g.join("scores.parquet")).unwrap();
        assert_eq!(rows.len(), 2, "{}", g.display());
        for r in &rows {
            assert!(r.reward.is_some() && r.error.is_none(), "{r:?}");
            assert_eq!(r.generation, Some(generation));
            assert_eq!(r.frame_count, 120);
        }
    }
    // Two generations told: the plan of the third is written, nothing beyond.
    assert!(campaign.join("gen002").join("plan.json").is_file());
    assert!(!campaign.join("gen002").join("trials").exists());
    assert!(campaign.join("best.json").is_file());
    // Every trial is a real rig's: no ground truth in it.
    let t = gen1.join("trials").join("g001-c00.mcap");
    assert!(
        topic_set(&t)
            .iter()
            .all(|topic| !topic.starts_with("/sim/"))
    );
}

#[test]
fn real_rig_eval_asks_the_operator_and_keeps_the_human_label_beside_the_analysis_label() {
    use std::io::Write;
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("unused", SPIN_B)]);
    let (s, d, g) = SPIN_B;
    let action = bench.out.with_file_name("action.json");
    std::fs::write(
        &action,
        serde_json::json!({"servo_deltas_deg": s, "catch_delay_secs": d, "grasp_offset_mm": g})
            .to_string(),
    )
    .unwrap();
    let out = bench.out.with_file_name("eval-pen1");
    let args: Vec<std::ffi::OsString> = vec![
        "eval".into(),
        "--rig".into(),
        bench.rig.clone().into(),
        "--object".into(),
        "pen1".into(),
        "--action".into(),
        action.into(),
        "--trials".into(),
        "2".into(),
        "--operator".into(),
        "prompt".into(),
        "--confirm-by-operator".into(),
        "--out".into(),
        out.clone().into(),
    ];
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let mut child = spawn_softspin(&args, std::process::Stdio::piped());
    // Per trial: Enter at the reset, then the answer to "success?" ("maybe" is asked again).
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"\ny\n\nmaybe\nn\n")
        .unwrap();
    let (status, err) = finish(&mut child, Duration::from_secs(60));
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    assert!(status.success(), "{err}");
    assert!(stdout.contains("pen1: 1 / 2 by the operator"), "{stdout}");
    assert!(stdout.contains("no ground truth (a real rig)"), "{stdout}");
    assert!(err.contains("please answer y or n"), "{err}");
    let labels: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.join("trials").join("operator_labels.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(labels, serde_json::json!({"e000": true, "e001": false}));
    use polars::prelude::SerReader;
    let df = polars::prelude::ParquetReader::new(
        std::fs::File::open(out.join("scores.parquet")).unwrap(),
    )
    .finish()
    .unwrap();
    let human: Vec<Option<bool>> = df
        .column("operator_success")
        .unwrap()
        .bool()
        .unwrap()
        .iter()
        .collect();
    assert_eq!(human, vec![Some(true), Some(false)]);
    assert_eq!(df.height(), 2);
}

/// The `rs2_*` C API as Intel's `pyrealsense2` wheel (in the venv) exports it, and the
/// `libpython` that library's Python half needs loaded first; `None` (with the reason) when
/// this Python is not a shared-library build.
fn realsense_library() -> Result<(std::path::PathBuf, std::path::PathBuf), String> {
    let out = std::process::Command::new(venv_python())
        .args([
            "-c",
            "import glob, os, sysconfig, pyrealsense2; \
             d = os.path.dirname(pyrealsense2.__file__); \
             print(glob.glob(os.path.join(d, 'pyrealsense2.cpython-*.so'))[0]); \
             print(os.path.join(sysconfig.get_config_var('LIBDIR'), sysconfig.get_config_var('LDLIBRARY'))); \
             print(sysconfig.get_config_var('Py_ENABLE_SHARED'))",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pyrealsense2 is not in the venv: {}",
        stderr(&out)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    if lines.get(2) != Some(&"1") {
        return Err(format!(
            "this Python is not a shared-library build ({text})"
        ));
    }
    Ok((lines[0].into(), lines[1].into()))
}

#[test]
fn real_rig_librealsense_is_loaded_at_run_time_and_a_missing_camera_is_named() {
    let _serial = serial();
    let (library, libpython) = match realsense_library() {
        Ok(l) => l,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!(
        "kind = \"realsense\"\nserial = \"\"\nlibrary = \"{}\"",
        library.display()
    );
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B)]);
    // doctor: the library's version, the arm's readings, and no camera attached.
    let o = TestCommand::new("softspin-record")
        .args(["doctor", "--rig"])
        .arg(&bench.rig)
        .env("LD_PRELOAD", &libpython)
        .output();
    let (out, err) = (String::from_utf8_lossy(&o.stdout).into_owned(), stderr(&o));
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert!(
        out.contains("camera: librealsense2 2.59.1 loaded from"),
        "{out}"
    );
    assert!(
        out.contains(&format!("xArm 127.0.0.1:{}: version", arm.port())),
        "{out}"
    );
    assert!(out.contains("no error"), "{out}");
    assert!(err.contains("no RealSense camera is attached"), "{err}");
    // run: refused at start-up with the same finding; nothing moved.
    clear_wire_log_when_quiet(&bench.emulator);
    let o = bench.run_preloading(&libpython);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("librealsense2 2.59.1 loaded from"), "{e}");
    assert!(e.contains("no RealSense camera is attached"), "{e}");
    assert!(e.contains("nothing was moved"), "{e}");
    assert!(moves(&arm.log()).is_empty() && !arm.motors_on());
    assert!(goal_writes(&bench.emulator.wire_log()).is_empty());
    assert!(!bench.out.exists());
    // A library that is not librealsense2 is named as such.
    let not_rs = bench.rig.with_file_name("NOTRS.toml");
    let text = std::fs::read_to_string(&bench.rig).unwrap().replace(
        &library.display().to_string(),
        "/lib/x86_64-linux-gnu/libm.so.6",
    );
    std::fs::write(&not_rs, text).unwrap();
    let o = TestCommand::new("softspin-record")
        .args(["doctor", "--rig"])
        .arg(&not_rs)
        .output();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("not librealsense2: it has no rs2_get_api_version"),
        "{e}"
    );
}

#[test]
fn real_rig_records_a_realsense_recording_through_librealsense_pipeline_and_align() {
    let _serial = serial();
    let (library, libpython) = match realsense_library() {
        Ok(l) => l,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let (source_dir, source) = source_trial();
    // The recording, made by Intel's SDK (a software device and its recorder).
    let recording = source_dir.path().join("camera.db3");
    let py = std::process::Command::new(venv_python())
        .arg(workspace_root().join("tests/python/realsense_recording.py"))
        .arg(&source)
        .arg(&recording)
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!(
        "kind = \"realsense\"\nlibrary = \"{}\"\nfile = \"{}\"",
        library.display(),
        recording.display()
    );
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B)]);
    let o = bench.run_preloading(&libpython);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the RealSense recording"),
        "{}",
        stderr(&o)
    );
    let recorded = Trial::open(&bench.trial("a")).unwrap();
    let original = Trial::open(&source).unwrap();
    assert!(recorded.complete);
    // The colour stream's intrinsics as the device (the recording) gives them.
    let (k, k0) = (recorded.calibration, original.calibration);
    assert_eq!((k.width, k.height), (k0.width, k0.height));
    for (a, b) in [(k.fx, k0.fx), (k.fy, k0.fy), (k.cx, k0.cx), (k.cy, k0.cy)] {
        assert!((a - b).abs() < 1e-3, "{k:?} against {k0:?}");
    }
    // 4 s of frames at 30 fps, each one of the recorded frames: colour exactly, depth
    // aligned to colour by librealsense (identity extrinsics, equal intrinsics: the same
    // depth but where the align's reprojection of pixel footprints moves depth edges, about
    // 8% of the pixels of these frames). Real-time playback drops frames
    // the pipeline is not asked for in time (a loaded two-core machine): the device's frame
    // numbers count them, so frames kept plus frames dropped are the 4 s.
    let frames = recorded.frames().unwrap();
    let source_frames = original.frames().unwrap();
    let meta = recorded.metadata.clone().unwrap();
    assert!(frames.len() >= 60, "{} frames in a 4 s trial", frames.len());
    assert!(
        (110..=125).contains(&(meta.frame_count + meta.dropped_frames)),
        "{} frames and {} dropped in a 4 s trial",
        meta.frame_count,
        meta.dropped_frames
    );
    for f in &frames {
        let Some(s) = source_frames.iter().find(|s| s.rgb == f.rgb) else {
            panic!(
                "frame {}: colour is none of the recording's frames",
                f.index
            );
        };
        let same = f
            .depth_mm
            .iter()
            .zip(&s.depth_mm)
            .filter(|(a, b)| a == b)
            .count();
        assert!(
            same as f64 >= 0.9 * f.depth_mm.len() as f64,
            "frame {}: only {same} depth pixels equal the recording's",
            f.index
        );
    }
    assert_eq!(meta.frame_count as usize, frames.len());
    assert_eq!(meta.fps, 30.0);
}

/// A RealSense's first frames are dark while its auto exposure settles: a recording that
/// starts so (Intel's SDK writes it, exposure metadata and all) is played through the rig's
/// camera, and the frames the trial keeps start after the exposure settled; the number
/// dropped is in the trial's metadata, and `doctor` reports the settled exposure.
#[test]
fn real_rig_a_realsense_recording_with_a_dark_start_is_kept_from_after_its_exposure_settled() {
    let _serial = serial();
    let (library, libpython) = match realsense_library() {
        Ok(l) => l,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let (source_dir, source) = source_trial();
    let recording = source_dir.path().join("dark.db3");
    let py = std::process::Command::new(venv_python())
        .arg(workspace_root().join("tests/python/realsense_recording.py"))
        .arg(&source)
        .arg(&recording)
        .args(["--dark-start", "0.35", "5"])
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!(
        "kind = \"realsense\"\nlibrary = \"{}\"\nfile = \"{}\"",
        library.display(),
        recording.display()
    );
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B)]);
    let o = TestCommand::new("softspin-record")
        .args(["doctor", "--rig"])
        .arg(&bench.rig)
        .env("LD_PRELOAD", &libpython)
        .output();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{out}{}", stderr(&o));
    assert!(
        out.contains("camera: auto exposure on, exposure 20000 us; settled after"),
        "{out}"
    );
    let o = bench.run_preloading(&libpython);
    assert!(o.status.success(), "{}", stderr(&o));
    let recorded = Trial::open(&bench.trial("a")).unwrap();
    let meta = recorded.metadata.clone().unwrap();
    // The five dark frames and the three that show the exposure steady.
    assert!(
        (8..=12).contains(&meta.warmup_frames_dropped),
        "{} frames dropped",
        meta.warmup_frames_dropped
    );
    let source_frames = Trial::open(&source).unwrap().frames().unwrap();
    let frames = recorded.frames().unwrap();
    assert!(frames.len() >= 60, "{} frames kept", frames.len());
    for f in &frames {
        let Some(at) = source_frames.iter().position(|s| s.rgb == f.rgb) else {
            panic!(
                "frame {}: colour is none of the recording's settled frames",
                f.index
            );
        };
        assert!(
            at >= 5,
            "frame {} is the recording's dark frame {at}",
            f.index
        );
    }
}

/// Reads `child`'s standard error line by line until a line contains `marker`; returns it.
fn stderr_line_with(child: &mut std::process::Child, marker: &str) -> String {
    use std::io::BufRead;
    let stderr = child.stderr.as_mut().unwrap();
    let mut reader = std::io::BufReader::new(stderr);
    let mut line = String::new();
    loop {
        line.clear();
        let n = reader.read_line(&mut line).unwrap();
        assert!(n > 0, "the process ended before printing {marker:?}");
        if line.contains(marker) {
            return line;
        }
    }
}

/// The number after `key = ` in `line`.
fn number_after(line: &str, key: &str) -> u16 {
    let at = line.find(&format!("{key} = ")).unwrap() + key.len() + 3;
    line[at..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect::<String>()
        .parse()
        .unwrap()
}

/// The full rig rehearsed with nothing but the binaries, as the guide tells a newcomer:
/// `emulate-hand` and `emulate-arm` serve the bus and the controller, a replay camera plays a
/// simulated trial; `doctor` finds all three healthy, `run` records a trial, and both
/// emulators stop on Ctrl-C.
#[test]
fn real_rig_rehearsed_with_emulate_hand_emulate_arm_and_a_replay_camera() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::{Command, Stdio};
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("bus");
    let mut hand = Command::new(bin("softspin-record"))
        .args(["emulate-hand", "--baud", "1000000", "--link"])
        .arg(&link)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut arm = Command::new(bin("softspin-record"))
        .args(["emulate-arm", "--port", "0", "--report-port", "0"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = stderr_line_with(&mut arm, "Ctrl-C to stop");
    let (port, report_port) = (
        number_after(&started, "port"),
        number_after(&started, "report_port"),
    );
    assert_ne!(port, report_port, "{started}");
    assert!(
        eventually(Duration::from_secs(5), || link.exists()),
        "no link"
    );
    let rig = dir.path().join("RIG.toml");
    std::fs::write(
        &rig,
        format!(
            "name = \"rehearsal\"\n[hand]\nport = \"{}\"\nbaud = 1000000\n{TOLERANT}\n[arm]\n\
             host = \"127.0.0.1\"\nport = {port}\nreport_port = {report_port}\nspeed_mm_s = \
             {SPEED_MM_S}\nacc_mm_s2 = 20000\nabove_slot = {}\ngrasp = {}\npre_spin = {}\nhome = \
             {}\nobject_axis_deg = {AXIS_DEG}\n[camera]\nkind = \"replay\"\nfile = \"{}\"\n",
            link.display(),
            toml_pose(&ABOVE_SLOT),
            toml_pose(&GRASP),
            toml_pose(&PRE_SPIN),
            toml_pose(&HOME),
            source.display()
        ),
    )
    .unwrap();
    let o = TestCommand::new("softspin-record")
        .args(["doctor", "--rig"])
        .arg(&rig)
        .assert_ok();
    let err = stderr(&o);
    assert!(
        err.contains("healthy: the hand (6 servos), the arm, the camera"),
        "{err}"
    );
    let plan = dir.path().join("plan.json");
    let (s, d, g) = SPIN_B;
    write_plan(&plan, "pen1", &[("a", s, d, g)]);
    let out = dir.path().join("trials");
    TestCommand::new("softspin-record")
        .args(["run", "--object", "pen1", "--operator", "auto", "--rig"])
        .arg(&rig)
        .arg("--plan")
        .arg(&plan)
        .arg("--out")
        .arg(&out)
        .assert_ok();
    let trial = Trial::open(&out.join("a.mcap")).unwrap();
    assert!(trial.complete);
    assert_eq!(
        trial.frames().unwrap().len(),
        Trial::open(&source).unwrap().frames().unwrap().len()
    );
    for (child, what) in [(&mut hand, "emulate-hand"), (&mut arm, "emulate-arm")] {
        let killed = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let status = child.wait().unwrap();
        assert!(
            status.success(),
            "{what}: {status:?} (signal {:?})",
            status.signal()
        );
    }
    let mut rest = String::new();
    arm.stderr
        .take()
        .unwrap()
        .read_to_string(&mut rest)
        .unwrap();
    assert!(rest.contains("stopped by signal 2 after"), "{rest}");
}

/// Whether process `pid` is alive (a zombie counts as gone).
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        !s.rsplit(')')
            .next()
            .unwrap_or("")
            .trim_start()
            .starts_with('Z')
    })
}

/// SIGKILL to one process.
fn kill_9(pid: u32) {
    let status = std::process::Command::new("kill")
        .args(["-s", "KILL", &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success(), "kill -9 {pid}");
}

/// A campaign killed with SIGKILL (a crash, the OOM killer) mid-trial: its recorder stops the
/// arm and turns torque off within 200 ms and ends; no recorder is left driving the rig, and
/// the campaign run again records each candidate once.
#[test]
fn real_rig_sigkill_of_the_campaign_mid_trial_stops_the_rig_within_200_ms_and_the_rerun_records_each_candidate_once()
 {
    sigkill_mid_trial(true);
}

/// The recorder killed with SIGKILL mid-trial cannot stop the rig itself: the campaign that
/// started it does (`softspin-record stop`) within 200 ms, and the rerun records each
/// candidate once.
#[test]
fn real_rig_sigkill_of_the_recorder_mid_trial_has_the_campaign_stop_the_rig_within_200_ms() {
    sigkill_mid_trial(false);
}

/// SIGKILL mid-trial of the campaign (`campaign`) or of its recorder, then the checks.
fn sigkill_mid_trial(campaign_killed: bool) {
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("unused", SPIN_B)]);
    let campaign = bench.out.with_file_name("lab-pen1");
    let args: Vec<std::ffi::OsString> = vec![
        "campaign".into(),
        "--rig".into(),
        bench.rig.clone().into(),
        "--object".into(),
        "pen1".into(),
        "--generations".into(),
        "1".into(),
        "--popsize".into(),
        "3".into(),
        "--jobs".into(),
        "1".into(),
        "--operator".into(),
        "auto".into(),
        "--out".into(),
        campaign.clone().into(),
    ];
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let trials = campaign.join("gen000").join("trials");
    let mut child = spawn_softspin(&args, std::process::Stdio::null());
    // Killed while it records its second trial, mid-spin.
    let deadline = Instant::now() + Duration::from_secs(120);
    while !trials.join("g000-c01.mcap.partial").exists() {
        assert!(Instant::now() < deadline, "the second trial never started");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the campaign ended early"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let from = bench.emulator.wire_log().len();
    std::thread::sleep(Duration::from_millis(1500));
    let recorders = children(child.id());
    assert_eq!(recorders.len(), 1, "one softspin-record running");
    let killed = Instant::now();
    if campaign_killed {
        kill_9(child.id());
        let _ = child.wait();
    } else {
        kill_9(recorders[0]);
        // The campaign stops the rig, then ends saying the recording stopped.
        let (status, err) = finish(&mut child, Duration::from_secs(20));
        assert!(!status.success());
        assert!(err.contains("softspin-record stop"), "{err}");
    }
    // The recorder stops the rig, then ends; the emulators' logs say when.
    assert!(
        eventually(Duration::from_secs(2), || !alive(recorders[0])),
        "the recorder outlived its campaign"
    );
    let stop = arm
        .log()
        .into_iter()
        .find(|r| r.at > killed && r.command == ArmCommand::SetState(4))
        .unwrap_or_else(|| {
            let tail: Vec<_> = arm.log().into_iter().rev().take(6).collect();
            panic!(
                "the arm did not stop after the kill; recorder alive {}; its last commands {tail:?}",
                alive(recorders[0])
            )
        });
    assert!(
        stop.at - killed < Duration::from_millis(200),
        "the arm stopped {:?} after the kill",
        stop.at - killed
    );
    let off = torque_off_write_once_read(&bench.emulator, from).expect("torque off");
    assert!(
        off.at.saturating_duration_since(killed) < Duration::from_millis(200),
        "torque off {:?} after the kill",
        off.at.saturating_duration_since(killed)
    );
    let partial = trials.join("g000-c01.mcap.partial");
    assert!(partial.exists(), "the fault's trial is kept");
    let meta = crate::hand_rig_cli::metadata(&partial);
    assert!(!meta.complete);
    let journal = trials.join(softspin_recorder::child_recorder::FAULT_JOURNAL);
    if campaign_killed {
        // The recorder closed the trial itself, naming its parent's death.
        let want = format!(
            "the process that started this recorder (pid {})",
            child.id()
        );
        assert!(meta.fault.contains(&want), "{meta:?}");
        assert!(!journal.exists());
    } else {
        // The recorder could write nothing: the campaign named the fault in the folder's
        // journal.
        let text = std::fs::read_to_string(&journal).expect("the faults journal");
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 1, "{text}");
        assert_eq!(lines[0]["trial"], "g000-c01");
        assert_eq!(lines[0]["file"], "g000-c01.mcap.partial");
        let fault = lines[0]["fault"].as_str().unwrap();
        assert!(fault.contains("killed by signal 9"), "{fault}");
    }

    // Run again: every candidate ends up recorded exactly once.
    let mut child = spawn_softspin(&args, std::process::Stdio::null());
    let (status, err) = finish(&mut child, Duration::from_secs(120));
    assert!(status.success(), "{err}");
    for c in ["g000-c00", "g000-c01", "g000-c02"] {
        assert!(
            trials.join(format!("{c}.mcap")).is_file(),
            "{c} not recorded"
        );
    }
    let finished = std::fs::read_dir(&trials)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".mcap"))
        .count();
    assert_eq!(finished, 3, "each candidate once");
    assert!(trials.join("g000-c01.mcap.attempt-1.partial").exists());
    let rows = softspin_analysis::score::tables::read_trial_rows(
        &campaign.join("gen000").join("scores.parquet"),
    )
    .unwrap();
    assert_eq!(rows.len(), 3);
}

/// One driver per device: while a recorder drives the rig, a second recorder, a `doctor` and
/// a second campaign on it are refused at once, naming the device and the holder, and nothing
/// of theirs reaches the bus or the arm; once the first is gone (ended, or killed with
/// SIGKILL), the same command works.
#[test]
fn real_rig_a_second_driver_on_a_held_rig_is_refused_naming_the_holder_until_the_first_is_gone() {
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B), ("b", SPIN_B)]);
    let mut first = bench.spawn();
    wait_for_goals(&bench, &mut first, 2);
    let (wire_from, arm_from) = (bench.emulator.wire_log().len(), arm.log().len());
    let second_out = bench.out.with_file_name("second");
    let second = |out: &Path| {
        TestCommand::new("softspin-record")
            .args(["run", "--object", "pen1", "--operator", "auto", "--rig"])
            .arg(&bench.rig)
            .arg("--plan")
            .arg(&bench.plan)
            .arg("--out")
            .arg(out)
            .output()
    };
    let refused = |o: &std::process::Output, what: &str| {
        let e = stderr(o);
        assert_eq!(o.status.code(), Some(1), "{what}: {e}");
        assert!(
            e.contains("the hand's bus")
                && e.contains(&format!("is in use by process {}", first.id()))
                && e.contains("softspin-record run"),
            "{what}: {e}"
        );
    };
    let started = Instant::now();
    let o = second(&second_out);
    refused(&o, "a second run");
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "not refused at once"
    );
    let o = TestCommand::new("softspin-record")
        .args(["doctor", "--rig"])
        .arg(&bench.rig)
        .output();
    refused(&o, "doctor");
    let o = TestCommand::new("softspin")
        .args([
            "campaign",
            "--object",
            "pen1",
            "--generations",
            "1",
            "--popsize",
            "2",
        ])
        .args(["--operator", "auto", "--jobs", "1", "--rig"])
        .arg(&bench.rig)
        .arg("--out")
        .arg(bench.out.with_file_name("second-campaign"))
        .output();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("is in use by process {}", first.id())),
        "a second campaign: {}",
        stderr(&o)
    );
    // Nothing of theirs on the wire: no ping (only a start-up pings) and no new connection
    // asking the arm's version (only a start-up asks it).
    let pings = bench.emulator.wire_log()[wire_from..]
        .iter()
        .filter(|r| r.instruction == softspin_emulators::dynamixel::Instruction::Ping)
        .count();
    assert_eq!(pings, 0, "a refused program pinged the bus");
    let versions = arm.log()[arm_from..]
        .iter()
        .filter(|r| r.command == ArmCommand::Get(softspin_rig::arm::frame::reg::GET_VERSION))
        .count();
    assert_eq!(versions, 0, "a refused program talked to the arm");
    // The first killed with SIGKILL: its locks go with it, and the same command works.
    kill_9(first.id());
    let _ = first.wait();
    clear_wire_log_when_quiet(&bench.emulator);
    let o = second(&second_out);
    assert!(
        o.status.success(),
        "after the holder's death: {}",
        stderr(&o)
    );
    // And after a run that ended normally, too.
    let o = second(&bench.out.with_file_name("third"));
    assert!(o.status.success(), "after the holder's end: {}", stderr(&o));
}

/// A D435's default depth mode: a trial at 848x480 through the emulated arm and hand and a
/// RealSense recording of that size (written by Intel's SDK) played through librealsense,
/// the rig file's `[camera]` asking for 848x480 at 30 fps and giving `camera_from_base`. The
/// trial is recorded at 848x480 with the recording's intrinsics, `softspin score` scores it,
/// its `/tf` holds the camera's pose from the rig file, and `softspin viz` places the camera
/// there.
#[test]
fn real_rig_records_an_848x480_realsense_recording_at_its_pose_and_scores_it() {
    use softspin_schemas::foxglove::FrameTransform;
    let _serial = serial();
    let (library, libpython) = match realsense_library() {
        Ok(l) => l,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    // The source frames: the simulated rig's camera at 848x480.
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let (s, d, g) = SPIN_B;
    write_plan(&plan, "pen1", &[("src", s, d, g)]);
    TestCommand::new("softspin-record")
        .args([
            "run",
            "--object",
            "pen1",
            "--seed",
            "7",
            "--camera-size",
            "848x480",
        ])
        .arg("--plan")
        .arg(&plan)
        .arg("--out")
        .arg(dir.path().join("trials"))
        .assert_ok();
    let source = dir.path().join("trials/src.mcap");
    let recording = dir.path().join("camera848.db3");
    let py = std::process::Command::new(venv_python())
        .arg(workspace_root().join("tests/python/realsense_recording.py"))
        .arg(&source)
        .arg(&recording)
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!(
        "kind = \"realsense\"\nlibrary = \"{}\"\nfile = \"{}\"\nwidth = 848\nheight = 480\n\
         fps = 30\ncamera_from_base = [250.0, -40.0, 650.0, 180.0, 0.0, 90.0]",
        library.display(),
        recording.display()
    );
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("a", SPIN_B)]);
    let o = bench.run_preloading(&libpython);
    assert!(o.status.success(), "{}", stderr(&o));
    let trial = bench.trial("a");
    let recorded = Trial::open(&trial).unwrap();
    let k0 = Trial::open(&source).unwrap().calibration;
    let k = recorded.calibration;
    assert_eq!((k.width, k.height), (848, 480));
    for (a, b) in [(k.fx, k0.fx), (k.fy, k0.fy), (k.cx, k0.cx), (k.cy, k0.cy)] {
        assert!((a - b).abs() < 1e-3, "{k:?} against {k0:?}");
    }
    let frames = recorded.frames().unwrap();
    assert!(frames.len() >= 60, "{} frames in a 4 s trial", frames.len());
    assert!(frames.iter().all(|f| f.depth_mm.len() == 848 * 480));

    // The camera's transform is the rig file's camera_from_base (mm and degrees as the
    // arm's poses: here 180 degrees of roll, then 90 of yaw).
    let tf: Vec<FrameTransform> = TrialFile::open(&trial)
        .unwrap()
        .read_all::<FrameTransform>(softspin_schemas::topics::TF)
        .unwrap()
        .into_iter()
        .map(|(_, m)| m)
        .filter(|m| m.child_frame_id.contains("camera"))
        .collect();
    assert!(!tf.is_empty(), "no camera transform on /tf");
    let t = tf[0].translation.unwrap();
    let q = tf[0].rotation.unwrap();
    assert!(
        (t.x - 0.25).abs() < 1e-9 && (t.y + 0.04).abs() < 1e-9 && (t.z - 0.65).abs() < 1e-9,
        "{t:?}"
    );
    // Rz(90) Rx(180) as a quaternion: (x, y, z, w) = (sqrt(1/2), sqrt(1/2), 0, 0).
    let h = std::f64::consts::FRAC_1_SQRT_2;
    assert!(
        (q.x - h).abs() < 1e-9 && (q.y - h).abs() < 1e-9 && q.z.abs() < 1e-9 && q.w.abs() < 1e-9,
        "{q:?}"
    );

    // Scored at 848x480 (the box and intrinsics from the trial).
    let scores = bench.out.join("scores.parquet");
    let o = TestCommand::new("softspin")
        .arg("score")
        .arg(&trial)
        .arg("--out")
        .arg(&scores)
        .arg("--no-cache")
        .output();
    assert!(o.status.success(), "{}", stderr(&o));
    let printed = stderr(&o) + &String::from_utf8_lossy(&o.stdout);
    assert!(
        printed.contains("scored 1 trial(s)") && printed.contains("0 failed"),
        "{printed}"
    );

    // `softspin viz` puts the camera where /tf says.
    let rrd = bench.out.join("a.rrd");
    TestCommand::new("softspin")
        .arg("viz")
        .arg(&trial)
        .arg("--out")
        .arg(&rrd)
        .arg("--no-cache")
        .assert_ok();
    let py = std::process::Command::new(venv_python())
        .args([
            "-c",
            "import sys, json; from rerun.experimental import RrdReader; \
             r = RrdReader(sys.argv[1]); out = {}; \
             [out.update({n: c.to_record_batch().column(n).to_pylist()[0]}) \
              for c in r.stream().to_chunks() if c.entity_path == '/world/camera' \
              for n in c.to_record_batch().schema.names if n.startswith('Transform3D:')]; \
             print(json.dumps(out, default=str))",
        ])
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    let shown: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let number = |v: &serde_json::Value| v.as_f64().unwrap();
    let tr = shown
        .as_object()
        .and_then(|o| o.iter().find(|(k, _)| k.contains("translation")))
        .map(|(_, v)| v.clone())
        .unwrap_or_else(|| panic!("no camera translation in {shown}"));
    // A component column holds a batch per row: the translation is its one instance.
    let tr = match tr.as_array().and_then(|a| a.first()) {
        Some(first) if first.is_array() => first.clone(),
        _ => tr,
    };
    let tr: Vec<f64> = tr
        .as_array()
        .unwrap_or_else(|| panic!("translation {tr} in {shown}"))
        .iter()
        .map(number)
        .collect();
    assert!(
        (tr[0] - 0.25).abs() < 1e-6 && (tr[1] + 0.04).abs() < 1e-6 && (tr[2] - 0.65).abs() < 1e-6,
        "{shown}"
    );
}

/// `softspin campaign --rig RIG.toml --live` streams as on the simulated rig: a headless
/// `rerun --test-receive` gets the stream, and `live.rrd` holds each trial's scores. The view
/// runs in `softspin campaign`, never in the recorder (whose crates have no Rerun: the
/// architecture test).
#[test]
fn real_rig_campaign_with_live_streams_to_the_viewer_and_tees_its_file() {
    let _serial = serial();
    let (_source_dir, source) = source_trial();
    let arm = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let camera = format!("kind = \"replay\"\nfile = \"{}\"", source.display());
    let bench = Bench::new(&rig_tables(&arm, &camera), &[("unused", SPIN_B)]);
    let campaign = bench.out.with_file_name("lab-pen1");
    let port = free_port();
    let mut receiver = rerun_receiver(port);
    let url = viewer_url(port);
    let args: Vec<std::ffi::OsString> = vec![
        "campaign".into(),
        "--rig".into(),
        bench.rig.clone().into(),
        "--object".into(),
        "pen1".into(),
        "--generations".into(),
        "1".into(),
        "--popsize".into(),
        "2".into(),
        "--jobs".into(),
        "1".into(),
        "--operator".into(),
        "auto".into(),
        "--out".into(),
        campaign.clone().into(),
        "--live".into(),
        url.into(),
    ];
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let mut child = spawn_softspin(&args, std::process::Stdio::null());
    let (status, err) = finish(&mut child, Duration::from_secs(180));
    assert!(status.success(), "{err}");
    assert!(!err.contains("warning: live view"), "{err}");
    let (status, rerr) = finish(&mut receiver, Duration::from_secs(60));
    assert!(status.success(), "rerun --test-receive: {rerr}");
    let py = std::process::Command::new(workspace_root().join(".venv/bin/python"))
        .arg(workspace_root().join("tests/python/check_viz_rrd.py"))
        .arg("live")
        .arg(campaign.join("live.rrd"))
        .arg(&campaign)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(v["trials_compared"], 2, "{v}");
}
