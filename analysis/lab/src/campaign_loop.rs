//! The learning loop on a rig: record each generation's plan, score it, tell CMA-ES, and
//! (optionally) run the confirmation trials; resumable at every step.

use std::path::{Path, PathBuf};

use softspin_analysis::optimize::campaign::{
    CampaignError, CampaignSettings, Scoring, generation_dir, init, load_plan, load_state,
    read_json, step,
};
use softspin_analysis::optimize::confirm::{self, Chosen};
use softspin_analysis::score::config::ScoreConfig;
use softspin_recorder::record_plan::RecordError;
use softspin_schemas::held_lock::{HeldLock, LockError, try_hold};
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

/// Where a loop's scored trials come from.
pub enum Trials<'r, 'f> {
    /// Recorded (any rig) and scored from the camera's frames.
    Recorded(&'r mut RecordPlan<'f>),
    /// Not recorded: the simulated rig's ground truth with this seed, scored by the camera's
    /// modelled reward ([`crate::seen_trials`], `--score seen`).
    Seen {
        /// The seed trials are drawn from, as `record_plan_sim`'s.
        seed: u64,
        /// The camera whose reward is modelled (a D435's depth frame sees the object at its
        /// own time).
        camera: Box<softspin_sim::view::SimCamera>,
    },
}

impl Trials<'_, '_> {
    /// The simulated rig with `seed` and the camera model named `camera` (empty: the ideal
    /// camera, as campaigns kept it before the D435 became the default), recorded or seen as
    /// `scoring` says, given to `f`.
    pub fn sim<T>(
        scoring: Scoring,
        seed: u64,
        camera: &str,
        f: impl FnOnce(&mut Trials<'_, '_>) -> T,
    ) -> Result<T, LoopError> {
        let model = softspin_sim::d435::CameraModel::from_flags(Some(camera_name(camera)), &[])?;
        let camera = softspin_sim::view::SimCamera {
            model,
            ..Default::default()
        };
        Ok(match scoring {
            Scoring::Camera => {
                let settings = softspin_sim::record::SimRecording {
                    seed,
                    camera,
                    ..Default::default()
                };
                let mut record = |plan: &Plan, out: &Path| {
                    softspin_sim::record::record_plan_sim_with(plan, out, &settings, |_, _| {})
                        .map(|_| ())
                        .map_err(LoopError::from)
                };
                f(&mut Trials::Recorded(&mut record))
            }
            Scoring::Seen => f(&mut Trials::Seen {
                seed,
                camera: Box::new(camera),
            }),
        })
    }
}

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
    /// No simulated camera by that name, or parameters out of range.
    #[error("the simulated camera: {0}")]
    Camera(#[from] softspin_sim::d435::CameraModelError),
    /// The run's scoring settings cannot be read or are not valid.
    #[error(transparent)]
    ScoreConfig(#[from] softspin_analysis::score::config::ConfigError),
    /// Other scoring settings for a run already begun with its own.
    #[error(
        "{dir}: this run was begun scoring with {kept}, and keeps it to the end; give --config \
         the same settings (or none), or start a new folder to score with {given}"
    )]
    ScoreConfigChanged {
        /// The run's folder.
        dir: PathBuf,
        /// The settings it keeps.
        kept: PathBuf,
        /// The file given.
        given: PathBuf,
    },
    /// The run's scoring settings cannot be kept in its folder.
    #[error("cannot write {path}: {source}")]
    ScoreConfigWrite {
        /// The copy in the run's folder.
        path: PathBuf,
        /// What the filesystem said.
        #[source]
        source: std::io::Error,
    },
    /// Recording failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// Recording on a real rig failed.
    #[error(transparent)]
    RigRecord(#[from] crate::rig_recorder::RigRecordError),
    /// Trials scored from the simulator's ground truth failed.
    #[error(transparent)]
    Seen(#[from] crate::seen_trials::SeenError),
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
    /// An evaluation whose trials did not all score; a table is not made of it.
    #[error("{}: {failed} of {trials} evaluation trials failed to score (the `error` column says why); fix the cause and run again: they are kept and scored again", path.display())]
    Unscored {
        /// The evaluation's scores table.
        path: PathBuf,
        /// Trials that failed to score.
        failed: usize,
        /// Trials evaluated.
        trials: usize,
    },
    /// Another run holds the folder.
    #[error("{} is in use by another softspin run, {holder} (it holds {}); wait for it to end, or use another folder", path.display(), lock.display())]
    Busy {
        /// The campaign or evaluation folder.
        path: PathBuf,
        /// Its lock file.
        lock: PathBuf,
        /// Who holds it (pid and command line, as it wrote them).
        holder: softspin_schemas::held_lock::Holder,
    },
    /// The folder or its lock file could not be made.
    #[error("cannot lock {}: {source}", path.display())]
    Lock {
        /// The lock file.
        path: PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// `--score seen` on a real rig.
    #[error("{}: --score seen needs the simulated rig (it reads the simulator's ground truth); score a real rig's trials from the camera", campaign.display())]
    SeenNeedsSim {
        /// Campaign folder.
        campaign: PathBuf,
    },
    /// The folder holds a campaign with other settings.
    #[error("{path} holds {found}, not {wanted}; use another folder")]
    Mismatch {
        /// Campaign folder.
        path: PathBuf,
        /// What it holds.
        found: String,
        /// What was asked for.
        wanted: String,
    },
}

/// The file in a campaign's or an evaluation's folder holding the scoring settings its trials
/// are scored with (`--config`, a `softspin calibrate` output say); without it, the defaults.
pub const SCORE_CONFIG_FILE: &str = "score.toml";

/// The scoring settings of the run in `dir`: its [`SCORE_CONFIG_FILE`], or the defaults.
pub fn score_config(dir: &Path) -> Result<ScoreConfig, LoopError> {
    let path = dir.join(SCORE_CONFIG_FILE);
    if !path.is_file() {
        return Ok(ScoreConfig::default());
    }
    Ok(ScoreConfig::load(&path)?)
}

/// Makes `given` the scoring settings of the run in `dir`: checked, then copied there before
/// its first trial (atomically). A run already begun keeps the settings it began with: the
/// same settings are accepted, others refused, naming both files.
pub fn keep_score_config(dir: &Path, given: &Path) -> Result<(), LoopError> {
    let config = ScoreConfig::load(given)?;
    let kept = dir.join(SCORE_CONFIG_FILE);
    let begun = ["state.json", "gen000", "trials", "scores.parquet"]
        .iter()
        .any(|f| dir.join(f).exists());
    if kept.is_file() || begun {
        if score_config(dir)? == config {
            return Ok(());
        }
        return Err(LoopError::ScoreConfigChanged {
            dir: dir.into(),
            kept: if kept.is_file() {
                kept
            } else {
                PathBuf::from("the default settings")
            },
            given: given.into(),
        });
    }
    std::fs::create_dir_all(dir).map_err(|source| LoopError::ScoreConfigWrite {
        path: kept.clone(),
        source,
    })?;
    let text = std::fs::read(given).map_err(|source| LoopError::ScoreConfigWrite {
        path: kept.clone(),
        source,
    })?;
    softspin_schemas::atomic_file::write_atomically(&kept, &text)
        .map_err(|source| LoopError::ScoreConfigWrite { path: kept, source })
}

/// Holds `dir/.lock` (an advisory lock, released when the file is dropped or the process
/// ends): two runs on one folder at once would record the same trials over each other.
pub fn lock_folder(dir: &Path) -> Result<HeldLock, LoopError> {
    let lock = dir.join(".lock");
    std::fs::create_dir_all(dir).map_err(|source| LoopError::Lock {
        path: lock.clone(),
        source,
    })?;
    try_hold(&lock, &dir.display().to_string()).map_err(|e| match e {
        LockError::Held { holder, .. } => LoopError::Busy {
            path: dir.into(),
            lock: lock.clone(),
            holder,
        },
        LockError::Io { source, .. } => LoopError::Lock {
            path: lock.clone(),
            source,
        },
    })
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
/// campaign's cache and writes `scores.parquet` and `frames.parquet` beside it; or, for
/// [`Trials::Seen`], scores it from the ground truth and writes the same tables.
fn record_and_score(
    dir: &Path,
    plan: &Plan,
    gen_dir: &Path,
    generation: u64,
    trials_from: &mut Trials<'_, '_>,
    jobs: usize,
) -> Result<
    (
        Vec<PathBuf>,
        Vec<softspin_analysis::score::tables::TrialRow>,
    ),
    LoopError,
> {
    let score_err = |e: ScoreStepError| LoopError::Score {
        generation,
        source: e,
    };
    let (trials, rows, per) = match trials_from {
        Trials::Seen { seed, camera } => {
            let seen = crate::seen_trials::score_plan(plan, *seed, camera, jobs)?;
            let rows: Vec<_> = seen.iter().map(|t| t.row.clone()).collect();
            let per: Vec<_> = seen
                .into_iter()
                .map(|t| (t.row.trial_id, t.frames))
                .collect();
            (Vec::new(), rows, per)
        }
        Trials::Recorded(record) => {
            let config = score_config(dir)?;
            let trials_dir = gen_dir.join("trials");
            record(plan, &trials_dir)?;
            let trials: Vec<PathBuf> = plan
                .candidates
                .iter()
                .map(|c| trial_path(&trials_dir, &c.id))
                .collect();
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
            let per: Vec<_> = results
                .iter()
                .map(|r| (r.row.trial_id.clone(), r.frames.clone()))
                .collect();
            (trials, rows, per)
        }
    };
    let mut df =
        softspin_analysis::score::tables::trials_frame(&rows).map_err(|e| score_err(e.into()))?;
    softspin_analysis::score::tables::write_table(&mut df, &gen_dir.join("scores.parquet"))
        .map_err(|e| score_err(e.into()))?;
    let mut df =
        softspin_analysis::score::tables::frames_frame(&per).map_err(|e| score_err(e.into()))?;
    softspin_analysis::score::tables::write_table(&mut df, &gen_dir.join("frames.parquet"))
        .map_err(|e| score_err(e.into()))?;
    Ok((trials, rows))
}

/// [`run`] on the simulated rig, every trial seeded from `record_seed` and its candidate;
/// recorded and scored from the camera, or seen from the ground truth, as the settings'
/// `scoring` says.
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
    Trials::sim(settings.scoring, record_seed, &settings.camera, |trials| {
        run(
            dir,
            settings,
            generations,
            trials,
            jobs,
            keep,
            confirm,
            on_generation,
        )
    })?
}

/// Runs the learning loop until `generations` generations are told: record each
/// generation's plan with `trials`, score it, step. With `confirm`, one more population's
/// worth of trials then re-tries the most promising actions and `chosen.json` names the one
/// to use (`softspin_analysis::optimize::confirm`). Everything on disk is reused, so a killed
/// run started again ends with the same state as an uninterrupted one. Returns the chosen
/// action when confirming.
#[allow(clippy::too_many_arguments)] // each is one of the loop's plain settings
pub fn run(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
    trials_from: &mut Trials<'_, '_>,
    jobs: usize,
    keep: KeepTrials,
    confirm: bool,
    on_generation: &mut dyn FnMut(&GenerationSummary),
) -> Result<Option<Chosen>, LoopError> {
    if settings.scoring == Scoring::Seen && matches!(trials_from, Trials::Recorded(_)) {
        return Err(LoopError::SeenNeedsSim {
            campaign: dir.into(),
        });
    }
    let _lock = lock_folder(dir)?;
    let settings = if dir.join("state.json").exists() {
        let found: CampaignSettings = read_json(&dir.join("campaign.json"))?;
        if found.object != settings.object
            || found.space != settings.space
            || found.popsize != settings.popsize
            || found.sigma0.to_bits() != settings.sigma0.to_bits()
            || found.grasp_step.to_bits() != settings.grasp_step.to_bits()
            || found.servo_step.to_bits() != settings.servo_step.to_bits()
            || found.servo_step_by_id.map(f64::to_bits)
                != settings.servo_step_by_id.map(f64::to_bits)
            || found.narrow_at_first_success.to_bits() != settings.narrow_at_first_success.to_bits()
            || found.restart_after != settings.restart_after
            || found.restart_steps() != settings.restart_steps()
            || found.confirmation != settings.confirmation
            || found.scoring != settings.scoring
            || camera_name(&found.camera) != camera_name(&settings.camera)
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
        let (trials, rows) = record_and_score(dir, &plan, &gen_dir, g, trials_from, jobs)?;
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
            record_and_score(dir, &next.plan, &next.dir, generations, trials_from, jobs)?;
        let all_rewards: Vec<Option<f64>> = rows.iter().map(|r| r.reward).collect();
        prune_trials(&trials, &all_rewards, keep);
        on_generation(&GenerationSummary {
            round: next.round,
            ..summary(generations, &rows, load_state(dir)?.sigma())
        });
    }
    Ok(Some(confirm::write_chosen(dir, &settings, generations)?))
}

/// The simulated camera model of the campaign in `dir`, when it has begun (`ideal` for one
/// begun before camera models existed).
pub fn kept_camera(dir: &Path) -> Option<String> {
    if !dir.join("state.json").exists() {
        return None;
    }
    let found: CampaignSettings = read_json(&dir.join("campaign.json")).ok()?;
    Some(camera_name(&found.camera).to_string())
}

/// The camera a campaign or evaluation records with: `asked` (`--camera`), else `kept` (the
/// one its campaign or table began with), else the simulated rig's default
/// ([`softspin_sim::d435::DEFAULT_SIM_CAMERA`]). The ideal camera is kept
/// as an empty name, as campaigns written before camera models existed have it.
pub fn camera_setting(asked: Option<&str>, kept: Option<&str>) -> String {
    match asked
        .or(kept)
        .unwrap_or(softspin_sim::d435::DEFAULT_SIM_CAMERA)
    {
        "ideal" => String::new(),
        name => name.to_string(),
    }
}

/// A campaign's camera model by its name: empty (campaigns written before camera models
/// existed) is the ideal camera.
fn camera_name(camera: &str) -> &str {
    if camera.is_empty() { "ideal" } else { camera }
}

fn describe(s: &CampaignSettings) -> String {
    format!(
        "a campaign for {} in the {:?} space (population {}, sigma0 {}, grasp step {}, servo step {} (by servo id {:?}), narrowed by {} at the first success, {}, {:?} confirmation, {}, the {} camera, seed {})",
        s.object,
        s.space,
        s.popsize,
        s.sigma0,
        s.grasp_step,
        s.servo_step,
        s.servo_step_by_id,
        s.narrow_at_first_success,
        match s.restart_after.as_slice() {
            [] => "no restart".to_string(),
            after => format!(
                "restarted after {} generations without a success (grasp step {}, servo step {})",
                after
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(" and "),
                s.restart_grasp_step.unwrap_or(s.grasp_step),
                s.restart_servo_step.unwrap_or(s.servo_step)
            ),
        },
        s.confirmation,
        match s.scoring {
            Scoring::Camera => "scored from the camera",
            Scoring::Seen => "scored from the ground truth (--score seen)",
        },
        camera_name(&s.camera),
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
