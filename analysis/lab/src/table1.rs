//! The paper's Table I regenerated on the simulated rig: the hand-crafted initialisation,
//! (s,d) with a centre grasp, pen 1's optimum reused on pens 2 and 3, and full (s,d,g) per
//! object, each evaluated over N trials, beside the paper's numbers. Each campaign spends
//! `generations` populations of 13 trials: all but the last on CMA-ES, the last on confirming
//! the most promising actions (`softspin_analysis::optimize::confirm`); the chosen action is the one evaluated.
//! Resumable: campaigns and evaluations reuse what is on disk.

use softspin_analysis::score::tables::read_trial_rows;
use std::path::Path;

use softspin_schemas::action::{Action, SearchSpace};

use softspin_analysis::optimize::campaign::Confirmation;
use softspin_analysis::optimize::campaign::{CampaignSettings, Scoring, generation_dir};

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

/// How every campaign of the table searches and confirms (`softspin campaign`'s switches).
#[derive(Debug, Clone, PartialEq)]
pub struct Search {
    /// How the confirmation spends its trials.
    pub confirmation: Confirmation,
    /// [`CampaignSettings::servo_step`].
    pub servo_step: f64,
    /// [`CampaignSettings::servo_step_by_id`].
    pub servo_step_by_id: [f64; softspin_schemas::action::SERVO_COUNT],
    /// [`CampaignSettings::narrow_at_first_success`].
    pub narrow_at_first_success: f64,
    /// [`CampaignSettings::restart_after`].
    pub restart_after: Vec<u64>,
    /// [`CampaignSettings::restart_grasp_step`].
    pub restart_grasp_step: f64,
    /// [`CampaignSettings::restart_servo_step`].
    pub restart_servo_step: f64,
    /// How every trial of the table, evaluations included, is scored.
    pub scoring: Scoring,
    /// The simulated camera model every trial is recorded with (empty: the ideal camera).
    pub camera: String,
}

/// Runs everything and returns the rows and, per object of the full optimisation, the trial
/// of its first success. `started` is told each campaign's or evaluation's folder as it
/// starts (the live view follows them).
#[allow(clippy::too_many_arguments)] // each is one of the table's plain settings
pub fn run(
    dir: &Path,
    generations: u64,
    popsize: usize,
    trials: usize,
    seed: u64,
    search: Search,
    keep: KeepTrials,
    progress: &mut dyn FnMut(&str),
    started: &mut dyn FnMut(&Path),
) -> Result<(Vec<Row>, FirstSuccesses), LoopError> {
    let pens = ["pen1", "pen2", "pen3"];
    let all = ["pen1", "pen2", "pen3", "brush", "screwdriver"];
    let eval_seed = seed + 10_000;
    let mut rows = Vec::new();
    for (i, obj) in pens.iter().enumerate() {
        started(&dir.join(format!("init-{obj}")));
        let e = evaluate_complete(
            &dir.join(format!("init-{obj}")),
            &format!("init-{obj}"),
            obj,
            &Action::INITIAL,
            trials,
            eval_seed,
            &search,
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
            grasp_step: softspin_analysis::optimize::campaign::GRASP_STEP,
            servo_step: search.servo_step,
            servo_step_by_id: search.servo_step_by_id,
            narrow_at_first_success: search.narrow_at_first_success,
            restart_after: search.restart_after.clone(),
            restart_grasp_step: Some(search.restart_grasp_step),
            restart_servo_step: Some(search.restart_servo_step),
            confirmation: search.confirmation,
            scoring: search.scoring,
            camera: search.camera.clone(),
            seed,
        };
        let searched = search_generations(generations);
        let chosen =
            campaign_loop::run_sim(&cdir, &settings, searched, seed, 2, keep, true, &mut |s| {
                let stage = if s.generation >= searched {
                    format!("confirmation round {}", s.round.max(1))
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
        started(&dir.join(format!("sd-{obj}")));
        let a = run_campaign(format!("sd-{obj}"), obj, SearchSpace::Sd, progress)?;
        let name = format!("sd-{obj}-eval");
        started(&dir.join(&name));
        let e = evaluate_complete(
            &dir.join(&name),
            &name,
            obj,
            &a,
            trials,
            eval_seed,
            &search,
            2,
            keep,
        )?;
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
        started(&dir.join(format!("full-{obj}")));
        full_best.push((
            obj,
            run_campaign(format!("full-{obj}"), obj, SearchSpace::Full, progress)?,
        ));
    }
    for (i, obj) in pens.iter().enumerate() {
        let name = format!("pen1opt-{obj}");
        started(&dir.join(&name));
        let e = evaluate_complete(
            &dir.join(&name),
            &name,
            obj,
            &full_best[0].1,
            trials,
            eval_seed,
            &search,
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
        started(&dir.join(&name));
        let e = evaluate_complete(
            &dir.join(&name),
            &name,
            obj,
            a,
            trials,
            eval_seed,
            &search,
            2,
            keep,
        )?;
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

/// [`evaluate_sim`] for a row of the table: an evaluation with trials that failed to score
/// stops the table, naming its scores, rather than standing in it as fewer successes.
#[allow(clippy::too_many_arguments)] // evaluate_sim's settings
fn evaluate_complete(
    dir: &Path,
    name: &str,
    object: &str,
    action: &Action,
    trials: usize,
    seed: u64,
    search: &Search,
    jobs: usize,
    keep: KeepTrials,
) -> Result<Evaluation, LoopError> {
    let e = evaluate_sim(
        dir,
        name,
        object,
        action,
        trials,
        seed,
        search.scoring,
        &search.camera,
        jobs,
        keep,
    )?;
    if e.failed > 0 {
        return Err(LoopError::Unscored {
            path: dir.join("scores.parquet"),
            failed: e.failed,
            trials: e.trials,
        });
    }
    Ok(e)
}

/// What a table's label is, said in its header: a seen table must not read as camera-scored.
fn label_source(scoring: Scoring) -> &'static str {
    match scoring {
        Scoring::Camera => "softspin's success label from the camera",
        Scoring::Seen => "the simulator's success (`--score seen`: nothing recorded)",
    }
}

/// The note that ends every table scored from the ground truth (none for the camera's).
fn scoring_note(scoring: Scoring) -> &'static str {
    match scoring {
        Scoring::Camera => "",
        Scoring::Seen => {
            "\nScored with `--score seen`: nothing was recorded; each trial's reward is the \
             camera's modelled from the simulator's ground truth and its label the simulator's \
             success (so label and truth agree).\n"
        }
    }
}

/// The table as Markdown.
pub fn markdown(
    rows: &[Row],
    firsts: &[(String, Option<usize>)],
    generations: u64,
    popsize: usize,
    scoring: Scoring,
) -> String {
    let mut s = format!(
        "# Table I on the simulated rig\n\nCMA-ES, population {popsize}: {} generations, then one generation of {popsize} confirmation trials re-trying the most promising actions ({} trials per campaign); the chosen action is evaluated on fresh trials. \"label\" is {}, \"truth\" the simulator's.\n\n| action parameterisation | parameters | object | ours (label) | 95% Wilson | ours (truth) | paper |\n|---|---|---|---|---|---|---|\n",
        search_generations(generations),
        popsize as u64 * generations,
        label_source(scoring),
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
    s.push_str(&format!("\nTrial of the first labelled success in the full optimisation (trials and generations counted from 1 as the paper does, {popsize} per generation; a campaign's folders `gen000`, `gen001`, ... count from 0):\n\n| object | first success |\n|---|---|\n"));
    for (o, f) in firsts {
        s.push_str(&format!(
            "| {o} | {} |\n",
            f.map_or("none".to_string(), |k| format!(
                "trial {k} (generation {})",
                softspin_schemas::plan::paper_generation(k, popsize)
            ))
        ));
    }
    s + scoring_note(scoring)
}

/// What a row must show for the table to reproduce the paper (the paper's bars, and its
/// 5/10 for the screwdriver), on the camera's success labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bar {
    /// At most this many successes (the initialisation fails).
    AtMost(usize),
    /// At least this many (full optimisation works).
    AtLeast(usize),
}

impl Bar {
    /// Whether `successes` meets it.
    pub fn holds(self, successes: usize) -> bool {
        match self {
            Bar::AtMost(k) => successes <= k,
            Bar::AtLeast(k) => successes >= k,
        }
    }

    fn describe(self, trials: usize) -> String {
        match self {
            Bar::AtMost(k) => format!("<= {k}/{trials}"),
            Bar::AtLeast(k) => format!(">= {k}/{trials}"),
        }
    }
}

/// The row's bar, if it has one: the initialisation 0 on pens 1 to 3; full optimisation 9/10
/// on pens 1 to 3 and the brush, and the paper's 5/10 on the screwdriver (scaled to the
/// trials run).
pub fn bar(row: &Row) -> Option<Bar> {
    let n = row.ours.trials;
    let share = |p: usize| (p * n).div_ceil(10);
    match (row.parameterisation, row.object.as_str()) {
        ("Initialization", _) => Some(Bar::AtMost(0)),
        ("Full optimization (proposed)", "screwdriver") => Some(Bar::AtLeast(share(5))),
        ("Full optimization (proposed)", _) => Some(Bar::AtLeast(share(9))),
        _ => None,
    }
}

/// The table's last bar: on at least one unbalanced pen (2 or 3) the centre grasp is clearly
/// worse than full optimisation, by at least 3 successes in 10.
pub fn sd_clearly_worse(rows: &[Row]) -> bool {
    ["pen2", "pen3"].iter().any(|obj| {
        let of = |p: &str| {
            rows.iter()
                .find(|r| r.parameterisation == p && r.object == *obj)
        };
        match (
            of("No grasp optimization"),
            of("Full optimization (proposed)"),
        ) {
            (Some(sd), Some(full)) => {
                let margin = (3 * full.ours.trials).div_ceil(10);
                full.ours.label_successes >= sd.ours.label_successes + margin
            }
            _ => false,
        }
    })
}

/// One seed's Table I.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedTable {
    /// The seed of its optimisers and rig.
    pub seed: u64,
    /// Its rows, in [`run`]'s order.
    pub rows: Vec<Row>,
    /// Its first successes.
    pub firsts: FirstSuccesses,
}

impl SeedTable {
    /// Whether every bar holds in this seed.
    pub fn passes(&self) -> bool {
        self.rows
            .iter()
            .all(|r| bar(r).is_none_or(|b| b.holds(r.ours.label_successes)))
            && sd_clearly_worse(&self.rows)
    }
}

/// The camera model of the first campaign begun in a table's folder `dir` (or in one of its
/// seeds' folders), so that a table resumed without `--camera` keeps the one it began with.
pub fn kept_camera(dir: &Path) -> Option<String> {
    let campaigns_in = |d: &Path| -> Vec<std::path::PathBuf> {
        let mut found: Vec<_> = std::fs::read_dir(d)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_dir())
            .collect();
        found.sort();
        found
    };
    campaigns_in(dir)
        .into_iter()
        .flat_map(|d| {
            let mut inner = campaigns_in(&d);
            inner.insert(0, d);
            inner
        })
        .find_map(|d| campaign_loop::kept_camera(&d))
}

/// Folder of one seed's Table I inside a `softspin table1 --seeds` folder.
pub fn seed_dir(dir: &Path, seed: u64) -> std::path::PathBuf {
    dir.join(format!("seed-{seed}"))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// Table I over seeds as Markdown: per row the median, minimum and maximum successes and how
/// many seeds meet its bar; then the seeds meeting every bar, and the trials to the first
/// success per object.
pub fn seeds_markdown(
    tables: &[SeedTable],
    generations: u64,
    popsize: usize,
    scoring: Scoring,
) -> String {
    let k = tables.len();
    let seeds: Vec<String> = tables.iter().map(|t| t.seed.to_string()).collect();
    let mut s = format!(
        "# Table I on the simulated rig over {k} seeds\n\nSeeds {}; each as `softspin table1 --seed S` (its table in `seed-S/table1.md`): CMA-ES, population {popsize}, {} generations, then one of confirmation. Successes are {} (\"truth\": the simulator's).\n\n| action parameterisation | parameters | object | median | min | max | per seed | truth median | paper | bar | seeds meeting it |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        seeds.join(", "),
        search_generations(generations),
        label_source(scoring),
    );
    let Some(first) = tables.first() else {
        s.push_str("\n(no seeds)\n");
        return s + scoring_note(scoring);
    };
    for (i, r) in first.rows.iter().enumerate() {
        let same: Vec<&Row> = tables.iter().filter_map(|t| t.rows.get(i)).collect();
        let mut label: Vec<f64> = same.iter().map(|r| r.ours.label_successes as f64).collect();
        let mut truth: Vec<f64> = same.iter().map(|r| r.ours.truth_successes as f64).collect();
        let per: Vec<String> = same
            .iter()
            .map(|r| r.ours.label_successes.to_string())
            .collect();
        let (lo, hi) = label
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let (bar_text, meeting) = match bar(r) {
            Some(b) => (
                b.describe(r.ours.trials),
                format!(
                    "{} / {k}",
                    same.iter()
                        .filter(|r| b.holds(r.ours.label_successes))
                        .count()
                ),
            ),
            None => ("-".to_string(), "-".to_string()),
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} / {n} | {lo} | {hi} | {} | {} | {} | {bar_text} | {meeting} |\n",
            r.parameterisation,
            r.parameters,
            r.object,
            median(&mut label),
            per.join(" "),
            median(&mut truth),
            r.paper.map_or("-".to_string(), |p| format!("{p} / 10")),
            n = r.ours.trials,
        ));
    }
    let sd = tables.iter().filter(|t| sd_clearly_worse(&t.rows)).count();
    let all = tables.iter().filter(|t| t.passes()).count();
    s.push_str(&format!(
        "\n(s,d) clearly worse than full (by 3 in 10 or more) on pen 2 or pen 3: {sd} / {k} seeds.\n\n**Every bar met: {all} / {k} seeds.**\n\nTrial of the first labelled success in the full optimisation (1-based, {popsize} per generation; the paper saw the brush's and the screwdriver's in generation 4, trials 40 to 52):\n\n| object | median | min | max | per seed | seeds without one |\n|---|---|---|---|---|---|\n"
    ));
    for (i, (obj, _)) in first.firsts.iter().enumerate() {
        let all: Vec<Option<usize>> = tables
            .iter()
            .filter_map(|t| t.firsts.get(i).map(|f| f.1))
            .collect();
        let mut found: Vec<f64> = all.iter().flatten().map(|&v| v as f64).collect();
        let none = all.iter().filter(|f| f.is_none()).count();
        // A seed without a success counts as later than any with one.
        let mut ranked: Vec<f64> = all
            .iter()
            .map(|f| f.map_or(f64::INFINITY, |v| v as f64))
            .collect();
        let med = median(&mut ranked);
        found.sort_by(f64::total_cmp);
        let show = |v: Option<&f64>| v.map_or("none".to_string(), |v| v.to_string());
        let per: Vec<String> = all
            .iter()
            .map(|f| f.map_or("none".to_string(), |v| v.to_string()))
            .collect();
        s.push_str(&format!(
            "| {obj} | {} | {} | {} | {} | {none} |\n",
            if med.is_finite() {
                med.to_string()
            } else {
                "none".to_string()
            },
            show(found.first()),
            if none > 0 {
                "none".to_string()
            } else {
                show(found.last())
            },
            per.join(" "),
        ));
    }
    s + scoring_note(scoring)
}

/// Every row of every seed as CSV (one line per seed and row), for pandas or polars.
pub fn seeds_csv(tables: &[SeedTable]) -> String {
    let mut s = String::from(
        "seed,parameterisation,parameters,object,trials,label_successes,truth_successes,paper_successes,bar,meets_bar\n",
    );
    for t in tables {
        for r in &t.rows {
            let b = bar(r);
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{}\n",
                t.seed,
                r.parameterisation,
                r.parameters.replace(',', ";"),
                r.object,
                r.ours.trials,
                r.ours.label_successes,
                r.ours.truth_successes,
                r.paper.map_or(String::new(), |p| p.to_string()),
                b.map_or(String::new(), |b| b.describe(r.ours.trials)),
                b.map_or(String::new(), |b| b
                    .holds(r.ours.label_successes)
                    .to_string()),
            ));
        }
    }
    s
}
