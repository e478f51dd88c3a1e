//! A learning campaign as a Rerun recording: every candidate's reward per generation, the
//! best and mean, the successes, and the CMA-ES mean and step size each generation was
//! sampled with. The campaign stores only the optimiser's current state, so the history is
//! recovered by replaying CMA-ES from the campaign's settings with the rewards of each
//! generation's `scores.parquet` (as `optimize step` told them) and checked against
//! `state.json`; if they differ (a re-scored generation), only the current state is shown.

use crate::score::tables::read_trial_rows;
use softspin_schemas::action::Action;
use softspin_schemas::scores;
use std::path::{Path, PathBuf};

use rerun::{RecordingStream, TimeColumn};

use super::paths::*;
use super::{VizError, rerun_err};
use crate::optimize::campaign::{
    Best, CampaignSettings, RestartPoint, generation_dir, initial_optimiser,
};
use crate::optimize::cmaes::Cmaes;

/// One candidate's score.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateScore {
    /// Candidate id.
    pub id: String,
    /// Reward (`None` when its trial failed to score).
    pub reward: Option<f64>,
    /// Success label.
    pub success: bool,
    /// Held in every frame (`p_fall` 0).
    pub held_throughout: bool,
}

/// A scored generation.
#[derive(Debug, Clone, PartialEq)]
pub struct Generation {
    /// Generation index.
    pub generation: u64,
    /// Its candidates, in the scores table's order.
    pub candidates: Vec<CandidateScore>,
}

/// The mean and step size a generation was sampled with.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampling {
    /// Generation index.
    pub generation: u64,
    /// Mean, action units (servo deltas in degrees, catch delay in seconds, grasp in mm).
    pub mean: Vec<f64>,
    /// Step size (the optimiser's normalised units).
    pub sigma: f64,
}

/// What `softspin viz` shows of a campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignData {
    /// The folder.
    pub dir: PathBuf,
    /// `campaign.json`.
    pub settings: CampaignSettings,
    /// Generations with a scores table.
    pub generations: Vec<Generation>,
    /// Mean and step size per generation.
    pub history: Vec<Sampling>,
    /// The history was replayed and matches `state.json`.
    pub history_verified: bool,
    /// `best.json`, if any.
    pub best: Option<Best>,
    /// The best candidate's trial file, if it exists.
    pub best_trial: Option<PathBuf>,
    /// What could not be shown, and why.
    pub notes: Vec<String>,
}

fn read_json<T: for<'de> serde::Deserialize<'de>>(path: &Path) -> Result<T, VizError> {
    let err = |message: String| VizError::Input {
        path: path.into(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| err(format!("not valid: {e}")))
}

/// A generation's scores table.
fn read_scores(path: &Path, generation: u64) -> Result<Generation, VizError> {
    let rows = read_trial_rows(path)?;
    let candidates = rows
        .into_iter()
        .map(|r| CandidateScore {
            id: r.candidate,
            reward: r.reward,
            success: r.success.unwrap_or(false),
            held_throughout: r.p_fall == Some(0.0),
        })
        .collect();
    Ok(Generation {
        generation,
        candidates,
    })
}

/// Replays CMA-ES over the told generations; `None` when the replay does not reach `saved`.
fn replay(
    settings: &CampaignSettings,
    generations: &[Generation],
    saved: &Cmaes,
) -> Option<Vec<Sampling>> {
    let mut es = initial_optimiser(settings).ok()?;
    es.ask().ok()?;
    let mut history = Vec::new();
    let mut succeeded = false;
    let mut restart_point = RestartPoint::default();
    for g in 0..saved.generation() {
        history.push(Sampling {
            generation: g,
            mean: es.mean(),
            sigma: es.sigma(),
        });
        let gen_scores = generations.iter().find(|x| x.generation == g)?;
        let told: Option<Vec<(String, f64)>> = gen_scores
            .candidates
            .iter()
            .map(|c| c.reward.map(|r| (c.id.clone(), -r)))
            .collect();
        if !settings.restart_after.is_empty() {
            for c in &gen_scores.candidates {
                let (Some(r), Some(p)) = (c.reward, es.pending().iter().find(|p| p.id == c.id))
                else {
                    continue;
                };
                let action = Action::from_vector(&p.x, settings.space).ok()?;
                restart_point.offer(&c.id, r, c.held_throughout, action, g);
            }
        }
        es.tell(&told?).ok()?;
        let succeeds = gen_scores.candidates.iter().any(|c| c.success);
        if settings.narrows(succeeded, succeeds) {
            es.scale_sigma(settings.narrow_at_first_success);
        }
        succeeded |= succeeds;
        if settings.restarts(g, succeeded)
            && let Some(from) = restart_point.point()
        {
            settings.restart(&mut es, from).ok()?;
        }
        es.ask().ok()?;
    }
    history.push(Sampling {
        generation: saved.generation(),
        mean: es.mean(),
        sigma: es.sigma(),
    });
    (es == *saved).then_some(history)
}

/// Reads a campaign folder.
pub fn load(dir: &Path) -> Result<CampaignData, VizError> {
    let settings: CampaignSettings = read_json(&dir.join("campaign.json"))?;
    let mut notes = Vec::new();
    let mut generations = Vec::new();
    for g in 0.. {
        let gen_dir = generation_dir(dir, g);
        if !gen_dir.is_dir() {
            break;
        }
        let scores = gen_dir.join("scores.parquet");
        if scores.exists() {
            generations.push(read_scores(&scores, g)?);
        }
    }
    let state_path = dir.join("state.json");
    let saved = std::fs::read_to_string(&state_path)
        .map_err(|e| e.to_string())
        .and_then(|t| Cmaes::from_json(&t).map_err(|e| e.to_string()));
    let (history, history_verified) = match &saved {
        Ok(saved) => match replay(&settings, &generations, saved) {
            Some(h) => (h, true),
            None => {
                notes.push(format!(
                    "{}: replaying CMA-ES with the generations' scores does not reproduce it \
                     (re-scored generations?); only its current mean and step size are shown",
                    state_path.display()
                ));
                (
                    vec![Sampling {
                        generation: saved.generation(),
                        mean: saved.mean(),
                        sigma: saved.sigma(),
                    }],
                    false,
                )
            }
        },
        Err(e) => {
            notes.push(format!(
                "{}: {e}; the CMA-ES mean and step size are not shown",
                state_path.display()
            ));
            (Vec::new(), false)
        }
    };
    let best_path = dir.join("best.json");
    let best: Option<Best> = if best_path.exists() {
        Some(read_json(&best_path)?)
    } else {
        notes.push(format!(
            "{}: none yet (no generation told); no best trial to show",
            best_path.display()
        ));
        None
    };
    let best_trial = best.as_ref().and_then(|b| {
        let p = softspin_schemas::plan::trial_path(
            &generation_dir(dir, u64::from(b.generation)).join("trials"),
            &b.candidate,
        );
        if p.is_file() {
            Some(p)
        } else {
            notes.push(format!(
                "best trial {} is missing; its view is left out",
                p.display()
            ));
            None
        }
    });
    Ok(CampaignData {
        dir: dir.into(),
        settings,
        generations,
        history,
        history_verified,
        best,
        best_trial,
        notes,
    })
}

/// Names of the action's parameters, in the optimiser's order.
pub fn parameter_names(settings: &CampaignSettings) -> Vec<String> {
    let mut names: Vec<String> = (0..6).map(scores::servo_delta_deg).collect();
    names.push(scores::CATCH_DELAY_SECS.into());
    if settings.space.dimension() > 7 {
        names.push(scores::GRASP_OFFSET_MM.into());
    }
    names
}

/// [`parameter_names`] of the campaign in `dir`; the seven of the action without a grasp
/// offset when its `campaign.json` is not there (an evaluation's folder, or not yet written).
pub fn parameter_names_in(dir: &Path) -> Vec<String> {
    match read_json::<CampaignSettings>(&dir.join("campaign.json")) {
        Ok(settings) => parameter_names(&settings),
        Err(_) => {
            let mut names: Vec<String> = (0..6).map(scores::servo_delta_deg).collect();
            names.push(scores::CATCH_DELAY_SECS.into());
            names
        }
    }
}

fn series(
    rec: &RecordingStream,
    entity: &str,
    generations: &[u64],
    values: &[f64],
) -> Result<(), VizError> {
    if values.is_empty() {
        return Ok(());
    }
    let columns = rerun::Scalars::new(values.iter().copied())
        .columns_of_unit_batches()
        .map_err(rerun_err)?;
    rec.send_columns(
        entity,
        [TimeColumn::new_sequence(
            GENERATION,
            generations.iter().map(|g| *g as i64),
        )],
        columns,
    )
    .map_err(rerun_err)
}

fn line(rec: &RecordingStream, entity: &str, name: &str, c: [u8; 3]) -> Result<(), VizError> {
    rec.log_static(
        entity,
        &rerun::SeriesLines::new()
            .with_names([name])
            .with_colors([rerun::Color::from_rgb(c[0], c[1], c[2])])
            .with_widths([2.0]),
    )
    .map_err(rerun_err)
}

fn summary_markdown(data: &CampaignData) -> String {
    let s = &data.settings;
    let mut md = format!(
        "# Campaign {}\n\n`{}`\n\n- object **{}**, space {:?}, population {}, sigma0 {}, seed {}\n- {} generation(s) scored\n",
        s.name,
        data.dir.display(),
        s.object,
        s.space,
        s.popsize,
        s.sigma0,
        s.seed,
        data.generations.len()
    );
    if let Some(b) = &data.best {
        md += &format!(
            "- best: **{:.3}** by {} (generation {}): s = [{}] deg, d = {:.3} s, g = {:.1} mm\n",
            b.reward,
            b.candidate,
            b.generation,
            b.action
                .servo_deltas_deg
                .iter()
                .map(|v| format!("{v:.1}"))
                .collect::<Vec<_>>()
                .join(", "),
            b.action.catch_delay_secs,
            b.action.grasp_offset_mm
        );
    }
    md += if data.history_verified {
        "- CMA-ES mean and step size: replayed from the scores, matching state.json\n"
    } else {
        "- CMA-ES mean and step size: current state only\n"
    };
    if data.best_trial.is_some() {
        md += "- the best trial is the other recording in this file (recording panel)\n";
    }
    for n in &data.notes {
        md += &format!("- note: {n}\n");
    }
    md
}

/// Logs the campaign's plots and summary.
pub fn log_campaign(rec: &RecordingStream, data: &CampaignData) -> Result<(), VizError> {
    let gens: Vec<u64> = data.generations.iter().map(|g| g.generation).collect();
    let rewards: Vec<Vec<f64>> = data
        .generations
        .iter()
        .map(|g| g.candidates.iter().filter_map(|c| c.reward).collect())
        .collect();
    // Every candidate: one multi-valued sample per generation, drawn as points.
    let width = rewards.iter().map(Vec::len).max().unwrap_or(0);
    rec.log_static(
        CANDIDATE_REWARDS,
        &rerun::SeriesPoints::new()
            .with_names((0..width).map(|_| "candidate"))
            .with_colors((0..width).map(|_| rerun::Color::from_rgb(120, 120, 120)))
            .with_marker_sizes((0..width).map(|_| 3.0)),
    )
    .map_err(rerun_err)?;
    for (g, r) in gens.iter().zip(&rewards) {
        rec.reset_time();
        rec.set_time_sequence(GENERATION, *g as i64);
        rec.log(CANDIDATE_REWARDS, &rerun::Scalars::new(r.iter().copied()))
            .map_err(rerun_err)?;
    }
    let best: Vec<f64> = rewards
        .iter()
        .map(|r| r.iter().copied().fold(f64::NEG_INFINITY, f64::max))
        .collect();
    let mean: Vec<f64> = rewards
        .iter()
        .map(|r| r.iter().sum::<f64>() / r.len().max(1) as f64)
        .collect();
    let successes: Vec<f64> = data
        .generations
        .iter()
        .map(|g| g.candidates.iter().filter(|c| c.success).count() as f64)
        .collect();
    line(rec, BEST_REWARD, "best", [230, 40, 40])?;
    line(rec, MEAN_REWARD, "mean", [60, 130, 255])?;
    line(rec, SUCCESSES, "successes", [40, 200, 60])?;
    series(rec, BEST_REWARD, &gens, &best)?;
    series(rec, MEAN_REWARD, &gens, &mean)?;
    series(rec, SUCCESSES, &gens, &successes)?;

    let hg: Vec<u64> = data.history.iter().map(|h| h.generation).collect();
    line(rec, SIGMA, "step size", [170, 90, 220])?;
    series(
        rec,
        SIGMA,
        &hg,
        &data.history.iter().map(|h| h.sigma).collect::<Vec<_>>(),
    )?;
    let palette = [
        [230, 40, 40],
        [255, 140, 0],
        [40, 200, 60],
        [20, 140, 60],
        [60, 130, 255],
        [170, 90, 220],
        [90, 90, 90],
        [0, 170, 170],
    ];
    for (k, name) in parameter_names(&data.settings).iter().enumerate() {
        let entity = format!("{MEAN}/{name}");
        line(rec, &entity, name, palette[k % palette.len()])?;
        let v: Vec<f64> = data
            .history
            .iter()
            .map(|h| h.mean.get(k).copied().unwrap_or(f64::NAN))
            .collect();
        series(rec, &entity, &hg, &v)?;
    }
    rec.log_static(
        CAMPAIGN_SUMMARY,
        &rerun::TextDocument::from_markdown(summary_markdown(data)),
    )
    .map_err(rerun_err)
}
