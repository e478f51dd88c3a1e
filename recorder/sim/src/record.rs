//! Recording a plan on the simulated rig: a fresh [`SimRig`] per trial, seeded from the run
//! seed and the candidate, so the same seed and plan give the same trials bit for bit.

use std::path::Path;

use softspin_recorder::image_encoding::ImageFormat;
use softspin_recorder::record_plan::{RecordError, TrialStatus, record_plan_with};
use softspin_recorder::rig::RigError;
use softspin_schemas::plan::Plan;

use crate::{SimRig, objects};

/// Records the plan's candidates on the simulated rig into `out_dir`; `on_trial` is called
/// after each candidate (for progress output). An object the simulator does not model is
/// refused before anything is written.
pub fn record_plan_sim(
    plan: &Plan,
    out_dir: &Path,
    seed: u64,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
    record_plan_sim_with(plan, out_dir, seed, ImageFormat::Raw, on_trial)
}

/// [`record_plan_sim`] storing the frames as `images` says (`--images png|jpeg`).
pub fn record_plan_sim_with(
    plan: &Plan,
    out_dir: &Path,
    seed: u64,
    images: ImageFormat,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
    let object = objects::by_name(&plan.object).ok_or_else(|| RecordError::RigSetup {
        trial: plan.campaign.clone(),
        source: RigError::Device {
            device: "sim",
            message: format!(
                "the simulated rig has no object {:?} (it models {})",
                plan.object,
                softspin_schemas::plan::OBJECTS.join(", ")
            ),
        },
    })?;
    record_plan_with(
        plan,
        out_dir,
        seed,
        false,
        images,
        &mut |info| Ok(SimRig::new(object.clone(), info.seed, true)),
        on_trial,
    )
}
