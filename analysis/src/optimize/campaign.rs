//! A learning campaign on disk: its settings, the CMA-ES state, one folder per generation
//! (plan, trials, scores) and the best action so far. `init` writes generation 0's plan;
//! `step` tells a generation's scores and writes the next plan. Every file is written
//! atomically and the state last, so a killed step is simply run again.
//!
//! ```text
//! CAMPAIGN/campaign.json        object, space, population, step size, scoring, seed
//! CAMPAIGN/state.json           CMA-ES state (random generator included)
//! CAMPAIGN/best.json            best action so far and its reward
//! CAMPAIGN/narrowed.json        the generation that narrowed the step (--narrow-at-first-success)
//! CAMPAIGN/restarted.json       the generations after which the search restarted (--restart-after)
//! CAMPAIGN/gen000/plan.json     the generation's candidates (softspin-record run --plan)
//! CAMPAIGN/gen000/trials/       the recorded trials
//! CAMPAIGN/gen000/scores.parquet  softspin score output
//! CAMPAIGN/confirm/, chosen.json  the confirmation trials and the chosen action (confirm.rs)
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use softspin_schemas::action::{Action, SearchSpace};
use softspin_schemas::atomic_file::write_atomically;
use softspin_schemas::plan::{Candidate, Plan};

use crate::optimize::cmaes::{Cmaes, CmaesConfig, CmaesError};
use crate::score::tables::read_trial_rows;

/// The campaign's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignSettings {
    /// Campaign name (the folder's name).
    pub name: String,
    /// Object being learnt.
    pub object: String,
    /// Search space.
    pub space: SearchSpace,
    /// Population per generation.
    pub popsize: usize,
    /// Initial step size as a fraction of each parameter's range.
    pub sigma0: f64,
    /// The grasp offset's initial step as a multiple of `sigma0` (the `full` space only): its
    /// range (80 mm) is another scale than the servos', and an unbalanced object's grasp lies
    /// centimetres from the centre. Campaigns written before it existed ran with 1.
    #[serde(default = "unit_scale")]
    pub grasp_step: f64,
    /// The six servos' initial step as a multiple of `sigma0`: wider finds a narrow success
    /// region more often (the screwdriver's), at a cost on the pens unless the search narrows
    /// at the first success. Campaigns written before it existed ran with 1.
    #[serde(default = "unit_scale")]
    pub servo_step: f64,
    /// Each servo's initial step as a multiple of `servo_step`, by servo id (a restart keeps
    /// these proportions): the screwdriver's successes lie on a ridge across the grasp and
    /// servo 4 (m3's first), which a wider first look along servo 4 finds more often.
    /// Campaigns written before it existed ran with 1 on every servo.
    #[serde(default = "unit_scales")]
    pub servo_step_by_id: [f64; softspin_schemas::action::SERVO_COUNT],
    /// Factor on the step size, applied once, when the first generation with a success is
    /// told (1: never): search wide until something works, then close in on it. Campaigns
    /// written before it existed ran with 1.
    #[serde(default = "unit_scale")]
    pub narrow_at_first_success: f64,
    /// Generations told, none with a success, after which the search starts afresh from the
    /// best-rewarded trial so far that was held throughout ([`RestartPoint`]), in order (empty:
    /// never): a run stuck on a plateau beside a narrow success region gets another look.
    /// Campaigns written before it existed ran with none; those written before a second
    /// restart existed hold one number (0: none).
    #[serde(default, deserialize_with = "one_or_many_generations")]
    pub restart_after: Vec<u64>,
    /// The grasp offset's step when the search restarts, as a multiple of `sigma0` (`None`:
    /// `grasp_step`, as campaigns written before it existed restarted): by then the first
    /// search has climbed to the grasp, and a restart as wide there spends its few trials on
    /// grasps already ruled out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart_grasp_step: Option<f64>,
    /// The six servos' step when the search restarts, as a multiple of `sigma0` (`None`:
    /// `servo_step`, as campaigns written before it existed restarted): the first search
    /// settled on a plateau beside the success region, and the second looks wider around it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart_servo_step: Option<f64>,
    /// How the confirmation spends its trials; campaigns written before it existed confirm
    /// with [`Confirmation::Fixed`].
    #[serde(default)]
    pub confirmation: Confirmation,
    /// How the trials get their rewards; campaigns written before it existed were scored
    /// from the camera.
    #[serde(default)]
    pub scoring: Scoring,
    /// The simulated camera model the trials are recorded with (`softspin-record run
    /// --camera`): empty for the ideal camera, which campaigns written before it existed had.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub camera: String,
    /// Seed of the optimiser.
    pub seed: u64,
}

/// How a campaign's trials get their rewards and labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scoring {
    /// Recorded, and scored from the camera's frames: the real loop.
    #[default]
    Camera,
    /// The simulated rig only, nothing recorded: the camera's reward modelled from the
    /// simulator's ground truth (`softspin_sim::seen`) and the simulator's success, hundreds
    /// of times faster, for studying the search over many seeds.
    Seen,
}

/// How the confirmation spends its population of trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Confirmation {
    /// One round: the top three candidates four trials each and the mean once (13 trials);
    /// campaigns written before the race existed ran this.
    #[default]
    Fixed,
    /// A race: the mean and the top three twice each, the two leading twice more,
    /// the leader once more (13 trials). Four trials cannot tell an action that passes 8 in 10
    /// from one that passes 10; the race gives the leaders more.
    Race,
}

/// The default of [`CampaignSettings::grasp_step`] for the best setting found by the landscape
/// study (`tests/python/cma_landscape.py` over 40 seeds per object; docs/learning-loop.md).
pub const GRASP_STEP: f64 = 3.0;

/// The command line's default of [`CampaignSettings::servo_step_by_id`]: servo 4's first
/// step 1.5 times the others' takes the screwdriver's chosen action to 5/10 in 131 of 160
/// seeds against 114, scored from the D435's ground truth (docs/learning-loop.md, "A wider
/// first look along servo 4"); twice the others' gives 129.
pub const SERVO_STEP_BY_ID: [f64; softspin_schemas::action::SERVO_COUNT] =
    [1.0, 1.0, 1.0, 1.0, 1.5, 1.0];

/// The command line's default of [`CampaignSettings::restart_after`]: on the real loop scored
/// from the ground truth (docs/learning-loop.md, "Restarts"), restarting after 5 and
/// again after 8 generations without a success, with [`RESTART_GRASP_STEP`] and
/// [`RESTART_SERVO_STEP`], takes the screwdriver's chosen action to 5/10 in 72% of 160 seeds
/// (expected from 100-trial evaluations) against 63% with one restart after 6 at the initial
/// steps; after 4 and 7 did as well or slightly better (75%) but left `table1`'s camera-scored seed 1 on a plateau
/// with no success; a search with a success by then never restarts.
pub const RESTART_AFTER: &[u64] = &[5, 8];

/// The command line's default of [`CampaignSettings::narrow_at_first_success`]: on the real
/// loop scored from the ground truth over 80 seeds per object (docs/learning-loop.md,
/// "Narrowing"), closing in by 0.8 once something works hands over an action that passes 9/10 in more
/// seeds on pen 1 and the brush (the search otherwise keeps its initial step to the end and
/// the chosen action often sits at the edge of the success region); 0.6 closes in too far.
pub const NARROW_AT_FIRST_SUCCESS: f64 = 0.8;

/// The command line's default of [`CampaignSettings::restart_grasp_step`]: by the restart
/// the first search has climbed to the grasp (the screwdriver's failing searches sit at 20 to
/// 30 mm, its successes' grasp), so the restart looks there at the servos' scale rather than
/// 3 times wider; with one restart after 6 it takes the screwdriver from 51 to 56 of 80 seeds
/// (docs/learning-loop.md, "Restarts").
pub const RESTART_GRASP_STEP: f64 = 1.0;

/// The command line's default of [`CampaignSettings::restart_servo_step`] (see
/// [`RESTART_GRASP_STEP`]).
pub const RESTART_SERVO_STEP: f64 = 1.5;

/// [`CampaignSettings::restart_after`] from the generations a user asked for: in order, each
/// once, 0 (the command line's "never") left out.
pub fn restart_generations(asked: &[u64]) -> Vec<u64> {
    let mut v: Vec<u64> = asked.iter().copied().filter(|&n| n > 0).collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// Reads [`CampaignSettings::restart_after`] as a list, or as the one number (0: none) that
/// campaigns written before a second restart existed hold.
fn one_or_many_generations<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<u64>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        One(u64),
        Many(Vec<u64>),
    }
    Ok(match OneOrMany::deserialize(d)? {
        OneOrMany::One(0) => Vec::new(),
        OneOrMany::One(n) => vec![n],
        OneOrMany::Many(v) => v,
    })
}

fn unit_scale() -> f64 {
    1.0
}

fn unit_scales() -> [f64; softspin_schemas::action::SERVO_COUNT] {
    [1.0; softspin_schemas::action::SERVO_COUNT]
}

impl CampaignSettings {
    /// Per-coordinate multipliers of `sigma0` for the optimiser, `None` when all are 1.
    pub fn step_scales(&self) -> Option<Vec<f64>> {
        let mut s = vec![1.0; self.space.dimension()];
        for (servo, by_id) in s.iter_mut().zip(self.servo_step_by_id) {
            *servo = self.servo_step * by_id;
        }
        if self.space == SearchSpace::Full {
            s[SearchSpace::Full.dimension() - 1] = self.grasp_step;
        }
        s.iter().any(|v| *v != 1.0).then_some(s)
    }

    /// Per-coordinate multipliers of each coordinate's initial step for a restart
    /// ([`Cmaes::restart_with_steps`]): `restart_servo_step` and `restart_grasp_step` against
    /// `servo_step` and `grasp_step`, the catch delay's 1.
    pub fn restart_steps(&self) -> Vec<f64> {
        let mut s = vec![1.0; self.space.dimension()];
        let servo = self.restart_servo_step.unwrap_or(self.servo_step) / self.servo_step;
        for v in s.iter_mut().take(softspin_schemas::action::SERVO_COUNT) {
            *v = servo;
        }
        if self.space == SearchSpace::Full {
            s[SearchSpace::Full.dimension() - 1] =
                self.restart_grasp_step.unwrap_or(self.grasp_step) / self.grasp_step;
        }
        s
    }

    /// Restarts `es` from `from` with [`CampaignSettings::restart_steps`]; `step` and
    /// `softspin viz`'s replay share it.
    pub fn restart(&self, es: &mut Cmaes, from: &Best) -> Result<(), CmaesError> {
        es.restart_with_steps(&from.action.to_vector(self.space), &self.restart_steps())
    }

    /// Whether telling a generation narrows the step: it has a success, no generation told
    /// before had one, and narrowing is asked for.
    pub fn narrows(&self, succeeded_before: bool, succeeds_now: bool) -> bool {
        self.narrow_at_first_success != 1.0 && succeeds_now && !succeeded_before
    }

    /// Whether telling generation `generation` restarts the search: a restart is asked for
    /// with this generation told, and no generation told so far (this one included) had a
    /// success.
    pub fn restarts(&self, generation: u64, succeeded_so_far: bool) -> bool {
        self.restart_after.contains(&(generation + 1)) && !succeeded_so_far
    }
}

/// Where a restart starts, offered every told trial in order: the best-rewarded trial held
/// throughout, or the best-rewarded one when every trial dropped (the first offered wins a
/// tie). A dropped trial's reward can count the tumble as the object leaves the fingertips,
/// which would restart the search at a cliff. `step` and `softspin viz`'s replay share it.
#[derive(Debug, Clone, Default)]
pub struct RestartPoint {
    best: Option<(bool, Best)>,
}

impl RestartPoint {
    /// Considers one told trial: its candidate, reward, whether it was held throughout, its
    /// action and generation.
    pub fn offer(
        &mut self,
        candidate: &str,
        reward: f64,
        held_throughout: bool,
        action: Action,
        generation: u64,
    ) {
        let better = self
            .best
            .as_ref()
            .is_none_or(|(held, b)| (held_throughout, reward) > (*held, b.reward));
        if better {
            let from = Best {
                action,
                reward,
                generation: generation as u32,
                candidate: candidate.to_string(),
            };
            self.best = Some((held_throughout, from));
        }
    }

    /// Considers every trial of a told generation (`outcomes` matched to `plan` by id).
    pub fn offer_generation(&mut self, generation: u64, plan: &Plan, outcomes: &[Outcome]) {
        for o in outcomes {
            if let Some(c) = plan.candidates.iter().find(|c| c.id == o.id) {
                self.offer(&o.id, o.reward, o.held_throughout, c.action, generation);
            }
        }
    }

    /// The restart point, once any trial was offered.
    pub fn point(&self) -> Option<&Best> {
        self.best.as_ref().map(|(_, b)| b)
    }
}

/// One restart in `CAMPAIGN/restarted.json` (a list, in order): the generation whose telling
/// restarted the search, and the trial it restarted from; written before the state, so a step
/// killed between redoes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Restarted {
    /// The generation.
    pub generation: u64,
    /// The new search's starting point ([`RestartPoint`]).
    pub from: Best,
}

/// The restarts recorded in `CAMPAIGN/restarted.json`, in order (none when it does not
/// exist); campaigns written before a second restart existed hold one object.
pub fn read_restarts(dir: &Path) -> Result<Vec<Restarted>, CampaignError> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        One(Restarted),
        Many(Vec<Restarted>),
    }
    let path = dir.join("restarted.json");
    if !path.exists() {
        return Ok(Vec::new());
    }
    Ok(match read_json::<OneOrMany>(&path)? {
        OneOrMany::One(r) => vec![r],
        OneOrMany::Many(v) => v,
    })
}

/// `CAMPAIGN/narrowed.json`: the generation whose telling narrowed the step (the first with
/// a success), written before the state so that a step killed between the two redoes it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Narrowed {
    /// The generation.
    pub generation: u64,
}

/// The best action seen so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Best {
    /// Its action.
    pub action: Action,
    /// Its reward.
    pub reward: f64,
    /// Generation and candidate it came from.
    pub generation: u32,
    /// Candidate id.
    pub candidate: String,
}

/// Why a campaign operation was refused.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// `init` into a folder that already holds a campaign.
    #[error("{0} already holds a campaign (state.json); pick another folder, nothing was changed")]
    Exists(PathBuf),
    /// A campaign file is missing or unreadable.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What failed: the file system's, the JSON parser's, the plan's or the optimiser
        /// state's own error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The scores do not belong to this campaign's pending generation.
    #[error("{path}: {problem}")]
    Scores {
        /// Scores file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The plan on disk is not the optimiser's.
    #[error(
        "{path}: {problem}; restore it (the optimiser's plan is in state.json) instead of editing it"
    )]
    PlanEdited {
        /// Plan file.
        path: PathBuf,
        /// What differs.
        problem: String,
    },
    /// The optimiser refused.
    #[error(transparent)]
    Cmaes(#[from] CmaesError),
    /// The scores table cannot be read.
    #[error(transparent)]
    Table {
        /// What the table reader said (it names the file).
        #[from]
        source: crate::score::tables::TableError,
    },
    /// The optimiser proposed a vector that is not an action (a bug in its bounds).
    #[error("the optimiser proposed an invalid action: {0}")]
    Action(#[from] softspin_schemas::action::VectorError),
}

/// Folder of generation `g`.
pub fn generation_dir(campaign: &Path, g: u64) -> PathBuf {
    campaign.join(format!("gen{g:03}"))
}

/// Writes `value` as pretty JSON to `path` atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), CampaignError> {
    let mut text = serde_json::to_string_pretty(value).map_err(|e| CampaignError::Write {
        path: path.into(),
        source: std::io::Error::other(e),
    })?;
    text.push('\n');
    write_atomically(path, text.as_bytes()).map_err(|source| CampaignError::Write {
        path: path.into(),
        source,
    })
}

/// A generation's (or the confirmation's) plan, read and validated; errors name the file.
pub fn load_plan(path: &Path) -> Result<Plan, CampaignError> {
    Plan::load(path).map_err(|e| CampaignError::Read {
        path: path.to_path_buf(),
        source: e.into(),
    })
}

/// Reads a JSON file; errors name it.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, CampaignError> {
    let text = std::fs::read_to_string(path).map_err(|e| CampaignError::Read {
        path: path.into(),
        source: e.into(),
    })?;
    serde_json::from_str(&text).map_err(|e| CampaignError::Read {
        path: path.into(),
        source: e.into(),
    })
}

/// The plan of the optimiser's pending candidates; a candidate that is not a valid action is
/// a bug in the optimiser's bounds and is refused, never replaced.
fn plan_from(
    settings: &CampaignSettings,
    es: &Cmaes,
    generation: u64,
) -> Result<Plan, CampaignError> {
    let candidates = es
        .pending()
        .iter()
        .map(|c| {
            Ok(Candidate {
                id: c.id.clone(),
                action: Action::from_vector(&c.x, settings.space)?,
            })
        })
        .collect::<Result<_, CampaignError>>()?;
    Ok(Plan {
        campaign: settings.name.clone(),
        generation: generation as u32,
        object: settings.object.clone(),
        space: settings.space,
        candidates,
    })
}

/// The CMA-ES state saved in `dir/state.json`.
pub fn load_state(dir: &Path) -> Result<Cmaes, CampaignError> {
    let path = dir.join("state.json");
    let text = std::fs::read_to_string(&path).map_err(|e| CampaignError::Read {
        path: path.clone(),
        source: e.into(),
    })?;
    Cmaes::from_json(&text).map_err(|e| CampaignError::Read {
        path: path.clone(),
        source: e.into(),
    })
}

/// Writes `dir/state.json` atomically.
fn save_state(dir: &Path, es: &Cmaes) -> Result<(), CampaignError> {
    let path = dir.join("state.json");
    let state = es.to_json().map_err(|e| CampaignError::Write {
        path: path.clone(),
        source: std::io::Error::other(e),
    })?;
    write_atomically(&path, state.as_bytes())
        .map_err(|source| CampaignError::Write { path, source })
}

/// The optimiser a campaign with `settings` starts from (before generation 0's `ask`);
/// `softspin viz` replays it to recover the mean and step size of every generation.
pub fn initial_optimiser(settings: &CampaignSettings) -> Result<Cmaes, CampaignError> {
    let (lo, hi) = settings.space.bounds();
    let mut config = CmaesConfig::new(Action::INITIAL.to_vector(settings.space), settings.sigma0);
    config.bounds = Some((lo, hi));
    config.popsize = Some(settings.popsize);
    config.stds = settings.step_scales();
    config.seed = settings.seed;
    config.max_generations = 1000;
    let es = Cmaes::new(config)?;
    // A restart step the restart would refuse is refused now, before anything is recorded.
    es.clone()
        .restart_with_steps(&es.mean(), &settings.restart_steps())?;
    Ok(es)
}

/// Creates a campaign in `dir` and writes generation 0's plan; returns the plan's path.
pub fn init(dir: &Path, settings: &CampaignSettings) -> Result<PathBuf, CampaignError> {
    if dir.join("state.json").exists() {
        return Err(CampaignError::Exists(dir.into()));
    }
    let mut es = initial_optimiser(settings)?;
    es.ask()?;
    let gen_dir = generation_dir(dir, 0);
    std::fs::create_dir_all(&gen_dir).map_err(|source| CampaignError::Write {
        path: gen_dir.clone(),
        source,
    })?;
    write_json(&dir.join("campaign.json"), settings)?;
    let plan_path = gen_dir.join("plan.json");
    write_json(&plan_path, &plan_from(settings, &es, 0)?)?;
    save_state(dir, &es)?;
    Ok(plan_path)
}

/// A campaign's settings and how many generations its optimiser has been told.
pub fn settings_and_told(dir: &Path) -> Result<(CampaignSettings, u64), CampaignError> {
    let settings: CampaignSettings = read_json(&dir.join("campaign.json"))?;
    Ok((settings, load_state(dir)?.generation()))
}

/// One scored trial of a generation.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Candidate id.
    pub id: String,
    /// Its reward.
    pub reward: f64,
    /// Its success label.
    pub success: bool,
    /// Held in every frame (`p_fall` 0): the camera's rotation of a trial that dropped can
    /// include the tumble as the object leaves the fingertips, so its reward can flatter it.
    pub held_throughout: bool,
}

/// Rewards and success labels of a generation from a scores table, checked to belong to it.
pub fn read_outcomes(
    path: &Path,
    settings: &CampaignSettings,
    generation: u64,
) -> Result<Vec<Outcome>, CampaignError> {
    let bad = |problem: String| CampaignError::Scores {
        path: path.into(),
        problem,
    };
    let rows = read_trial_rows(path).map_err(|source| CampaignError::Table { source })?;
    let mut out = Vec::new();
    for row in rows {
        let id = row.candidate.as_str();
        if let Some(e) = &row.error {
            return Err(bad(format!(
                "trial {id} failed to score ({e}); re-record or re-score it"
            )));
        }
        if row.object != settings.object {
            return Err(bad(format!(
                "trial {id} is of object {:?}, this campaign learns {:?}",
                row.object, settings.object
            )));
        }
        if row.campaign != settings.name || row.generation != Some(generation as u32) {
            return Err(bad(format!(
                "trial {id} belongs to campaign {:?} generation {:?}, not {:?} generation {generation}",
                row.campaign, row.generation, settings.name
            )));
        }
        let r = row
            .reward
            .ok_or_else(|| bad(format!("trial {id} has no reward")))?;
        out.push(Outcome {
            id: id.to_string(),
            reward: r,
            success: row.success == Some(true),
            held_throughout: row.p_fall == Some(0.0),
        });
    }
    Ok(out)
}

/// Tells generation `g`'s scores (from `scores`, or `gen{g}/scores.parquet`) and writes the
/// next plan; returns its path.
pub fn step(dir: &Path, scores: Option<&Path>) -> Result<PathBuf, CampaignError> {
    let settings: CampaignSettings = read_json(&dir.join("campaign.json"))?;
    let mut es = load_state(dir)?;
    let g = es.generation();
    let gen_dir = generation_dir(dir, g);
    let plan_path = gen_dir.join("plan.json");
    let plan = load_plan(&plan_path)?;
    let expected = plan_from(&settings, &es, g)?;
    if plan != expected {
        let problem = if plan.candidates.len() != expected.candidates.len() {
            format!(
                "{} candidates, the optimiser asked for {}",
                plan.candidates.len(),
                expected.candidates.len()
            )
        } else {
            let diff = plan
                .candidates
                .iter()
                .zip(&expected.candidates)
                .find(|(a, b)| a != b)
                .map(|(a, _)| a.id.clone())
                .unwrap_or_else(|| "the header".into());
            format!("candidate {diff} differs from what the optimiser asked for")
        };
        return Err(CampaignError::PlanEdited {
            path: plan_path,
            problem,
        });
    }
    let scores_path = scores
        .map(Path::to_path_buf)
        .unwrap_or_else(|| gen_dir.join("scores.parquet"));
    let outcomes = read_outcomes(&scores_path, &settings, g)?;
    let told: Vec<(String, f64)> = outcomes.iter().map(|o| (o.id.clone(), -o.reward)).collect();
    es.tell(&told).map_err(|e| CampaignError::Scores {
        path: scores_path.clone(),
        problem: e.to_string(),
    })?;
    // Best so far.
    let best_path = dir.join("best.json");
    let mut best: Option<Best> = read_json(&best_path).ok();
    for o in &outcomes {
        if best.as_ref().is_none_or(|b| o.reward > b.reward)
            && let Some(c) = plan.candidates.iter().find(|c| c.id == o.id)
        {
            best = Some(Best {
                action: c.action,
                reward: o.reward,
                generation: g as u32,
                candidate: o.id.clone(),
            });
        }
    }
    let narrowed_path = dir.join("narrowed.json");
    let narrowed: Option<Narrowed> = narrowed_path
        .exists()
        .then(|| read_json(&narrowed_path))
        .transpose()?;
    let before = narrowed.is_some_and(|n| n.generation < g);
    if settings.narrows(before, outcomes.iter().any(|o| o.success)) {
        write_json(&narrowed_path, &Narrowed { generation: g })?;
        es.scale_sigma(settings.narrow_at_first_success);
    }
    if settings.restarts(g, false) {
        // Only at the restart's generation: the earlier generations, from their folders.
        let mut point = RestartPoint::default();
        let mut succeeded_so_far = outcomes.iter().any(|o| o.success);
        for earlier in 0..g {
            let gen_dir = generation_dir(dir, earlier);
            let plan = load_plan(&gen_dir.join("plan.json"))?;
            let told = read_outcomes(&gen_dir.join("scores.parquet"), &settings, earlier)?;
            succeeded_so_far |= told.iter().any(|o| o.success);
            point.offer_generation(earlier, &plan, &told);
        }
        point.offer_generation(g, &plan, &outcomes);
        if settings.restarts(g, succeeded_so_far)
            && let Some(from) = point.point()
        {
            // A rerun of this step (killed before the state) replaces its own record.
            let mut restarts = read_restarts(dir)?;
            restarts.retain(|r| r.generation < g);
            restarts.push(Restarted {
                generation: g,
                from: from.clone(),
            });
            write_json(&dir.join("restarted.json"), &restarts)?;
            settings.restart(&mut es, from)?;
        }
    }
    es.ask()?;
    let next_dir = generation_dir(dir, g + 1);
    std::fs::create_dir_all(&next_dir).map_err(|source| CampaignError::Write {
        path: next_dir.clone(),
        source,
    })?;
    let next_plan = next_dir.join("plan.json");
    write_json(&next_plan, &plan_from(&settings, &es, g + 1)?)?;
    if let Some(b) = &best {
        write_json(&best_path, b)?;
    }
    save_state(dir, &es)?;
    Ok(next_plan)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::tables::{TrialRow, trials_frame, write_table};

    fn settings(name: &str, narrow: f64) -> CampaignSettings {
        CampaignSettings {
            name: name.into(),
            object: "screwdriver".into(),
            space: SearchSpace::Full,
            popsize: 4,
            sigma0: 0.05,
            grasp_step: 3.0,
            servo_step: 2.0,
            servo_step_by_id: [1.0; 6],
            narrow_at_first_success: narrow,
            restart_after: Vec::new(),
            restart_grasp_step: None,
            restart_servo_step: None,
            confirmation: Default::default(),
            scoring: Scoring::Camera,
            camera: String::new(),
            seed: 7,
        }
    }

    /// Writes the pending generation's scores (candidate `i` rewarded `0.1 i`, successes at
    /// `succeeded`; candidate 3 dropped, the others held throughout) and returns what `step`
    /// will tell.
    fn score(dir: &Path, s: &CampaignSettings, succeeded: &[usize]) -> Vec<(String, f64)> {
        let g = load_state(dir).unwrap().generation();
        let plan = load_plan(&generation_dir(dir, g).join("plan.json")).unwrap();
        let rows: Vec<TrialRow> = plan
            .candidates
            .iter()
            .enumerate()
            .map(|(i, c)| TrialRow {
                trial_id: format!("{}/{}", s.name, c.id),
                object: s.object.clone(),
                campaign: s.name.clone(),
                generation: Some(g as u32),
                candidate: c.id.clone(),
                reward: Some(0.1 * i as f64),
                p_fall: Some(if i == 3 { 0.5 } else { 0.0 }),
                success: Some(succeeded.contains(&i)),
                ..Default::default()
            })
            .collect();
        let mut df = trials_frame(&rows).unwrap();
        write_table(&mut df, &generation_dir(dir, g).join("scores.parquet")).unwrap();
        rows.iter()
            .map(|r| (r.candidate.clone(), -r.reward.unwrap()))
            .collect()
    }

    #[test]
    fn servo_and_grasp_steps_scale_their_coordinates() {
        let s = settings("a", 1.0);
        assert_eq!(
            s.step_scales(),
            Some(vec![2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 1.0, 3.0])
        );
        // Servo 4's own factor multiplies the servos' step; a restart keeps the proportions.
        let wide4 = CampaignSettings {
            servo_step_by_id: [1.0, 1.0, 1.0, 1.0, 1.5, 1.0],
            restart_servo_step: Some(3.0),
            ..s.clone()
        };
        assert_eq!(
            wide4.step_scales(),
            Some(vec![2.0, 2.0, 2.0, 2.0, 3.0, 2.0, 1.0, 3.0])
        );
        assert_eq!(wide4.restart_steps()[..6], [1.5; 6]);
        let sd = CampaignSettings {
            space: SearchSpace::Sd,
            servo_step: 1.0,
            ..s.clone()
        };
        assert_eq!(sd.step_scales(), None);
        let sd4 = CampaignSettings {
            servo_step_by_id: [1.0, 1.0, 1.0, 1.0, 1.5, 1.0],
            ..sd
        };
        assert_eq!(
            sd4.step_scales(),
            Some(vec![1.0, 1.0, 1.0, 1.0, 1.5, 1.0, 1.0])
        );
    }

    #[test]
    fn the_step_narrows_once_at_the_first_generation_with_a_success_and_a_rerun_redoes_it() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        let (sa, sb) = (settings("a", 0.5), settings("b", 1.0));
        init(&a, &sa).unwrap();
        init(&b, &sb).unwrap();
        // Generation 0 has no success: nothing narrows.
        score(&a, &sa, &[]);
        score(&b, &sb, &[]);
        step(&a, None).unwrap();
        step(&b, None).unwrap();
        assert_eq!(
            load_state(&a).unwrap().sigma(),
            load_state(&b).unwrap().sigma()
        );
        assert!(!a.join("narrowed.json").exists());
        // Generation 1 has the first success: a's step is halved, b's is not.
        score(&a, &sa, &[2]);
        score(&b, &sb, &[2]);
        let before = std::fs::read(a.join("state.json")).unwrap();
        step(&a, None).unwrap();
        step(&b, None).unwrap();
        let (ea, eb) = (load_state(&a).unwrap(), load_state(&b).unwrap());
        assert_eq!(ea.sigma(), 0.5 * eb.sigma());
        let n: Narrowed = read_json(&a.join("narrowed.json")).unwrap();
        assert_eq!(n.generation, 1);
        // Killed after narrowed.json but before the state: the rerun narrows again, once.
        std::fs::write(a.join("state.json"), &before).unwrap();
        step(&a, None).unwrap();
        assert_eq!(load_state(&a).unwrap(), ea);
        // Generation 2 succeeds too: told as usual, not narrowed again.
        let told = score(&a, &sa, &[0, 1]);
        let mut expected = ea.clone();
        expected.tell(&told).unwrap();
        expected.ask().unwrap();
        step(&a, None).unwrap();
        assert_eq!(load_state(&a).unwrap(), expected);
        let n: Narrowed = read_json(&a.join("narrowed.json")).unwrap();
        assert_eq!(n.generation, 1);
        // `softspin viz` replays the narrowing and arrives at the saved state.
        let shown = crate::viz::campaign::load(&a).unwrap();
        assert!(shown.history_verified, "{:?}", shown.notes);
        assert_eq!(
            shown.history[2].sigma,
            0.5 * load_state(&b).unwrap().sigma()
        );
    }

    #[test]
    fn a_search_without_a_success_restarts_once_from_its_best_held_trial_and_a_rerun_redoes_it() {
        let dir = tempfile::tempdir().unwrap();
        let (r, w, n) = (
            dir.path().join("r"),
            dir.path().join("w"),
            dir.path().join("n"),
        );
        // The restart looks 1/3 as wide at the grasp and 1.5 times as wide at the servos.
        let restarting = |name: &str| CampaignSettings {
            restart_after: vec![3],
            restart_grasp_step: Some(1.0),
            restart_servo_step: Some(3.0),
            ..settings(name, 1.0)
        };
        let (sr, sw, sn) = (restarting("r"), restarting("w"), settings("n", 1.0));
        for (d, s) in [(&r, &sr), (&w, &sw), (&n, &sn)] {
            init(d, s).unwrap();
        }
        // Generations 0 and 1: no success in r; w's generation 1 has one.
        for g in 0..2 {
            score(&r, &sr, &[]);
            score(&w, &sw, if g == 1 { &[1] } else { &[] });
            score(&n, &sn, &[]);
            step(&r, None).unwrap();
            step(&w, None).unwrap();
            step(&n, None).unwrap();
        }
        assert!(!r.join("restarted.json").exists());
        // Generation 2 is the third without a success: r restarts, with the initial step, from
        // its best trial held throughout (generation 0's candidate 2: the first of the rewards
        // 0.2; candidate 3's 0.3 dropped).
        let first_best = load_plan(&generation_dir(&r, 0).join("plan.json"))
            .unwrap()
            .candidates[2]
            .action;
        let told = score(&r, &sr, &[]);
        score(&w, &sw, &[]);
        score(&n, &sn, &[]);
        let before = std::fs::read(r.join("state.json")).unwrap();
        step(&r, None).unwrap();
        step(&w, None).unwrap();
        step(&n, None).unwrap();
        let restarted = read_restarts(&r).unwrap()[0].clone();
        assert_eq!(restarted.generation, 2);
        assert_eq!(restarted.from.candidate, "g000-c02");
        assert_eq!(restarted.from.reward, 0.2);
        assert_eq!(restarted.from.action, first_best);
        let er = load_state(&r).unwrap();
        assert_eq!(er.generation(), 3);
        assert_eq!(er.sigma(), 0.05);
        for (m, x) in er
            .mean()
            .iter()
            .zip(first_best.to_vector(SearchSpace::Full))
        {
            assert!((m - x).abs() < 1e-9, "{m} vs {x}");
        }
        // With the restart's own steps: the state is the told one restarted with them.
        assert_eq!(
            sr.restart_steps(),
            [1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.0, 1.0 / 3.0]
        );
        let restarted_with = |steps: &[f64]| {
            let mut es = Cmaes::from_json(std::str::from_utf8(&before).unwrap()).unwrap();
            es.tell(&told).unwrap();
            es.restart_with_steps(&first_best.to_vector(SearchSpace::Full), steps)
                .unwrap();
            es.ask().unwrap();
            es
        };
        assert_eq!(restarted_with(&sr.restart_steps()), er);
        assert_ne!(restarted_with(&[1.0; 8]), er);
        let en = load_state(&n).unwrap();
        assert!(en.sigma() != 0.05 && en.mean() != er.mean());
        // w had a success: no restart, the same search as without the switch.
        assert!(!w.join("restarted.json").exists());
        assert_eq!(load_state(&w).unwrap().mean(), en.mean());
        assert_eq!(load_state(&w).unwrap().sigma(), en.sigma());
        // The next plan is sampled around the restart point with fresh ids.
        let next = load_plan(&generation_dir(&r, 3).join("plan.json")).unwrap();
        assert!(next.candidates.iter().all(|c| c.id.starts_with("g003-")));
        // Killed after restarted.json but before the state: the rerun restarts the same way.
        std::fs::write(r.join("state.json"), &before).unwrap();
        step(&r, None).unwrap();
        assert_eq!(load_state(&r).unwrap(), er);
        // Later generations without a success do not restart again.
        score(&r, &sr, &[]);
        step(&r, None).unwrap();
        assert!(load_state(&r).unwrap().sigma() != 0.05);
        assert_eq!(read_restarts(&r).unwrap(), [restarted]);
        // `softspin viz` replays the restart and arrives at the saved state.
        let shown = crate::viz::campaign::load(&r).unwrap();
        assert!(shown.history_verified, "{:?}", shown.notes);
        assert_eq!(shown.history[3].sigma, 0.05);
    }

    #[test]
    fn a_search_restarts_again_at_each_asked_generation_while_nothing_succeeds() {
        let dir = tempfile::tempdir().unwrap();
        let (r, w) = (dir.path().join("r"), dir.path().join("w"));
        let twice = |name: &str| CampaignSettings {
            restart_after: restart_generations(&[5, 0, 2, 2]),
            ..settings(name, 1.0)
        };
        let (sr, sw) = (twice("r"), twice("w"));
        assert_eq!(sr.restart_after, [2, 5]);
        init(&r, &sr).unwrap();
        init(&w, &sw).unwrap();
        for g in 0..5u64 {
            score(&r, &sr, &[]);
            // w's first success comes in generation 3, between its two restarts.
            score(&w, &sw, if g == 3 { &[1] } else { &[] });
            step(&r, None).unwrap();
            step(&w, None).unwrap();
            let after: Vec<u64> = read_restarts(&r)
                .unwrap()
                .iter()
                .map(|x| x.generation)
                .collect();
            let expected: &[u64] = if g < 1 {
                &[]
            } else if g < 4 {
                &[1]
            } else {
                &[1, 4]
            };
            assert_eq!(after, expected, "after generation {g}");
            if expected.last() == Some(&g) {
                assert_eq!(load_state(&r).unwrap().sigma(), 0.05, "generation {g}");
            }
        }
        // w restarted once, before its success, and not after.
        let w_restarts = read_restarts(&w).unwrap();
        assert_eq!(w_restarts.len(), 1);
        assert_eq!(w_restarts[0].generation, 1);
        // `softspin viz` replays both restarts and arrives at the saved state.
        let shown = crate::viz::campaign::load(&r).unwrap();
        assert!(shown.history_verified, "{:?}", shown.notes);
        assert_eq!(shown.history[5].sigma, 0.05);
    }

    #[test]
    fn campaigns_written_before_a_second_restart_existed_read_as_before() {
        let mut json = serde_json::to_value(settings("old", 1.0)).unwrap();
        let read = |json: &serde_json::Value| -> CampaignSettings {
            serde_json::from_value(json.clone()).unwrap()
        };
        for (old, now) in [(6, vec![6]), (0, vec![])] {
            json["restart_after"] = old.into();
            assert_eq!(read(&json).restart_after, now);
        }
        // No restart steps written: the restart keeps the initial steps.
        json.as_object_mut().unwrap().remove("restart_grasp_step");
        json.as_object_mut().unwrap().remove("restart_servo_step");
        assert_eq!(read(&json).restart_steps(), vec![1.0; 8]);
        // No servo factors by id written: every servo at the servos' step.
        json["servo_step_by_id"] = serde_json::json!([1.0, 1.0, 1.0, 1.0, 1.5, 1.0]);
        assert_eq!(read(&json).servo_step_by_id[4], 1.5);
        json.as_object_mut().unwrap().remove("servo_step_by_id");
        assert_eq!(read(&json).servo_step_by_id, [1.0; 6]);
        // restarted.json held one object.
        let dir = tempfile::tempdir().unwrap();
        let one = Restarted {
            generation: 5,
            from: Best {
                action: Action::INITIAL,
                reward: 0.4,
                generation: 2,
                candidate: "g002-c01".into(),
            },
        };
        write_json(&dir.path().join("restarted.json"), &one).unwrap();
        assert_eq!(read_restarts(dir.path()).unwrap(), [one]);
        assert!(read_restarts(&dir.path().join("none")).unwrap().is_empty());
    }

    #[test]
    fn a_restart_prefers_a_trial_held_throughout_and_takes_the_best_drop_when_all_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let s = settings("p", 1.0);
        init(&dir.path().join("p"), &s).unwrap();
        let plan = load_plan(&generation_dir(&dir.path().join("p"), 0).join("plan.json")).unwrap();
        let outcome = |k: usize, reward: f64, held: bool| Outcome {
            id: plan.candidates[k].id.clone(),
            reward,
            success: false,
            held_throughout: held,
        };
        let restart_point = |outcomes: Vec<Outcome>| {
            let mut point = RestartPoint::default();
            point.offer_generation(0, &plan, &outcomes);
            point.point().cloned()
        };
        // A spinning drop out-rewards every held trial; the held one is chosen.
        let from = restart_point(vec![
            outcome(0, 0.9, false),
            outcome(1, 0.4, true),
            outcome(2, 0.4, true),
        ])
        .unwrap();
        assert_eq!((from.candidate.as_str(), from.reward), ("g000-c01", 0.4));
        // Every trial dropped: the best-rewarded.
        let from = restart_point(vec![
            outcome(0, -0.5, false),
            outcome(1, 0.1, false),
            outcome(3, 0.1, false),
        ]);
        assert_eq!(from.unwrap().candidate, "g000-c01");
        assert!(restart_point(vec![]).is_none());
    }
}
