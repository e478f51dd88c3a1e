//! One trial from frames to the per-frame state and the reward: segment, back-project, box,
//! PCA, orient, unwrap.

use crate::cloud::masked_cloud;
use crate::config::ScoreConfig;
use crate::orientation::{euler_angles, marker_pixels, orient, principal_axis};
use crate::reward::{FrameState, RewardTerms, reward};
use crate::segment::{SegmentError, Segmenter};
use crate::trial_reader::{Calibration, Frame};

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

/// Scores frames with a segmenter prompted at `prompts_px` (red and green marker centres).
pub fn score_frames(
    frames: &[Frame],
    k: &Calibration,
    prompts_px: &[[f64; 2]],
    segmenter: &mut dyn Segmenter,
    config: &ScoreConfig,
) -> Result<TrialScore, SegmentError> {
    let mut rows = Vec::with_capacity(frames.len());
    let mut states = Vec::with_capacity(frames.len());
    let mut previous_dir: Option<[f64; 3]> = None;
    for (i, frame) in frames.iter().enumerate() {
        let mask = if i == 0 {
            segmenter.prompt(frame, prompts_px)?
        } else {
            segmenter.propagate(frame)?
        };
        let cloud = masked_cloud(frame, &mask, k, &config.fingertip_box);
        let held = cloud.kept_m.len() > config.n_points;
        let theta = principal_axis(&cloud.kept_m).map(|axis| {
            let (red, green) = marker_pixels(frame, &mask, k.width);
            let dir = orient(&axis, red, green, k, previous_dir);
            previous_dir = Some(dir);
            euler_angles(dir)
        });
        states.push(FrameState {
            held,
            theta_z_rad: theta.map(|t| t.2),
        });
        rows.push(FrameRow {
            frame: frame.index,
            time_secs: frame.time_ns as f64 * 1e-9,
            points: cloud.kept_m.len(),
            held,
            theta_rad: theta,
            theta_z_unwrapped_rad: None,
        });
    }
    let terms = reward(&states, config.lambda, config.success_min_turns);
    for (row, u) in rows.iter_mut().zip(&terms.theta_z_unwrapped_rad) {
        row.theta_z_unwrapped_rad = *u;
    }
    Ok(TrialScore { rows, terms })
}
