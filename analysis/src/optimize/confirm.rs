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
    CampaignError, CampaignSettings, Confirmation, Outcome, generation_dir, load_plan, load_state,
    read_json, read_outcomes, write_json,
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

/// One round of a confirmation: how many sources it re-tries and how many trials each gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Round {
    /// Sources re-tried: the leaders so far (all of them in the first round).
    pub sources: usize,
    /// Trials each.
    pub trials: usize,
}

/// The rounds of a race over `budget` trials and `sources` sources: up to 4 sources twice
/// each, then the 2 leading up to twice more, then the leader the rest.
pub fn race_rounds(budget: usize, sources: usize) -> Vec<Round> {
    let first = sources.min(4).min(budget).max(1);
    let per = (budget / first).clamp(1, 2);
    let mut rounds = vec![Round {
        sources: first,
        trials: per,
    }];
    let mut left = budget.saturating_sub(first * per);
    if left >= 2 && first > 2 {
        let trials = (left / 2).min(2);
        rounds.push(Round { sources: 2, trials });
        left -= 2 * trials;
    }
    if left > 0 {
        rounds.push(Round {
            sources: 1,
            trials: left,
        });
    }
    rounds
}

/// Folder of round `round` (1-based): `confirm/` for the first, `confirm/round-N` after.
pub fn round_dir(campaign: &Path, round: usize) -> PathBuf {
    match round {
        0 | 1 => confirm_dir(campaign),
        r => confirm_dir(campaign).join(format!("round-{r}")),
    }
}

/// The sources a confirmation starts from: the top-ranked candidates of the history, then
/// the CMA-ES mean, each with its action.
fn sources(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Vec<(String, Action)>, CampaignError> {
    let past = history(dir, settings, generations)?;
    let es = load_state(dir)?;
    let mut out: Vec<(String, Action)> = rank(&past, settings)
        .into_iter()
        .take(CONFIRMED_CANDIDATES)
        .map(|i| (past[i].id.clone(), past[i].action))
        .collect();
    out.push((
        MEAN_SOURCE.to_string(),
        Action::from_vector(&es.mean(), settings.space)?,
    ));
    Ok(out)
}

/// How many rounds the campaign's confirmation has.
fn round_count(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<usize, CampaignError> {
    Ok(match settings.confirmation {
        Confirmation::Fixed => 1,
        Confirmation::Race => {
            race_rounds(settings.popsize, sources(dir, settings, generations)?.len()).len()
        }
    })
}

/// The fixed confirmation's plan: the top-ranked candidates and the CMA-ES mean, sharing one
/// population's worth of trials (13: four trials each for three candidates, one for the mean).
pub fn plan(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Plan, CampaignError> {
    let all = sources(dir, settings, generations)?;
    let Some((mean, picked)) = all.split_last() else {
        return Ok(round_plan(settings, generations, &[], &BTreeMap::new()));
    };
    let population = settings.popsize.max(picked.len() + 1);
    let per = ((population - 1) / picked.len().max(1)).max(1);
    let mean_trials = population.saturating_sub(per * picked.len()).max(1);
    let mut counts: Vec<(&(String, Action), usize)> = picked.iter().map(|p| (p, per)).collect();
    counts.push((mean, mean_trials));
    Ok(round_plan(settings, generations, &counts, &BTreeMap::new()))
}

/// The plan of one round: each source its trials, numbered on from its earlier rounds' so
/// every trial id (and so its rig seed) is new.
fn round_plan(
    settings: &CampaignSettings,
    generations: u64,
    counts: &[(&(String, Action), usize)],
    done: &BTreeMap<String, usize>,
) -> Plan {
    let mut candidates = Vec::new();
    for ((source, action), n) in counts {
        let before = done.get(source).copied().unwrap_or(0);
        for k in before + 1..=before + n {
            candidates.push(Candidate {
                id: format!("confirm-{source}-r{k}"),
                action: *action,
            });
        }
    }
    Plan {
        campaign: settings.name.clone(),
        generation: generations as u32,
        object: settings.object.clone(),
        space: settings.space,
        candidates,
    }
}

/// A confirmation round waiting to be recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct NextRound {
    /// Its plan.
    pub plan: Plan,
    /// Its folder ([`round_dir`]).
    pub dir: PathBuf,
    /// Its number, from 1.
    pub round: usize,
}

/// The next confirmation round to record, its plan written into its folder (or checked
/// against the one there); `None` once every round is scored. A round counts as scored when
/// its folder holds `scores.parquet`.
pub fn next_round(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Option<NextRound>, CampaignError> {
    for r in 1..=round_count(dir, settings, generations)? {
        let rdir = round_dir(dir, r);
        if rdir.join("scores.parquet").exists() {
            continue;
        }
        let plan = round_plan_at(dir, settings, generations, r)?;
        write_or_check(&rdir.join("plan.json"), &plan)?;
        return Ok(Some(NextRound {
            plan,
            dir: rdir,
            round: r,
        }));
    }
    Ok(None)
}

/// Round `r`'s plan (1-based), from the rounds before it.
fn round_plan_at(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
    r: usize,
) -> Result<Plan, CampaignError> {
    if settings.confirmation == Confirmation::Fixed {
        return plan(dir, settings, generations);
    }
    let all = sources(dir, settings, generations)?;
    let rounds = race_rounds(settings.popsize, all.len());
    let round = rounds[(r.max(1) - 1).min(rounds.len() - 1)];
    // Sources in race order: the mean first (CMA-ES's own estimate), then the history's.
    let ordered: Vec<&(String, Action)> = all
        .last()
        .into_iter()
        .chain(&all[..all.len().saturating_sub(1)])
        .collect();
    let (leaders, done) = if r <= 1 {
        (ordered, BTreeMap::new())
    } else {
        let tallies = tally(dir, settings, generations, r - 1)?;
        let done = tallies
            .iter()
            .map(|t| (t.source.clone(), t.trials))
            .collect();
        let leaders = ranked(tallies)
            .iter()
            .filter_map(|t| ordered.iter().find(|s| s.0 == t.source).copied())
            .collect();
        (leaders, done)
    };
    let counts: Vec<(&(String, Action), usize)> = leaders
        .into_iter()
        .take(round.sources)
        .map(|s| (s, round.trials))
        .collect();
    Ok(round_plan(settings, generations, &counts, &done))
}

fn write_or_check(path: &Path, plan: &Plan) -> Result<(), CampaignError> {
    if path.exists() {
        let on_disk = load_plan(path)?;
        if &on_disk != plan {
            return Err(CampaignError::PlanEdited {
                path: path.into(),
                problem: "the confirmation plan differs from the one the history gives".into(),
            });
        }
        return Ok(());
    }
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|source| CampaignError::Write {
            path: parent.into(),
            source,
        })?;
    }
    write_json(path, plan)
}

/// Source of a confirmation candidate id (`confirm-SOURCE-rK`).
fn source_of(id: &str) -> &str {
    let inner = id.strip_prefix("confirm-").unwrap_or(id);
    inner.rsplit_once("-r").map_or(inner, |(s, _)| s)
}

/// Each source's confirmation tally over rounds `1..=rounds`, in the order first planned.
fn tally(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
    rounds: usize,
) -> Result<Vec<Chosen>, CampaignError> {
    let mut tallies: Vec<Chosen> = Vec::new();
    for r in 1..=rounds {
        let rdir = round_dir(dir, r);
        let plan = load_plan(&rdir.join("plan.json"))?;
        let scores = rdir.join("scores.parquet");
        let outcomes = by_id(read_outcomes(&scores, settings, generations)?);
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
            // Summed here, divided below.
            t.mean_reward += o.reward;
        }
    }
    for t in &mut tallies {
        t.mean_reward /= t.trials.max(1) as f64;
    }
    Ok(tallies)
}

/// Tallies best first: the success rate by Laplace's rule, (successes + 1) / (trials + 2), so
/// one lucky trial does not beat 3 of 4; then more trials, then the higher mean reward, then
/// the order first planned (the better ranked).
fn ranked(tallies: Vec<Chosen>) -> Vec<Chosen> {
    let rate = |t: &Chosen| (t.successes as f64 + 1.0) / (t.trials as f64 + 2.0);
    let mut order: Vec<(usize, Chosen)> = tallies.into_iter().enumerate().collect();
    order.sort_by(|(i, a), (j, b)| {
        rate(b)
            .total_cmp(&rate(a))
            .then(b.trials.cmp(&a.trials))
            .then(b.mean_reward.total_cmp(&a.mean_reward))
            .then(i.cmp(j))
    });
    order.into_iter().map(|(_, t)| t).collect()
}

/// Tallies every round's scores and chooses the best-ranked source ([`ranked`]); refused
/// while a round waits for its scores.
pub fn choose(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Chosen, CampaignError> {
    let rounds = round_count(dir, settings, generations)?;
    if let Some(r) = (1..=rounds).find(|&r| !round_dir(dir, r).join("scores.parquet").exists()) {
        return Err(CampaignError::Scores {
            path: round_dir(dir, r).join("scores.parquet"),
            problem: format!(
                "confirmation round {r} of {rounds} is not scored yet; run `softspin optimize \
                 confirm`, record and score its plan"
            ),
        });
    }
    ranked(tally(dir, settings, generations, rounds)?)
        .into_iter()
        .next()
        .ok_or_else(|| CampaignError::Scores {
            path: confirm_dir(dir).join("scores.parquet"),
            problem: "no confirmation trials".into(),
        })
}

/// Writes the first confirmation round's plan into `CAMPAIGN/confirm/plan.json`, or checks
/// the one there is it (a plan edited by hand is refused); returns it.
pub fn write_plan(
    dir: &Path,
    settings: &CampaignSettings,
    generations: u64,
) -> Result<Plan, CampaignError> {
    let plan = round_plan_at(dir, settings, generations, 1)?;
    write_or_check(&confirm_dir(dir).join("plan.json"), &plan)?;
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
            servo_step: 1.0,
            servo_step_by_id: [1.0; 6],
            narrow_at_first_success: 1.0,
            restart_after: Vec::new(),
            restart_grasp_step: None,
            restart_servo_step: None,
            confirmation: Confirmation::Fixed,
            scoring: crate::optimize::campaign::Scoring::Camera,
            camera: String::new(),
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
    fn a_race_spends_the_population_on_the_leaders() {
        let r = |sources, trials| Round { sources, trials };
        // The paper's population: the mean and 3 candidates twice, 2 twice more, 1 once more.
        assert_eq!(race_rounds(13, 4), vec![r(4, 2), r(2, 2), r(1, 1)]);
        assert_eq!(race_rounds(8, 4), vec![r(4, 2)]);
        assert_eq!(race_rounds(10, 4), vec![r(4, 2), r(2, 1)]);
        // A small population is one round; a short history has fewer sources.
        assert_eq!(race_rounds(4, 4), vec![r(4, 1)]);
        assert_eq!(race_rounds(3, 4), vec![r(3, 1)]);
        assert_eq!(race_rounds(13, 2), vec![r(2, 2), r(1, 9)]);
        for (budget, sources) in [(13, 4), (8, 4), (10, 4), (4, 4), (13, 2), (20, 4)] {
            let spent: usize = race_rounds(budget, sources)
                .iter()
                .map(|r| r.sources * r.trials)
                .sum();
            assert_eq!(spent, budget, "budget {budget}, {sources} sources");
        }
    }

    #[test]
    fn confirmation_ids_give_back_their_source() {
        assert_eq!(source_of("confirm-g003-c11-r4"), "g003-c11");
        assert_eq!(source_of("confirm-mean-r1"), "mean");
    }
}
