//! `softspin export lerobot`: trials (softspin's, or ROS 2 bags) as a LeRobot v3.0 dataset,
//! RGB-D included. One episode per trial: `observation.images.color` (AV1 video by default),
//! `observation.images.depth` (lossless HEVC of 12-bit log-quantised depth, as LeRobot 0.6
//! stores it), `observation.state` (the six servos' positions, and the arm pose when
//! recorded) and `action` (the six servo goals), each sampled at the camera's frame times;
//! per-episode extras (the action s, d, g, the reward, r_rot, p_fall, the success label,
//! object, generation, candidate) in the episodes table; one task text per object.
//!
//! Modules by stage: [`grid`] (frame times on the 1/fps grid, zero-order hold), [`source`]
//! (a trial's servo, goal and arm streams, or a bag's joint states), [`depth_quant`]
//! (LeRobot's depth codes), [`encode`] (ffmpeg), [`stats`], [`episode`] (one trial into one
//! episode's parts, in parallel and resumable), [`layout`] (the v3.0 files), and
//! [`assemble`] (episodes into the dataset). The dataset is built in `DIR.partial` and
//! renamed to `DIR` only when whole: a killed export leaves no folder that looks finished,
//! and run again it reuses the episodes it had finished.

pub mod assemble;
pub mod depth_quant;
pub mod encode;
pub mod episode;
pub mod grid;
pub mod layout;
pub mod source;
pub mod stats;

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use sha2::{Digest, Sha256};

use crate::score::sidecar::Actions;
use episode::{EpisodeError, EpisodeRecord, EpisodeSettings};

/// How a dataset is exported.
#[derive(Debug, Clone)]
pub struct ExportSettings {
    /// How each episode is made.
    pub episode: EpisodeSettings,
    /// Trials made at once.
    pub jobs: usize,
    /// `robot_type` (default: from the trials' rig, `softspin_RIG`).
    pub robot_type: Option<String>,
    /// Scores tables (`softspin score`'s `scores.parquet`) besides those found next to the
    /// trials (`DIR/scores.parquet` for `DIR/trials/T.mcap` or `DIR/T.mcap`).
    pub scores: Vec<PathBuf>,
    /// Actions and identity of trials without softspin metadata (ROS 2 bags), by file stem.
    pub actions: Option<Actions>,
    /// Make the dataset of the trials that succeeded when some fail (default: no dataset).
    pub skip_failed: bool,
}

/// What happened to one trial.
#[derive(Debug, Clone, Copy)]
pub enum TrialEvent<'a> {
    /// Its episode was made.
    Made(&'a Path),
    /// A finished episode from an earlier run was reused.
    Reused(&'a Path),
    /// It failed (the message names the file).
    Failed(&'a str),
}

/// What an export did.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportReport {
    /// The dataset, when one was made.
    pub out: Option<PathBuf>,
    /// Episodes in it.
    pub episodes: usize,
    /// Frames in it.
    pub frames: usize,
    /// Episodes reused from an earlier, interrupted run.
    pub reused: usize,
    /// The trials that failed, each message naming its file.
    pub failed: Vec<String>,
    /// The dataset's size on disk, bytes.
    pub bytes: u64,
    /// Where the finished episodes are kept when no dataset was made.
    pub staging: PathBuf,
}

/// Why an export could not run or finish.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The output exists.
    #[error("{path} exists; an export never replaces a folder: give another --out or remove it")]
    OutputExists {
        /// The output.
        path: PathBuf,
    },
    /// The staging folder is not an export's.
    #[error(
        "{path} exists and is not an interrupted softspin export (no {marker} in it); remove it \
         or give another --out"
    )]
    StagingNotOurs {
        /// The folder.
        path: PathBuf,
        /// The file that marks an export's staging folder.
        marker: &'static str,
    },
    /// No trials.
    #[error("no trial files to export")]
    NoTrials,
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// ffmpeg is missing or lacks an encoder.
    #[error(transparent)]
    Encode(#[from] encode::EncodeError),
    /// Assembling the dataset failed.
    #[error(transparent)]
    Assemble(#[from] assemble::AssembleError),
}

/// The file that marks an export's staging folder.
pub const STAGING_MARKER: &str = "softspin-export-staging";

/// `DIR.partial`, beside `DIR`.
pub fn staging_dir(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    out.with_file_name(name)
}

/// The staging folder of one trial's episode: named by a hash of the trial's path.
fn episode_dir(staging: &Path, trial: &Path) -> PathBuf {
    let digest = Sha256::digest(trial.as_os_str().as_encoded_bytes());
    let hex: String = digest.iter().take(8).map(|b| format!("{b:02x}")).collect();
    staging.join("episodes").join(hex)
}

/// Exports `trials` (in this order: episode `k` is `trials[k]`) to `out`.
pub fn export_lerobot(
    trials: &[PathBuf],
    out: &Path,
    settings: &ExportSettings,
    on_trial: &(dyn Fn(TrialEvent<'_>) + Sync),
) -> Result<ExportReport, ExportError> {
    if trials.is_empty() {
        return Err(ExportError::NoTrials);
    }
    if out.exists() {
        return Err(ExportError::OutputExists { path: out.into() });
    }
    let mut encoders = vec![settings.episode.colour.codec.encoder()];
    if settings.episode.depth.is_some() {
        encoders.push("libx265");
    }
    encode::check_ffmpeg(&encoders)?;
    let staging = staging_dir(out);
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ExportError::Io { path, source }
    };
    if staging.exists() && !staging.join(STAGING_MARKER).is_file() {
        return Err(ExportError::StagingNotOurs {
            path: staging,
            marker: STAGING_MARKER,
        });
    }
    std::fs::create_dir_all(staging.join("episodes")).map_err(io(&staging))?;
    std::fs::write(
        staging.join(STAGING_MARKER),
        "a softspin export lerobot in progress; run it again to finish it\n",
    )
    .map_err(io(&staging))?;
    // Absolute paths: a trial is the same trial from any working folder.
    let trials: Vec<PathBuf> = trials
        .iter()
        .map(|t| std::path::absolute(t).unwrap_or_else(|_| t.clone()))
        .collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(settings.jobs.max(1))
        .build()
        .map_err(|e| ExportError::Io {
            path: staging.clone(),
            source: std::io::Error::other(e),
        })?;
    let results: Vec<(Result<EpisodeRecord, EpisodeError>, bool)> = pool.install(|| {
        trials
            .par_iter()
            .map(|trial| {
                let dir = episode_dir(&staging, trial);
                if let Some(record) = episode::finished_episode(&dir, trial, &settings.episode) {
                    on_trial(TrialEvent::Reused(trial));
                    return (Ok(record), true);
                }
                let made = episode::make_episode(trial, &dir, &settings.episode);
                match &made {
                    Ok(_) => on_trial(TrialEvent::Made(trial)),
                    Err(e) => {
                        // A failed episode leaves nothing that could be taken for finished.
                        let _ = std::fs::remove_dir_all(&dir);
                        on_trial(TrialEvent::Failed(&e.to_string()));
                    }
                }
                (made, false)
            })
            .collect()
    });
    let reused = results
        .iter()
        .filter(|(r, reused)| r.is_ok() && *reused)
        .count();
    let mut failed = Vec::new();
    let mut episodes = Vec::new();
    for (trial, (r, _)) in trials.iter().zip(results) {
        match r {
            Ok(record) => episodes.push((episode_dir(&staging, trial), record)),
            Err(e) => failed.push(e.to_string()),
        }
    }
    let no_dataset = || ExportReport {
        out: None,
        episodes: 0,
        frames: 0,
        reused,
        failed: failed.clone(),
        bytes: 0,
        staging: staging.clone(),
    };
    if episodes.is_empty() || (!failed.is_empty() && !settings.skip_failed) {
        return Ok(no_dataset());
    }
    let building = staging.join("dataset");
    if building.exists() {
        std::fs::remove_dir_all(&building).map_err(io(&building))?;
    }
    let made = assemble::assemble(&episodes, &building, settings)?;
    std::fs::rename(&building, out).map_err(io(out))?;
    softspin_schemas::atomic_file::sync_dir(out.parent().unwrap_or(Path::new(".")));
    std::fs::remove_dir_all(&staging).map_err(io(&staging))?;
    Ok(ExportReport {
        out: Some(out.into()),
        episodes: made.episodes,
        frames: made.frames,
        reused,
        failed,
        bytes: folder_bytes(out),
        staging,
    })
}

/// The bytes of every file under `dir`.
pub fn folder_bytes(dir: &Path) -> u64 {
    let mut total = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if let Ok(m) = e.metadata() {
                total += m.len();
            }
        }
    }
    total
}
