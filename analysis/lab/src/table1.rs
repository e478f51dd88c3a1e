//! The paper's Table I regenerated on the simulated rig: the hand-crafted initialisation,
//! (s,d) with a centre grasp, pen 1's optimum reused on pens 2 and 3, and full (s,d,g) per
//! object, each evaluated over N trials, beside the paper's numbers. Each campaign spends
//! `generations` populations of 13 trials: all but the last on CMA-ES, the last on confirming
//! the most promising actions (`softspin_analysis::optimize::confirm`); the chosen action is the one evaluated.
//! Resumable: campaigns and evaluations reuse what is on disk.

use softspin_analysis::score::tables::read_trial_rows;
use std::path::Path;

use softspin_schemas::action::{Action, SearchSpace};

use softspin_analysis::optimize::campaign::{CampaignSettings, generation_dir};

use crate::campaign_loop::{self, KeepTrials, LoopError};
use crate::evaluate::{Evaluation, evaluate_sim, wilson_interval};

/// Per object of the full optimisation, the trial of its first labelled success.
pub type FirstSuccesses = Vec<(String, Option<usize>)>;

/// One row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Action parameterisation.
    pub parameterisation: &'static str,
    /// Parameters searched.
    pub parameters: &'static str,
    /// Object.
    pub object: String,
    /// Our evaluation.
    pub ours: Evaluation,
    /// The paper's successes out of 10 (None where it reports none).
    pub paper: Option<u32>,
}

const PAPER_INIT: [u32; 3] = [0, 0, 0];
const PAPER_SD: [u32; 3] = [0, 7, 0];
const PAPER_PEN1: [u32; 3] = [10, 0, 7];
const PAPER_FULL: [u32; 5] = [10, 10, 10, 10, 5];

/// CMA-ES generations of a campaign that spends `generations` populations in all (the last
/// one confirms).
pub fn search_generations(generations: u64) -> u64 {
    generations.saturating_sub(1).max(1)
}

/// Trial number (1-based, in sampling order) of a campaign's first labelled success.
pub fn first_success(dir: &Path, popsize: usize, generations: u64) -> Option<usize> {
    for g in 0..generations {
        let path = generation_dir(dir, g).join("scores.parquet");
        let rows = read_trial_rows(&path).ok()?;
        let mut best: Option<usize> = None;
        for row in rows.iter().filter(|r| r.success == Some(true)) {
            let k = row
                .candidate
                .rsplit('c')
                .next()
                .and_then(|n| n.parse().ok())?;
            best = Some(best.map_or(k, |b: usize| b.min(k)));
        }
        if let Some(k) = best {
            return Some(g as usize * popsize + k + 1);
        }
    }
    None
}

/// Runs everything and returns the rows and, per object of the full optimisation, the trial
/// of its first success.
pub fn run(
    dir: &Path,
    generations: u64,
    popsize: usize,
    trials: usize,
    seed: u64,
    keep: KeepTrials,
    progress: &mut dyn FnMut(&str),
) -> Result<(Vec<Row>, FirstSuccesses), LoopError> {
    let pens = ["pen1", "pen2", "pen3"];
    let all = ["pen1", "pen2", "pen3", "brush", "screwdriver"];
    let eval_seed = seed + 10_000;
    let mut rows = Vec::new();
    for (i, obj) in pens.iter().enumerate() {
        let e = evaluate_sim(
            &dir.join(format!("init-{obj}")),
            &format!("init-{obj}"),
            obj,
            &Action::INITIAL,
            trials,
            eval_seed,
            2,
            keep,
        )?;
        progress(&format!(
            "initialisation on {obj}: {}/{}",
            e.label_successes, e.trials
        ));
        rows.push(Row {
            parameterisation: "Initialization",
            parameters: "none",
            object: obj.to_string(),
            ours: e,
            paper: Some(PAPER_INIT[i]),
        });
    }
    let run_campaign = |name: String,
                        obj: &str,
                        space: SearchSpace,
                        progress: &mut dyn FnMut(&str)|
     -> Result<Action, LoopError> {
        let cdir = dir.join(&name);
        let settings = CampaignSettings {
            name: name.clone(),
            object: obj.into(),
            space,
            popsize,
            sigma0: 0.05,
            seed,
        };
        let searched = search_generations(generations);
        let chosen =
            campaign_loop::run_sim(&cdir, &settings, searched, seed, 2, keep, true, &mut |s| {
                let stage = if s.generation >= searched {
                    "confirmation".to_string()
                } else {
                    format!("generation {}", s.generation)
                };
                progress(&format!(
                    "{name} {stage}: best {:.3}, {} successes",
                    s.best_reward, s.successes
                ));
            })?;
        chosen.map(|c| c.action).ok_or_else(|| LoopError::NoChoice {
            campaign: cdir.clone(),
        })
    };
    for (i, obj) in pens.iter().enumerate() {
        let a = run_campaign(format!("sd-{obj}"), obj, SearchSpace::Sd, progress)?;
        let name = format!("sd-{obj}-eval");
        let e = evaluate_sim(&dir.join(&name), &name, obj, &a, trials, eval_seed, 2, keep)?;
        progress(&format!(
            "(s,d) on {obj}: {}/{}",
            e.label_successes, e.trials
        ));
        rows.push(Row {
            parameterisation: "No grasp optimization",
            parameters: "(s,d)",
            object: obj.to_string(),
            ours: e,
            paper: Some(PAPER_SD[i]),
        });
    }
    let mut full_best = Vec::new();
    for obj in all {
        full_best.push((
            obj,
            run_campaign(format!("full-{obj}"), obj, SearchSpace::Full, progress)?,
        ));
    }
    for (i, obj) in pens.iter().enumerate() {
        let name = format!("pen1opt-{obj}");
        let e = evaluate_sim(
            &dir.join(&name),
            &name,
            obj,
            &full_best[0].1,
            trials,
            eval_seed,
            2,
            keep,
        )?;
        progress(&format!(
            "pen 1's optimum on {obj}: {}/{}",
            e.label_successes, e.trials
        ));
        rows.push(Row {
            parameterisation: "Optimal action from Pen 1",
            parameters: "(s,d,g)",
            object: obj.to_string(),
            ours: e,
            paper: Some(PAPER_PEN1[i]),
        });
    }
    let mut firsts = Vec::new();
    for (i, (obj, a)) in full_best.iter().enumerate() {
        let name = format!("full-{obj}-eval");
        let e = evaluate_sim(&dir.join(&name), &name, obj, a, trials, eval_seed, 2, keep)?;
        progress(&format!(
            "full on {obj}: {}/{}",
            e.label_successes, e.trials
        ));
        rows.push(Row {
            parameterisation: "Full optimization (proposed)",
            parameters: "(s,d,g)",
            object: obj.to_string(),
            ours: e,
            paper: Some(PAPER_FULL[i]),
        });
        firsts.push((
            obj.to_string(),
            first_success(
                &dir.join(format!("full-{obj}")),
                popsize,
                search_generations(generations),
            ),
        ));
    }
    Ok((rows, firsts))
}

/// The table as Markdown.
pub fn markdown(
    rows: &[Row],
    firsts: &[(String, Option<usize>)],
    generations: u64,
    popsize: usize,
) -> String {
    let mut s = format!(
        "# Table I on the simulated rig\n\nCMA-ES, population {popsize}: {} generations, then one generation of {popsize} confirmation trials re-trying the most promising actions ({} trials per campaign); the chosen action is evaluated on fresh trials. \"label\" is softspin's success label from the camera, \"truth\" the simulator's.\n\n| action parameterisation | parameters | object | ours (label) | 95% Wilson | ours (truth) | paper |\n|---|---|---|---|---|---|---|\n",
        search_generations(generations),
        popsize as u64 * generations
    );
    for r in rows {
        let (lo, hi) = wilson_interval(r.ours.label_successes, r.ours.trials);
        s.push_str(&format!(
            "| {} | {} | {} | {} / {} | {:.2}..{:.2} | {} / {} | {} |\n",
            r.parameterisation,
            r.parameters,
            r.object,
            r.ours.label_successes,
            r.ours.trials,
            lo,
            hi,
            r.ours.truth_successes,
            r.ours.trials,
            r.paper.map_or("-".to_string(), |p| format!("{p} / 10"))
        ));
    }
    s.push_str(&format!("\nTrial of the first labelled success in the full optimisation (1-based, {popsize} per generation):\n\n| object | first success |\n|---|---|\n"));
    for (o, f) in firsts {
        s.push_str(&format!(
            "| {o} | {} |\n",
            f.map_or("none".to_string(), |k| format!(
                "trial {k} (generation {})",
                (k - 1) / popsize.max(1)
            ))
        ));
    }
    s
}
