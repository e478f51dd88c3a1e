//! Batch scoring: finds trials under the given paths, scores them in parallel (markers,
//! segmentation or the mask cache, the geometry and the reward), and turns every failure
//! into a row that says what went wrong, so one bad file never stops a batch.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use crate::score::cache::{self, CachedHeader, cache_key, sha256_hex};
use crate::score::config::ScoreConfig;
use crate::score::markers::find_prompts;
use crate::score::pipeline::{Accumulator, FrameRow, TrialScore, score_segmented};
use crate::score::segmented::SegmentedFrame;
use crate::score::tables::TrialRow;
use crate::segment::Segmenter;
use crate::segment::region::RegionSegmenter;
use crate::segment::sam::{ModelError, RuntimeOptions, SamModel};
use softspin_trial::{ReadError, Trial};

/// One scored (or failed) trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialResult {
    /// The per-trial row (with `error` set on failure).
    pub row: TrialRow,
    /// Per-frame rows (empty on failure).
    pub frames: Vec<FrameRow>,
    /// The segmentation came from the cache: no model ran and the trial file was not read.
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

/// Identity of the model-free region segmenter's output (bump when it changes).
pub const REGION_SEGMENTER_ID: &str = "region-v1";

/// Which segmenter scores trials.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum SegmenterSpec {
    /// The ONNX model shipped with softspin (built into the binary).
    #[default]
    Shipped,
    /// A user's ONNX model, by its manifest.
    Manifest(PathBuf),
    /// The model-free region-growing segmenter (no ONNX Runtime needed).
    Region,
}

/// The segmenters of a batch: the model is loaded once, on first need, and each trial gets
/// its own instance (sessions are per trial, so trials run in parallel).
#[derive(Debug, Default)]
pub struct Segmenters {
    spec: SegmenterSpec,
    runtime: RuntimeOptions,
    model: OnceLock<Result<SamModel, Arc<ModelError>>>,
}

impl Segmenters {
    /// Segmenters of `spec`, run with `runtime`.
    pub fn new(spec: SegmenterSpec, runtime: RuntimeOptions) -> Segmenters {
        Segmenters {
            spec,
            runtime,
            model: OnceLock::new(),
        }
    }

    /// The ONNX model (loaded and hashed; ONNX Runtime itself loads with the first segmenter).
    pub fn model(&self) -> Result<Option<&SamModel>, Arc<ModelError>> {
        let load = |spec: &SegmenterSpec| match spec {
            SegmenterSpec::Manifest(p) => SamModel::load(p, &self.runtime),
            _ => SamModel::shipped(&self.runtime),
        };
        if self.spec == SegmenterSpec::Region {
            return Ok(None);
        }
        self.model
            .get_or_init(|| load(&self.spec).map_err(Arc::new))
            .as_ref()
            .map(Some)
            .map_err(Clone::clone)
    }

    /// Identity of the segmenter's output, for the cache key.
    pub fn id(&self) -> Result<String, Arc<ModelError>> {
        Ok(match self.model()? {
            Some(m) => m.id().to_string(),
            None => REGION_SEGMENTER_ID.to_string(),
        })
    }

    /// A fresh segmenter for one trial of `width x height` frames.
    pub fn make(&self, width: u32, height: u32) -> Result<Box<dyn Segmenter>, Arc<ModelError>> {
        match self.model()? {
            Some(m) => Ok(Box::new(m.segmenter(width, height).map_err(Arc::new)?)),
            None => Ok(Box::new(RegionSegmenter::new(width, height))),
        }
    }

    /// Loads the model and ONNX Runtime now, so a missing runtime or a wrong model is one
    /// clear error before a batch starts rather than one per trial.
    pub fn check(&self) -> Result<(), Arc<ModelError>> {
        if let Some(m) = self.model()? {
            m.validate().map_err(Arc::new)?;
        }
        Ok(())
    }
}

/// ONNX Runtime threads per session when `jobs` trials run at once on this machine.
pub fn threads_per_job(jobs: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    (cores / jobs.max(1)).max(1)
}

/// The default segmenters (the shipped ONNX model on the CPU) for `jobs` parallel trials.
pub fn default_segmenters(jobs: usize) -> Segmenters {
    Segmenters::new(
        SegmenterSpec::Shipped,
        RuntimeOptions {
            threads: threads_per_job(jobs),
            ..Default::default()
        },
    )
}

/// Scores one trial; never fails: problems become the row's `error`.
pub fn score_trial(
    path: &Path,
    config: &ScoreConfig,
    cache_dir: Option<&Path>,
    segmenters: &Segmenters,
) -> TrialResult {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut row = TrialRow {
        trial_id: stem,
        path: path.display().to_string(),
        ..Default::default()
    };
    match score_inner(path, config, cache_dir, segmenters, &mut row) {
        Ok((frames, from_cache)) => TrialResult {
            row,
            frames,
            masks_from_cache: from_cache,
        },
        Err(Failure(e)) => {
            row.error = Some(e);
            TrialResult {
                row,
                frames: Vec::new(),
                masks_from_cache: false,
            }
        }
    }
}

/// A trial's failure, as the message its row carries.
struct Failure(String);

impl From<ReadError> for Failure {
    fn from(e: ReadError) -> Self {
        Failure(e.to_string())
    }
}

impl From<String> for Failure {
    fn from(e: String) -> Self {
        Failure(e)
    }
}

fn fill_terms(row: &mut TrialRow, score: TrialScore) -> Vec<FrameRow> {
    row.frame_count = score.rows.len() as u32;
    row.r_rot_turns = Some(score.terms.r_rot);
    row.p_fall = Some(score.terms.p_fall);
    row.reward = Some(score.terms.reward);
    row.success = Some(score.terms.success);
    score.rows
}

fn from_cache(
    dir: &Path,
    content_sha256: &str,
    segmenters: &Segmenters,
    config: &ScoreConfig,
    row: &mut TrialRow,
) -> Option<Vec<FrameRow>> {
    let id = segmenters.id().ok()?;
    let (header, frames) = cache::load(dir, &cache_key(content_sha256, &id))?;
    if header.segmenter != id {
        return None;
    }
    header.fill(row);
    Some(fill_terms(
        row,
        score_segmented(&frames, &header.calibration(), config),
    ))
}

fn score_inner(
    path: &Path,
    config: &ScoreConfig,
    cache_dir: Option<&Path>,
    segmenters: &Segmenters,
    row: &mut TrialRow,
) -> Result<(Vec<FrameRow>, bool), Failure> {
    // An unchanged file already in the cache is scored without reading it.
    if let Some(dir) = cache_dir
        && let Some(hash) = cache::known_content_hash(dir, path)
        && let Some(rows) = from_cache(dir, &hash, segmenters, config, row)
    {
        return Ok((rows, true));
    }
    let trial = Trial::open(path)?;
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
    let content = cache_dir.map(|dir| {
        let hash = sha256_hex(trial.bytes());
        // A failed write only costs hashing the file again next time.
        let _ = cache::remember_content_hash(dir, path, &hash);
        hash
    });
    if let (Some(dir), Some(hash)) = (cache_dir, &content)
        && let Some(rows) = from_cache(dir, hash, segmenters, config, row)
    {
        return Ok((rows, true));
    }

    let k = trial.calibration;
    let mut acc = Accumulator::new(k, config);
    let mut segmenter: Option<Box<dyn Segmenter>> = None;
    let mut kept: Vec<SegmentedFrame> = Vec::new();
    let mut any_depth = false;
    let mut frames = 0_usize;
    trial.for_each_frame(&mut |frame| -> Result<(), Failure> {
        frames += 1;
        any_depth |= frame.depth_mm.iter().any(|d| *d != 0);
        let mask = match segmenter.as_mut() {
            None => {
                let prompts = find_prompts(&frame, k.width, k.height)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                let mut s = segmenters
                    .make(k.width, k.height)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                let m = s
                    .prompt(&frame, &prompts)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                segmenter = Some(s);
                m
            }
            Some(s) => s
                .propagate(&frame)
                .map_err(|e| format!("{}: {e}", path.display()))?,
        };
        let seg = SegmentedFrame::new(&frame, &mask);
        acc.push(&seg);
        if cache_dir.is_some() {
            kept.push(seg);
        }
        Ok(())
    })?;
    if frames == 0 {
        return Err(Failure(format!(
            "{}: no complete colour and depth frame",
            path.display()
        )));
    }
    if !any_depth {
        return Err(Failure(format!(
            "{}: the depth images hold no valid reading (all zero)",
            path.display()
        )));
    }
    let rows = fill_terms(row, acc.finish());
    if let (Some(dir), Some(hash), Ok(id)) = (cache_dir, &content, segmenters.id()) {
        let header = CachedHeader::new(&id, &k, row);
        // A failed cache write only costs a recompute next time.
        let _ = cache::store(dir, &cache_key(hash, &id), &header, &kept);
    }
    Ok((rows, false))
}

/// Scores every trial with `jobs` threads; `on_done` is called after each (progress).
pub fn score_all(
    trials: &[PathBuf],
    config: &ScoreConfig,
    cache_dir: Option<&Path>,
    segmenters: &Segmenters,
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
                let r = score_trial(p, config, cache_dir, segmenters);
                on_done(&r);
                r
            })
            .collect()
    }))
}
