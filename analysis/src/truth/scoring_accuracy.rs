//! Accuracy of the whole scoring pipeline against the simulated rig's ground truth: theta_z
//! error over the frames where the object is really held, the r_rot error per trial, and
//! agreement of the success label. Used by the tests and `softspin-bench accuracy`.

use std::f64::consts::TAU;
use std::path::Path;

use softspin_schemas::camera::Intrinsics;
use softspin_trial::{Frame, Trial};

use crate::score::batch::TrialResult;
use crate::score::config::{FingertipBox, ScoreConfig};
use crate::truth::AccuracyError;
use crate::truth::sim_truth::read_truth;

/// How a simulated trial really ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// At least a full turn and still held.
    Success,
    /// The object fell off.
    Drop,
    /// Neither: it stayed but did not turn a full turn.
    Partial,
}

/// One trial compared with the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialAccuracy {
    /// |estimated - true| unwrapped theta_z over truly held frames, degrees.
    pub theta_errors_deg: Vec<f64>,
    /// |r_rot - the true rotation over the frames where the true mask has more than n points
    /// in the fingertip box|, turns.
    pub r_rot_error_turns: f64,
    /// The estimate, turns.
    pub r_rot_turns: f64,
    /// The truth it is compared with, turns.
    pub true_r_rot_turns: f64,
    /// The success label equals the truth.
    pub label_agrees: bool,
    /// What really happened.
    pub outcome: Outcome,
}

/// The object's points inside the fingertip box by the ground truth: the true mask's pixels
/// back-projected through their depth. Written out here on purpose rather than through the
/// scoring's own cloud code, so the truth does not share a bug with the code it measures.
pub fn true_points_in_box(frame: &Frame, mask: &[bool], k: &Intrinsics, b: &FingertipBox) -> usize {
    let w = k.width.max(1) as usize;
    mask.iter()
        .zip(&frame.depth_mm)
        .enumerate()
        .filter(|&(i, (&m, &d))| {
            if !m || d == 0 {
                return false;
            }
            let z_m = f64::from(d) / 1000.0;
            let u_px = (i % w) as f64 + 0.5;
            let v_px = (i / w) as f64 + 0.5;
            let p_m = [(u_px - k.cx) / k.fx * z_m, (v_px - k.cy) / k.fy * z_m, z_m];
            (0..3).all(|a| b.min_m[a] <= p_m[a] && p_m[a] <= b.max_m[a])
        })
        .count()
}

/// Compares a scored trial with its file's ground truth.
pub fn compare(
    path: &Path,
    scored: &TrialResult,
    config: &ScoreConfig,
) -> Result<TrialAccuracy, AccuracyError> {
    let invalid = |problem: String| AccuracyError::Invalid {
        path: path.into(),
        problem,
    };
    if let Some(e) = &scored.row.error {
        return Err(invalid(format!("did not score: {e}")));
    }
    let truth = read_truth(path)?;
    let outcome = truth
        .outcome
        .as_ref()
        .ok_or_else(|| invalid("no /sim/outcome".into()))?;
    // The paper's indicator counts a frame while more than n of the object's points are in
    // the fingertip box (a falling object stays in it for a frame or two). Its truth: the
    // points of the true mask in the box, and the true rotation over those frames.
    let trial = Trial::open(path)?;
    let k = trial.calibration;
    let mut held_truth = std::collections::BTreeMap::new();
    trial.for_each_frame(&mut |frame| -> Result<(), AccuracyError> {
        if let Some(t) = truth.frames.iter().find(|t| t.index == frame.index) {
            let kept = true_points_in_box(&frame, &t.mask, &k, &config.fingertip_box);
            held_truth.insert(frame.index, kept > config.n_points);
        }
        Ok(())
    })?;
    let mut true_r_rot = 0.0;
    for (prev, now) in truth.frames.iter().zip(truth.frames.iter().skip(1)) {
        if held_truth.get(&now.index) == Some(&true) {
            true_r_rot += (now.theta_z_unwrapped_rad - prev.theta_z_unwrapped_rad) / TAU;
        }
    }
    let mut theta_errors_deg = Vec::new();
    for row in &scored.frames {
        let Some(t) = truth.frames.iter().find(|t| t.index == row.frame) else {
            continue;
        };
        if t.supported {
            // A held frame without an estimate counts as a half-turn error.
            let err = row
                .theta_z_unwrapped_rad
                .map_or(180.0, |e| (e - t.theta_z_unwrapped_rad).to_degrees().abs());
            theta_errors_deg.push(err);
        }
    }
    let r_rot = scored.row.r_rot_turns.unwrap_or(f64::NAN);
    Ok(TrialAccuracy {
        theta_errors_deg,
        r_rot_error_turns: (r_rot - true_r_rot).abs(),
        r_rot_turns: r_rot,
        true_r_rot_turns: true_r_rot,
        label_agrees: scored.row.success == Some(outcome.success),
        outcome: if outcome.success {
            Outcome::Success
        } else if outcome.dropped {
            Outcome::Drop
        } else {
            Outcome::Partial
        },
    })
}

/// The figures over many trials.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccuracySummary {
    /// Trials compared.
    pub trials: usize,
    /// Successes, drops and partial spins among them (truth).
    pub outcomes: (usize, usize, usize),
    /// Median theta_z error over held frames, degrees.
    pub theta_median_deg: f64,
    /// 95th percentile of it, degrees.
    pub theta_p95_deg: f64,
    /// Largest r_rot error, turns.
    pub r_rot_max_error_turns: f64,
    /// Trials whose r_rot error exceeds 0.05 turn.
    pub r_rot_over_005: usize,
    /// Share of trials whose success label agrees with the truth.
    pub label_agreement: f64,
}

/// Summarises trial comparisons.
pub fn summarise(trials: &[TrialAccuracy]) -> AccuracySummary {
    let mut errs: Vec<f64> = trials
        .iter()
        .flat_map(|t| t.theta_errors_deg.iter().copied())
        .collect();
    errs.sort_by(f64::total_cmp);
    let pick = |q: f64| {
        if errs.is_empty() {
            f64::NAN
        } else {
            errs[((errs.len() - 1) as f64 * q).round() as usize]
        }
    };
    let count = |o: Outcome| trials.iter().filter(|t| t.outcome == o).count();
    AccuracySummary {
        trials: trials.len(),
        outcomes: (
            count(Outcome::Success),
            count(Outcome::Drop),
            count(Outcome::Partial),
        ),
        theta_median_deg: pick(0.5),
        theta_p95_deg: pick(0.95),
        r_rot_max_error_turns: trials
            .iter()
            .map(|t| t.r_rot_error_turns)
            .fold(0.0, f64::max),
        r_rot_over_005: trials.iter().filter(|t| t.r_rot_error_turns > 0.05).count(),
        label_agreement: trials.iter().filter(|t| t.label_agrees).count() as f64
            / trials.len().max(1) as f64,
    }
}
