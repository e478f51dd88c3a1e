//! A campaign folder as the notebooks read it: `campaign.json`, `best.json` and each scored
//! generation's `genNNN/scores.parquet` (the tables `softspin campaign` and `softspin score`
//! write). Only the fields the notebooks use are read.

use softspin_schemas::scores;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::NotebookError;
use crate::io::{Table, malformed, read_json};

/// `campaign.json`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Settings {
    /// Campaign name.
    pub name: String,
    /// Object learnt.
    pub object: String,
    /// Search space (`full` or `sd`).
    pub space: String,
    /// Population per generation.
    pub popsize: usize,
}

/// An action as JSON (`best.json`'s `action`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct ActionJson {
    /// Servo deltas, degrees.
    pub servo_deltas_deg: [f64; 6],
    /// Catch delay, seconds.
    pub catch_delay_secs: f64,
    /// Grasp offset, millimetres.
    pub grasp_offset_mm: f64,
}

/// `best.json`: the best action so far.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Best {
    /// The action.
    pub action: ActionJson,
    /// Its reward.
    pub reward: f64,
    /// Generation it came from.
    pub generation: u32,
    /// Candidate id.
    pub candidate: String,
}

/// One trial's row of a scores table.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialScore {
    /// Trial id (`campaign/candidate`).
    pub trial_id: String,
    /// Candidate id.
    pub candidate: String,
    /// Grasp offset g, millimetres.
    pub grasp_offset_mm: Option<f64>,
    /// Counted rotation, turns.
    pub r_rot_turns: Option<f64>,
    /// Fraction of frames not held.
    pub p_fall: Option<f64>,
    /// Reward.
    pub reward: Option<f64>,
    /// Success label.
    pub success: Option<bool>,
    /// Why scoring failed.
    pub error: Option<String>,
}

/// One scored generation.
#[derive(Debug, Clone, PartialEq)]
pub struct Generation {
    /// Index.
    pub index: u32,
    /// Its scores table.
    pub scores_path: PathBuf,
    /// Its trials, in table order.
    pub trials: Vec<TrialScore>,
}

/// A campaign's settings, best action and scored generations.
#[derive(Debug, Clone, PartialEq)]
pub struct Campaign {
    /// The folder.
    pub dir: PathBuf,
    /// `campaign.json`.
    pub settings: Settings,
    /// `best.json`, when a generation has been told.
    pub best: Option<Best>,
    /// Generations with a scores table, in order.
    pub generations: Vec<Generation>,
}

/// Folder of generation `g`.
pub fn generation_dir(campaign: &Path, g: u32) -> PathBuf {
    campaign.join(format!("gen{g:03}"))
}

/// Reads a scores table (`softspin score`'s per-trial table).
pub fn read_scores(path: &Path) -> Result<Vec<TrialScore>, NotebookError> {
    let t = Table::read(path, "run `softspin score` (or `softspin campaign`) first")?;
    let ids = t.strs(scores::TRIAL_ID)?;
    let cands = t.strs(scores::CANDIDATE)?;
    let g = t.f64s(scores::GRASP_OFFSET_MM)?;
    let r_rot = t.f64s(scores::R_ROT_TURNS)?;
    let p_fall = t.f64s(scores::P_FALL)?;
    let reward = t.f64s(scores::REWARD)?;
    let success = t.bools(scores::SUCCESS)?;
    let error = t.strs(scores::ERROR)?;
    let mut out = Vec::with_capacity(t.height());
    for i in 0..t.height() {
        let trial_id = ids[i]
            .clone()
            .ok_or_else(|| malformed(path, format!("row {i} has no trial_id")))?;
        let row = TrialScore {
            trial_id,
            candidate: cands[i].clone().unwrap_or_default(),
            grasp_offset_mm: g[i],
            r_rot_turns: r_rot[i],
            p_fall: p_fall[i],
            reward: reward[i],
            success: success[i],
            error: error[i].clone(),
        };
        if row.error.is_none() && (row.reward.is_none() || row.success.is_none()) {
            return Err(malformed(
                path,
                format!(
                    "trial {} has neither a reward and label nor an error",
                    row.trial_id
                ),
            ));
        }
        out.push(row);
    }
    Ok(out)
}

/// Loads a campaign folder.
pub fn load(dir: &Path) -> Result<Campaign, NotebookError> {
    let settings: Settings = read_json(
        &dir.join("campaign.json"),
        "not a campaign folder (`softspin campaign` or `softspin optimize init` writes it)",
    )?;
    let best_path = dir.join("best.json");
    let best = if best_path.exists() {
        Some(read_json(&best_path, "")?)
    } else {
        None
    };
    let mut generations = Vec::new();
    let mut g = 0;
    while generation_dir(dir, g).is_dir() {
        let path = generation_dir(dir, g).join("scores.parquet");
        if path.exists() {
            generations.push(Generation {
                index: g,
                trials: read_scores(&path)?,
                scores_path: path,
            });
        }
        g += 1;
    }
    if generations.is_empty() {
        return Err(NotebookError::Missing {
            path: generation_dir(dir, 0).join("scores.parquet"),
            hint: "no generation of this campaign has been scored; run `softspin campaign` or \
                   `softspin score` first"
                .into(),
        });
    }
    Ok(Campaign {
        dir: dir.into(),
        settings,
        best,
        generations,
    })
}
