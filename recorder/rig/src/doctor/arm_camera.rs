//! `softspin-record doctor` for the arm and the camera of a full rig: reads only, nothing
//! moves and nothing is enabled. The arm: reachable on both ports, firmware version, state
//! and mode, error and warning codes with the controller's messages, TCP pose and joints.
//! The camera: librealsense2's version and the cameras attached (see [`crate::camera::realsense`]),
//! then the camera opened and its streams described (a replay camera: its trial's frames,
//! rate and intrinsics).

use std::time::Duration;

use crate::arm::FIRST_REPORT_TIMEOUT;
use crate::arm::{ArmConfig, XArmClient, XArmError};
use crate::camera::realsense_stream::Settled;
use crate::camera::{CameraConfig, CameraSource};
use crate::rig_file::RigFile;

/// What the doctor found on one device: lines to print and problems to report.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DeviceReport {
    /// One line per reading.
    pub lines: Vec<String>,
    /// Each problem, naming the device and what it reported.
    pub problems: Vec<String>,
}

/// Checks the arm of `[arm]` without moving or enabling it.
pub fn check_arm(rig: &RigFile) -> DeviceReport {
    let mut report = DeviceReport::default();
    let Some(table) = &rig.arm else {
        return report;
    };
    let config = match ArmConfig::from_table(table, &rig.path) {
        Ok(c) => c,
        Err(e) => {
            report.problems.push(format!("arm: {e}"));
            return report;
        }
    };
    let arm = format!("xArm {}:{}", config.host, config.port);
    if let Err(e) = read_arm(&config, &mut report) {
        report.problems.push(format!("{arm}: {e}"));
    }
    if config.poses.is_none() {
        report.problems.push(format!(
            "{arm}: [arm] has no procedure poses (above_slot, grasp, pre_spin, home, \
             object_axis_deg); the full rig needs them"
        ));
    }
    report
}

fn read_arm(config: &ArmConfig, report: &mut DeviceReport) -> Result<(), XArmError> {
    let mut client = XArmClient::connect(&config.client_config())?;
    let arm = client.arm().to_owned();
    report.lines.push(format!(
        "xArm {arm}: reachable (command port {}, report port {})",
        config.port, config.report_port
    ));
    report
        .lines
        .push(format!("xArm {arm}: version {}", client.version()?));
    let state = client.state()?;
    report.lines.push(format!(
        "xArm {arm}: state {state} ({})",
        match state {
            0 | 2 => "ready",
            1 => "moving",
            3 => "paused",
            4 => "stopped: motion is enabled by `run`",
            5 => "stopped (5)",
            _ => "unknown",
        }
    ));
    let ew = client.error_warning()?;
    for (kind, code) in [("error", &ew.error), ("warning", &ew.warning)] {
        if code.code == 0 {
            report.lines.push(format!("xArm {arm}: no {kind}"));
        } else {
            report.lines.push(format!(
                "xArm {arm}: {kind} {}: {}",
                code.code, code.message
            ));
        }
    }
    if ew.error.code != 0 {
        report.problems.push(format!(
            "xArm {arm}: controller error {}: {} (`run` clears it at start-up only if it goes \
             away; check the arm first)",
            ew.error.code, ew.error.message
        ));
    }
    let pose = client.tcp_pose()?;
    report.lines.push(format!(
        "xArm {arm}: TCP at x {:.1} y {:.1} z {:.1} mm, roll {:.1} pitch {:.1} yaw {:.1} deg",
        pose.x_mm, pose.y_mm, pose.z_mm, pose.roll_deg, pose.pitch_deg, pose.yaw_deg
    ));
    let joints = client.joint_positions_deg()?;
    report.lines.push(format!(
        "xArm {arm}: joints {} deg",
        joints
            .iter()
            .map(|j| format!("{j:.1}"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    let r = client.next_report(FIRST_REPORT_TIMEOUT)?;
    let (_, before) = client.latest_report();
    std::thread::sleep(Duration::from_millis(200));
    let (_, after) = client.latest_report();
    report.lines.push(format!(
        "xArm {arm}: report stream live, {} reports/s (state {}, mode {})",
        (after - before) * 5,
        r.state,
        r.mode
    ));
    Ok(())
}

/// Checks the camera of `[camera]`.
pub fn check_camera(rig: &RigFile) -> DeviceReport {
    let mut report = DeviceReport::default();
    let Some(table) = &rig.camera else {
        return report;
    };
    let config = match CameraConfig::from_table(table, &rig.path) {
        Ok(c) => c,
        Err(e) => {
            report.problems.push(format!("camera: {e}"));
            return report;
        }
    };
    if let CameraConfig::RealSense {
        serial,
        library,
        recording: None,
        ..
    } = &config
    {
        // The library and the cameras attached, before trying to stream.
        crate::camera::realsense::doctor(serial, library.as_deref(), &rig.path, &mut report);
        if !report.problems.is_empty() {
            return report;
        }
    }
    match crate::camera::config::camera_from_base(table, &rig.path) {
        Ok(Some(t)) => report.lines.push(format!(
            "camera: camera_from_base places the camera at ({:.3}, {:.3}, {:.3}) m in the arm's \
             base frame, rotation (x, y, z, w) ({:.3}, {:.3}, {:.3}, {:.3}): each trial's \
             /tf holds it",
            t.translation_m[0],
            t.translation_m[1],
            t.translation_m[2],
            t.rotation_xyzw[0],
            t.rotation_xyzw[1],
            t.rotation_xyzw[2],
            t.rotation_xyzw[3]
        )),
        Ok(None) => report.lines.push(
            "camera: no camera_from_base in [camera]: trials log the camera at the arm base's \
             origin (identity), so Rerun and Foxglove show it there; give its pose in the base \
             frame, [x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg]"
                .into(),
        ),
        Err(e) => report.problems.push(format!("camera: {e}")),
    }
    match CameraSource::open(config, &rig.path) {
        Ok(camera) => {
            report.lines.push(format!("camera: {}", camera.describe()));
            if let CameraSource::RealSense(c) = &camera {
                report
                    .lines
                    .push(format!("camera: {}", describe_settling(&c.settled())));
            }
        }
        Err(e) => report.problems.push(format!("camera: {e}")),
    }
    report
}

/// The doctor's line on the camera's exposure once it settled.
fn describe_settling(s: &Settled) -> String {
    let auto = match s.auto_exposure {
        Some(true) => "auto exposure on",
        Some(false) => "auto exposure off",
        None => "auto exposure not reported (no frame metadata)",
    };
    let exposure = s
        .exposure_us
        .map_or(String::new(), |us| format!(", exposure {us} us"));
    let settled = if s.steady {
        format!("settled after {} frames", s.dropped)
    } else {
        format!("not steady after {} frames (settle_max_frames)", s.dropped)
    };
    format!("{auto}{exposure}; {settled}")
}
