//! Accuracy of the whole scoring pipeline against the simulated rig's ground truth: theta_z
//! error over the frames where the object is really held, the r_rot error per trial, and
//! agreement of the success label. Used by the tests and `softspin-bench accuracy`.

use std::f64::consts::TAU;
use std::path::Path;

use crate::cloud::segmented_cloud;
use crate::config::ScoreConfig;
use crate::score::TrialResult;
use crate::segmented::SegmentedFrame;
use crate::sim_truth::read_truth;
use crate::trial_reader::Trial;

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

/// Compares a scored trial with its file's ground truth.
pub fn compare(
    path: &Path,
    scored: &TrialResult,
    config: &ScoreConfig,
) -> Result<TrialAccuracy, String> {
    if let Some(e) = &scored.row.error {
        return Err(e.clone());
    }
    let truth = read_truth(path).map_err(|e| e.to_string())?;
    let outcome = truth
        .outcome
        .as_ref()
        .ok_or_else(|| format!("{}: no /sim/outcome", path.display()))?;
    // The paper's indicator counts a frame while more than n of the object's points are in
    // the fingertip box (a falling object stays in it for a frame or two). Its truth: the
    // points of the true mask in the box, and the true rotation over those frames.
    let trial = Trial::open(path).map_err(|e| e.to_string())?;
    let k = trial.calibration;
    let mut held_truth = std::collections::BTreeMap::new();
    trial.for_each_frame(&mut |frame| -> Result<(), String> {
        if let Some(t) = truth.frames.iter().find(|t| t.index == frame.index) {
            let seg = SegmentedFrame::new(&frame, &t.mask);
            let kept = segmented_cloud(&seg, &k, &config.fingertip_box)
                .kept_m
                .len();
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
