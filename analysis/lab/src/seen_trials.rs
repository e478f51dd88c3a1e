//! A plan's trials scored without recording them (`--score seen`): each trial's physics on
//! the simulated rig with the seed a recording would use, the camera's reward modelled from
//! its ground truth (`softspin_sim::seen`) and the simulator's success label. Hundreds of times
//! faster than rendering and scoring frames, so the real loop (CMA-ES, confirmation, restart)
//! can be studied over many seeds; its rows stand in for the camera's (the scoring test
//! checks the model against the scoring on spins and drops).

use rayon::prelude::*;
use softspin_analysis::score::pipeline::FrameRow;
use softspin_analysis::score::tables::TrialRow;
use softspin_recorder::record_plan::trial_seed;
use softspin_recorder::rig::RigError;
use softspin_schemas::plan::Plan;
use softspin_sim::seen::{SeenScoring, points_in_box, seen_reward};
use softspin_sim::view::SimCamera;

/// Why a plan could not be scored this way.
#[derive(Debug, thiserror::Error)]
pub enum SeenError {
    /// The plan names an object the simulator does not have.
    #[error("the simulated rig has no object {object:?}")]
    UnknownObject {
        /// The plan's object.
        object: String,
    },
    /// A trial's physics failed.
    #[error("trial {candidate} on the simulated rig: {source}")]
    Trial {
        /// Candidate id.
        candidate: String,
        /// What the rig said.
        #[source]
        source: RigError,
    },
    /// The output folder could not be made.
    #[error("cannot create {}: {source}", path.display())]
    Folder {
        /// The folder.
        path: std::path::PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// The threads could not start.
    #[error("cannot start the simulation threads: {0}")]
    Threads(#[from] rayon::ThreadPoolBuildError),
}

/// One trial scored from the ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SeenTrial {
    /// Its row, as the scoring would write it (no file: `path` is empty).
    pub row: TrialRow,
    /// Its frames: the modelled points in the box, held, and the true unwrapped rotation (no
    /// axis estimate).
    pub frames: Vec<FrameRow>,
}

/// Scores every candidate of `plan`, trial seeds from `seed` as `record_plan_sim` draws them,
/// as `camera` would see them, on `jobs` threads; the rows come back in the plan's order.
pub fn score_plan(
    plan: &Plan,
    seed: u64,
    camera: &SimCamera,
    jobs: usize,
) -> Result<Vec<SeenTrial>, SeenError> {
    let object =
        softspin_sim::objects::by_name(&plan.object).ok_or_else(|| SeenError::UnknownObject {
            object: plan.object.clone(),
        })?;
    let scoring = SeenScoring::default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()?;
    pool.install(|| {
        plan.candidates
            .par_iter()
            .map(|c| {
                let (outcome, truth) = softspin_sim::evaluate_traced_with(
                    &object,
                    &c.action,
                    trial_seed(seed, plan, &c.id),
                    *camera,
                )
                .map_err(|source| SeenError::Trial {
                    candidate: c.id.clone(),
                    source,
                })?;
                let seen = seen_reward(&object, &truth, &camera.intrinsics, &scoring);
                let t0 = truth.first().map_or(0, |f| f.time_ns);
                let frames = truth
                    .iter()
                    .zip(&seen.held)
                    .map(|(f, &held)| FrameRow {
                        frame: f.sequence,
                        time_secs: (f.time_ns - t0) as f64 * 1e-9,
                        points: points_in_box(&object, f, &camera.intrinsics, &scoring).round()
                            as usize,
                        held,
                        theta_rad: None,
                        theta_z_unwrapped_rad: Some(f.theta_z_unwrapped_rad),
                    })
                    .collect();
                let a = &c.action;
                let row = TrialRow {
                    trial_id: format!("{}/{}", plan.campaign, c.id),
                    path: String::new(),
                    object: plan.object.clone(),
                    campaign: plan.campaign.clone(),
                    generation: Some(plan.generation),
                    candidate: c.id.clone(),
                    servo_deltas_deg: Some(a.servo_deltas_deg),
                    catch_delay_secs: Some(a.catch_delay_secs),
                    grasp_offset_mm: Some(a.grasp_offset_mm),
                    r_rot_turns: Some(seen.r_rot_turns),
                    p_fall: Some(seen.p_fall),
                    reward: Some(seen.reward),
                    success: Some(outcome.success),
                    frame_count: truth.len() as u32,
                    prompt_frame: Some(0),
                    damaged: None,
                    error: None,
                };
                Ok(SeenTrial { row, frames })
            })
            .collect()
    })
}
