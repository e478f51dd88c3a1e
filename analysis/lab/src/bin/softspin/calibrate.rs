//! `softspin calibrate`: the fingertip box and `n_points` of a lab's rig from its bring-up
//! trials, written as a scoring config.

use super::*;
use softspin_analysis::score::batch::find_trials;
use softspin_analysis::score::calibrate::{CalibrationSettings, calibrate, describe, to_toml};

/// Find the scoring's fingertip box and held threshold (`n_points`) for this rig's camera
/// from a few bring-up trials, and write them as a scoring config for `softspin score
/// --config` (and `campaign`, `eval`, `viz`).
///
/// The default box and threshold are the simulated rig's: its camera 0.42 m in front of the
/// fingertips, on their axis. A lab's camera sits where its mount put it, so record a few
/// bring-up trials first (5 is plenty): in each, grasp the object and hold it still for half
/// a second, then spin it once or let it drop (the first generation's plan does this: the
/// object is held still until the spin at 0.5 s). Each trial is segmented as `softspin
/// score` does; the held frames (the object still from the first frame with markers) give
/// where the fingertips are and how far the object reaches, the spins give the plane it
/// turns in, and the frames held and after a drop give `n_points`. What was found, and
/// why, is printed and kept as comments in the file. Trials without a held object are left
/// out, saying why; with none left, or none where the object moved after being held, the
/// calibration is refused (exit 1) and nothing is written.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Bring-up trial files or folders (searched recursively for `.mcap` files).
    #[arg(required = true)]
    pub trials: Vec<PathBuf>,
    /// The scoring config to write (TOML), replaced atomically.
    #[arg(long)]
    pub out: PathBuf,
    /// A scoring config to start from: its lambda, success_min_turns, [input] and [markers]
    /// are kept (and used to read the trials); its box and n_points are replaced.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Also write a Rerun recording (.rrd) of the box over every trial's masked points,
    /// kept (orange) and left out (grey), beside the default box.
    #[arg(long)]
    pub viz: Option<PathBuf>,
    /// Replace a --viz file softspin did not write.
    #[arg(long)]
    pub force: bool,
    /// Trials segmented in parallel (at least 1).
    #[arg(long, default_value_t = 2, value_parser = jobs_parser())]
    pub jobs: usize,
    #[command(flatten)]
    pub segmenter: SegmenterArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let base = match &args.config {
        Some(p) => ScoreConfig::load(p)?,
        None => ScoreConfig::default(),
    };
    let trials = find_trials(&args.trials)?;
    eprintln!("calibrating from {} trial(s)", trials.len());
    let segmenters = args.segmenter.segmenters(args.jobs);
    segmenters.check()?;
    let cal = calibrate(
        &trials,
        &base,
        &segmenters,
        &CalibrationSettings::default(),
        args.jobs,
    )?;
    print!("{}", describe(&cal));
    let text = to_toml(&cal).context("cannot write the calibrated config as TOML")?;
    softspin_schemas::atomic_file::write_atomically(&args.out, text.as_bytes())
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    println!(
        "wrote {} (use it with `softspin score --config {}`)",
        args.out.display(),
        args.out.display()
    );
    if let Some(path) = &args.viz {
        let written =
            softspin_analysis::viz::calibration::write_calibration(&cal, path, args.force)?;
        println!(
            "wrote {} (open it with `rerun {}`)",
            written.display(),
            written.display()
        );
    }
    Ok(true)
}
