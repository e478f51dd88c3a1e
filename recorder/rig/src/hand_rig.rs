//! The hand-only bring-up rig: the real MOE hand on its Dynamixel bus, a real-time clock, an
//! arm that does nothing and reports a fixed pose, and a camera that yields no frames. It is
//! what `softspin-record run --rig RIG.toml` records on when the rig file has neither an
//! `[arm]` nor a `[camera]` table (with both it is [`crate::RealRig`]); [`HandOnlyRig::open`]
//! refuses a rig file with either ([`refuse_missing_drivers`]) rather than run without them.
//!
//! Its trials hold the whole hand part of the procedure (phases, every goal sent, every state
//! read) but no images, so they cannot be scored. Before anything moves, a whole plan is
//! checked against the servo limits ([`check_plan`]); each trial's goals are checked again and
//! the bus is kept free for their times ([`DynamixelHand::reserve_schedule`]) when the trial
//! starts; `/hand/servo_state` gets one message per bus read, stamped when the read was sent,
//! with only the servos that answered it ([`DynamixelHand::poll_state`]).

use std::path::PathBuf;

use softspin_recorder::record_plan::plan_timeline;
use softspin_recorder::rig::{
    Arm, Camera, Clock, Hand, HandState, Intrinsics, RgbdFrame, Rig, RigError, ServoSample,
    Transform,
};
use softspin_recorder::schedule::{Step, schedule};
use softspin_schemas::action::SERVO_COUNT;
use softspin_schemas::plan::Plan;

use crate::hand::driver::{DynamixelHand, check_targets};
use crate::hand::error::HandError;
use crate::hand::torque_off::TorqueOff;
use crate::rig_file::{HandConfig, RigFile};
use crate::trial_clock::TrialClock;

/// The pose the hand-only rig reports for the hand and the camera: the world origin.
pub const FIXED_POSE: Transform = Transform {
    translation_m: [0.0; 3],
    rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
};

/// Why the hand-only rig does not start or refuses a plan. Nothing has moved in any case.
#[derive(Debug, thiserror::Error)]
pub enum HandRigError {
    /// The rig file names devices this build has no driver for.
    #[error(
        "rig file {}: the hand-only bring-up rig drives no {tables}; nothing was moved. Remove \
         the {tables} table(s) for a hand-only bring-up run, give both [arm] and [camera] for \
         the full rig (`RealRig`), or record on the simulated rig with --rig sim",
        path.display()
    )]
    DriversMissing {
        /// The rig file.
        path: PathBuf,
        /// The tables named, e.g. `[arm] and [camera]`.
        tables: String,
    },
    /// The rig file's name is the simulated rig's.
    #[error(
        "rig file {}: name \"sim\" is kept for the simulated rig (its trials carry ground truth); \
         give the real rig another name",
        path.display()
    )]
    ReservedName {
        /// The rig file.
        path: PathBuf,
    },
    /// A goal of the plan is beyond a servo's limits.
    #[error("plan refused before anything moved: candidate {candidate}, {phase} goal: {source}")]
    BeyondLimits {
        /// The candidate's id.
        candidate: String,
        /// The phase whose goal it is (`grasp`, `spin`, `catch`).
        phase: String,
        /// The refused target.
        #[source]
        source: HandError,
    },
    /// The hand did not come up (start-up checks, the bus).
    #[error("the hand did not start: {source}")]
    Hand {
        /// What the driver reported.
        #[source]
        source: HandError,
    },
}

/// Refuses a rig file with an `[arm]` or `[camera]` table: the hand-only rig would run without
/// them.
pub fn refuse_missing_drivers(rig: &RigFile) -> Result<(), HandRigError> {
    let tables: Vec<&str> = [
        rig.arm.as_ref().map(|_| "[arm]"),
        rig.camera.as_ref().map(|_| "[camera]"),
    ]
    .into_iter()
    .flatten()
    .collect();
    if !tables.is_empty() {
        return Err(HandRigError::DriversMissing {
            path: rig.path.clone(),
            tables: tables.join(" and "),
        });
    }
    if rig.name == "sim" {
        return Err(HandRigError::ReservedName {
            path: rig.path.clone(),
        });
    }
    Ok(())
}

/// Checks every goal of every candidate's schedule (the timeline `record_plan` runs) against
/// the servo limits, without anything on the wire.
pub fn check_plan(config: &HandConfig, plan: &Plan) -> Result<(), HandRigError> {
    let timeline = plan_timeline();
    for candidate in &plan.candidates {
        for step in schedule(&candidate.action, &timeline) {
            if let Some(targets) = &step.targets_deg {
                check_targets(config, targets).map_err(|source| HandRigError::BeyondLimits {
                    candidate: candidate.id.clone(),
                    phase: phase_name(step.phase),
                    source,
                })?;
            }
        }
    }
    Ok(())
}

/// `spin` for `TRIAL_PHASE_SPIN`.
fn phase_name(phase: softspin_schemas::softspin::TrialPhase) -> String {
    let name = phase.as_str_name();
    name.strip_prefix("TRIAL_PHASE_")
        .unwrap_or(name)
        .to_lowercase()
}

/// The hand-only bring-up rig (see the module doc).
#[derive(Debug)]
pub struct HandOnlyRig {
    name: String,
    hand: DynamixelHand,
    /// Time 0 of the current trial (of the rig's start before the first trial).
    clock: TrialClock,
}

impl HandOnlyRig {
    /// Refuses what this build cannot drive ([`refuse_missing_drivers`]), then opens the hand
    /// and brings it up (torque on, goals at the present positions).
    pub fn open(rig: &RigFile) -> Result<HandOnlyRig, HandRigError> {
        refuse_missing_drivers(rig)?;
        let hand =
            DynamixelHand::open(&rig.hand).map_err(|source| HandRigError::Hand { source })?;
        Ok(HandOnlyRig {
            name: rig.name.clone(),
            hand,
            clock: TrialClock::new(),
        })
    }

    /// What this rig is, for the operator (one paragraph).
    pub fn describe(&self) -> String {
        let config = self.hand.config();
        format!(
            "hand-only bring-up rig {:?}: the Dynamixel hand on {} at {} baud (ids {:?}); no arm \
             driver (grasp and release do nothing, the hand's pose is fixed at the origin) and \
             no camera driver (no frames): these trials hold the hand's commands and states \
             only and cannot be scored",
            self.name,
            config.port.display(),
            config.baud,
            config.ids()
        )
    }

    /// The hand driver.
    pub fn hand(&self) -> &DynamixelHand {
        &self.hand
    }

    /// The hand driver, mutably (bring-up moves, torque off).
    pub fn hand_mut(&mut self) -> &mut DynamixelHand {
        &mut self.hand
    }

    /// A handle that turns torque off on every servo from any thread (signals, panics).
    pub fn torque_off_handle(&self) -> TorqueOff {
        self.hand.torque_off_handle()
    }
}

impl Clock for HandOnlyRig {
    fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    /// Sleeps, then fails once a signal has stopped the rig (the trial closes naming it).
    fn sleep_until_ns(&mut self, time_ns: u64) -> Result<(), RigError> {
        self.clock.sleep_until_ns(time_ns);
        crate::estop::check_stop_request()
    }
}

impl Camera for HandOnlyRig {
    /// No camera: all zero.
    fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: 0,
            height: 0,
            fx: 0.0,
            fy: 0.0,
            cx: 0.0,
            cy: 0.0,
        }
    }

    fn world_from_camera(&self) -> Transform {
        FIXED_POSE
    }

    fn poll_frames(&mut self) -> Result<Vec<RgbdFrame>, RigError> {
        Ok(Vec::new())
    }

    /// No camera: 0 frames per second.
    fn fps(&self) -> f64 {
        0.0
    }
}

impl Hand for HandOnlyRig {
    fn command(&mut self, targets_deg: &[f64; SERVO_COUNT]) -> Result<(), RigError> {
        crate::estop::check_stop_request()?;
        crate::estop::blame_stop(self.hand.command(targets_deg))
    }

    fn read_state(&mut self) -> Result<[ServoSample; SERVO_COUNT], RigError> {
        crate::estop::blame_stop(self.hand.read_state())
    }

    /// A bus read when one is due at the servo-state rate and fits before the next goal,
    /// stamped when its instruction was sent; only the servos that answered it.
    fn poll_state(&mut self, _tick_ns: u64) -> Result<Option<HandState>, RigError> {
        crate::estop::blame_stop(self.clock.poll_hand(&mut self.hand))
    }
}

impl Arm for HandOnlyRig {
    /// No arm: the object is placed in the hand by the lab.
    fn grasp(&mut self, _grasp_offset_mm: f64) -> Result<(), RigError> {
        Ok(())
    }

    fn move_to_pre_spin(&mut self) -> Result<(), RigError> {
        Ok(())
    }

    fn release(&mut self) -> Result<(), RigError> {
        Ok(())
    }

    fn world_from_hand(&mut self) -> Result<Transform, RigError> {
        Ok(FIXED_POSE)
    }
}

impl Rig for HandOnlyRig {
    fn name(&self) -> String {
        self.name.clone()
    }

    /// Checks the trial's goals, starts the trial clock at 0 now, and keeps the bus free for
    /// the goals' times.
    fn prepare_trial(&mut self, steps: &[Step]) -> Result<(), RigError> {
        crate::estop::check_stop_request()?;
        self.clock.start_trial(&mut self.hand, steps)?;
        Ok(())
    }
}
