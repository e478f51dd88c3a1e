//! `softspin score`: Score trials: reward (r_rot - lambda p_fall) and success label per trial, and the pen's

use super::*;
use indicatif::{ProgressBar, ProgressStyle};
use softspin_analysis::score::batch::{find_trials, score_all};
use softspin_analysis::score::tables::{frames_frame, trials_frame, write_table};

/// Score trials: reward (r_rot - lambda p_fall) and success label per trial, and the pen's
/// state per frame. A failed trial becomes a row with its error; the exit code is 1 when
/// any trial failed.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Trial files or folders (searched recursively for `.mcap` files).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Per-trial table (`.parquet`, or `.csv`).
    #[arg(long)]
    pub out: PathBuf,
    /// Per-frame table (`.parquet`, or `.csv`).
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// Scoring settings (TOML: lambda, n_points, success_min_turns, fingertip_box).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Trials scored in parallel.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Folder of cached masks: re-scoring with other settings skips segmentation.
    #[arg(long, default_value = ".softspin-cache")]
    pub cache: PathBuf,
    /// Do not read or write the mask cache.
    #[arg(long)]
    pub no_cache: bool,
    #[command(flatten)]
    pub segmenter: SegmenterArgs,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        paths,
        out,
        frames,
        config,
        jobs,
        cache,
        no_cache,
        segmenter,
    } = args;

    let config = match config {
        Some(p) => ScoreConfig::load(&p)?,
        None => ScoreConfig::default(),
    };
    let segmenters = segmenter.segmenters(jobs);
    let trials = find_trials(&paths)?;
    if trials.is_empty() {
        anyhow::bail!("no .mcap trial files under {paths:?}");
    }
    let bar = ProgressBar::new(trials.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let cache_dir = (!no_cache).then_some(cache.as_path());
    if no_cache {
        // Every trial needs the model: fail once, clearly, if it cannot run.
        segmenters.check().map_err(anyhow::Error::msg)?;
    }
    let results = score_all(&trials, &config, cache_dir, &segmenters, jobs, &|r| {
        bar.inc(1);
        if let Some(e) = &r.row.error {
            bar.println(format!("failed: {e}"));
        }
    })?;
    bar.finish_and_clear();
    let rows: Vec<_> = results.iter().map(|r| r.row.clone()).collect();
    let mut df = trials_frame(&rows).context("building the trials table")?;
    write_table(&mut df, &out)?;
    if let Some(fpath) = &frames {
        let per: Vec<_> = results
            .iter()
            .map(|r| (r.row.trial_id.clone(), r.frames.clone()))
            .collect();
        let mut df = frames_frame(&per).context("building the frames table")?;
        write_table(&mut df, fpath)?;
    }
    let failed = results.iter().filter(|r| r.row.error.is_some()).count();
    let cached = results.iter().filter(|r| r.masks_from_cache).count();
    let wins = results
        .iter()
        .filter(|r| r.row.success == Some(true))
        .count();
    eprintln!(
        "scored {} trial(s): {wins} successes, {failed} failed; masks: {} segmented, {cached} from cache; wrote {}",
        results.len(),
        results.len() - failed - cached,
        out.display()
    );
    Ok(failed == 0)
}
