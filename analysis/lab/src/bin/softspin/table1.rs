//! `softspin table1`: Regenerate the paper's Table I on the simulated rig (runs eight campaigns and fourteen

use super::*;

/// Regenerate the paper's Table I on the simulated rig (runs eight campaigns and fourteen
/// evaluations; resumable) and write OUT/table1.md.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder for the campaigns, evaluations and the table.
    #[arg(long)]
    pub out: PathBuf,
    /// Populations of 13 trials per campaign: all but the last are CMA-ES generations, the
    /// last re-tries the most promising actions to choose the one evaluated (the paper: 10).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub generations: u64,
    /// Candidates per generation (the paper: 13); smaller for a quick smoke run.
    #[arg(long, default_value_t = 13, value_parser = clap::value_parser!(u64).range(2..))]
    pub popsize: u64,
    /// Trials per evaluation.
    #[arg(long, default_value_t = 10, value_parser = at_least(1))]
    pub trials: usize,
    /// Seed of the optimisers and the rig.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Trial files to keep once scored: `all`, `best` (each generation's or evaluation's
    /// best-rewarded trial) or `none`; the tables keep every score. A trial is ~85 MB.
    #[arg(long, value_enum, default_value = "best")]
    pub keep_trials: KeepTrialsArg,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        out,
        generations,
        popsize,
        trials,
        seed,
        keep_trials,
    } = args;
    let popsize = popsize as usize;

    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let (rows, firsts) = softspin_lab::table1::run(
        &out,
        generations,
        popsize,
        trials,
        seed,
        keep_trials.into(),
        &mut |m| eprintln!("{m}"),
    )?;
    let md = softspin_lab::table1::markdown(&rows, &firsts, generations, popsize);
    let path = out.join("table1.md");
    softspin_schemas::atomic_file::write_atomically(&path, md.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    let result = softspin_lab::report_inputs::table1_result(&rows, &firsts, generations, popsize);
    softspin_lab::report_inputs::write_table1_json(&out, &result)?;
    print!("{md}");
    Ok(true)
}
