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

use softspin_rig_moe::emulator::xarm::{ArmCommand, ArmRecord, XArmEmulator, XArmEmulatorConfig};
use softspin_trial::{Trial, TrialFile};

use crate::common::*;
use crate::rig_moe_cli::{Bench, SPIN_B, TOLERANT, goal_writes, serial, torque_off_write};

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
    let log = bench.emulator.wire_log();
    let off = torque_off_write(&log, spin_index).expect("torque off");
    let off_after = off.at.saturating_duration_since(injected);
    assert!(off_after < Duration::from_millis(200), "{off_after:?}");
    assert!(bench.partial("a").exists());
    assert!(!bench.trial("a").exists());
}
