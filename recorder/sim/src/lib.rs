//! The built-in simulated rig: the paper's objects on a physically modelled soft hand, seen by
//! a ray-traced RGB-D camera, implementing the recorder's rig traits. It also reports ground
//! truth (`/sim/*` topics) that scoring never reads. Model and equations: `SIMULATION.md`.

pub mod d435;
pub mod exposure;
pub mod hand;
pub mod objects;
pub mod physics;
pub mod record;
pub mod render;
pub mod rig;
pub mod scene;
pub mod search;
pub mod seen;
pub mod view;

use softspin_recorder::rig::{Arm, Clock, FrameTruth, Hand, Outcome, Rig, RigError};
use softspin_recorder::schedule::{Timeline, ns, schedule};
use softspin_schemas::action::Action;
use softspin_schemas::softspin::TrialPhase;

pub use record::record_plan_sim;
pub use rig::SimRig;

/// Runs one trial's physics without rendering or writing anything and returns its true
/// outcome. It executes the same timeline, at the same control ticks, as a recorded trial,
/// so it gives the same outcome as recording with the same seed.
pub fn evaluate(
    object: &objects::ObjectSpec,
    action: &Action,
    seed: u64,
) -> Result<Outcome, RigError> {
    evaluate_traced(object, action, seed).map(|(outcome, _)| outcome)
}

/// [`evaluate`], also returning each camera frame's ground truth (pose, rotation, support;
/// no mask, since nothing is rendered): what a recorded trial's `/sim/*` topics would hold,
/// with the default camera.
pub fn evaluate_traced(
    object: &objects::ObjectSpec,
    action: &Action,
    seed: u64,
) -> Result<(Outcome, Vec<FrameTruth>), RigError> {
    evaluate_traced_with(object, action, seed, view::SimCamera::default())
}

/// [`evaluate_traced`] for `camera`: with a D435, each frame's truth also holds the pose its
/// depth frame saw, at its own time.
pub fn evaluate_traced_with(
    object: &objects::ObjectSpec,
    action: &Action,
    seed: u64,
    camera: view::SimCamera,
) -> Result<(Outcome, Vec<FrameTruth>), RigError> {
    let mut rig = SimRig::new(object.clone(), seed, false).with_camera(camera);
    let timeline = Timeline::default();
    let steps = schedule(action, &timeline);
    let end_ns = ns(timeline.duration_secs);
    let period_ns = ns(timeline.control_period_secs).max(1);
    let mut next = 0;
    let mut tick = 0u64;
    loop {
        let t = (tick * period_ns).min(end_ns);
        rig.sleep_until_ns(t)?;
        while next < steps.len() && steps[next].time_ns <= t {
            let step = steps[next];
            next += 1;
            if step.phase == TrialPhase::Grasp {
                rig.grasp(action.grasp_offset_mm)?;
            }
            if let Some(targets) = step.targets_deg {
                rig.command(&targets)?;
            }
        }
        if t >= end_ns {
            break;
        }
        tick += 1;
    }
    let outcome = rig.current_outcome().ok_or(RigError::Device {
        device: "sim",
        message: "the trial ended without an outcome (the object was never grasped)".into(),
        source: None,
    })?;
    let mut frames = rig.take_frame_truth();
    // A recording's camera stops at the trial's end and keeps the frames before it.
    frames.retain(|f| f.time_ns < end_ns);
    Ok((outcome, frames))
}
