//! Our client against the emulator.

use std::time::{Duration, Instant};

use softspin_emulators::xarm::ArmCommand;
use softspin_rig::arm::{Pose, Tolerance, XArmError};

use crate::start;

const TOL: Tolerance = Tolerance {
    position_mm: 0.5,
    angle_deg: 0.1,
};

fn ready(client: &mut softspin_rig::arm::XArmClient) {
    client.clean_error().unwrap();
    client.motion_enable(true).unwrap();
    client.set_mode(0).unwrap();
    client.set_state(0).unwrap();
}

#[test]
fn enable_mode_state_then_a_linear_move_waits_for_arrival_on_the_reports() {
    let (emulator, mut client) = start();
    assert!(client.version().unwrap().contains("v1.10.0"));
    // A controller starts with the motors off, stopped.
    assert_eq!(client.state().unwrap(), 4);
    assert!(!emulator.motors_on());
    ready(&mut client);
    assert!(emulator.motors_on());
    assert_eq!(emulator.mode(), 0);
    assert_eq!(emulator.state(), 0);
    assert_eq!(client.state().unwrap(), 0);
    let start_pose = client.tcp_pose().unwrap();
    assert!((start_pose.x_mm - 300.0).abs() < 1e-3);
    assert!((start_pose.roll_deg - 180.0).abs() < 1e-3, "{start_pose:?}");
    // 60 mm at 300 mm/s: 200 ms.
    let target = Pose {
        x_mm: 300.0,
        y_mm: 60.0,
        z_mm: 300.0,
        roll_deg: 180.0,
        pitch_deg: 0.0,
        yaw_deg: 10.0,
    };
    let t0 = Instant::now();
    client.move_line(&target, 300.0, 2000.0).unwrap();
    assert!(emulator.moving(), "the move takes time");
    let report = client
        .wait_until_reached(&target, TOL, Duration::from_secs(3))
        .unwrap();
    let took = t0.elapsed();
    assert!(took >= Duration::from_millis(190), "arrived after {took:?}");
    assert!(took < Duration::from_millis(600), "arrived after {took:?}");
    assert_ne!(report.state, 1);
    assert!(report.pose.distance_mm(&target) <= TOL.position_mm);
    // The emulator's own pose agrees, and it sleeps (state 2) once there.
    let p = emulator.pose_mm_rad();
    assert!((p[1] - 60.0).abs() < 0.5 && (p[5] - 10f32.to_radians()).abs() < 1e-3);
    assert_eq!(emulator.state(), 2);
    assert!(client.tcp_pose().unwrap().distance_mm(&target) < 1e-3);
    assert_eq!(client.joint_positions_deg().unwrap(), [0.0; 7]);
    // The wire carried radians, speed and acceleration.
    let moves: Vec<_> = emulator
        .log()
        .into_iter()
        .filter_map(|r| match r.command {
            ArmCommand::MoveLine {
                pose_mm_rad,
                speed_mm_s,
                acc_mm_s2,
            } => Some((pose_mm_rad, speed_mm_s, acc_mm_s2)),
            _ => None,
        })
        .collect();
    assert_eq!(moves.len(), 1);
    assert!((moves[0].0[3] - std::f32::consts::PI).abs() < 1e-5);
    assert_eq!((moves[0].1, moves[0].2), (300.0, 2000.0));
    assert!(emulator.log().iter().any(|r| r.command
        == ArmCommand::MotionEnable {
            axis: 8,
            enable: true
        }));
    // Heartbeats arrive (every 100 ms in this test) and get no reply.
    std::thread::sleep(Duration::from_millis(250));
    assert!(emulator.heartbeats() >= 1);
    assert_eq!(client.state().unwrap(), 2);
}

#[test]
fn an_error_mid_move_ends_the_wait_naming_the_code() {
    let (emulator, mut client) = start();
    ready(&mut client);
    let target = Pose {
        x_mm: 500.0,
        y_mm: 0.0,
        z_mm: 300.0,
        roll_deg: 180.0,
        pitch_deg: 0.0,
        yaw_deg: 0.0,
    };
    client.move_line(&target, 200.0, 1000.0).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    emulator.inject_error(22);
    let t0 = Instant::now();
    let err = client
        .wait_until_reached(&target, TOL, Duration::from_secs(3))
        .unwrap_err();
    assert!(
        t0.elapsed() < Duration::from_millis(200),
        "{:?}",
        t0.elapsed()
    );
    let XArmError::Controller { code, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(*code, 22);
    let text = err.to_string();
    assert!(text.contains("xArm 127.0.0.1:"), "{text}");
    assert!(text.contains("error 22: Self-Collision Error"), "{text}");
    assert_eq!(emulator.state(), 4);
    assert!(!emulator.moving());
    // The decoded codes; then recovery as the SDK documents it.
    let ew = client.error_warning().unwrap();
    assert_eq!(ew.error.code, 22);
    assert!(
        client.motion_enable(true).is_err(),
        "refused while in error"
    );
    client.clean_error().unwrap();
    assert_eq!(emulator.error_warning(), (0, 0));
    ready(&mut client);
    assert_eq!(emulator.state(), 0);
}

#[test]
fn a_dropped_connection_ends_the_wait_and_the_commands() {
    let (emulator, mut client) = start();
    ready(&mut client);
    let target = Pose {
        x_mm: 500.0,
        y_mm: 0.0,
        z_mm: 300.0,
        roll_deg: 180.0,
        pitch_deg: 0.0,
        yaw_deg: 0.0,
    };
    client.move_line(&target, 200.0, 1000.0).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    emulator.drop_connections();
    let t0 = Instant::now();
    let err = client
        .wait_until_reached(&target, TOL, Duration::from_secs(3))
        .unwrap_err();
    assert!(t0.elapsed() < Duration::from_millis(200));
    assert!(
        matches!(
            err,
            XArmError::ConnectionLost {
                port_name: "report",
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().starts_with("xArm 127.0.0.1:"), "{err}");
    let err = client.state().unwrap_err();
    assert!(
        matches!(
            err,
            XArmError::ConnectionLost {
                port_name: "command",
                ..
            } | XArmError::Io { .. }
        ),
        "{err}"
    );
}

#[test]
fn stop_sets_state_4_and_abandons_the_move() {
    let (emulator, mut client) = start();
    ready(&mut client);
    let target = Pose {
        x_mm: 500.0,
        y_mm: 0.0,
        z_mm: 300.0,
        roll_deg: 180.0,
        pitch_deg: 0.0,
        yaw_deg: 0.0,
    };
    client.move_line(&target, 200.0, 1000.0).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    client.stop().unwrap();
    assert_eq!(emulator.state(), 4);
    assert_eq!(client.state().unwrap(), 4);
    let x = emulator.pose_mm_rad()[0];
    assert!(x > 305.0 && x < 400.0, "stopped part-way: x = {x}");
    let err = client
        .wait_until_reached(&target, TOL, Duration::from_secs(1))
        .unwrap_err();
    assert!(matches!(err, XArmError::Stopped { state: 4, .. }), "{err}");
    // A move while stopped is refused with the not-ready bit.
    let err = client.move_line(&target, 200.0, 1000.0).unwrap_err();
    assert!(matches!(err, XArmError::Stopped { state: 4, .. }), "{err}");
    assert!(!emulator.moving());
}

#[test]
fn a_target_not_reached_in_time_is_a_timeout_with_the_last_pose() {
    let (_emulator, mut client) = start();
    ready(&mut client);
    let target = Pose {
        x_mm: 600.0,
        y_mm: 0.0,
        z_mm: 300.0,
        roll_deg: 180.0,
        pitch_deg: 0.0,
        yaw_deg: 0.0,
    };
    // 300 mm at 100 mm/s: 3 s; the wait gives it 150 ms.
    client.move_line(&target, 100.0, 1000.0).unwrap();
    let err = client
        .wait_until_reached(&target, TOL, Duration::from_millis(150))
        .unwrap_err();
    let XArmError::Timeout { last, state, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(*state, 1, "still moving");
    let x = last.unwrap().x_mm;
    assert!(x > 300.0 && x < 330.0, "part-way: {x}");
    client.stop().unwrap();
}

#[test]
fn the_report_stream_carries_state_mode_and_pose() {
    let (emulator, mut client) = start();
    let first = client.next_report(Duration::from_secs(1)).unwrap();
    assert_eq!((first.state, first.mode), (4, 0));
    assert!((first.pose.z_mm - 300.0).abs() < 1e-3);
    ready(&mut client);
    let r = client.next_report(Duration::from_secs(1)).unwrap();
    assert_eq!(r.state, 0);
    // About 100 reports a second.
    let (_, before) = client.latest_report();
    std::thread::sleep(Duration::from_millis(300));
    let (_, after) = client.latest_report();
    assert!(
        (15..=45).contains(&(after - before)),
        "{} reports in 300 ms",
        after - before
    );
    assert_eq!(emulator.state(), 0);
}
