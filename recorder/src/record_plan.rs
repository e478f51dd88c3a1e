//! Records every candidate of a plan into a folder, one MCAP file per trial, skipping trials
//! already finished there so that a killed run resumes.

use std::path::{Path, PathBuf};

use crate::plan::Plan;
use crate::procedure::{TrialError, TrialInfo, record_trial};
use crate::schedule::Timeline;
use crate::sim::{SimRig, objects, rng::derive_seed};
use crate::trial_writer::partial_path;

/// Why recording a plan stopped.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The output folder cannot be created or written.
    #[error("output folder {path} is not writable: {source}")]
    OutputDir {
        /// The folder.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The rig does not know the object.
    #[error("the simulated rig has no object {0:?}")]
    UnknownObject(String),
    /// A trial failed.
    #[error(transparent)]
    Trial(#[from] TrialError),
}

/// What happened to one candidate.
#[derive(Debug, Clone, PartialEq)]
pub enum TrialStatus {
    /// Recorded now, to this file.
    Recorded(PathBuf),
    /// Already in the folder from an earlier run.
    Skipped(PathBuf),
}

/// The file a candidate's trial is written to.
pub fn trial_path(out_dir: &Path, candidate_id: &str) -> PathBuf {
    out_dir.join(format!("{candidate_id}.mcap"))
}

/// The seed of one candidate's trial, from the run seed and the candidate's identity.
pub fn trial_seed(seed: u64, plan: &Plan, candidate_id: &str) -> u64 {
    derive_seed(
        seed,
        &[&plan.campaign, &plan.generation.to_string(), candidate_id],
    )
}

/// Records the plan's candidates on the simulated rig into `out_dir`; `on_trial` is called
/// after each candidate (for progress output).
pub fn record_plan_sim(
    plan: &Plan,
    out_dir: &Path,
    seed: u64,
    mut on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
    let object = objects::by_name(&plan.object)
        .ok_or_else(|| RecordError::UnknownObject(plan.object.clone()))?;
    std::fs::create_dir_all(out_dir).map_err(|source| RecordError::OutputDir {
        path: out_dir.to_owned(),
        source,
    })?;
    probe_writable(out_dir)?;
    let timeline = Timeline::default();
    let mut statuses = Vec::new();
    for (i, c) in plan.candidates.iter().enumerate() {
        let path = trial_path(out_dir, &c.id);
        let status = if path.exists() {
            TrialStatus::Skipped(path)
        } else {
            let info = TrialInfo {
                campaign: plan.campaign.clone(),
                generation: plan.generation,
                candidate_id: c.id.clone(),
                object: plan.object.clone(),
                action: c.action,
                seed: trial_seed(seed, plan, &c.id),
            };
            let mut rig = SimRig::new(object.clone(), info.seed, true);
            match record_trial(&mut rig, &info, &timeline, &path) {
                Ok(p) => TrialStatus::Recorded(p),
                Err(e) => {
                    // Leave no damaged file behind: the partial trial is removed.
                    let _ = std::fs::remove_file(partial_path(&path));
                    return Err(e.into());
                }
            }
        };
        on_trial(i, &status);
        statuses.push(status);
    }
    Ok(statuses)
}

fn probe_writable(dir: &Path) -> Result<(), RecordError> {
    let probe = dir.join(format!(".softspin-write-probe-{}", std::process::id()));
    let r = std::fs::write(&probe, b"ok");
    let _ = std::fs::remove_file(&probe);
    r.map_err(|source| RecordError::OutputDir {
        path: dir.to_owned(),
        source,
    })
}
