//! The learning loop on a rig: record each generation's plan, score it, tell CMA-ES, and
//! (optionally) run the confirmation trials; resumable at every step.

use std::path::{Path, PathBuf};

use softspin_analysis::optimize::campaign::{
    CampaignError, CampaignSettings, generation_dir, init, load_plan, load_state, read_json, step,
};
use softspin_analysis::optimize::confirm::{self, Chosen};
use softspin_recorder::record_plan::RecordError;
use softspin_schemas::plan::{Plan, trial_path};

/// What failed while scoring a generation.
#[derive(Debug, thiserror::Error)]
pub enum ScoreStepError {
    /// The scoring threads could not start.
    #[error("cannot start the scoring threads: {0}")]
    Threads(#[from] rayon::ThreadPoolBuildError),
    /// A table could not be built.
    #[error("cannot build a table: {0}")]
    Frame(#[from] polars::prelude::PolarsError),
    /// A table could not be written.
    #[error(transparent)]
    Table(#[from] softspin_analysis::score::tables::TableError),
}

/// Records a plan's trials into a folder (reusing finished ones): the simulated rig with a
/// seed, or a real rig ([`crate::rig_recorder`]). The loop does not know which.
pub type RecordPlan<'a> = dyn FnMut(&Plan, &Path) -> Result<(), LoopError> + 'a;

/// One generation's summary, for progress output.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerationSummary {
    /// Generation index.
    pub generation: u64,
    /// Best reward in the generation.
    pub best_reward: f64,
    /// Mean reward.
    pub mean_reward: f64,
    /// Trials labelled successful.
    pub successes: usize,
    /// Trials.
    pub trials: usize,
    /// Step size after the update.
    pub sigma: f64,
    /// The confirmation round (1-based) these trials were, or 0 for a CMA-ES generation.
    pub round: usize,
}

/// Why the learning loop stopped.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// The campaign refused.
    #[error(transparent)]
    Campaign(#[from] CampaignError),
    /// Recording failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// Recording on a real rig failed.
    #[error(transparent)]
    RigRecord(#[from] crate::rig_recorder::RigRecordError),
    /// Scoring or its tables failed.
    #[error("scoring generation {generation}: {source}")]
    Score {
        /// Generation.
        generation: u64,
        /// What failed.
        #[source]
        source: ScoreStepError,
    },
    /// The operator's answers could not be read.
    #[error("operator labels {}: {problem}", path.display())]
    OperatorLabels {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A confirming campaign ended without a chosen action.
    #[error("{}: the campaign confirmed no action (no chosen.json)", campaign.display())]
    NoChoice {
        /// Campaign folder.
        campaign: PathBuf,
    },
    /// The folder holds a campaign with other settings.
    #[error("{path} holds a campaign for {found}, not {wanted}; use another folder")]
    Mismatch {
        /// Campaign folder.
        path: PathBuf,
        /// What it holds.
        found: String,
        /// What was asked for.
        wanted: String,
    },
}

/// Which trial files a loop keeps once they are scored (the tables keep every score). A
/// simulated trial is about 85 MB, so a Table I run keeps only what people look at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum KeepTrials {
    /// Every trial.
    #[default]
    All,
    /// The best-rewarded trial of each generation (or evaluation).
    Best,
    /// None.
    None,
}

/// Deletes the scored trial files that `keep` does not keep. A file that cannot be deleted
/// only costs disk space.
pub fn prune_trials(trials: &[PathBuf], rewards: &[Option<f64>], keep: KeepTrials) {
    let best = rewards
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.map(|r| (i, r)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i);
    for (i, t) in trials.iter().enumerate() {
        let drop = match keep {
            KeepTrials::All => false,
            KeepTrials::Best => Some(i) != best,
            KeepTrials::None => true,
        };
        if drop {
            // A file that cannot be deleted only costs disk space; its score is in the table.
            let _ = std::fs::remove_file(t);
        }
    }
}

/// Records a plan into `gen_dir/trials` (reusing finished trials), scores it with the
/// campaign's cache and writes `scores.parquet` and `frames.parquet` beside it.
fn record_and_score(
    dir: &Path,
    plan: &Plan,
    gen_dir: &Path,
    generation: u64,
    record: &mut RecordPlan<'_>,
    jobs: usize,
) -> Result<
    (
        Vec<PathBuf>,
        Vec<softspin_analysis::score::tables::TrialRow>,
    ),
    LoopError,
> {
    let config = softspin_analysis::score::config::ScoreConfig::default();
    let trials_dir = gen_dir.join("trials");
    record(plan, &trials_dir)?;
    let trials: Vec<PathBuf> = plan
        .candidates
        .iter()
        .map(|c| trial_path(&trials_dir, &c.id))
        .collect();
    let score_err = |e: ScoreStepError| LoopError::Score {
        generation,
        source: e,
    };
    let results = softspin_analysis::score::batch::score_all(
        &trials,
        &config,
        Some(&dir.join("cache")),
        &softspin_analysis::score::batch::default_segmenters(jobs),
        jobs,
        &|_| {},
    )
    .map_err(|e| score_err(e.into()))?;
    let rows: Vec<_> = results.iter().map(|r| r.row.clone()).collect();
    let mut df =
        softspin_analysis::score::tables::trials_frame(&rows).map_err(|e| score_err(e.into()))?;
    softspin_analysis::score::tables::write_table(&mut df, &gen_dir.join("scores.parquet"))
        .map_err(|e| score_err(e.into()))?;
    let per: Vec<_> = results
        .iter()
        .map(|r| (r.row.trial_id.clone(), r.frames.clone()))
        .collect();
    let mut df =
        softspin_analysis::score::tables::frames_frame(&per).map_err(|e| score_err(e.into()))?;
    softspin_analysis::score::tables::write_table(&mut df, &gen_dir.join("frames.parquet"))
        .map_err(|e| score_err(e.into()))?;
    Ok((trials, rows))
}

/// [`run`] on the simulated rig, every trial seeded from `record_seed` and its candidate.
#[allow(clippy::too_many_arguments)] // each is one of the loop's plain settings
pub fn run_sim(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
    record_seed: u64,
    jobs: usize,
    keep: KeepTrials,
    confirm: bool,
    on_generation: &mut dyn FnMut(&GenerationSummary),
) -> Result<Option<Chosen>, LoopError> {
    let mut record = |plan: &Plan, out: &Path| {
        softspin_sim::record_plan_sim(plan, out, record_seed, |_, _| {})
            .map(|_| ())
            .map_err(LoopError::from)
    };
    run(
        dir,
        settings,
        generations,
        &mut record,
        jobs,
        keep,
        confirm,
        on_generation,
    )
}

/// Runs the learning loop until `generations` generations are told: record each
/// generation's plan with `record`, score it, step. With `confirm`, one more population's
/// worth of trials then re-tries the most promising actions and `chosen.json` names the one
/// to use (`softspin_analysis::optimize::confirm`). Everything on disk is reused, so a killed
/// run started again ends with the same state as an uninterrupted one. Returns the chosen
/// action when confirming.
#[allow(clippy::too_many_arguments)] // each is one of the loop's plain settings
pub fn run(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
    record: &mut RecordPlan<'_>,
    jobs: usize,
    keep: KeepTrials,
    confirm: bool,
    on_generation: &mut dyn FnMut(&GenerationSummary),
) -> Result<Option<Chosen>, LoopError> {
    let settings = if dir.join("state.json").exists() {
        let found: CampaignSettings = read_json(&dir.join("campaign.json"))?;
        if found.object != settings.object
            || found.space != settings.space
            || found.popsize != settings.popsize
            || found.sigma0.to_bits() != settings.sigma0.to_bits()
            || found.grasp_step.to_bits() != settings.grasp_step.to_bits()
            || found.servo_step.to_bits() != settings.servo_step.to_bits()
            || found.narrow_at_first_success.to_bits() != settings.narrow_at_first_success.to_bits()
            || found.restart_after != settings.restart_after
            || found.confirmation != settings.confirmation
            || found.seed != settings.seed
        {
            return Err(LoopError::Mismatch {
                path: dir.into(),
                found: describe(&found),
                wanted: describe(settings),
            });
        }
        found
    } else {
        init(dir, settings)?;
        settings.clone()
    };
    loop {
        let g = load_state(dir)?.generation();
        if g >= generations {
            break;
        }
        let gen_dir = generation_dir(dir, g);
        let plan_path = gen_dir.join("plan.json");
        let plan = load_plan(&plan_path)?;
        let (trials, rows) = record_and_score(dir, &plan, &gen_dir, g, record, jobs)?;
        step(dir, None)?;
        // After the step, so a killed run never needs these trials again.
        let all_rewards: Vec<Option<f64>> = rows.iter().map(|r| r.reward).collect();
        prune_trials(&trials, &all_rewards, keep);
        on_generation(&summary(g, &rows, load_state(dir)?.sigma()));
    }
    if !confirm {
        return Ok(None);
    }
    if let Ok(chosen) = confirm::read_chosen(dir) {
        return Ok(Some(chosen));
    }
    // Round by round (one for the fixed confirmation); a scored round is never recorded again.
    while let Some(next) = confirm::next_round(dir, &settings, generations)? {
        let (trials, rows) =
            record_and_score(dir, &next.plan, &next.dir, generations, record, jobs)?;
        let all_rewards: Vec<Option<f64>> = rows.iter().map(|r| r.reward).collect();
        prune_trials(&trials, &all_rewards, keep);
        on_generation(&GenerationSummary {
            round: next.round,
            ..summary(generations, &rows, load_state(dir)?.sigma())
        });
    }
    Ok(Some(confirm::write_chosen(dir, &settings, generations)?))
}

fn describe(s: &CampaignSettings) -> String {
    format!(
        "{} in the {:?} space (population {}, sigma0 {}, grasp step {}, servo step {}, narrowed by {} at the first success, {}, {:?} confirmation, seed {})",
        s.object,
        s.space,
        s.popsize,
        s.sigma0,
        s.grasp_step,
        s.servo_step,
        s.narrow_at_first_success,
        match s.restart_after {
            0 => "no restart".to_string(),
            n => format!("restarted after {n} generations without a success"),
        },
        s.confirmation,
        s.seed
    )
}

fn summary(
    generation: u64,
    rows: &[softspin_analysis::score::tables::TrialRow],
    sigma: f64,
) -> GenerationSummary {
    let rewards: Vec<f64> = rows.iter().filter_map(|r| r.reward).collect();
    GenerationSummary {
        generation,
        best_reward: rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        mean_reward: rewards.iter().sum::<f64>() / rewards.len().max(1) as f64,
        successes: rows.iter().filter(|r| r.success == Some(true)).count(),
        trials: rows.len(),
        sigma,
        round: 0,
    }
}
