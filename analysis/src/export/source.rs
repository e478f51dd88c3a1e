//! What an episode is made of besides its frames: the servo positions, the servo goals and
//! the arm pose of a softspin trial (`/hand/servo_state`, `/hand/servo_command`,
//! `/arm/pose`), or a ROS 2 bag's `sensor_msgs/msg/JointState` topics, as stamped streams on
//! the frames' time base, with their feature names.

use std::path::{Path, PathBuf};

use softspin_schemas::foxglove::PoseInFrame;
use softspin_schemas::softspin::{ServoCommand, ServoState};
use softspin_schemas::topics;
use softspin_trial::{ReadError, TrialFile};

use super::grid::Held;

/// The six servos' names by id: finger `m1`..`m3`, servo `a` (even id) or `b` (odd id), in
/// degrees from neutral.
pub const SERVO_NAMES: [&str; 6] = [
    "m1a_deg", "m1b_deg", "m2a_deg", "m2b_deg", "m3a_deg", "m3b_deg",
];

/// The arm pose's names in `observation.state`: the hand base's position in `world`
/// (metres) and orientation (unit quaternion).
pub const ARM_NAMES: [&str; 7] = [
    "arm_x_m", "arm_y_m", "arm_z_m", "arm_qx", "arm_qy", "arm_qz", "arm_qw",
];

/// A ROS 2 bag's joint topics (`--joint-states`, `--joint-goals`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JointTopics {
    /// Measured joint positions: `observation.state`.
    pub states: String,
    /// Joint goals: `action`.
    pub goals: String,
}

impl Default for JointTopics {
    fn default() -> Self {
        JointTopics {
            states: "/joint_states".into(),
            goals: "/joint_goals".into(),
        }
    }
}

/// A stream's values, stamped on the frames' time base (nanoseconds; for a bag, from the
/// origin the frames count from).
#[derive(Debug, Clone, PartialEq)]
pub struct Stream {
    /// Feature names, one per value.
    pub names: Vec<String>,
    /// Samples: time, values.
    pub held: Held<Vec<f64>>,
}

/// What an episode's state and action are sampled from.
#[derive(Debug, Clone, PartialEq)]
pub struct Signals {
    /// Servo (or joint) positions.
    pub positions: Stream,
    /// The arm pose, when the trial recorded one.
    pub arm: Option<Stream>,
    /// Servo (or joint) goals.
    pub goals: Stream,
}

/// Why a trial's signals could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SignalError {
    /// The trial file could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// A topic the episode needs is missing or empty.
    #[error("{path} has no {topic} messages ({what}); {hint}")]
    MissingTopic {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// What it would give.
        what: &'static str,
        /// What to do.
        hint: &'static str,
    },
    /// A message lacks what the others hold.
    #[error("{path}: {topic} at {time_s:.3} s: {problem}")]
    Inconsistent {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's time, seconds on the frames' time base.
        time_s: f64,
        /// What is wrong.
        problem: String,
    },
}

/// A softspin trial's servo states, goals and arm pose.
pub fn softspin_signals(path: &Path) -> Result<Signals, SignalError> {
    let mut file = TrialFile::open(path)?;
    let states: Vec<(u64, ServoState)> = file.read_all(topics::SERVO_STATE)?;
    let commands: Vec<(u64, ServoCommand)> = file.read_all(topics::SERVO_COMMAND)?;
    let poses: Vec<(u64, PoseInFrame)> = file.read_all(topics::ARM_POSE)?;
    let missing = |topic: &str, what| SignalError::MissingTopic {
        path: path.into(),
        topic: topic.into(),
        what,
        hint: "a trial recorded by softspin-record has it",
    };
    if states.is_empty() {
        return Err(missing(topics::SERVO_STATE.name, "the servo positions"));
    }
    if commands.is_empty() {
        return Err(missing(topics::SERVO_COMMAND.name, "the servo goals"));
    }
    let mut positions = Vec::with_capacity(states.len());
    for (t, s) in states {
        let mut p = [None; 6];
        for r in &s.servos {
            if let Some(slot) = p.get_mut(r.servo_id as usize) {
                *slot = Some(r.position_deg);
            }
        }
        let values: Option<Vec<f64>> = p.iter().copied().collect();
        let Some(values) = values else {
            return Err(SignalError::Inconsistent {
                path: path.into(),
                topic: topics::SERVO_STATE.name.into(),
                time_s: t as f64 * 1e-9,
                problem: "a reading lacks one of the six servos".into(),
            });
        };
        positions.push((t, values));
    }
    // Goals: each command sets some servos; a goal holds until the next command sets it.
    let mut current = [None; 6];
    let mut goals = Vec::with_capacity(commands.len());
    for (t, c) in commands {
        for target in &c.targets {
            if let Some(slot) = current.get_mut(target.servo_id as usize) {
                *slot = Some(target.target_deg);
            }
        }
        if let Some(values) = current.iter().copied().collect::<Option<Vec<f64>>>() {
            goals.push((t, values));
        }
    }
    if goals.is_empty() {
        return Err(SignalError::Inconsistent {
            path: path.into(),
            topic: topics::SERVO_COMMAND.name.into(),
            time_s: 0.0,
            problem: "no command sets all six servos' goals".into(),
        });
    }
    let arm = (!poses.is_empty()).then(|| Stream {
        names: ARM_NAMES.iter().map(|s| s.to_string()).collect(),
        held: Held::new(
            poses
                .into_iter()
                .map(|(t, p)| {
                    let pose = p.pose.unwrap_or_default();
                    let pos = pose.position.unwrap_or_default();
                    let q = pose.orientation.unwrap_or_default();
                    (t, vec![pos.x, pos.y, pos.z, q.x, q.y, q.z, q.w])
                })
                .collect(),
        ),
    });
    let names = || SERVO_NAMES.iter().map(|s| s.to_string()).collect();
    Ok(Signals {
        positions: Stream {
            names: names(),
            held: Held::new(positions),
        },
        arm,
        goals: Stream {
            names: names(),
            held: Held::new(goals),
        },
    })
}

/// A ROS 2 bag's joint states and goals, stamped in nanoseconds since the epoch (put them on
/// the frames' time base with [`Signals::rebased`]).
pub fn bag_signals(path: &Path, joints: &JointTopics) -> Result<Signals, SignalError> {
    let stream = |topic: &str, what| -> Result<Stream, SignalError> {
        let messages = softspin_trial::read_joint_states(path, topic)?;
        let Some(first) = messages.first() else {
            return Err(SignalError::MissingTopic {
                path: path.into(),
                topic: topic.into(),
                what,
                hint: "name the bag's sensor_msgs/msg/JointState topics with --joint-states \
                       and --joint-goals",
            });
        };
        let names = first.names.clone();
        let mut samples = Vec::with_capacity(messages.len());
        for m in &messages {
            let t = m.stamp_ns.max(0) as u64;
            let values: Option<Vec<f64>> = names
                .iter()
                .map(|n| {
                    m.names
                        .iter()
                        .position(|x| x == n)
                        .and_then(|i| m.positions.get(i).copied())
                })
                .collect();
            let Some(values) = values else {
                return Err(SignalError::Inconsistent {
                    path: path.into(),
                    topic: topic.into(),
                    time_s: t as f64 * 1e-9,
                    problem: format!("a message lacks one of the joints {names:?}"),
                });
            };
            samples.push((t, values));
        }
        Ok(Stream {
            names,
            held: Held::new(samples),
        })
    };
    Ok(Signals {
        positions: stream(&joints.states, "the joint positions, observation.state")?,
        arm: None,
        goals: stream(&joints.goals, "the joint goals, action")?,
    })
}

impl Signals {
    /// Every stream with `origin_ns` (the stamp a bag's frame times count from) taken off.
    pub fn rebased(self, origin_ns: u64) -> Signals {
        let rebase = |s: Stream| Stream {
            names: s.names,
            held: s.held.rebased(origin_ns),
        };
        Signals {
            positions: rebase(self.positions),
            arm: self.arm.map(rebase),
            goals: rebase(self.goals),
        }
    }

    /// The names of `observation.state`: positions, then the arm pose.
    pub fn state_names(&self) -> Vec<String> {
        let mut names = self.positions.names.clone();
        if let Some(arm) = &self.arm {
            names.extend(arm.names.iter().cloned());
        }
        names
    }

    /// `observation.state` at `t`: each stream's last value at or before it.
    pub fn state_at(&self, t: u64) -> Vec<f32> {
        let mut v: Vec<f32> = held_f32(&self.positions.held, t);
        if let Some(arm) = &self.arm {
            v.extend(held_f32(&arm.held, t));
        }
        v
    }

    /// `action` at `t`: the goals in force.
    pub fn action_at(&self, t: u64) -> Vec<f32> {
        held_f32(&self.goals.held, t)
    }
}

fn held_f32(h: &Held<Vec<f64>>, t: u64) -> Vec<f32> {
    h.at(t)
        .map(|v| v.iter().map(|&x| x as f32).collect())
        .unwrap_or_default()
}
