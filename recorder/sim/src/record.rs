//! Recording a plan on the simulated rig: a fresh [`SimRig`] per trial, seeded from the run
//! seed and the candidate, so the same seed and plan give the same trials bit for bit.

use std::path::Path;

use softspin_recorder::record_plan::{RecordError, TrialStatus, record_plan_with};
use softspin_recorder::rig::RigError;
use softspin_schemas::plan::Plan;
use softspin_trial::image_encoding::ImageFormat;

use crate::exposure::ExposureWarmup;
use crate::view::SimCamera;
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
    let settings = SimRecording {
        seed,
        ..SimRecording::default()
    };
    record_plan_sim_with(plan, out_dir, &settings, on_trial)
}

/// How the simulated rig records a plan beyond the plan itself.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SimRecording {
    /// The run's seed: each trial's noise is seeded from it and the candidate.
    pub seed: u64,
    /// How frames are stored (`--images raw|png|jpeg`).
    pub images: ImageFormat,
    /// The colour camera's first frames under-exposed (`--warmup-gain`), or none.
    pub warmup: Option<ExposureWarmup>,
    /// The camera's placement and image size (`--camera-shift-mm`, `--camera-tilt-deg`,
    /// `--camera-size`).
    pub camera: SimCamera,
}

/// [`record_plan_sim`] with the frames stored and the camera set as `settings` says.
pub fn record_plan_sim_with(
    plan: &Plan,
    out_dir: &Path,
    settings: &SimRecording,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
    let SimRecording {
        seed,
        images,
        warmup,
        camera,
    } = *settings;
    let object = objects::by_name(&plan.object).ok_or_else(|| RecordError::RigSetup {
        trial: plan.campaign.clone(),
        source: RigError::Device {
            device: "sim",
            message: format!(
                "the simulated rig has no object {:?} (it models {})",
                plan.object,
                softspin_schemas::plan::OBJECTS.join(", ")
            ),
            source: None,
        },
    })?;
    record_plan_with(
        plan,
        out_dir,
        seed,
        false,
        images,
        &mut |info| {
            Ok(SimRig::new(object.clone(), info.seed, true)
                .with_exposure_warmup(warmup)
                .with_camera(camera))
        },
        on_trial,
    )
}
