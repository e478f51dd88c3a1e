//! Choosing the action a campaign hands over. One trial's reward is a noisy measure, so the
//! best-rewarded trial is often a lucky one near the edge of the actions that work. After the
//! CMA-ES generations, one more population's worth of trials re-tries the most promising
//! actions: successful candidates whose neighbours also succeeded (a Gaussian kernel over all
//! trials in the space normalised to the bounds), and the CMA-ES mean. The action with the best
//! confirmed success rate (Laplace's rule) is written to `chosen.json`.
//!
//! ```text
//! CAMPAIGN/confirm/plan.json       the confirmation trials (each action a few times)
//! CAMPAIGN/confirm/trials/         their recordings
//! CAMPAIGN/confirm/scores.parquet  softspin score output
//! CAMPAIGN/chosen.json             the chosen action and its confirmation tally
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use softspin_schemas::action::Action;
use softspin_schemas::plan::{Candidate, Plan};

use crate::optimize::campaign::{
    CampaignError, CampaignSettings, Outcome, generation_dir, load_plan, load_state, read_json,
    read_outcomes, write_json,
};

/// Kernel width in the space normalised to the bounds (a tenth of each range).
pub const BANDWIDTH: f64 = 0.1;
/// Candidates from the history re-tried (the CMA-ES mean comes on top).
pub const CONFIRMED_CANDIDATES: usize = 3;
/// Source name of the CMA-ES mean in the confirmation plan.
pub const MEAN_SOURCE: &str = "mean";

/// The action a campaign hands over, with how it did in confirmation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Chosen {
    /// The action.
    pub action: Action,
    /// The candidate it was (`gNNN-cMM`), or `mean` for the CMA-ES mean.
    pub source: String,
    /// Confirmation trials labelled successful.
    pub successes: usize,
    /// Confirmation trials.
    pub trials: usize,
    /// Mean reward over them.
    pub mean_reward: f64,
}

/// Folder of a campaign's confirmation trials.
pub fn confirm_dir(campaign: &Path) -> PathBuf {
    campaign.join("confirm")
}

fn by_id(outcomes: Vec<Outcome>) -> BTreeMap<String, Outcome> {
    outcomes.into_iter().map(|o| (o.id.clone(), o)).collect()
}

/// The scored outcome of a planned candidate; a candidate without one is an error.
fn outcome_of<'a>(
    outcomes: &'a BTreeMap<String, Outcome>,
    id: &str,
    scores: &Path,
) -> Result<&'a Outcome, CampaignError> {
    outcomes.get(id).ok_or_else(|| CampaignError::Scores {
        path: scores.into(),
        problem: format!("no score for candidate {id}"),
    })
}

/// One scored trial of the campaign's history.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluated {
    /// Candidate id.
    pub id: String,
    /// Its action.
    pub action: Action,
    /// Its reward.
    pub reward: f64,
    /// Its success label.
    pub success: bool,
}

/// Every trial of generations `0..generations`, in sampling order.
pub fn history(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Vec<Evaluated>, CampaignError> {
    let mut out = Vec::new();
    for g in 0..generations {
        let gen_dir = generation_dir(dir, g);
        let plan_path = gen_dir.join("plan.json");
        let plan = load_plan(&plan_path)?;
        let scores = gen_dir.join("scores.parquet");
        let outcomes = by_id(read_outcomes(&scores, settings, g)?);
        for c in &plan.candidates {
            let o = outcome_of(&outcomes, &c.id, &scores)?;
            out.push(Evaluated {
                id: c.id.clone(),
                action: c.action,
                reward: o.reward,
                success: o.success,
            });
        }
    }
    Ok(out)
}

/// Indices of the history ranked for confirmation: successes first, then by the
/// kernel-smoothed success rate around each, then the smoothed reward, then sampling order.
pub fn rank(history: &[Evaluated], settings: &CampaignSettings) -> Vec<usize> {
    let (lo, hi) = settings.space.bounds();
    let unit: Vec<Vec<f64>> = history
        .iter()
        .map(|e| {
            e.action
                .to_vector(settings.space)
                .iter()
                .enumerate()
                .map(|(i, v)| (v - lo[i]) / (hi[i] - lo[i]))
                .collect()
        })
        .collect();
    let smoothed: Vec<(f64, f64)> = unit
        .iter()
        .map(|a| {
            let (mut w_sum, mut s_sum, mut r_sum) = (0.0, 0.0, 0.0);
            for (b, e) in unit.iter().zip(history) {
                let d2: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
                let w = (-d2 / (2.0 * BANDWIDTH * BANDWIDTH)).exp();
                w_sum += w;
                s_sum += w * f64::from(u8::from(e.success));
                r_sum += w * e.reward;
            }
            (s_sum / w_sum, r_sum / w_sum)
        })
        .collect();
    let mut order: Vec<usize> = (0..history.len()).collect();
    order.sort_by(|&a, &b| {
        history[b]
            .success
            .cmp(&history[a].success)
            .then(smoothed[b].0.total_cmp(&smoothed[a].0))
            .then(smoothed[b].1.total_cmp(&smoothed[a].1))
            .then(a.cmp(&b))
    });
    order
}

/// The confirmation plan: the top-ranked candidates and the CMA-ES mean, sharing one
/// population's worth of trials (13: four trials each for three candidates, one for the mean).
pub fn plan(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Plan, CampaignError> {
    let past = history(dir, settings, generations)?;
    let es = load_state(dir)?;
    let picked: Vec<&Evaluated> = rank(&past, settings)
        .into_iter()
        .take(CONFIRMED_CANDIDATES)
        .map(|i| &past[i])
        .collect();
    let population = settings.popsize.max(picked.len() + 1);
    let per = ((population - 1) / picked.len().max(1)).max(1);
    let mean_trials = population.saturating_sub(per * picked.len()).max(1);
    let mean = Action::from_vector(&es.mean(), settings.space)?;
    let mut candidates = Vec::new();
    for e in &picked {
        for k in 1..=per {
            candidates.push(Candidate {
                id: format!("confirm-{}-r{k}", e.id),
                action: e.action,
            });
        }
    }
    for k in 1..=mean_trials {
        candidates.push(Candidate {
            id: format!("confirm-{MEAN_SOURCE}-r{k}"),
            action: mean,
        });
    }
    Ok(Plan {
        campaign: settings.name.clone(),
        generation: generations as u32,
        object: settings.object.clone(),
        space: settings.space,
        candidates,
    })
}

/// Source of a confirmation candidate id (`confirm-SOURCE-rK`).
fn source_of(id: &str) -> &str {
    let inner = id.strip_prefix("confirm-").unwrap_or(id);
    inner.rsplit_once("-r").map_or(inner, |(s, _)| s)
}

/// Tallies the confirmation scores and chooses: the best success rate by Laplace's rule,
/// (successes + 1) / (trials + 2), so one lucky trial of the mean does not beat 3 of 4; then
/// more trials, then the higher mean reward, then the plan's order (the better ranked).
pub fn choose(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Chosen, CampaignError> {
    let cdir = confirm_dir(dir);
    let plan_path = cdir.join("plan.json");
    let plan = load_plan(&plan_path)?;
    let scores = cdir.join("scores.parquet");
    let outcomes = by_id(read_outcomes(&scores, settings, generations)?);
    let mut tallies: Vec<Chosen> = Vec::new();
    for c in &plan.candidates {
        let o = outcome_of(&outcomes, &c.id, &scores)?;
        let source = source_of(&c.id);
        let i = match tallies.iter().position(|t| t.source == source) {
            Some(i) => i,
            None => {
                tallies.push(Chosen {
                    action: c.action,
                    source: source.to_string(),
                    successes: 0,
                    trials: 0,
                    mean_reward: 0.0,
                });
                tallies.len() - 1
            }
        };
        let t = &mut tallies[i];
        t.successes += usize::from(o.success);
        t.trials += 1;
        t.mean_reward += o.reward;
    }
    for t in &mut tallies {
        t.mean_reward /= t.trials.max(1) as f64;
    }
    let rate = |t: &Chosen| (t.successes as f64 + 1.0) / (t.trials as f64 + 2.0);
    let mut best: Option<Chosen> = None;
    for t in tallies {
        let better = best.as_ref().is_none_or(|b| {
            rate(&t)
                .total_cmp(&rate(b))
                .then(t.trials.cmp(&b.trials))
                .then(t.mean_reward.total_cmp(&b.mean_reward))
                .is_gt()
        });
        if better {
            best = Some(t);
        }
    }
    best.ok_or_else(|| CampaignError::Scores {
        path: scores,
        problem: "no confirmation trials".into(),
    })
}

/// Writes the confirmation plan into `CAMPAIGN/confirm/plan.json`, or checks the one there is
/// it (a plan edited by hand is refused); returns it.
pub fn write_plan(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Plan, CampaignError> {
    let plan = plan(dir, settings, generations)?;
    let cdir = confirm_dir(dir);
    let path = cdir.join("plan.json");
    if path.exists() {
        let on_disk = load_plan(&path)?;
        if on_disk != plan {
            return Err(CampaignError::PlanEdited {
                path,
                problem: "the confirmation plan differs from the one the history gives".into(),
            });
        }
        return Ok(plan);
    }
    std::fs::create_dir_all(&cdir).map_err(|source| CampaignError::Write {
        path: cdir.clone(),
        source,
    })?;
    write_json(&path, &plan)?;
    Ok(plan)
}

/// Chooses from the scored confirmation trials and writes `CAMPAIGN/chosen.json`.
pub fn write_chosen(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Chosen, CampaignError> {
    let chosen = choose(dir, settings, generations)?;
    write_json(&dir.join("chosen.json"), &chosen)?;
    Ok(chosen)
}

/// The chosen action of a campaign, if it has one.
pub fn read_chosen(dir: &Path) -> Result<Chosen, CampaignError> {
    read_json(&dir.join("chosen.json"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use softspin_schemas::action::SearchSpace;

    fn settings() -> CampaignSettings {
        CampaignSettings {
            name: "t".into(),
            object: "pen1".into(),
            space: SearchSpace::Full,
            popsize: 13,
            sigma0: 0.1,
            grasp_step: 1.0,
            seed: 1,
        }
    }

    fn trial(id: &str, g_mm: f64, reward: f64, success: bool) -> Evaluated {
        let mut action = Action::INITIAL;
        action.grasp_offset_mm = g_mm;
        Evaluated {
            id: id.into(),
            action,
            reward,
            success,
        }
    }

    #[test]
    fn a_success_among_successes_ranks_above_a_lucky_isolated_one() {
        // The isolated success has the highest reward; its neighbours failed.
        let h = vec![
            trial("g000-c00", -20.0, 1.4, true),
            trial("g000-c01", -19.0, 0.1, false),
            trial("g000-c02", -21.0, 0.0, false),
            trial("g000-c03", 10.0, 0.95, true),
            trial("g000-c04", 11.0, 0.97, true),
            trial("g000-c05", 12.0, 0.96, true),
        ];
        let order = rank(&h, &settings());
        assert!(
            order[..3]
                .iter()
                .all(|&i| h[i].action.grasp_offset_mm > 0.0),
            "{order:?}"
        );
        assert_eq!(h[order[3]].id, "g000-c00", "{order:?}");
        assert!(order[4..].iter().all(|&i| !h[i].success));
    }

    #[test]
    fn confirmation_ids_give_back_their_source() {
        assert_eq!(source_of("confirm-g003-c11-r4"), "g003-c11");
        assert_eq!(source_of("confirm-mean-r1"), "mean");
    }
}
