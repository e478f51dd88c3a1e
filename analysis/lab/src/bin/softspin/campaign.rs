//! `softspin campaign`: The learning loop on the simulated rig: record, score and step each generation. Killed

use super::*;

/// The learning loop on the simulated rig: record, score and step each generation. Killed
/// and run again, it continues and ends as an uninterrupted run would.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Rig to record on.
    #[arg(long, value_parser = ["sim"], default_value = "sim")]
    pub rig: String,
    /// Object to learn.
    #[arg(long)]
    pub object: String,
    /// Generations to run (the paper: 10; at least 1).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub generations: u64,
    /// `full` searches (s, d, g); `sd` keeps the grasp at the centre.
    #[arg(long, value_enum, default_value = "full")]
    pub space: SpaceArg,
    /// Candidates per generation (at least 2).
    #[arg(long, default_value_t = 13, value_parser = at_least(2))]
    pub popsize: usize,
    /// Initial step size, as a fraction of each parameter's range.
    #[arg(long, default_value_t = 0.05)]
    pub sigma: f64,
    /// Seed of the optimiser and of the simulated rig's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Trials scored in parallel (at least 1).
    #[arg(long, default_value_t = 2, value_parser = jobs_parser())]
    pub jobs: usize,
    /// Campaign folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Trial files to keep once scored: `all`, `best` (each generation's or evaluation's
    /// best-rewarded trial) or `none`; the tables keep every score. A trial is ~85 MB.
    #[arg(long, value_enum, default_value = "all")]
    pub keep_trials: KeepTrialsArg,
    /// After the generations, spend one more population's worth of trials re-trying the
    /// most promising actions and write CAMPAIGN/chosen.json, the action to use (a single
    /// trial's reward is noisy; the best-rewarded trial is often a lucky one).
    #[arg(long)]
    pub confirm: bool,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        rig: _,
        object,
        generations,
        space,
        popsize,
        sigma,
        seed,
        jobs,
        out,
        keep_trials,
        confirm,
    } = args;

    let settings = campaign_settings(object, space, popsize, sigma, seed, &out)?;
    eprintln!(
        "{:>4} {:>8} {:>8} {:>9} {:>8}",
        "gen", "best", "mean", "successes", "sigma"
    );
    let chosen = softspin_lab::campaign_loop::run_sim(
        &out,
        &settings,
        generations,
        seed,
        jobs,
        keep_trials.into(),
        confirm,
        &mut |s| {
            let label = if s.generation >= generations {
                "conf".to_string()
            } else {
                s.generation.to_string()
            };
            eprintln!(
                "{:>4} {:>8.3} {:>8.3} {:>5}/{:<3} {:>8.4}",
                label, s.best_reward, s.mean_reward, s.successes, s.trials, s.sigma
            );
        },
    )?;
    match chosen {
        Some(c) => eprintln!(
            "campaign {} done; chosen action ({}, {}/{} confirmation trials successful) in {}",
            out.display(),
            c.source,
            c.successes,
            c.trials,
            out.join("chosen.json").display()
        ),
        // Name only a file that is there: a run that told no generation wrote none.
        None => match out.join("best.json") {
            best if best.is_file() => eprintln!(
                "campaign {} done; best action in {}",
                out.display(),
                best.display()
            ),
            _ => eprintln!(
                "campaign {} done; no generation was told, so there is no best action yet",
                out.display()
            ),
        },
    }
    Ok(true)
}
