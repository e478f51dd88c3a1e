//! Records every candidate of a plan into a folder, one MCAP file per trial, on any [`Rig`],
//! skipping trials already finished there so that a killed run resumes.

use std::path::{Path, PathBuf};

use softspin_schemas::plan::Plan;
pub use softspin_schemas::plan::trial_path;
use softspin_schemas::rng::derive_seed;

use crate::procedure::{TrialError, TrialInfo, record_trial_with};
use crate::rig::{Rig, RigError};
use crate::schedule::Timeline;
use softspin_trial::image_encoding::ImageFormat;
use softspin_trial::writer::partial_path;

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
    /// An earlier attempt's partial file could not be moved aside (it is never overwritten).
    #[error("cannot move the earlier attempt {} aside to {}: {source}", partial.display(), aside.display())]
    KeepAttempt {
        /// The earlier attempt's partial file.
        partial: PathBuf,
        /// Where it was to go.
        aside: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Another live process is writing the trial's partial file: it is neither reopened nor
    /// moved aside.
    #[error(
        "{} is being written by another live process (a recorder still running on this \
         folder); nothing was changed. Wait for it to end, or stop it, then run this again",
        partial.display()
    )]
    PartialInUse {
        /// The partial file.
        partial: PathBuf,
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

/// The timeline every trial of a plan runs (the procedure's defaults). A rig that checks a
/// whole plan before anything moves schedules each candidate with it.
pub fn plan_timeline() -> Timeline {
    Timeline::default()
}

/// Records the plan's candidates into `out_dir`. `make_rig` gives the rig of each trial (a
/// fresh simulated rig per seed); `on_trial` is called after each candidate (for progress
/// output). A failed trial's `.partial` file is removed when `keep_partial` is false (the
/// simulated rig reruns it exactly), and kept, for inspection, when true (a real rig's
/// attempt cannot be replayed; see [`record_plan_on`]).
pub fn record_plan<R: Rig>(
    plan: &Plan,
    out_dir: &Path,
    seed: u64,
    keep_partial: bool,
    make_rig: &mut dyn FnMut(&TrialInfo) -> Result<R, RigError>,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
    record_plan_with(
        plan,
        out_dir,
        seed,
        keep_partial,
        ImageFormat::Raw,
        make_rig,
        on_trial,
    )
}

/// [`record_plan`] storing the frames as `images` says.
pub fn record_plan_with<R: Rig>(
    plan: &Plan,
    out_dir: &Path,
    seed: u64,
    keep_partial: bool,
    images: ImageFormat,
    make_rig: &mut dyn FnMut(&TrialInfo) -> Result<R, RigError>,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
    record_each(
        plan,
        out_dir,
        seed,
        keep_partial,
        &mut |_, info, timeline, path| {
            let mut rig = make_rig(info).map_err(|source| RecordError::RigSetup {
                trial: info.trial_id(),
                source,
            })?;
            Ok(record_trial_with(&mut rig, info, timeline, path, images)?)
        },
        on_trial,
    )
}

/// Records the plan's candidates into `out_dir` on one rig that stays up for the whole run
/// (a real rig: its bus and drivers are opened once). Finished trials are skipped; a trial
/// the rig failed in stops the run and its `.partial` file is kept (closed with
/// `complete = false` and the fault, see [`crate::procedure::record_trial`]). A `.partial` file already there
/// from an earlier attempt is never overwritten: it is first moved aside to
/// `NAME.mcap.attempt-N.partial` (the first free N), and the trial is recorded again.
///
/// `before_trial` runs before each trial that is recorded (not before skipped ones), before
/// anything moves: the reset, where the operator places the object in the slot. Its error
/// stops the run before that trial starts.
pub fn record_plan_on<R: Rig>(
    plan: &Plan,
    out_dir: &Path,
    seed: u64,
    rig: &mut R,
    before_trial: &mut dyn FnMut(usize, &TrialInfo) -> Result<(), RigError>,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
    record_plan_on_with(
        plan,
        out_dir,
        seed,
        ImageFormat::Raw,
        rig,
        before_trial,
        on_trial,
    )
}

/// [`record_plan_on`] storing the frames as `images` says.
pub fn record_plan_on_with<R: Rig>(
    plan: &Plan,
    out_dir: &Path,
    seed: u64,
    images: ImageFormat,
    rig: &mut R,
    before_trial: &mut dyn FnMut(usize, &TrialInfo) -> Result<(), RigError>,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
    record_each(
        plan,
        out_dir,
        seed,
        true,
        &mut |i, info, timeline, path| {
            before_trial(i, info).map_err(|source| RecordError::RigSetup {
                trial: info.trial_id(),
                source,
            })?;
            Ok(record_trial_with(rig, info, timeline, path, images)?)
        },
        on_trial,
    )
}

/// Records one candidate: its index in the plan, its trial, the timeline, the final path.
type RecordOne<'a> =
    dyn FnMut(usize, &TrialInfo, &Timeline, &Path) -> Result<PathBuf, RecordError> + 'a;

/// The loop both entry points share: one candidate after the other, skipping finished ones.
fn record_each(
    plan: &Plan,
    out_dir: &Path,
    seed: u64,
    keep_partial: bool,
    record_one: &mut RecordOne<'_>,
    mut on_trial: impl FnMut(usize, &TrialStatus),
) -> Result<Vec<TrialStatus>, RecordError> {
    std::fs::create_dir_all(out_dir).map_err(|source| RecordError::OutputDir {
        path: out_dir.to_owned(),
        source,
    })?;
    probe_writable(out_dir)?;
    let timeline = plan_timeline();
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
            if keep_partial {
                move_aside_earlier_attempt(&path)?;
            }
            match record_one(i, &info, &timeline, &path) {
                Ok(p) => TrialStatus::Recorded(p),
                Err(e) => {
                    if !keep_partial {
                        // A rerun records this trial again from the start; a missing partial
                        // file (the writer never created it) is not a further error.
                        let _ = std::fs::remove_file(partial_path(&path));
                    }
                    return Err(e);
                }
            }
        };
        on_trial(i, &status);
        statuses.push(status);
    }
    Ok(statuses)
}

/// `NAME.mcap.attempt-N.partial`: where an earlier attempt's partial file of `final_path` is
/// kept.
pub fn attempt_path(final_path: &Path, attempt: u32) -> PathBuf {
    let mut s = final_path.as_os_str().to_owned();
    s.push(format!(".attempt-{attempt}.partial"));
    PathBuf::from(s)
}

/// Moves `NAME.mcap.partial`, if there, to the first free `NAME.mcap.attempt-N.partial`.
fn move_aside_earlier_attempt(final_path: &Path) -> Result<(), RecordError> {
    let partial = partial_path(final_path);
    if std::fs::symlink_metadata(&partial).is_err() {
        return Ok(());
    }
    // A trial file has one writer: a partial file a live recorder holds stays where it is.
    if let Ok(file) = std::fs::File::open(&partial)
        && let Err(std::fs::TryLockError::WouldBlock) = file.try_lock()
    {
        return Err(RecordError::PartialInUse { partial });
    }
    let mut attempt = 1;
    let mut aside = attempt_path(final_path, attempt);
    while std::fs::symlink_metadata(&aside).is_ok() {
        attempt += 1;
        aside = attempt_path(final_path, attempt);
    }
    std::fs::rename(&partial, &aside).map_err(|source| RecordError::KeepAttempt {
        partial,
        aside,
        source,
    })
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
