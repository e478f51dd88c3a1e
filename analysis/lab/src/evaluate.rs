//! Evaluating an action: N trials recorded on the simulated rig, scored, and counted as
//! successes by the analysis label and (simulated rig only) by the ground truth, each with a
//! 95 % Wilson score interval.

use std::path::{Path, PathBuf};

use softspin_analysis::optimize::campaign::Scoring;
use softspin_analysis::truth::sim_truth::read_outcome;
use softspin_schemas::action::{Action, SearchSpace};
use softspin_schemas::plan::trial_path;
use softspin_schemas::plan::{Candidate, Plan};
pub use softspin_schemas::stats::wilson_interval;

use crate::campaign_loop::{LoopError, Trials};
use softspin_analysis::score::batch::score_all;

/// An evaluation's counts.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Evaluation {
    /// Trials run.
    pub trials: usize,
    /// Successes by the analysis label.
    pub label_successes: usize,
    /// Successes by the simulator's ground truth.
    pub truth_successes: usize,
    /// Trials with ground truth (0 on a real rig).
    pub truth_trials: usize,
    /// Successes by the operator's answer, and trials the operator answered for (both 0
    /// without `--confirm-by-operator`).
    pub operator_successes: usize,
    /// Trials the operator answered for.
    pub operator_trials: usize,
    /// Trials that failed to score.
    pub failed: usize,
}

/// The file in a trials folder where `softspin-record run --ask-success` keeps the operator's
/// answers: `{"CANDIDATE": true|false, ...}`.
pub const OPERATOR_LABELS: &str = "operator_labels.json";

/// The operator's answers in `trials_dir`, by candidate id (empty when none were asked).
pub fn read_operator_labels(
    trials_dir: &Path,
) -> Result<std::collections::BTreeMap<String, bool>, LoopError> {
    let path = trials_dir.join(OPERATOR_LABELS);
    match std::fs::read_to_string(&path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Default::default()),
        Err(source) => Err(LoopError::OperatorLabels {
            path,
            problem: source.to_string(),
        }),
        Ok(text) => serde_json::from_str(&text).map_err(|e| LoopError::OperatorLabels {
            path,
            problem: format!("not a map of candidate ids to true/false: {e}"),
        }),
    }
}

/// The simulator's verdict on a trial, read through the index (`/sim/outcome` only); a trial
/// whose truth cannot be read counts as no success, and is already a failed row in the scores.
fn truth_success(path: &Path) -> Option<bool> {
    read_outcome(path).ok().flatten().map(|o| o.success)
}

/// Records `trials` trials of `action` on `object` into `dir` on the simulated rig with the
/// camera model named `camera` (empty: the ideal one), reusing those already there, and
/// counts successes; with [`Scoring::Seen`], scores them from the
/// ground truth instead and records nothing.
#[allow(clippy::too_many_arguments)] // each is one of the evaluation's plain settings
pub fn evaluate_sim(
    dir: &Path,
    name: &str,
    object: &str,
    action: &Action,
    trials: usize,
    seed: u64,
    scoring: Scoring,
    camera: &str,
    jobs: usize,
    keep: crate::campaign_loop::KeepTrials,
) -> Result<Evaluation, LoopError> {
    Trials::sim(scoring, seed, camera, |from| {
        evaluate(dir, name, object, action, trials, from, jobs, keep)
    })?
}

/// Records `trials` trials of `action` on `object` into `dir/trials` with `from` (any rig;
/// trials already there are reused; or seen from the ground truth), scores them into `dir/scores.parquet` (with the
/// operator's answers as `operator_success` when `softspin-record --ask-success` kept any),
/// and counts successes by the label, the ground truth (simulated trials) and the operator.
#[allow(clippy::too_many_arguments)] // each is one of the evaluation's plain settings
pub fn evaluate(
    dir: &Path,
    name: &str,
    object: &str,
    action: &Action,
    trials: usize,
    from: &mut Trials<'_, '_>,
    jobs: usize,
    keep: crate::campaign_loop::KeepTrials,
) -> Result<Evaluation, LoopError> {
    let scoring = match from {
        Trials::Recorded(_) => Scoring::Camera,
        Trials::Seen { .. } => Scoring::Seen,
    };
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
    // A finished evaluation of the same plan is reused: its trials may be gone (--keep-trials),
    // and recording them again only to count what `evaluation.json` already says costs minutes.
    let _lock = crate::campaign_loop::lock_folder(dir)?;
    let done_path = dir.join("evaluation.json");
    let done = std::fs::read_to_string(&done_path)
        .ok()
        .and_then(|t| serde_json::from_str::<Finished>(&t).ok());
    if let Some(done) = &done {
        // Camera-scored and seen scores are not to be mixed, nor one replaced by the other.
        if done.scoring != scoring {
            return Err(LoopError::Mismatch {
                path: dir.into(),
                found: describe_scoring(done.scoring),
                wanted: describe_scoring(scoring),
            });
        }
        if done.plan == plan && dir.join("scores.parquet").is_file() {
            return Ok(done.evaluation.clone());
        }
    }
    if let Trials::Seen { seed, camera } = from {
        return evaluate_seen(dir, plan, *seed, camera, jobs);
    }
    let Trials::Recorded(record) = from else {
        unreachable!("seen evaluations returned above")
    };
    let trials_dir = dir.join("trials");
    record(&plan, &trials_dir)?;
    let paths: Vec<PathBuf> = plan
        .candidates
        .iter()
        .map(|c| trial_path(&trials_dir, &c.id))
        .collect();
    let results = score_all(
        &paths,
        &crate::campaign_loop::score_config(dir)?,
        Some(&dir.join("cache")),
        &softspin_analysis::score::batch::default_segmenters(jobs),
        jobs,
        &|_| {},
    )
    .map_err(|e| LoopError::Score {
        generation: 0,
        source: e.into(),
    })?;
    let truths: Vec<Option<bool>> = paths.iter().map(|p| truth_success(p)).collect();
    let labels = read_operator_labels(&trials_dir)?;
    let operator: Vec<Option<bool>> = plan
        .candidates
        .iter()
        .map(|c| labels.get(&c.id).copied())
        .collect();
    let rows: Vec<_> = results.iter().map(|r| r.row.clone()).collect();
    let score_err = |e: crate::campaign_loop::ScoreStepError| LoopError::Score {
        generation: 0,
        source: e,
    };
    let mut df =
        softspin_analysis::score::tables::trials_frame(&rows).map_err(|e| score_err(e.into()))?;
    if operator.iter().any(Option::is_some) {
        df.with_column(polars::prelude::Column::new(
            softspin_schemas::scores::OPERATOR_SUCCESS.into(),
            operator.clone(),
        ))
        .map_err(|e| score_err(e.into()))?;
    }
    softspin_analysis::score::tables::write_table(&mut df, &dir.join("scores.parquet"))
        .map_err(|e| score_err(e.into()))?;
    let rewards: Vec<Option<f64>> = results.iter().map(|r| r.row.reward).collect();
    let evaluation = Evaluation {
        trials,
        label_successes: results
            .iter()
            .filter(|r| r.row.success == Some(true))
            .count(),
        truth_successes: truths.iter().filter(|t| **t == Some(true)).count(),
        truth_trials: truths.iter().filter(|t| t.is_some()).count(),
        operator_successes: operator.iter().filter(|o| **o == Some(true)).count(),
        operator_trials: operator.iter().filter(|o| o.is_some()).count(),
        failed: results.iter().filter(|r| r.row.error.is_some()).count(),
    };
    // An evaluation with trials that failed to score is not finished: it is not reused as one
    // (its counts would stand in a table as if every trial had run) and its trials stay for
    // the next run to score again once the cause is fixed.
    if evaluation.failed > 0 {
        return Ok(evaluation);
    }
    // Written before the trials are pruned, so a killed run never needs them again.
    let finished = Finished {
        plan,
        scoring,
        evaluation,
    };
    if let Ok(text) = serde_json::to_string_pretty(&finished) {
        // Without it the next run records the evaluation again; nothing is lost.
        let _ = softspin_schemas::atomic_file::write_atomically(&done_path, text.as_bytes());
    }
    crate::campaign_loop::prune_trials(&paths, &rewards, keep);
    Ok(finished.evaluation)
}

/// [`evaluate`] from the ground truth: the seen rows into `dir/scores.parquet`, the
/// simulator's success as both the label and the truth.
fn evaluate_seen(
    dir: &Path,
    plan: Plan,
    seed: u64,
    camera: &softspin_sim::view::SimCamera,
    jobs: usize,
) -> Result<Evaluation, LoopError> {
    std::fs::create_dir_all(dir).map_err(|source| crate::seen_trials::SeenError::Folder {
        path: dir.into(),
        source,
    })?;
    let seen = crate::seen_trials::score_plan(&plan, seed, camera, jobs)?;
    let rows: Vec<_> = seen.into_iter().map(|t| t.row).collect();
    let score_err = |e: crate::campaign_loop::ScoreStepError| LoopError::Score {
        generation: 0,
        source: e,
    };
    let mut df =
        softspin_analysis::score::tables::trials_frame(&rows).map_err(|e| score_err(e.into()))?;
    softspin_analysis::score::tables::write_table(&mut df, &dir.join("scores.parquet"))
        .map_err(|e| score_err(e.into()))?;
    let successes = rows.iter().filter(|r| r.success == Some(true)).count();
    let evaluation = Evaluation {
        trials: rows.len(),
        label_successes: successes,
        truth_successes: successes,
        truth_trials: rows.len(),
        operator_successes: 0,
        operator_trials: 0,
        failed: 0,
    };
    let finished = Finished {
        plan,
        scoring: Scoring::Seen,
        evaluation,
    };
    if let Ok(text) = serde_json::to_string_pretty(&finished) {
        // Without it the next run scores the evaluation again; nothing is lost.
        let _ = softspin_schemas::atomic_file::write_atomically(
            &dir.join("evaluation.json"),
            text.as_bytes(),
        );
    }
    Ok(finished.evaluation)
}

fn describe_scoring(scoring: Scoring) -> String {
    match scoring {
        Scoring::Camera => "an evaluation scored from the camera".into(),
        Scoring::Seen => "an evaluation scored from the ground truth (--score seen)".into(),
    }
}

/// `DIR/evaluation.json`: a finished evaluation's plan and counts.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Finished {
    plan: Plan,
    /// Evaluations written before it existed were scored from the camera.
    #[serde(default)]
    scoring: Scoring,
    evaluation: Evaluation,
}
