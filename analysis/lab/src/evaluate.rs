//! Evaluating an action: N trials recorded on the simulated rig, scored, and counted as
//! successes by the analysis label and (simulated rig only) by the ground truth, each with a
//! 95 % Wilson score interval.

use std::path::{Path, PathBuf};

use softspin_analysis::truth::sim_truth::read_outcome;
use softspin_schemas::action::{Action, SearchSpace};
use softspin_schemas::plan::trial_path;
use softspin_schemas::plan::{Candidate, Plan};
pub use softspin_schemas::stats::wilson_interval;
use softspin_sim::record_plan_sim;

use crate::campaign_loop::LoopError;
use softspin_analysis::score::batch::score_all;
use softspin_analysis::score::config::ScoreConfig;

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

/// The simulator's verdict on a trial, read through the index (`/sim/outcome` only); a trial
/// whose truth cannot be read counts as no success, and is already a failed row in the scores.
fn truth_success(path: &Path) -> Option<bool> {
    read_outcome(path).ok().flatten().map(|o| o.success)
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
    keep: crate::campaign_loop::KeepTrials,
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
        &softspin_analysis::score::batch::default_segmenters(jobs),
        jobs,
        &|_| {},
    )
    .map_err(|e| LoopError::Score {
        generation: 0,
        source: e.into(),
    })?;
    let truth_successes = paths
        .iter()
        .filter(|p| truth_success(p) == Some(true))
        .count();
    let rewards: Vec<Option<f64>> = results.iter().map(|r| r.row.reward).collect();
    crate::campaign_loop::prune_trials(&paths, &rewards, keep);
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
