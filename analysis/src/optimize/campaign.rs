//! A learning campaign on disk: its settings, the CMA-ES state, one folder per generation
//! (plan, trials, scores) and the best action so far. `init` writes generation 0's plan;
//! `step` tells a generation's scores and writes the next plan. Every file is written
//! atomically and the state last, so a killed step is simply run again.
//!
//! ```text
//! CAMPAIGN/campaign.json        object, space, population, step size, seed
//! CAMPAIGN/state.json           CMA-ES state (random generator included)
//! CAMPAIGN/best.json            best action so far and its reward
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

use crate::optimize::cmaes::{Cmaes, CmaesConfig};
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
    /// How the confirmation spends its trials; campaigns written before it existed confirm
    /// with [`Confirmation::Fixed`].
    #[serde(default)]
    pub confirmation: crate::optimize::confirm::Confirmation,
    /// Seed of the optimiser.
    pub seed: u64,
}

/// The default of [`CampaignSettings::grasp_step`] for the best setting by the study of issue
/// 21 (`tests/python/cma_landscape.py` over 40 seeds per object).
pub const GRASP_STEP: f64 = 3.0;

fn unit_scale() -> f64 {
    1.0
}

impl CampaignSettings {
    /// Per-coordinate multipliers of `sigma0` for the optimiser, `None` when all are 1.
    pub fn step_scales(&self) -> Option<Vec<f64>> {
        let mut s = vec![1.0; self.space.dimension()];
        if self.space == SearchSpace::Full {
            s[SearchSpace::Full.dimension() - 1] = self.grasp_step;
        }
        s.iter().any(|v| *v != 1.0).then_some(s)
    }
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
    #[error("cannot read {path}: {message}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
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
    Cmaes(#[from] crate::optimize::cmaes::CmaesError),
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
        message: e.to_string(),
    })
}

/// Reads a JSON file; errors name it.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, CampaignError> {
    let text = std::fs::read_to_string(path).map_err(|e| CampaignError::Read {
        path: path.into(),
        message: e.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| CampaignError::Read {
        path: path.into(),
        message: e.to_string(),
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
    let read = |message: String| CampaignError::Read {
        path: path.clone(),
        message,
    };
    let text = std::fs::read_to_string(&path).map_err(|e| read(e.to_string()))?;
    Cmaes::from_json(&text).map_err(|e| read(e.to_string()))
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
    Ok(Cmaes::new(config)?)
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
