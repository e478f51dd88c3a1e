//! Batch scoring: finds trials under the given paths, scores them in parallel (markers,
//! segmentation or the mask cache, the geometry and the reward), and turns every failure
//! into a row that says what went wrong, so one bad file never stops a batch.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use crate::score::cache::{self, CachedHeader, cache_key, sha256_hex};
use crate::score::config::{FingertipBox, ScoreConfig};
use crate::score::markers::{MarkerError, exposure_normalised, find_prompts};
use crate::score::pipeline::{Accumulator, FrameRow, TrialScore, score_segmented};
use crate::score::segmented::SegmentedFrame;
use crate::score::tables::TrialRow;
use crate::segment::Segmenter;
use crate::segment::region::RegionSegmenter;
use crate::segment::rolling_shutter::RollingShutter;
use crate::segment::sam::{ModelError, RuntimeOptions, SamModel};
use softspin_schemas::camera::Intrinsics;
use softspin_trial::{DamagePolicy, ReadError, Trial};

/// One scored (or failed) trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialResult {
    /// The per-trial row (with `error` set on failure).
    pub row: TrialRow,
    /// Per-frame rows (empty on failure).
    pub frames: Vec<FrameRow>,
    /// The segmentation came from the cache: no model ran and the trial file was not read.
    pub masks_from_cache: bool,
    /// The trial failed because its file is damaged (`--allow-damaged` would score what
    /// survived).
    pub refused_as_damaged: bool,
    /// Things worth telling the user that did not stop the trial (a damaged cache entry
    /// computed again).
    pub notes: Vec<String>,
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
        // The masks are turned back from a rolling shutter's rows (`:rs`), with the readout
        // the trial's metadata gives (in its content hash).
        Ok(match self.model()? {
            Some(m) => format!("{}:rs", m.id()),
            None => format!("{REGION_SEGMENTER_ID}:rs"),
        })
    }

    /// A fresh segmenter for one trial of frames with intrinsics `k`; `fingertip_box` places
    /// the big models' fixed crop; its masks are turned back to each frame's mid-exposure
    /// from a rolling shutter read out over `color_readout_ms` ([`RollingShutter`]).
    pub fn make(
        &self,
        k: &Intrinsics,
        fingertip_box: &FingertipBox,
        color_readout_ms: f64,
    ) -> Result<Box<dyn Segmenter>, Arc<ModelError>> {
        let inner: Box<dyn Segmenter> = match self.model()? {
            Some(m) => Box::new(m.segmenter(k, fingertip_box).map_err(Arc::new)?),
            None => Box::new(RegionSegmenter::new(k.width, k.height)),
        };
        Ok(Box::new(RollingShutter::new(
            inner,
            color_readout_ms,
            k.width,
            k.height,
        )))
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

/// Scores one trial, refusing a damaged file; never fails: problems become the row's `error`.
pub fn score_trial(
    path: &Path,
    config: &ScoreConfig,
    cache_dir: Option<&Path>,
    segmenters: &Segmenters,
) -> TrialResult {
    score_trial_with(path, config, cache_dir, segmenters, DamagePolicy::Refuse)
}

/// Scores one trial with `policy` for a damaged file (read what survived: the row's
/// `damaged` says where and how); never fails: problems become the row's `error`.
pub fn score_trial_with(
    path: &Path,
    config: &ScoreConfig,
    cache_dir: Option<&Path>,
    segmenters: &Segmenters,
    policy: DamagePolicy,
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
    let mut notes = Vec::new();
    let scoring = Scoring {
        path,
        config,
        cache_dir,
        segmenters,
        policy,
    };
    match scoring.run(&mut row, &mut notes) {
        Ok((frames, from_cache)) => TrialResult {
            row,
            frames,
            masks_from_cache: from_cache,
            refused_as_damaged: false,
            notes,
        },
        Err(f) => {
            row.error = Some(f.message);
            TrialResult {
                row,
                frames: Vec::new(),
                masks_from_cache: false,
                refused_as_damaged: f.damaged,
                notes,
            }
        }
    }
}

/// A trial's failure, as the message its row carries.
struct Failure {
    message: String,
    /// The file is damaged.
    damaged: bool,
}

impl From<ReadError> for Failure {
    fn from(e: ReadError) -> Self {
        Failure {
            damaged: e.damage().is_some(),
            message: e.to_string(),
        }
    }
}

impl From<String> for Failure {
    fn from(message: String) -> Self {
        Failure {
            message,
            damaged: false,
        }
    }
}

fn fill_terms(row: &mut TrialRow, score: TrialScore) -> Vec<FrameRow> {
    row.frame_count = score.rows.len() as u32;
    row.r_rot_turns = Some(score.terms.r_rot);
    row.p_fall = Some(score.terms.p_fall);
    row.reward = Some(score.terms.reward);
    row.success = Some(score.terms.success);
    row.prompt_frame = score.rows.first().map(|r| r.frame);
    score.rows
}

/// One trial being scored.
struct Scoring<'a> {
    path: &'a Path,
    config: &'a ScoreConfig,
    cache_dir: Option<&'a Path>,
    segmenters: &'a Segmenters,
    policy: DamagePolicy,
}

impl Scoring<'_> {
    /// What the cached segmentation depends on besides the file: the segmenter, and a ROS 2
    /// bag's topics when the config's `[input]` names them (other topics, other frames).
    fn cache_id(&self) -> Result<String, Arc<ModelError>> {
        let mut id = self.segmenters.id()?;
        // The fingertip square is placed by the box: another box, other masks.
        if id.contains(":tip") && self.config.fingertip_box != FingertipBox::default() {
            let b = self.config.fingertip_box;
            id.push_str(&format!(" box {:?}-{:?}", b.min_m, b.max_m));
        }
        // Another prompt window, maybe another prompt frame.
        let window = self.config.markers.prompt_window_frames;
        if window != crate::score::config::MarkerSettings::default().prompt_window_frames {
            id.push_str(&format!(" window {window}"));
        }
        let i = &self.config.input;
        Ok(if *i == softspin_trial::InputTopics::default() {
            id
        } else {
            format!(
                "{id} input {}|{}|{}",
                i.color.as_deref().unwrap_or(""),
                i.depth.as_deref().unwrap_or(""),
                i.camera_info.as_deref().unwrap_or("")
            )
        })
    }

    /// The rows from the cache entry of `content_sha256`, if it holds a sound one; a damaged
    /// entry is a note and a miss (it is computed again and rewritten).
    fn cached_rows(
        &self,
        dir: &Path,
        content_sha256: &str,
        row: &mut TrialRow,
        notes: &mut Vec<String>,
    ) -> Option<Vec<FrameRow>> {
        let id = self.cache_id().ok()?;
        let (header, frames) = match cache::load(dir, &cache_key(content_sha256, &id)) {
            Ok(found) => found?,
            Err(e) => {
                notes.push(format!("{}: {e}", self.path.display()));
                return None;
            }
        };
        if header.segmenter != id || header.content_sha256 != content_sha256 {
            notes.push(format!(
                "{}: cache entry for another trial or segmenter under its key; computing it again",
                self.path.display()
            ));
            return None;
        }
        header.fill(row);
        Some(fill_terms(
            row,
            score_segmented(&frames, &header.calibration(), self.config),
        ))
    }

    fn run(
        &self,
        row: &mut TrialRow,
        notes: &mut Vec<String>,
    ) -> Result<(Vec<FrameRow>, bool), Failure> {
        let Scoring {
            path,
            config,
            cache_dir,
            segmenters,
            policy,
        } = *self;
        // An unchanged file already in the cache is scored without reading it.
        if let Some(dir) = cache_dir
            && let Some(hash) = cache::known_content_hash(dir, path)
            && let Some(rows) = self.cached_rows(dir, &hash, row, notes)
        {
            return Ok((rows, true));
        }
        let trial = Trial::open_input(path, policy, &config.input)?;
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
            && let Some(rows) = self.cached_rows(dir, hash, row, notes)
        {
            return Ok((rows, true));
        }

        let k = trial.calibration;
        let mut acc = Accumulator::new(k, config);
        let mut segmenter: Option<Box<dyn Segmenter>> = None;
        let mut kept: Vec<SegmentedFrame> = Vec::new();
        let mut any_depth = false;
        let window = config.markers.prompt_window_frames;
        let mut looked = 0u32;
        let scan = trial.for_each_frame(&mut |frame| -> Result<(), Failure> {
            any_depth |= frame.depth_mm.iter().any(|d| *d != 0);
            let frame = exposure_normalised(frame);
            let mask = match segmenter.as_mut() {
                None => {
                    // The first frame of the window whose markers are found (its exposure
                    // normalised if it is dark) prompts; the frames before it are not scored.
                    looked += 1;
                    let prompts = match find_prompts(&frame, k.width, k.height) {
                        Ok(prompts) => prompts,
                        Err(MarkerError::NoneFound) if looked < window => return Ok(()),
                        Err(MarkerError::NoneFound) => {
                            return Err(Failure::from(format!(
                                "{}: {}",
                                path.display(),
                                MarkerError::NoneInWindow { window }
                            )));
                        }
                        Err(e) => return Err(Failure::from(format!("{}: {e}", path.display()))),
                    };
                    let mut s = segmenters
                        .make(&k, &config.fingertip_box, trial.color_readout_ms())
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
        if scan.frames == 0 {
            return Err(Failure::from(format!(
                "{}: no complete colour and depth frame",
                path.display()
            )));
        }
        if !any_depth {
            return Err(Failure::from(format!(
                "{}: the depth images hold no valid reading (all zero)",
                path.display()
            )));
        }
        if scan.unpaired_color + scan.unpaired_depth > 0 {
            notes.push(unpaired_note(path, &scan));
        }
        let rows = fill_terms(row, acc.finish());
        row.damaged = scan.damage.map(|d| d.to_string());
        // What survived of a damaged file is not cached: a later run refusing damage must read
        // the file and refuse it.
        if row.damaged.is_none()
            && let (Some(dir), Some(hash), Ok(id)) = (cache_dir, &content, self.cache_id())
        {
            let header = CachedHeader::new(&id, hash, &k, row);
            // A failed cache write only costs a recompute next time.
            let _ = cache::store(dir, &cache_key(hash, &id), &header, &kept);
        }
        Ok((rows, false))
    }
}

/// What a trial's unpaired frames are, for the console.
fn unpaired_note(path: &Path, scan: &softspin_trial::FrameScan) -> String {
    format!(
        "{}: {} colour and {} depth frame(s) had no partner (a ROS 2 bag: none within half a frame of their stamp) and were not scored; {} frame pairs were",
        path.display(),
        scan.unpaired_color,
        scan.unpaired_depth,
        scan.frames
    )
}

/// Scores every trial with `jobs` threads, refusing damaged files; `on_done` is called after
/// each (progress).
pub fn score_all(
    trials: &[PathBuf],
    config: &ScoreConfig,
    cache_dir: Option<&Path>,
    segmenters: &Segmenters,
    jobs: usize,
    on_done: &(dyn Fn(&TrialResult) + Sync),
) -> Result<Vec<TrialResult>, rayon::ThreadPoolBuildError> {
    score_all_with(
        trials,
        config,
        cache_dir,
        segmenters,
        jobs,
        DamagePolicy::Refuse,
        on_done,
    )
}

/// [`score_all`] with `policy` for damaged files.
pub fn score_all_with(
    trials: &[PathBuf],
    config: &ScoreConfig,
    cache_dir: Option<&Path>,
    segmenters: &Segmenters,
    jobs: usize,
    policy: DamagePolicy,
    on_done: &(dyn Fn(&TrialResult) + Sync),
) -> Result<Vec<TrialResult>, rayon::ThreadPoolBuildError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()?;
    Ok(pool.install(|| {
        trials
            .par_iter()
            .map(|p| {
                let r = score_trial_with(p, config, cache_dir, segmenters, policy);
                on_done(&r);
                r
            })
            .collect()
    }))
}
