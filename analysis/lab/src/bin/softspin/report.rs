//! `softspin report`: a report of campaigns as plots (learning curves, theta_z, grasp offset, Table I).

use super::*;

/// Write a report of one or more campaigns to OUT: learning curves, theta_z traces of the
/// initial and the best action (one fresh trial each on the simulated rig), success against
/// the grasp offset g, Table I with 95% Wilson intervals (with --table1) and the
/// sensitivity of labels and rewards to lambda and n (the campaigns re-scored on a grid).
/// Plots are PNG and SVG; OUT/index.md embeds them with the numbers behind them; the
/// tables made for it are in OUT/inputs/.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Campaign folders (`softspin campaign --out`); several are drawn in one plot.
    #[arg(required = true)]
    pub campaigns: Vec<PathBuf>,
    /// Report folder (index.md, plots, inputs/).
    #[arg(long)]
    pub out: PathBuf,
    /// Folder of a `softspin table1` run (its table1.json), or the table1.json itself.
    #[arg(long)]
    pub table1: Option<PathBuf>,
    /// Seed of the simulated rig for the traced trials.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Trials scored in parallel (at least 1).
    #[arg(long, default_value_t = 2, value_parser = jobs_parser())]
    pub jobs: usize,
    /// Skip recording the traces of the initial and the best action.
    #[arg(long)]
    pub no_traces: bool,
    /// Keep the traced trials' MCAP files (about 85 MB each) in OUT/inputs/NAME/trials.
    #[arg(long)]
    pub keep_trace_trials: bool,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        campaigns,
        out,
        table1,
        seed,
        jobs,
        no_traces,
        keep_trace_trials,
    } = args;

    let options = softspin_lab::report_inputs::Options {
        seed,
        jobs,
        traces: !no_traces,
        keep_trials: keep_trace_trials,
    };
    let inputs = softspin_lab::report_inputs::prepare(
        &campaigns,
        table1.as_deref(),
        &out,
        &options,
        &mut |m| eprintln!("{m}"),
    )?;
    let report = softspin_notebooks::write_report(&inputs, &out)?;
    eprintln!(
        "wrote {} and {} plot(s) (PNG and SVG)",
        report.index.display(),
        report.plots.len()
    );
    Ok(true)
}
