//! `softspin optimize`: CMA-ES over the action, one generation at a time.

use super::*;

/// The `optimize` subcommands.
#[derive(Subcommand, Debug)]
pub enum OptimizeCommand {
    /// Start a campaign: CMA-ES from the hand-crafted initial action; writes generation 0's
    /// plan (record it with `softspin-record run --plan CAMPAIGN/gen000/plan.json`).
    Init(InitArgs),
    /// Tell the pending generation's scores and write the next generation's plan.
    Step(StepArgs),
    /// After the last generation: write the next confirmation round's plan
    /// (CAMPAIGN/confirm/plan.json, then confirm/round-2/..., a race's rounds), one population's
    /// worth of trials in all re-trying the most promising actions (successful candidates
    /// whose neighbours also succeeded, and the CMA-ES mean). Record and score each round
    /// into its folder's scores.parquet and run this again; then `optimize choose`.
    Confirm(ConfirmArgs),
    /// Choose the action with the best success rate in the scored confirmation trials and
    /// write CAMPAIGN/chosen.json (`softspin eval --action chosen` reads it).
    Choose(ChooseArgs),
}

/// Start a campaign: CMA-ES from the hand-crafted initial action; writes generation 0's
/// plan (record it with `softspin-record run --plan CAMPAIGN/gen000/plan.json`).
#[derive(Debug, clap::Args)]
pub struct InitArgs {
    /// Object to learn.
    #[arg(long)]
    pub object: String,
    /// `full` searches (s, d, g); `sd` keeps the grasp at the centre.
    #[arg(long, value_enum, default_value = "full")]
    pub space: SpaceArg,
    /// Candidates per generation (the paper: 13).
    #[arg(long, default_value_t = 13, value_parser = at_least(2))]
    pub popsize: usize,
    #[command(flatten)]
    pub steps: crate::StepArgs,
    /// How the confirmation (--confirm, `optimize confirm`) spends its population of trials:
    /// `race` (the mean and the top 3 candidates twice each, the 2 leading twice more, the
    /// leader once more) or `fixed` (the top 3 four times each, the mean once, as campaigns made before the race ran).
    #[arg(long, value_enum, default_value = "race")]
    pub confirmation: ConfirmationArg,
    /// Optimiser seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Campaign folder (its name is the campaign's name).
    #[arg(long)]
    pub out: PathBuf,
}

/// Tell the pending generation's scores and write the next generation's plan.
#[derive(Debug, clap::Args)]
pub struct StepArgs {
    /// Campaign folder.
    pub campaign: PathBuf,
    /// Scores table (default: CAMPAIGN/genNNN/scores.parquet of the pending generation).
    #[arg(long)]
    pub scores: Option<PathBuf>,
}

/// After the last generation: write the next confirmation round's plan (see the subcommand).
#[derive(Debug, clap::Args)]
pub struct ConfirmArgs {
    /// Campaign folder.
    pub campaign: PathBuf,
}

/// Choose the action with the best success rate in the scored confirmation trials and
/// write CAMPAIGN/chosen.json (`softspin eval --action chosen` reads it).
#[derive(Debug, clap::Args)]
pub struct ChooseArgs {
    /// Campaign folder.
    pub campaign: PathBuf,
}

/// Runs an `optimize` subcommand.
pub fn run(command: OptimizeCommand) -> anyhow::Result<bool> {
    match command {
        OptimizeCommand::Init(InitArgs {
            object,
            space,
            popsize,
            steps,
            confirmation,
            seed,
            out,
        }) => {
            let settings =
                campaign_settings(object, space, popsize, &steps, confirmation, seed, &out)?;
            let plan = softspin_analysis::optimize::campaign::init(&out, &settings)?;
            eprintln!(
                "campaign {}: generation 0's plan is {}",
                out.display(),
                plan.display()
            );
            Ok(true)
        }
        OptimizeCommand::Step(StepArgs {
            campaign: dir,
            scores,
        }) => {
            let plan = softspin_analysis::optimize::campaign::step(&dir, scores.as_deref())?;
            eprintln!(
                "campaign {}: next plan is {}",
                dir.display(),
                plan.display()
            );
            Ok(true)
        }
        OptimizeCommand::Confirm(ConfirmArgs { campaign: dir }) => {
            use softspin_analysis::optimize::confirm;
            let (settings, told) = softspin_analysis::optimize::campaign::settings_and_told(&dir)?;
            // The first round's plan is checked even when every round is scored.
            confirm::write_plan(&dir, &settings, told)?;
            match confirm::next_round(&dir, &settings, told)? {
                Some(confirm::NextRound { dir: round, .. }) => eprintln!(
                    "campaign {}: the next confirmation round's plan (generations 0..{told}) is \
                     {}; record it into {} and score it into {}, then run this again",
                    dir.display(),
                    round.join("plan.json").display(),
                    round.join("trials").display(),
                    round.join("scores.parquet").display()
                ),
                None => eprintln!(
                    "campaign {}: every confirmation round is scored; run `softspin optimize \
                     choose {}`",
                    dir.display(),
                    dir.display()
                ),
            }
            Ok(true)
        }
        OptimizeCommand::Choose(ChooseArgs { campaign: dir }) => {
            let (settings, told) = softspin_analysis::optimize::campaign::settings_and_told(&dir)?;
            let c = softspin_analysis::optimize::confirm::write_chosen(&dir, &settings, told)?;
            eprintln!(
                "campaign {}: chose {} ({}/{} confirmation trials successful, mean reward {:.3}); written to {}",
                dir.display(),
                c.source,
                c.successes,
                c.trials,
                c.mean_reward,
                dir.join("chosen.json").display()
            );
            Ok(true)
        }
    }
}
