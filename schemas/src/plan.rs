//! The JSON plan of one generation: what the optimiser writes and the recorder executes.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::action::{Action, OutOfBounds, SearchSpace};
use crate::atomic_file::write_atomically;

/// One candidate of a generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Candidate {
    /// Unique within the plan; also the trial's file stem, so letters, digits, `-` and `_` only.
    pub id: String,
    /// The action to execute.
    pub action: Action,
}

/// A generation's plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// Campaign name.
    pub campaign: String,
    /// Generation index, from 0.
    pub generation: u32,
    /// Object to spin (`pen1`, `pen2`, `pen3`, `brush`, `screwdriver`).
    pub object: String,
    /// Search space the candidates come from.
    pub space: SearchSpace,
    /// The candidates, in execution order.
    pub candidates: Vec<Candidate>,
}

/// Why a plan file was refused.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The file could not be read.
    #[error("cannot read plan {path}: {source}")]
    Read {
        /// Plan file.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// Not valid plan JSON.
    #[error("plan {path} is not a valid plan: {source} (see schemas/README.md for the format)")]
    Parse {
        /// Plan file.
        path: PathBuf,
        /// Underlying error.
        source: serde_json::Error,
    },
    /// An action is outside the bounds.
    #[error("plan {path}: candidate {candidate}: {source}")]
    Bounds {
        /// Plan file.
        path: PathBuf,
        /// Candidate id.
        candidate: String,
        /// Which parameter.
        source: OutOfBounds,
    },
    /// Structural problem: duplicate or unusable ids, no candidates, g set in the (s,d) space.
    #[error("plan {path}: {problem}")]
    Invalid {
        /// Plan file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The plan could not be written.
    #[error("cannot write plan {path}: {source}")]
    Write {
        /// Plan file.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
}

/// Objects the rig knows.
pub const OBJECTS: [&str; 5] = ["pen1", "pen2", "pen3", "brush", "screwdriver"];

/// The generation, counted from 1 as the paper counts ("generation 4": trials 40 to 52 of 13),
/// that holds the 1-based `trial` of a campaign of `popsize` per generation; a campaign's
/// folders (`gen000`, ...) count from 0.
pub fn paper_generation(trial: usize, popsize: usize) -> usize {
    trial.saturating_sub(1) / popsize.max(1) + 1
}

/// The file a candidate's trial is written to in a generation's trials folder.
pub fn trial_path(trials_dir: &Path, candidate_id: &str) -> PathBuf {
    trials_dir.join(format!("{candidate_id}.mcap"))
}

/// True when `id` is usable as a file stem.
pub fn is_valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 100
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl Plan {
    /// Reads and validates a plan file.
    pub fn load(path: &Path) -> Result<Plan, PlanError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlanError::Read {
            path: path.to_owned(),
            source,
        })?;
        let plan: Plan = serde_json::from_str(&text).map_err(|source| PlanError::Parse {
            path: path.to_owned(),
            source,
        })?;
        plan.validate(path)?;
        Ok(plan)
    }

    /// Checks ids, object, bounds and the search space; `path` names the file in errors.
    pub fn validate(&self, path: &Path) -> Result<(), PlanError> {
        let invalid = |problem: String| PlanError::Invalid {
            path: path.to_owned(),
            problem,
        };
        if !is_valid_id(&self.campaign) {
            return Err(invalid(format!(
                "campaign name {:?} must be letters, digits, '-' or '_'",
                self.campaign
            )));
        }
        if !OBJECTS.contains(&self.object.as_str()) {
            return Err(invalid(format!(
                "unknown object {:?}; expected one of {}",
                self.object,
                OBJECTS.join(", ")
            )));
        }
        if self.candidates.is_empty() {
            return Err(invalid("the plan has no candidates".into()));
        }
        let mut seen = std::collections::BTreeSet::new();
        for c in &self.candidates {
            if !is_valid_id(&c.id) {
                return Err(invalid(format!(
                    "candidate id {:?} must be letters, digits, '-' or '_'",
                    c.id
                )));
            }
            if !seen.insert(c.id.as_str()) {
                return Err(invalid(format!("candidate id {:?} appears twice", c.id)));
            }
            c.action.validate().map_err(|source| PlanError::Bounds {
                path: path.to_owned(),
                candidate: c.id.clone(),
                source,
            })?;
            if self.space == SearchSpace::Sd && c.action.grasp_offset_mm != 0.0 {
                return Err(invalid(format!(
                    "candidate {}: the (s,d) space grasps at the centre, but grasp_offset_mm = {}",
                    c.id, c.action.grasp_offset_mm
                )));
            }
        }
        Ok(())
    }

    /// Writes the plan as pretty JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<(), PlanError> {
        let mut text = serde_json::to_string_pretty(self).map_err(|source| PlanError::Parse {
            path: path.to_owned(),
            source,
        })?;
        text.push('\n');
        write_atomically(path, text.as_bytes()).map_err(|source| PlanError::Write {
            path: path.to_owned(),
            source,
        })
    }
}
