//! Evaluating an action: N trials recorded on the simulated rig, scored, and counted as
//! successes by the analysis label and (simulated rig only) by the ground truth, each with a
//! 95 % Wilson score interval.

use std::path::{Path, PathBuf};

use prost::Message;
use softspin_recorder::action::{Action, SearchSpace};
use softspin_recorder::plan::{Candidate, Plan};
use softspin_recorder::record_plan::{record_plan_sim, trial_path};
use softspin_schemas::softspin::sim::TrialOutcome;
use softspin_schemas::topics;

use crate::campaign::LoopError;
use crate::config::ScoreConfig;
use crate::score::score_all;

/// The 95 % Wilson score interval of `k` successes in `n` trials.
pub fn wilson_interval(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054f64;
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let denom = 1.0 + z * z / nf;
    let centre = (p + z * z / (2.0 * nf)) / denom;
    let half = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// An evaluation's counts.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Trials run.
    pub trials: usize,
    /// Successes by the analysis label.
    pub label_successes: usize,
    /// Successes by the simulator's ground truth.
    pub truth_successes: usize,
    /// Trials that failed to score.
    pub failed: usize,
}

fn truth_success(path: &Path) -> Option<bool> {
    let bytes = std::fs::read(path).ok()?;
    let stream = mcap::MessageStream::new(&bytes).ok()?;
    stream
        .flatten()
        .filter(|m| m.channel.topic == topics::SIM_OUTCOME.name)
        .filter_map(|m| TrialOutcome::decode(&*m.data).ok())
        .map(|o| o.success)
        .last()
}

/// Records `trials` trials of `action` on `object` into `dir` (reusing those already there)
/// and counts successes.
#[allow(clippy::too_many_arguments)] // each is one of the evaluation's plain settings
pub fn evaluate_sim(
    dir: &Path,
    name: &str,
    object: &str,
    action: &Action,
    trials: usize,
    seed: u64,
    jobs: usize,
    keep: crate::campaign::KeepTrials,
) -> Result<Evaluation, LoopError> {
    let plan = Plan {
        campaign: name.into(),
        generation: 0,
        object: object.into(),
        space: SearchSpace::Full,
        candidates: (0..trials)
            .map(|i| Candidate {
                id: format!("e{i:03}"),
                action: *action,
            })
            .collect(),
    };
    let trials_dir = dir.join("trials");
    record_plan_sim(&plan, &trials_dir, seed, |_, _| {})?;
    let paths: Vec<PathBuf> = plan
        .candidates
        .iter()
        .map(|c| trial_path(&trials_dir, &c.id))
        .collect();
    let results = score_all(
        &paths,
        &ScoreConfig::default(),
        Some(&dir.join("cache")),
        &crate::score::default_segmenters(jobs),
        jobs,
        &|_| {},
    )
    .map_err(|e| LoopError::Score {
        generation: 0,
        message: e.to_string(),
    })?;
    let truth_successes = paths
        .iter()
        .filter(|p| truth_success(p) == Some(true))
        .count();
    let rewards: Vec<Option<f64>> = results.iter().map(|r| r.row.reward).collect();
    crate::campaign::prune_trials(&paths, &rewards, keep);
    Ok(Evaluation {
        trials,
        label_successes: results
            .iter()
            .filter(|r| r.row.success == Some(true))
            .count(),
        truth_successes,
        failed: results.iter().filter(|r| r.row.error.is_some()).count(),
    })
}

#[cfg(test)]
mod tests {
    use super::wilson_interval;

    #[test]
    fn wilson_matches_known_values() {
        let (lo, hi) = wilson_interval(9, 10);
        assert!(
            (lo - 0.5958).abs() < 1e-3 && (hi - 0.9821).abs() < 1e-3,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson_interval(0, 10);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 1e-3, "{lo} {hi}");
    }
}
