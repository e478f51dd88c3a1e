//! A trial's topics besides the images, decoded for logging: the camera's place in `world`,
//! the arm pose, servo commands and readings, phases, and on the simulated rig the ground
//! truth (`/sim/object_state`, `/sim/object_mask`, `/sim/outcome`). A cut file yields what
//! precedes the cut.

use std::path::Path;

use prost::Message;
use softspin_schemas::foxglove::{FrameTransform, PoseInFrame, Quaternion, Vector3};
use softspin_schemas::softspin::sim::{ObjectMask, ObjectState, TrialOutcome};
use softspin_schemas::softspin::{PhaseEvent, ServoCommand, ServoState, TrialPhase};
use softspin_schemas::topics;

use super::VizError;

/// A rigid transform: translation (metres) and unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Translation, metres.
    pub translation_m: [f64; 3],
    /// Rotation, `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
}

impl Pose {
    fn from_parts(t: Option<&Vector3>, q: Option<&Quaternion>) -> Pose {
        let translation_m = t.map_or([0.0; 3], |t| [t.x, t.y, t.z]);
        let rotation_xyzw = q.map_or([0.0, 0.0, 0.0, 1.0], |q| [q.x, q.y, q.z, q.w]);
        Pose {
            translation_m,
            rotation_xyzw,
        }
    }

    /// Rotates a vector by the pose's rotation.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let [x, y, z, w] = self.rotation_xyzw;
        // v + 2 q_vec x (q_vec x v + w v)
        let c1 = [
            y * v[2] - z * v[1] + w * v[0],
            z * v[0] - x * v[2] + w * v[1],
            x * v[1] - y * v[0] + w * v[2],
        ];
        [
            v[0] + 2.0 * (y * c1[2] - z * c1[1]),
            v[1] + 2.0 * (z * c1[0] - x * c1[2]),
            v[2] + 2.0 * (x * c1[1] - y * c1[0]),
        ]
    }
}

/// One servo's value at a time.
#[derive(Debug, Clone, PartialEq)]
pub struct ServoSample {
    /// Time from the trial start, nanoseconds.
    pub time_ns: u64,
    /// Servo id (0..5).
    pub servo_id: u32,
    /// Finger (`m1`, `m2`, `m3`).
    pub finger: String,
    /// Degrees from neutral.
    pub deg: f64,
}

/// The ground truth of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthFrame {
    /// Capture time, nanoseconds from the trial start.
    pub time_ns: u64,
    /// The decoded state.
    pub state: ObjectState,
}

/// The decoded topics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrialTopics {
    /// `world` -> `camera_color_optical_frame` from `/tf`.
    pub camera_in_world: Option<Pose>,
    /// `/arm/pose` samples (time, pose in `world`).
    pub arm: Vec<(u64, Pose)>,
    /// Servo goals from `/hand/servo_command`.
    pub servo_commands: Vec<ServoSample>,
    /// Servo positions from `/hand/servo_state`.
    pub servo_positions: Vec<ServoSample>,
    /// Phase changes: time, phase name, note.
    pub phases: Vec<(u64, String, String)>,
    /// `/sim/object_state` per frame.
    pub truth: Vec<TruthFrame>,
    /// `/sim/object_mask` per frame: time and the run-length-encoded mask.
    pub truth_masks: Vec<(u64, ObjectMask)>,
    /// `/sim/outcome`.
    pub outcome: Option<TrialOutcome>,
}

impl TrialTopics {
    /// True on a simulated trial (any ground truth present).
    pub fn has_truth(&self) -> bool {
        !self.truth.is_empty() || !self.truth_masks.is_empty() || self.outcome.is_some()
    }
}

fn phase_name(p: i32) -> String {
    TrialPhase::try_from(p)
        .map(|p| {
            p.as_str_name()
                .trim_start_matches("TRIAL_PHASE_")
                .to_string()
        })
        .unwrap_or_else(|_| format!("phase {p}"))
}

/// Reads the topics of the trial at `path`.
pub fn read_topics(path: &Path) -> Result<TrialTopics, VizError> {
    let input = |message: String| VizError::Input {
        path: path.into(),
        message,
    };
    let mut file = softspin_trial::TrialFile::open(path)?;
    let wanted = [
        topics::TF.name,
        topics::ARM_POSE.name,
        topics::SERVO_COMMAND.name,
        topics::SERVO_STATE.name,
        topics::PHASE.name,
        topics::SIM_OBJECT_STATE.name,
        topics::SIM_OBJECT_MASK.name,
        topics::SIM_OUTCOME.name,
    ];
    let mut out = TrialTopics::default();
    file.for_each_message(Some(&wanted), &mut |m| {
        let topic = m.topic;
        let bad = |e: prost::DecodeError| input(format!("bad {topic} message: {e}"));
        let t = m.log_time_ns;
        match topic {
            _ if topic == topics::TF.name => {
                let tf = FrameTransform::decode(m.data).map_err(bad)?;
                if tf.parent_frame_id == "world"
                    && tf.child_frame_id == "camera_color_optical_frame"
                    && out.camera_in_world.is_none()
                {
                    out.camera_in_world = Some(Pose::from_parts(
                        tf.translation.as_ref(),
                        tf.rotation.as_ref(),
                    ));
                }
            }
            _ if topic == topics::ARM_POSE.name => {
                let p = PoseInFrame::decode(m.data).map_err(bad)?;
                if let Some(pose) = &p.pose {
                    out.arm.push((
                        t,
                        Pose::from_parts(pose.position.as_ref(), pose.orientation.as_ref()),
                    ));
                }
            }
            _ if topic == topics::SERVO_COMMAND.name => {
                let c = ServoCommand::decode(m.data).map_err(bad)?;
                out.servo_commands
                    .extend(c.targets.into_iter().map(|s| ServoSample {
                        time_ns: t,
                        servo_id: s.servo_id,
                        finger: s.finger,
                        deg: s.target_deg,
                    }));
            }
            _ if topic == topics::SERVO_STATE.name => {
                let s = ServoState::decode(m.data).map_err(bad)?;
                out.servo_positions
                    .extend(s.servos.into_iter().map(|s| ServoSample {
                        time_ns: t,
                        servo_id: s.servo_id,
                        finger: s.finger,
                        deg: s.position_deg,
                    }));
            }
            _ if topic == topics::PHASE.name => {
                let p = PhaseEvent::decode(m.data).map_err(bad)?;
                out.phases.push((t, phase_name(p.phase), p.note));
            }
            _ if topic == topics::SIM_OBJECT_STATE.name => {
                let state = ObjectState::decode(m.data).map_err(bad)?;
                out.truth.push(TruthFrame { time_ns: t, state });
            }
            _ if topic == topics::SIM_OBJECT_MASK.name => {
                out.truth_masks
                    .push((t, ObjectMask::decode(m.data).map_err(bad)?));
            }
            _ if topic == topics::SIM_OUTCOME.name => {
                out.outcome = Some(TrialOutcome::decode(m.data).map_err(bad)?);
            }
            _ => {}
        }
        Ok::<(), VizError>(())
    })?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quarter_turn_about_z_rotates_x_onto_y() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let p = Pose {
            translation_m: [0.0; 3],
            rotation_xyzw: [0.0, 0.0, h, h],
        };
        let v = p.rotate([1.0, 0.0, 0.0]);
        assert!((v[0]).abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12 && v[2].abs() < 1e-12);
    }
}
