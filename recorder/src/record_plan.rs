//! Records every candidate of a plan into a folder, one MCAP file per trial, on any [`Rig`],
//! skipping trials already finished there so that a killed run resumes.

use std::path::{Path, PathBuf};

use softspin_schemas::plan::Plan;
pub use softspin_schemas::plan::trial_path;
use softspin_schemas::rng::derive_seed;

use crate::procedure::{TrialError, TrialInfo, record_trial};
use crate::rig::{Rig, RigError};
use crate::schedule::Timeline;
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
    /// The rig could not be set up for a trial (unknown object, a device missing).
    #[error("cannot set up the rig for trial {trial}: {source}")]
    RigSetup {
        /// Trial id.
        trial: String,
        /// What the rig reported.
        #[source]
        source: RigError,
    },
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

/// The seed of one candidate's trial, from the run seed and the candidate's identity.
pub fn trial_seed(seed: u64, plan: &Plan, candidate_id: &str) -> u64 {
    derive_seed(
        seed,
        &[&plan.campaign, &plan.generation.to_string(), candidate_id],
    )
}

/// Records the plan's candidates into `out_dir`. `make_rig` gives the rig of each trial (a
/// fresh simulated rig per seed, or the one real rig reset for the next attempt); `on_trial`
/// is called after each candidate (for progress output). A failed trial's `.partial` file is
/// removed when `keep_partial` is false (the simulated rig reruns it exactly), and kept, for
/// inspection, when true (a real rig's attempt cannot be replayed).
pub fn record_plan<R: Rig>(
    plan: &Plan,
    out_dir: &Path,
    seed: u64,
    keep_partial: bool,
    make_rig: &mut dyn FnMut(&TrialInfo) -> Result<R, RigError>,
    mut on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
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
            let mut rig = make_rig(&info).map_err(|source| RecordError::RigSetup {
                trial: info.trial_id(),
                source,
            })?;
            match record_trial(&mut rig, &info, &timeline, &path) {
                Ok(p) => TrialStatus::Recorded(p),
                Err(e) => {
                    if !keep_partial {
                        // A rerun records this trial again from the start; a missing partial
                        // file (the writer never created it) is not a further error.
                        let _ = std::fs::remove_file(partial_path(&path));
                    }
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
    // The probe is a throwaway file; failing to remove it only leaves a few bytes behind.
    let _ = std::fs::remove_file(&probe);
    r.map_err(|source| RecordError::OutputDir {
        path: dir.to_owned(),
        source,
    })
}
