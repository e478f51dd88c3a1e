//! The xArm as the procedure's [`Arm`]: start-up, the procedure's moves from the `[arm]` poses,
//! each awaited on the report stream, and the hand's pose from the latest report; on any fault
//! the arm is stopped (state 4) and the error names the arm and the controller's message.

use std::path::Path;
use std::time::Duration;

use softspin_recorder::rig::{Arm, RigError, Transform};

use crate::arm::config::ProcedurePoses;
use crate::arm::{ArmConfig, ArmStop, Pose, Tolerance, XArmClient, XArmError};
use crate::full_rig::RealRigError;
use crate::rig_file::RigFileError;

/// How close the arm must report the TCP to a target for the move to count as finished.
pub const ARRIVAL: Tolerance = Tolerance {
    position_mm: 1.0,
    angle_deg: 0.5,
};

/// Time allowed for a move beyond its length at the speed limit.
pub const MOVE_MARGIN: Duration = Duration::from_secs(5);

/// How long start-up waits for the first report of the report stream.
pub const FIRST_REPORT_TIMEOUT: Duration = Duration::from_secs(2);

/// The xArm as the procedure's [`Arm`].
pub struct XArm {
    client: XArmClient,
    config: ArmConfig,
    poses: ProcedurePoses,
    /// What start-up found (version, state, codes cleared), for the operator.
    start_up: String,
}

impl std::fmt::Debug for XArm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("XArm")
            .field("arm", &self.client.arm())
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl XArm {
    /// Connects and brings the arm up: version and state read, error and warning cleared,
    /// motion enabled, mode 0, state 0, then the first report awaited. Nothing moves.
    pub fn connect(config: &ArmConfig, path: &Path) -> Result<XArm, RealRigError> {
        let poses = config.poses.ok_or_else(|| RealRigError::Config {
            source: RigFileError::Invalid {
                path: path.to_path_buf(),
                key: "arm.above_slot".into(),
                problem: "is missing: the full rig needs the procedure's poses (above_slot, \
                          grasp, pre_spin, home, object_axis_deg)"
                    .into(),
            },
        })?;
        let arm_err = |source| RealRigError::Arm { source };
        let mut client = XArmClient::connect(&config.client_config()).map_err(arm_err)?;
        let version = client.version().map_err(arm_err)?;
        let state = client.state().map_err(arm_err)?;
        let before = client.error_warning().map_err(arm_err)?;
        client.clean_error().map_err(arm_err)?;
        client.clean_warning().map_err(arm_err)?;
        client.motion_enable(true).map_err(arm_err)?;
        client.set_mode(0).map_err(arm_err)?;
        client.set_state(0).map_err(arm_err)?;
        let after = client.error_warning().map_err(arm_err)?;
        if after.error.code != 0 {
            let _ = client.stop();
            return Err(RealRigError::ArmFault {
                arm: client.arm().to_owned(),
                code: after.error.code,
                message: after.error.message,
            });
        }
        client.next_report(FIRST_REPORT_TIMEOUT).map_err(arm_err)?;
        let cleared = if before.error.code != 0 || before.warning.code != 0 {
            format!(
                "; cleared error {} ({}) and warning {} ({})",
                before.error.code,
                before.error.message,
                before.warning.code,
                before.warning.message
            )
        } else {
            String::new()
        };
        let start_up = format!(
            "xArm {} version {version:?}, state {state} at start-up{cleared}; motion enabled, \
             mode 0, state 0",
            client.arm()
        );
        Ok(XArm {
            client,
            config: config.clone(),
            poses,
            start_up,
        })
    }

    /// What start-up found, one line.
    pub fn start_up(&self) -> &str {
        &self.start_up
    }

    /// The procedure's poses.
    pub fn poses(&self) -> &ProcedurePoses {
        &self.poses
    }

    /// Stops the arm (state 4); for the end of a failed run.
    pub fn stop(&mut self) -> Result<(), XArmError> {
        self.client.stop()
    }

    /// A handle that stops the arm from any thread (signals, panics).
    pub fn stop_handle(&self) -> ArmStop {
        self.client.stop_handle()
    }

    /// Stops the arm and turns `error` into the rig's error, naming the move. A lost
    /// connection is not tried again: the stop goes on a fresh one.
    fn fault(&mut self, what: &str, error: XArmError) -> RigError {
        let on_client = if matches!(error, XArmError::ConnectionLost { .. }) {
            None
        } else {
            Some(self.client.stop())
        };
        let stopped = match on_client {
            Some(Ok(())) => "arm stopped (state 4)".to_owned(),
            other => {
                let first = match other {
                    Some(Err(e)) => format!("stopping the arm failed ({e}); "),
                    _ => String::new(),
                };
                match self.client.stop_handle().engage_fresh() {
                    Ok(_) => format!("{first}arm stopped (state 4) on a new connection"),
                    Err(e) => format!(
                        "{first}the arm could not be reached to stop it ({e}): check it; it may \
                         finish its current move"
                    ),
                }
            }
        };
        RigError::Device {
            device: "arm",
            message: format!("{what}: {error}; {stopped}"),
            source: Some(Box::new(error)),
        }
    }

    /// A linear move to `target` at the rig file's limits, awaited on the report stream.
    fn move_to(&mut self, target: Pose, what: &str) -> Result<(), RigError> {
        let from = self.client.latest_report().0.map(|r| r.pose);
        let distance_mm = from.map_or(0.0, |p| p.distance_mm(&target));
        let timeout = Duration::from_secs_f64(distance_mm / self.config.speed_mm_s) + MOVE_MARGIN;
        let result = self
            .client
            .move_line(&target, self.config.speed_mm_s, self.config.acc_mm_s2)
            .and_then(|()| self.client.wait_until_reached(&target, ARRIVAL, timeout));
        match result {
            Ok(_) => Ok(()),
            Err(e) => Err(self.fault(what, e)),
        }
    }
}

/// `world_from_hand` from a TCP pose in mm and degrees (roll, pitch, yaw about fixed x, y, z:
/// `R = Rz(yaw) Ry(pitch) Rx(roll)`, the xArm's convention): metres and a quaternion.
pub fn transform_from_pose(p: &Pose) -> Transform {
    let (r, pch, y) = (
        p.roll_deg.to_radians() / 2.0,
        p.pitch_deg.to_radians() / 2.0,
        p.yaw_deg.to_radians() / 2.0,
    );
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = pch.sin_cos();
    let (sy, cy) = y.sin_cos();
    Transform {
        translation_m: [p.x_mm / 1000.0, p.y_mm / 1000.0, p.z_mm / 1000.0],
        rotation_xyzw: [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
    }
}

impl Arm for XArm {
    /// Above the slot, then down to the grasp pose offset by `grasp_offset_mm` along the
    /// object's axis (the fingers close afterwards: the procedure sends their goals).
    fn grasp(&mut self, grasp_offset_mm: f64) -> Result<(), RigError> {
        self.move_to(self.poses.above_slot, "moving above the slot")?;
        let target = self.poses.grasp_at(grasp_offset_mm);
        self.move_to(
            target,
            &format!("moving to the grasp (g = {grasp_offset_mm} mm)"),
        )
    }

    /// To the pre-spin pose; returns once the arm reports it reached.
    fn move_to_pre_spin(&mut self) -> Result<(), RigError> {
        self.move_to(
            self.poses.pre_spin,
            "carrying the object to the pre-spin pose",
        )
    }

    /// Home, where the object drops into the cage.
    fn release(&mut self) -> Result<(), RigError> {
        self.move_to(self.poses.home, "returning home")
    }

    /// The latest report's TCP pose; a report in a stopped or error state stops the arm and
    /// ends the trial with the controller's message, and so does a report stream that closed
    /// or fell silent for `[arm] report_silence_ms` (the connection was lost; the procedure
    /// reads the pose every 30 ms, so with the default 100 ms a loss ends the trial within
    /// 200 ms).
    fn world_from_hand(&mut self) -> Result<Transform, RigError> {
        let silence = Duration::from_secs_f64(self.config.report_silence_ms / 1000.0);
        let report = match self.client.fresh_report(silence) {
            Ok(r) => r,
            Err(e) => return Err(self.fault("during the trial", e)),
        };
        if report.state >= 4 {
            let error = match self.client.error_warning() {
                Ok(ew) if ew.error.code != 0 => XArmError::Controller {
                    arm: self.client.arm().to_owned(),
                    code: ew.error.code,
                    message: ew.error.message,
                },
                Ok(_) => XArmError::Stopped {
                    arm: self.client.arm().to_owned(),
                    state: report.state,
                },
                Err(e) => e,
            };
            return Err(self.fault("between moves", error));
        }
        Ok(transform_from_pose(&report.pose))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_becomes_metres_and_a_unit_quaternion() {
        let t = transform_from_pose(&Pose {
            x_mm: 300.0,
            y_mm: -20.0,
            z_mm: 150.0,
            roll_deg: 180.0,
            pitch_deg: 0.0,
            yaw_deg: 0.0,
        });
        assert_eq!(t.translation_m, [0.3, -0.02, 0.15]);
        let q = t.rotation_xyzw;
        assert!((q[0] - 1.0).abs() < 1e-12 && q[1].abs() < 1e-12 && q[3].abs() < 1e-12);
        let t = transform_from_pose(&Pose {
            yaw_deg: 90.0,
            ..Pose::default()
        });
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = t.rotation_xyzw;
        assert!((q[2] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12);
    }
}
