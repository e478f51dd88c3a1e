//! The tables `softspin report` needs that a campaign does not already hold, made with the
//! analysis code, then handed to the notebooks (`softspin-notebooks`, which only reads tables):
//!
//! - traces: one fresh trial of [`Action::INITIAL`] and one of the campaign's best action,
//!   recorded on the simulated rig and scored (`OUT/inputs/NAME/traces_scores.parquet`,
//!   `traces_frames.parquet`);
//! - sensitivity: every scored trial re-scored over a grid of λ and n
//!   (`OUT/inputs/sensitivity.parquet`). n and λ only enter after segmentation and the PCA (a
//!   frame is held when its box-filtered cloud has more than n points; the reward is
//!   `r_rot - λ p_fall`), so each trial's per-frame state is taken once, from the
//!   generation's `frames.parquet` or, where that is missing, by re-scoring its trials with
//!   the campaign's segmentation cache, and [`reward::reward`] is applied per setting;
//! - Table I: `DIR/table1.json`, which `softspin table1` writes beside `table1.md`
//!   ([`table1_result`]).

use softspin_schemas::scores;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

use polars::prelude::*;
use softspin_notebooks::report::ReportInputs;
use softspin_notebooks::sensitivity::SensitivityInput;
use softspin_notebooks::table1::{FirstSuccess, Table1Result, Table1Row};
use softspin_notebooks::theta_traces::TracesInput;
use softspin_recorder::record_plan::{RecordError, trial_path};
use softspin_schemas::action::{Action, SearchSpace};
use softspin_schemas::plan::{Candidate, Plan};
use softspin_sim::record_plan_sim;

use softspin_analysis::optimize::campaign::{Best, CampaignSettings, generation_dir};
use softspin_analysis::score::batch::{find_trials, score_all};
use softspin_analysis::score::config::ScoreConfig;
use softspin_analysis::score::reward::{self, FrameState};
use softspin_analysis::score::tables::{TableError, frames_frame, trials_frame, write_table};

/// The λ values of the sensitivity grid.
pub const LAMBDAS: [f64; 5] = [0.0, 0.5, 1.0, 2.0, 4.0];
/// The n values (points) of the sensitivity grid.
pub const N_POINTS: [usize; 5] = [100, 250, 500, 1000, 2000];

/// How to prepare the inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Seed of the simulated rig for the traced trials.
    pub seed: u64,
    /// Trials scored in parallel.
    pub jobs: usize,
    /// Record and score the traces (about a minute per campaign).
    pub traces: bool,
    /// Keep the traced trials' MCAP files (about 85 MB each) in `OUT/inputs/NAME/trials`.
    pub keep_trials: bool,
}

/// Why the inputs could not be prepared.
#[derive(Debug, thiserror::Error)]
pub enum ReportInputError {
    /// A campaign file is missing or malformed.
    #[error("cannot read {path}: {message}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// Two campaign folders hold campaigns of the same name.
    #[error("{first} and {second} both hold a campaign named {name:?}; report them separately")]
    DuplicateName {
        /// First folder.
        first: PathBuf,
        /// Second folder.
        second: PathBuf,
        /// The name.
        name: String,
    },
    /// Recording a traced trial failed.
    #[error("recording the traces of campaign {campaign}: {source}")]
    Record {
        /// Campaign.
        campaign: String,
        /// Underlying error (boxed: a recording error is large, and rare here).
        #[source]
        source: Box<RecordError>,
    },
    /// A trial could not be scored.
    #[error("scoring {path}: {message}")]
    Score {
        /// The trial or table.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A table could not be written.
    #[error(transparent)]
    Table(#[from] TableError),
    /// A folder could not be made or cleaned.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The folder.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
}

fn read_json<T: for<'de> serde::Deserialize<'de>>(path: &Path) -> Result<T, ReportInputError> {
    let read = |message: String| ReportInputError::Read {
        path: path.into(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| read(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| read(e.to_string()))
}

/// Prepares every input under `out/inputs` and returns what the notebooks read.
pub fn prepare(
    campaigns: &[PathBuf],
    table1: Option<&Path>,
    out: &Path,
    options: &Options,
    progress: &mut dyn FnMut(&str),
) -> Result<ReportInputs, ReportInputError> {
    let inputs = out.join("inputs");
    std::fs::create_dir_all(&inputs).map_err(|source| ReportInputError::Write {
        path: inputs.clone(),
        source,
    })?;
    let mut settings = Vec::new();
    for dir in campaigns {
        let path = dir.join("campaign.json");
        if !path.exists() {
            return Err(ReportInputError::Read {
                path,
                message: "missing: not a campaign folder (`softspin campaign` and `softspin \
                          optimize init` write it)"
                    .into(),
            });
        }
        let s: CampaignSettings = read_json(&path)?;
        if let Some((first, _)) = settings
            .iter()
            .find(|(_, o): &&(PathBuf, CampaignSettings)| o.name == s.name)
        {
            return Err(ReportInputError::DuplicateName {
                first: first.clone(),
                second: dir.clone(),
                name: s.name,
            });
        }
        settings.push((dir.clone(), s));
    }
    let mut traces = Vec::new();
    if options.traces {
        for (dir, s) in &settings {
            if let Some(rig) = crate::rig_recorder::recorded_on(dir) {
                // Fresh trials on a real rig need its operator and move the arm: the report
                // works from what the campaign recorded.
                progress(&format!(
                    "{}: recorded on the real rig {}; no fresh traces are recorded for it (the \
                     traces plot leaves it out)",
                    s.name,
                    rig.display()
                ));
                continue;
            }
            progress(&format!(
                "{}: recording one trial of the initial and one of the best action",
                s.name
            ));
            traces.push(record_traces(dir, s, &inputs.join(&s.name), options)?);
        }
    }
    progress("re-scoring the campaigns over the lambda and n grid");
    let sensitivity = sensitivity(&settings, &inputs.join("sensitivity.parquet"), options.jobs)?;
    let table1 = table1.map(|p| {
        if p.is_dir() {
            p.join(softspin_notebooks::table1::FILE_NAME)
        } else {
            p.to_path_buf()
        }
    });
    Ok(ReportInputs {
        campaigns: campaigns.to_vec(),
        traces,
        sensitivity: Some(sensitivity),
        table1,
    })
}

/// Records and scores one trial of the initial action and one of the campaign's action
/// (`chosen.json`'s when it was confirmed, else `best.json`'s).
fn record_traces(
    dir: &Path,
    settings: &CampaignSettings,
    out: &Path,
    options: &Options,
) -> Result<TracesInput, ReportInputError> {
    let best_path = dir.join("best.json");
    let mut candidates = vec![Candidate {
        id: "initial".into(),
        action: Action::INITIAL,
    }];
    // A confirmed campaign hands over chosen.json's action; otherwise the best-rewarded trial's.
    let chosen_path = dir.join("chosen.json");
    if chosen_path.exists() {
        let chosen: softspin_analysis::optimize::confirm::Chosen = read_json(&chosen_path)?;
        candidates.push(Candidate {
            id: "best".into(),
            action: chosen.action,
        });
    } else if best_path.exists() {
        let best: Best = read_json(&best_path)?;
        candidates.push(Candidate {
            id: "best".into(),
            action: best.action,
        });
    }
    let plan = Plan {
        campaign: format!("{}-report", settings.name),
        generation: 0,
        object: settings.object.clone(),
        space: SearchSpace::Full,
        candidates,
    };
    // Recorded afresh every time: best.json may have changed since the last report.
    let trials_dir = out.join("trials");
    let write_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ReportInputError::Write { path, source }
    };
    if trials_dir.exists() {
        std::fs::remove_dir_all(&trials_dir).map_err(write_err(&trials_dir))?;
    }
    record_plan_sim(&plan, &trials_dir, options.seed, |_, _| {}).map_err(|source| {
        ReportInputError::Record {
            campaign: settings.name.clone(),
            source: Box::new(source),
        }
    })?;
    let paths: Vec<PathBuf> = plan
        .candidates
        .iter()
        .map(|c| trial_path(&trials_dir, &c.id))
        .collect();
    let results = score_all(
        &paths,
        &ScoreConfig::default(),
        None,
        &softspin_analysis::score::batch::default_segmenters(options.jobs),
        options.jobs,
        &|_| {},
    )
    .map_err(|e| ReportInputError::Score {
        path: trials_dir.clone(),
        message: e.to_string(),
    })?;
    if let Some(failed) = results.iter().find(|r| r.row.error.is_some()) {
        return Err(ReportInputError::Score {
            path: failed.row.path.clone().into(),
            message: failed.row.error.clone().unwrap_or_default(),
        });
    }
    let table_err = |path: &Path| {
        let path = path.to_path_buf();
        move |e: PolarsError| ReportInputError::Score {
            path,
            message: e.to_string(),
        }
    };
    let scores = out.join("traces_scores.parquet");
    let frames = out.join("traces_frames.parquet");
    let rows: Vec<_> = results.iter().map(|r| r.row.clone()).collect();
    write_table(
        &mut trials_frame(&rows).map_err(table_err(&scores))?,
        &scores,
    )?;
    let per: Vec<_> = results
        .iter()
        .map(|r| (r.row.trial_id.clone(), r.frames.clone()))
        .collect();
    write_table(
        &mut frames_frame(&per).map_err(table_err(&frames))?,
        &frames,
    )?;
    if !options.keep_trials {
        std::fs::remove_dir_all(&trials_dir).map_err(write_err(&trials_dir))?;
    }
    Ok(TracesInput {
        campaign: settings.name.clone(),
        object: settings.object.clone(),
        scores,
        frames,
    })
}

/// One trial's per-frame state: `(box-filtered points, theta_z wrapped)` per frame.
type FrameStates = Vec<(u32, Option<f64>)>;

/// The scored trials (no error) of a generation's scores table, by trial id.
fn scored_trials(path: &Path) -> Result<HashSet<String>, ReportInputError> {
    let bad = |message: String| ReportInputError::Read {
        path: path.into(),
        message,
    };
    let file = std::fs::File::open(path).map_err(|e| bad(e.to_string()))?;
    let df = ParquetReader::new(file)
        .finish()
        .map_err(|e| bad(format!("not a Parquet table ({e})")))?;
    let col = |name: &str| {
        df.column(name)
            .and_then(|c| c.str().cloned())
            .map_err(|e| bad(format!("column {name:?}: {e}")))
    };
    let (ids, errors) = (col(scores::TRIAL_ID)?, col(scores::ERROR)?);
    Ok(ids
        .iter()
        .zip(errors.iter())
        .filter(|(_, e)| e.is_none())
        .filter_map(|(id, _)| id.map(str::to_string))
        .collect())
}

/// Per-frame states from a `frames.parquet`, trials in table order.
fn states_from_frames(path: &Path) -> Result<Vec<(String, FrameStates)>, ReportInputError> {
    let bad = |message: String| ReportInputError::Read {
        path: path.into(),
        message,
    };
    let file = std::fs::File::open(path).map_err(|e| bad(e.to_string()))?;
    let df = ParquetReader::new(file)
        .finish()
        .map_err(|e| bad(format!("not a Parquet table ({e})")))?;
    let ids = df
        .column(scores::TRIAL_ID)
        .and_then(|c| c.str().cloned())
        .map_err(|e| bad(format!("column \"trial_id\": {e}")))?;
    let points = df
        .column(scores::POINTS)
        .and_then(|c| c.cast(&DataType::UInt32))
        .and_then(|c| c.u32().cloned())
        .map_err(|e| bad(format!("column \"points\": {e}")))?;
    let theta = df
        .column(scores::THETA_Z_RAD)
        .and_then(|c| c.f64().cloned())
        .map_err(|e| bad(format!("column \"theta_z_rad\": {e}")))?;
    let mut out: Vec<(String, FrameStates)> = Vec::new();
    for ((id, p), th) in ids.iter().zip(points.iter()).zip(theta.iter()) {
        let id = id.ok_or_else(|| bad("a row has no trial_id".into()))?;
        let p = p.ok_or_else(|| bad(format!("trial {id}: a row has no points")))?;
        match out.last_mut() {
            Some((last, states)) if last == id => states.push((p, th)),
            _ => out.push((id.to_string(), vec![(p, th)])),
        }
    }
    Ok(out)
}

/// Per-frame states by re-scoring a generation's trials (masks from the campaign's cache).
fn states_from_trials(
    gen_dir: &Path,
    cache: &Path,
    jobs: usize,
) -> Result<Vec<(String, FrameStates)>, ReportInputError> {
    let trials_dir = gen_dir.join("trials");
    let trials =
        find_trials(std::slice::from_ref(&trials_dir)).map_err(|e| ReportInputError::Read {
            path: gen_dir.join("frames.parquet"),
            message: format!("missing, and the trials cannot be re-scored instead: {e}"),
        })?;
    let results = score_all(
        &trials,
        &ScoreConfig::default(),
        Some(cache),
        &softspin_analysis::score::batch::default_segmenters(jobs),
        jobs,
        &|_| {},
    )
    .map_err(|e| ReportInputError::Score {
        path: trials_dir.clone(),
        message: e.to_string(),
    })?;
    Ok(results
        .into_iter()
        .filter(|r| r.row.error.is_none())
        .map(|r| {
            let states = r
                .frames
                .iter()
                .map(|f| (f.points as u32, f.theta_rad.map(|t| t.2)))
                .collect();
            (r.row.trial_id, states)
        })
        .collect())
}

/// One trial's reward terms for every (λ, n) of the grid: `(λ, n, terms)`.
pub fn rescore_grid(
    states: &[(u32, Option<f64>)],
    base: &ScoreConfig,
) -> Vec<(f64, usize, reward::RewardTerms)> {
    let mut out = Vec::new();
    for &lambda in &LAMBDAS {
        for &n in &N_POINTS {
            let frames: Vec<FrameState> = states
                .iter()
                .map(|&(points, theta)| FrameState {
                    held: points as usize > n,
                    theta_z_rad: theta,
                })
                .collect();
            out.push((
                lambda,
                n,
                reward::reward(&frames, lambda, base.success_min_turns),
            ));
        }
    }
    out
}

/// Re-scores every scored trial of the campaigns over the grid and writes the table.
fn sensitivity(
    campaigns: &[(PathBuf, CampaignSettings)],
    path: &Path,
    jobs: usize,
) -> Result<SensitivityInput, ReportInputError> {
    let base = ScoreConfig::default();
    /// One trial re-scored with one setting.
    struct Row {
        campaign: String,
        generation: u32,
        trial_id: String,
        lambda: f64,
        n_points: u32,
        terms: reward::RewardTerms,
    }
    let mut rows: Vec<Row> = Vec::new();
    let (mut from_frames, mut from_trials) = (0, 0);
    for (dir, s) in campaigns {
        let mut g = 0u64;
        while generation_dir(dir, g).is_dir() {
            let gen_dir = generation_dir(dir, g);
            let scores = gen_dir.join("scores.parquet");
            if scores.exists() {
                let keep = scored_trials(&scores)?;
                let frames = gen_dir.join("frames.parquet");
                let (states, source) = if frames.exists() {
                    from_frames += 1;
                    (states_from_frames(&frames)?, frames)
                } else {
                    from_trials += 1;
                    let trials = gen_dir.join("trials");
                    (
                        states_from_trials(&gen_dir, &dir.join("cache"), jobs)?,
                        trials,
                    )
                };
                let found: HashSet<&String> = states.iter().map(|(id, _)| id).collect();
                if let Some(id) = keep.iter().find(|id| !found.contains(id)) {
                    return Err(ReportInputError::Read {
                        path: source,
                        message: format!(
                            "no per-frame state of trial {id}, which {} scores",
                            scores.display()
                        ),
                    });
                }
                for (id, st) in states.iter().filter(|(id, _)| keep.contains(id)) {
                    for (lambda, n, terms) in rescore_grid(st, &base) {
                        rows.push(Row {
                            campaign: s.name.clone(),
                            generation: g as u32,
                            trial_id: id.clone(),
                            lambda,
                            n_points: n as u32,
                            terms,
                        });
                    }
                }
            }
            g += 1;
        }
    }
    let mut df = DataFrame::new(
        rows.len(),
        vec![
            Column::new(
                scores::CAMPAIGN.into(),
                rows.iter().map(|r| r.campaign.clone()).collect::<Vec<_>>(),
            ),
            Column::new(
                scores::GENERATION.into(),
                rows.iter().map(|r| r.generation).collect::<Vec<_>>(),
            ),
            Column::new(
                scores::TRIAL_ID.into(),
                rows.iter().map(|r| r.trial_id.clone()).collect::<Vec<_>>(),
            ),
            Column::new(
                "lambda".into(),
                rows.iter().map(|r| r.lambda).collect::<Vec<_>>(),
            ),
            Column::new(
                "n_points".into(),
                rows.iter().map(|r| r.n_points).collect::<Vec<_>>(),
            ),
            Column::new(
                scores::R_ROT_TURNS.into(),
                rows.iter().map(|r| r.terms.r_rot).collect::<Vec<_>>(),
            ),
            Column::new(
                scores::P_FALL.into(),
                rows.iter().map(|r| r.terms.p_fall).collect::<Vec<_>>(),
            ),
            Column::new(
                scores::REWARD.into(),
                rows.iter().map(|r| r.terms.reward).collect::<Vec<_>>(),
            ),
            Column::new(
                scores::SUCCESS.into(),
                rows.iter().map(|r| r.terms.success).collect::<Vec<_>>(),
            ),
            Column::new(
                "reference".into(),
                rows.iter()
                    .map(|r| r.lambda == base.lambda && r.n_points as usize == base.n_points)
                    .collect::<Vec<_>>(),
            ),
        ],
    )
    .map_err(|e| ReportInputError::Score {
        path: path.into(),
        message: e.to_string(),
    })?;
    write_table(&mut df, path)?;
    Ok(SensitivityInput {
        table: path.into(),
        source: format!(
            "λ in {LAMBDAS:?}, n in {N_POINTS:?} points; per-frame state from frames.parquet \
             for {from_frames} generation(s), re-scored from the trials (segmentation from the campaign's \
             cache) for {from_trials}"
        ),
    })
}

/// Table I's result in the form the notebooks read (`table1.json`).
pub fn table1_result(
    rows: &[crate::table1::Row],
    firsts: &[(String, Option<usize>)],
    generations: u64,
    popsize: usize,
) -> Table1Result {
    Table1Result {
        generations,
        popsize,
        rows: rows
            .iter()
            .map(|r| Table1Row {
                parameterisation: r.parameterisation.into(),
                parameters: r.parameters.into(),
                object: r.object.clone(),
                trials: r.ours.trials,
                label_successes: r.ours.label_successes,
                truth_successes: r.ours.truth_successes,
                failed: r.ours.failed,
                paper_successes: r.paper.map(|p| p as usize),
                paper_trials: 10,
            })
            .collect(),
        first_successes: firsts
            .iter()
            .map(|(object, trial)| FirstSuccess {
                object: object.clone(),
                trial: *trial,
            })
            .collect(),
    }
}

/// Writes `dir/table1.json` atomically.
pub fn write_table1_json(dir: &Path, result: &Table1Result) -> Result<PathBuf, ReportInputError> {
    let path = dir.join(softspin_notebooks::table1::FILE_NAME);
    let write = |source: std::io::Error| ReportInputError::Write {
        path: path.clone(),
        source,
    };
    let mut text =
        serde_json::to_string_pretty(result).map_err(|e| write(std::io::Error::other(e)))?;
    text.push('\n');
    softspin_schemas::atomic_file::write_atomically(&path, text.as_bytes()).map_err(write)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_holds_the_default_setting_and_n_only_moves_labels() {
        let base = ScoreConfig::default();
        // Held with 600 points while turning a full turn in 40 steps.
        let states: Vec<(u32, Option<f64>)> = (0..=40)
            .map(|i| {
                (
                    600,
                    Some(reward::wrap(i as f64 * std::f64::consts::TAU / 40.0)),
                )
            })
            .collect();
        let grid = rescore_grid(&states, &base);
        assert_eq!(grid.len(), LAMBDAS.len() * N_POINTS.len());
        let at = |l: f64, n: usize| {
            grid.iter()
                .find(|(a, b, _)| *a == l && *b == n)
                .map(|(_, _, t)| t.clone())
                .unwrap()
        };
        let reference = at(base.lambda, base.n_points);
        assert!(reference.success && (reference.r_rot - 1.0).abs() < 1e-9);
        // Above 600 points nothing is held: no rotation counted, no success.
        let strict = at(base.lambda, 1000);
        assert!(!strict.success && strict.p_fall == 1.0);
        // λ moves the reward only.
        assert_eq!(at(4.0, 1000).success, strict.success);
        assert!((at(4.0, 1000).reward - (strict.r_rot - 4.0)).abs() < 1e-12);
    }

    #[test]
    fn table1_json_round_trips_through_the_notebooks_reader() {
        let rows = vec![crate::table1::Row {
            parameterisation: "Initialization",
            parameters: "none",
            object: "pen1".into(),
            ours: crate::evaluate::Evaluation {
                trials: 10,
                label_successes: 2,
                truth_successes: 3,
                truth_trials: 10,
                operator_successes: 0,
                operator_trials: 0,
                failed: 0,
            },
            paper: Some(0),
        }];
        let dir = std::env::temp_dir().join(format!("softspin-t1-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = table1_result(&rows, &[("pen1".into(), Some(14))], 10, 13);
        let path = write_table1_json(&dir, &r).unwrap();
        assert_eq!(softspin_notebooks::table1::load(&path).unwrap(), r);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
