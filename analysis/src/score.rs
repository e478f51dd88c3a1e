//! Batch scoring: finds trials under the given paths, scores them in parallel (markers,
//! segmentation or the mask cache, the geometry and the reward), and turns every failure
//! into a row that says what went wrong, so one bad file never stops a batch.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::config::ScoreConfig;
use crate::markers::find_markers;
use crate::mask_cache::{self, SEGMENTER_ID};
use crate::pipeline::{FrameRow, score_frames};
use crate::region_segmenter::RegionSegmenter;
use crate::segment::{SegmentError, Segmenter};
use crate::tables::TrialRow;
use crate::trial_reader::{Frame, Trial};

/// One scored (or failed) trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialResult {
    /// The per-trial row (with `error` set on failure).
    pub row: TrialRow,
    /// Per-frame rows (empty on failure).
    pub frames: Vec<FrameRow>,
    /// The masks came from the cache: no segmentation ran.
    pub masks_from_cache: bool,
}

/// Why the trial list could not be built.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct FindError {
    /// The path given.
    pub path: PathBuf,
    /// What is wrong.
    pub message: String,
}

/// Every `.mcap` file named or found (recursively) under the paths, sorted.
pub fn find_trials(paths: &[PathBuf]) -> Result<Vec<PathBuf>, FindError> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_file() {
            out.push(p.clone());
        } else if p.is_dir() {
            let mut stack = vec![p.clone()];
            while let Some(dir) = stack.pop() {
                let entries = std::fs::read_dir(&dir).map_err(|e| FindError {
                    path: dir.clone(),
                    message: e.to_string(),
                })?;
                for e in entries.flatten() {
                    let path = e.path();
                    if path.is_dir() {
                        stack.push(path);
                    } else if path.extension().is_some_and(|x| x == "mcap") {
                        out.push(path);
                    }
                }
            }
        } else {
            return Err(FindError {
                path: p.clone(),
                message: "no such file or folder".into(),
            });
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

/// A segmenter replaying cached masks.
struct Replay(std::vec::IntoIter<Vec<bool>>);

impl Segmenter for Replay {
    fn prompt(&mut self, frame: &Frame, _: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        self.propagate(frame)
    }
    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        self.0.next().ok_or(SegmentError {
            frame: frame.index,
            message: "cache ran out of masks".into(),
        })
    }
}

/// A segmenter that records what it returns (to fill the cache).
struct Recording<'a> {
    inner: &'a mut dyn Segmenter,
    masks: Vec<Vec<bool>>,
}

impl Segmenter for Recording<'_> {
    fn prompt(&mut self, frame: &Frame, p: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        let m = self.inner.prompt(frame, p)?;
        self.masks.push(m.clone());
        Ok(m)
    }
    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        let m = self.inner.propagate(frame)?;
        self.masks.push(m.clone());
        Ok(m)
    }
}

/// Scores one trial; never fails: problems become the row's `error`.
pub fn score_trial(path: &Path, config: &ScoreConfig, cache_dir: Option<&Path>) -> TrialResult {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut row = TrialRow {
        trial_id: stem,
        path: path.display().to_string(),
        ..Default::default()
    };
    match score_inner(path, config, cache_dir, &mut row) {
        Ok((frames, from_cache)) => TrialResult {
            row,
            frames,
            masks_from_cache: from_cache,
        },
        Err(e) => {
            row.error = Some(e);
            TrialResult {
                row,
                frames: Vec::new(),
                masks_from_cache: false,
            }
        }
    }
}

fn score_inner(
    path: &Path,
    config: &ScoreConfig,
    cache_dir: Option<&Path>,
    row: &mut TrialRow,
) -> Result<(Vec<FrameRow>, bool), String> {
    let trial = Trial::open(path).map_err(|e| e.to_string())?;
    if let Some(m) = &trial.metadata {
        row.trial_id = m.trial_id.clone();
        row.object = m.object.clone();
        row.campaign = m.campaign.clone();
        row.generation = Some(m.generation);
        row.candidate = m.candidate_id.clone();
        if let Some(a) = &m.action {
            let mut s = [0.0; 6];
            for (d, v) in s.iter_mut().zip(&a.servo_deltas_deg) {
                *d = *v;
            }
            row.servo_deltas_deg = Some(s);
            row.catch_delay_secs = Some(a.catch_delay_secs);
            row.grasp_offset_mm = Some(a.grasp_offset_mm);
        }
    }
    let frames = trial.frames().map_err(|e| e.to_string())?;
    row.frame_count = frames.len() as u32;
    let Some(first) = frames.first() else {
        return Err(format!(
            "{}: no complete colour and depth frame",
            path.display()
        ));
    };
    if frames.iter().all(|f| f.depth_mm.iter().all(|d| *d == 0)) {
        return Err(format!(
            "{}: the depth images hold no valid reading (all zero)",
            path.display()
        ));
    }
    let k = trial.calibration;
    let pixels = (k.width * k.height) as usize;
    let key = match cache_dir {
        Some(_) => {
            let bytes =
                std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            Some(mask_cache::cache_key(&bytes, SEGMENTER_ID))
        }
        None => None,
    };
    let cached = match (cache_dir, &key) {
        (Some(dir), Some(key)) => {
            mask_cache::load(dir, key, pixels).filter(|m| m.len() == frames.len())
        }
        _ => None,
    };
    let (score, from_cache) = match cached {
        Some(masks) => {
            let mut replay = Replay(masks.into_iter());
            (
                score_frames(&frames, &k, &[], &mut replay, config).map_err(|e| e.to_string())?,
                true,
            )
        }
        None => {
            let (red, green) = find_markers(first, k.width, k.height)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            let mut seg = RegionSegmenter::new(k.width, k.height);
            let mut rec = Recording {
                inner: &mut seg,
                masks: Vec::new(),
            };
            let s = score_frames(
                &frames,
                &k,
                &[red.center_px, green.center_px],
                &mut rec,
                config,
            )
            .map_err(|e| format!("{}: {e}", path.display()))?;
            if let (Some(dir), Some(key)) = (cache_dir, &key) {
                // A failed cache write only costs a recompute next time.
                let _ = mask_cache::store(dir, key, &rec.masks);
            }
            (s, false)
        }
    };
    row.r_rot_turns = Some(score.terms.r_rot);
    row.p_fall = Some(score.terms.p_fall);
    row.reward = Some(score.terms.reward);
    row.success = Some(score.terms.success);
    Ok((score.rows, from_cache))
}

/// Scores every trial with `jobs` threads; `on_done` is called after each (progress).
pub fn score_all(
    trials: &[PathBuf],
    config: &ScoreConfig,
    cache_dir: Option<&Path>,
    jobs: usize,
    on_done: &(dyn Fn(&TrialResult) + Sync),
) -> Result<Vec<TrialResult>, rayon::ThreadPoolBuildError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()?;
    Ok(pool.install(|| {
        trials
            .par_iter()
            .map(|p| {
                let r = score_trial(p, config, cache_dir);
                on_done(&r);
                r
            })
            .collect()
    }))
}
