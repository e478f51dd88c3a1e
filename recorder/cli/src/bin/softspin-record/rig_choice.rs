//! The rig a run records on, from `--rig`: `sim` (the built-in simulated rig, when this binary
//! is built with the `sim` feature) or the path of a lab's rig file (`RIG.toml`).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use softspin_recorder::record_plan::{RecordError, TrialStatus};
use softspin_schemas::plan::Plan;

/// What `--rig` named.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RigChoice {
    /// The built-in simulated rig.
    Sim,
    /// A real rig described by this rig file.
    File(PathBuf),
}

impl std::str::FromStr for RigChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "sim" {
            Ok(RigChoice::Sim)
        } else if s.ends_with(".toml") {
            Ok(RigChoice::File(PathBuf::from(s)))
        } else {
            Err(format!(
                "{s:?} is neither `sim` nor a rig file (RIG.toml); see README, \"Running on the real rig\""
            ))
        }
    }
}

/// Records `plan` into `out` on the chosen rig; `on_trial` reports each candidate.
pub fn record(
    rig: &RigChoice,
    plan: &Plan,
    out: &Path,
    seed: u64,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> anyhow::Result<Vec<TrialStatus>> {
    match rig {
        RigChoice::Sim => record_sim(plan, out, seed, on_trial),
        RigChoice::File(path) => {
            std::fs::metadata(path)
                .with_context(|| format!("cannot read rig file {}", path.display()))?;
            bail!(
                "rig file {}: this build has no real-rig drivers linked yet; record on the \
                 simulated rig with --rig sim",
                path.display()
            )
        }
    }
}

#[cfg(feature = "sim")]
fn record_sim(
    plan: &Plan,
    out: &Path,
    seed: u64,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> anyhow::Result<Vec<TrialStatus>> {
    softspin_sim::record_plan_sim(plan, out, seed, on_trial).map_err(|e: RecordError| e.into())
}

#[cfg(not(feature = "sim"))]
fn record_sim(
    _plan: &Plan,
    _out: &Path,
    _seed: u64,
    _on_trial: impl FnMut(usize, &TrialStatus),
) -> anyhow::Result<Vec<TrialStatus>> {
    bail!(
        "this softspin-record was built without the simulated rig (feature `sim`); use --rig RIG.toml"
    )
}
