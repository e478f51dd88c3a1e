//! One trial from frames to the per-frame state and the reward: segment, back-project, box,
//! PCA of the depth (its plane) and of the mask on it (the axis), orient, unwrap.

use crate::score::cloud::{Cloud, segmented_cloud};
use crate::score::config::ScoreConfig;
use crate::score::markers::exposure_normalised_view;
use crate::score::mask_axis::{depth_agreeing, mask_axis, same_instant};
use crate::score::orientation::{Axis, euler_angles, marker_centroids, orient, principal_axis};
use crate::score::reward::{FrameState, RewardTerms, reward};
use crate::score::segmented::SegmentedFrame;
use crate::segment::{SegmentError, Segmenter};
use softspin_schemas::camera::Intrinsics;
use softspin_trial::Frame;

/// One frame's row of the per-frame table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameRow {
    /// Frame index.
    pub frame: u32,
    /// Capture time, seconds from the trial start.
    pub time_secs: f64,
    /// Box-filtered points.
    pub points: usize,
    /// More than `n` points.
    pub held: bool,
    /// Axis angles (yz, zx, xy planes), radians, when estimated.
    pub theta_rad: Option<(f64, f64, f64)>,
    /// theta_z unwrapped over the trial, radians.
    pub theta_z_unwrapped_rad: Option<f64>,
}

/// A scored trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialScore {
    /// Per-frame rows.
    pub rows: Vec<FrameRow>,
    /// Reward terms and success.
    pub terms: RewardTerms,
}

/// What the pipeline computed for one frame, shown to an observer (`softspin viz`).
#[derive(Debug, Clone, Copy)]
pub struct FrameDetail<'a> {
    /// The frame.
    pub frame: &'a Frame,
    /// The segmenter's mask, row-major.
    pub mask: &'a [bool],
    /// The frame reduced to its masked pixels, as the scoring saw it.
    pub seg: &'a SegmentedFrame,
    /// Its cloud, axis and oriented direction.
    pub geometry: &'a FrameGeometry,
    /// The frame's row (`theta_z_unwrapped_rad` is filled in after the last frame).
    pub row: &'a FrameRow,
}

/// One frame's geometry: cloud, axis and oriented direction.
#[derive(Debug, Clone)]
pub struct FrameGeometry {
    /// The masked points (box-filtered in `kept_m`).
    pub cloud: Cloud,
    /// The PCA axis of the kept points, when estimated.
    pub axis: Option<Axis>,
    /// The axis direction oriented red to green, when estimated.
    pub dir: Option<[f64; 3]>,
}

/// Scores a trial frame by frame, so frames can be streamed and dropped as they go.
#[derive(Debug, Clone)]
pub struct Accumulator<'c> {
    k: Intrinsics,
    config: &'c ScoreConfig,
    rows: Vec<FrameRow>,
    states: Vec<FrameState>,
    previous_dir: Option<[f64; 3]>,
}

impl<'c> Accumulator<'c> {
    /// An empty trial.
    pub fn new(k: Intrinsics, config: &'c ScoreConfig) -> Self {
        Accumulator {
            k,
            config,
            rows: Vec::new(),
            states: Vec::new(),
            previous_dir: None,
        }
    }

    /// Adds the next frame (already reduced to its masked pixels); returns its geometry.
    pub fn push(&mut self, seg: &SegmentedFrame) -> FrameGeometry {
        let k = &self.k;
        let cloud = segmented_cloud(seg, k, &self.config.fingertip_box);
        let held = cloud.kept_m.len() > self.config.n_points;
        // Depth gives the plane, the mask where the object is in it at the colour's instant.
        let depth_axis = principal_axis(&depth_agreeing(&cloud.kept_m));
        let axis = depth_axis.map(|a| {
            mask_axis(seg, k, &a, &self.config.fingertip_box)
                .filter(|m| !same_instant(&a, m))
                .unwrap_or(a)
        });
        let dir = axis.map(|axis| {
            let (red, green) = marker_centroids(seg, k.width);
            let dir = orient(&axis, red, green, k, self.previous_dir);
            self.previous_dir = Some(dir);
            dir
        });
        let theta = dir.map(euler_angles);
        self.states.push(FrameState {
            held,
            theta_z_rad: theta.map(|t| t.2),
        });
        self.rows.push(FrameRow {
            frame: seg.index,
            time_secs: seg.time_ns as f64 * 1e-9,
            points: cloud.kept_m.len(),
            held,
            theta_rad: theta,
            theta_z_unwrapped_rad: None,
        });
        FrameGeometry { cloud, axis, dir }
    }

    /// The last pushed frame's row (`theta_z_unwrapped_rad` is filled in by `finish`).
    pub fn last_row(&self) -> Option<&FrameRow> {
        self.rows.last()
    }

    /// The reward over the frames pushed so far, and every row with unwrapped theta_z.
    pub fn finish(self) -> TrialScore {
        let mut rows = self.rows;
        let terms = reward(
            &self.states,
            self.config.lambda,
            self.config.success_min_turns,
        );
        for (row, u) in rows.iter_mut().zip(&terms.theta_z_unwrapped_rad) {
            row.theta_z_unwrapped_rad = *u;
        }
        TrialScore { rows, terms }
    }
}

/// Scores frames already reduced to their masked pixels (the segment cache's path).
pub fn score_segmented(
    frames: &[SegmentedFrame],
    k: &Intrinsics,
    config: &ScoreConfig,
) -> TrialScore {
    let mut acc = Accumulator::new(*k, config);
    for f in frames {
        acc.push(f);
    }
    acc.finish()
}

/// Scores frames with a segmenter prompted at `prompts_px` (red and green marker centres) on
/// the first of them (the prompt frame: the caller leaves out the frames before it).
pub fn score_frames(
    frames: &[Frame],
    k: &Intrinsics,
    prompts_px: &[[f64; 2]],
    segmenter: &mut dyn Segmenter,
    config: &ScoreConfig,
) -> Result<TrialScore, SegmentError> {
    score_frames_observed(frames, k, prompts_px, segmenter, config, &mut |_| {})
}

/// [`score_frames`], calling `on_frame` with each frame's intermediate results.
pub fn score_frames_observed(
    frames: &[Frame],
    k: &Intrinsics,
    prompts_px: &[[f64; 2]],
    segmenter: &mut dyn Segmenter,
    config: &ScoreConfig,
    on_frame: &mut dyn FnMut(&FrameDetail),
) -> Result<TrialScore, SegmentError> {
    let mut acc = Accumulator::new(*k, config);
    for (i, frame) in frames.iter().enumerate() {
        // An under-exposed frame is scored as `softspin score` scores it: brought up first.
        let frame = &*exposure_normalised_view(frame);
        let mask = if i == 0 {
            segmenter.prompt(frame, prompts_px)?
        } else {
            segmenter.propagate(frame)?
        };
        let seg = SegmentedFrame::new(frame, &mask);
        let g = acc.push(&seg);
        if let Some(row) = acc.last_row() {
            on_frame(&FrameDetail {
                frame,
                mask: &mask,
                seg: &seg,
                geometry: &g,
                row,
            });
        }
    }
    Ok(acc.finish())
}
