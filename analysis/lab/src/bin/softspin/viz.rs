//! `softspin viz`: a trial or a campaign in Rerun (an .rrd file, or a spawned viewer).

use super::*;

/// Visualise a trial or a campaign in Rerun: write an .rrd file (or --spawn a viewer).
///
/// A trial (TRIAL.mcap): colour and depth frames under the camera's pinhole, the markers,
/// the mask over the colour frame, the segmented and box-filtered clouds, the fingertip
/// box and the PCA axis in 3D; theta_z (wrapped and unwrapped), points in the box and the
/// reward so far as plots, scored by the same pipeline as `softspin score` (so the values
/// equal its tables); servo goals and positions, the arm pose, the phases; and on
/// simulated trials the ground truth (mask, markers, axis, unwrapped theta_z, support)
/// beside the estimates. Timelines: `time` (from the trial start) and `frame`.
///
/// A campaign folder (with campaign.json): every candidate's reward per generation, the
/// best and mean, successes, and the CMA-ES mean and step size of each generation
/// (replayed from the scores and checked against state.json), plus the best trial's view
/// as a second recording in the same file.
///
/// The file opens laid out (`rerun FILE.rrd`; the viewer is in the venv that
/// scripts/setup.sh makes: .venv/bin/rerun). By default it is written next to the input
/// (TRIAL.rrd, CAMPAIGN/campaign.rrd), atomically; an existing file that softspin did not
/// write is never replaced without --force.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A trial file (`.mcap`, or an unfinished `.mcap.partial`) or a campaign folder.
    pub input: PathBuf,
    /// Write the recording to this `.rrd` file (default: next to the input).
    #[arg(long, conflicts_with = "spawn")]
    pub out: Option<PathBuf>,
    /// Stream to a new Rerun viewer instead of writing a file (`rerun` on PATH, or --viewer).
    #[arg(long)]
    pub spawn: bool,
    /// The viewer executable for --spawn (e.g. .venv/bin/rerun).
    #[arg(long, requires = "spawn")]
    pub viewer: Option<PathBuf>,
    /// Replace an existing output file even if softspin did not write it.
    #[arg(long)]
    pub force: bool,
    /// Scoring settings, as for `softspin score --config` (lambda, n_points, ...).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// `softspin score`'s segment cache, read for masks already computed (default:
    /// .softspin-cache, or CAMPAIGN/cache for a campaign); viz never writes it.
    #[arg(long, conflicts_with = "no_cache")]
    pub cache: Option<PathBuf>,
    /// Segment every frame, ignoring any cache.
    #[arg(long)]
    pub no_cache: bool,
    #[command(flatten)]
    pub segmenter: SegmenterArgs,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        input,
        out,
        spawn,
        viewer,
        force,
        config,
        cache,
        no_cache,
        segmenter,
    } = args;

    use softspin_analysis::viz;
    let config = match config {
        Some(p) => ScoreConfig::load(&p)?,
        None => ScoreConfig::default(),
    };
    let target = if spawn {
        Some(viz::Target::Spawn(viewer))
    } else {
        out.map(viz::Target::File)
    };
    let outcome = viz::run(&viz::Request {
        input,
        target,
        force,
        config,
        segmenters: segmenter.segmenters(1),
        cache: match (no_cache, cache) {
            (true, _) => viz::Cache::Off,
            (false, Some(d)) => viz::Cache::Dir(d),
            (false, None) => viz::Cache::Default,
        },
    })?;
    eprint!("{}", viz::describe(&outcome));
    Ok(true)
}
