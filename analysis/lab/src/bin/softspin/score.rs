//! `softspin score`: Score trials: reward (r_rot - lambda p_fall) and success label per trial, and the pen's

use super::*;
use indicatif::{ProgressBar, ProgressStyle};
use softspin_analysis::score::batch::{find_trials, score_all_with};
use softspin_analysis::score::tables::{frames_frame, trials_frame, write_table};
use softspin_trial::DamagePolicy;

/// Score trials: reward (r_rot - lambda p_fall) and success label per trial, and the pen's
/// state per frame. A failed trial becomes a row with its error; the exit code is 1 when
/// any trial failed. A damaged trial file (cut, failing a CRC or its declared sizes, fewer
/// frames or messages than its metadata and summary say) fails, unless --allow-damaged.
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
    /// Scoring settings (TOML: lambda, n_points, success_min_turns, fingertip_box, and an
    /// `[input]` table naming a ROS 2 bag's `color`, `depth` and `camera_info` topics when
    /// they are not realsense-ros's).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Trials scored in parallel (at least 1).
    #[arg(long, default_value_t = 2, value_parser = jobs_parser())]
    pub jobs: usize,
    /// Folder of cached masks: re-scoring with other settings skips segmentation.
    #[arg(long, default_value = ".softspin-cache")]
    pub cache: PathBuf,
    /// Do not read or write the mask cache.
    #[arg(long)]
    pub no_cache: bool,
    /// Score what survived of damaged trial files (the frames up to the first damaged record)
    /// instead of failing them; such rows say where and how in the `damaged` column, and are
    /// not cached.
    #[arg(long)]
    pub allow_damaged: bool,
    /// Actions table (`.csv` or `.parquet`) for trials without softspin metadata (ROS 2 bags):
    /// a `file_stem` column (the trial file's name without `.mcap`) and any of `object`,
    /// `campaign`, `generation`, `candidate`, `trial_id`, `s0_deg`..`s5_deg`,
    /// `catch_delay_secs`, `grasp_offset_mm`; it fills only what a trial's metadata left empty.
    #[arg(long)]
    pub actions: Option<PathBuf>,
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
        allow_damaged,
        actions,
        segmenter,
    } = args;
    let actions = actions
        .map(|p| softspin_analysis::score::sidecar::Actions::load(&p))
        .transpose()?;
    let policy = if allow_damaged {
        DamagePolicy::ReadWhatSurvived
    } else {
        DamagePolicy::Refuse
    };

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
    let results = score_all_with(
        &trials,
        &config,
        cache_dir,
        &segmenters,
        jobs,
        policy,
        &|r| {
            bar.inc(1);
            if let Some(e) = &r.row.error {
                bar.println(format!("failed: {e}"));
            }
        },
    )?;
    bar.finish_and_clear();
    let mut results = results;
    if let Some(actions) = &actions {
        for r in &mut results {
            actions.apply(&mut r.row);
        }
    }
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
    // The console lists what went wrong by trial, not only how many (the progress bar's
    // lines are not shown when the output is not a terminal).
    for r in &results {
        for n in &r.notes {
            eprintln!("note: {n}");
        }
    }
    for r in results.iter().filter(|r| r.row.damaged.is_some()) {
        eprintln!(
            "damaged (scored anyway): {}: {}",
            r.row.path,
            r.row.damaged.as_deref().unwrap_or("")
        );
    }
    for r in &results {
        if let Some(e) = &r.row.error {
            eprintln!("failed: {e}");
        }
    }
    let refused = results.iter().filter(|r| r.refused_as_damaged).count();
    if refused > 0 {
        eprintln!(
            "{refused} trial file(s) are damaged; --allow-damaged scores what survived of them (marked in the damaged column)"
        );
    }
    let damaged = results.iter().filter(|r| r.row.damaged.is_some()).count();
    eprintln!(
        "scored {} trial(s): {wins} successes, {failed} failed{}; masks: {} segmented, {cached} from cache; wrote {}",
        results.len(),
        if damaged > 0 {
            format!(", {damaged} damaged scored anyway")
        } else {
            String::new()
        },
        results.len() - failed - cached,
        out.display()
    );
    Ok(failed == 0)
}
