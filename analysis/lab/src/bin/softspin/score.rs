//! `softspin score`: trials scored into per-trial and per-frame tables (reward, label, pen state).

use super::*;
use indicatif::{ProgressBar, ProgressStyle};
use softspin_analysis::score::batch::{TrialResult, score_all_with};
use softspin_analysis::score::cache::sweep_stale_temporaries;
use softspin_analysis::score::provenance::{Provenance, TableKind, settings_json};
use softspin_analysis::score::shard::{Shard, TrialList};
use softspin_analysis::score::tables::{
    frames_frame, is_csv, read_table_with_metadata, read_trial_rows, trials_frame,
    write_table_with_metadata,
};
use softspin_trial::DamagePolicy;
use std::path::Path;

/// Score trials: reward (r_rot - lambda p_fall) and success label per trial, and the pen's
/// state per frame. A failed trial becomes a row with its error; the exit code is 1 when
/// any trial failed. A damaged trial file (cut, failing a CRC or its declared sizes, fewer
/// frames or messages than its metadata and summary say) fails, unless --allow-damaged.
///
/// On a cluster, each task scores one shard of the trial list (--shard I/N, or Slurm's
/// SLURM_ARRAY_TASK_ID, or a Kubernetes Indexed Job's JOB_COMPLETION_INDEX) into its own
/// tables beside --out (`scores.shard-0003-of-0016.parquet`), and `softspin merge` puts them
/// together; a shard already finished is skipped when run again.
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
    /// Folder of cached masks: re-scoring with other settings skips segmentation. Safe to
    /// share between processes and machines scoring at once (e.g. on a cluster's shared
    /// filesystem): entries are written whole and renamed into place.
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
    /// Score only shard I of N (from 0): the trials at positions I, I+N, I+2N, ... of the
    /// sorted trial list, into tables beside --out and --frames named
    /// NAME.shard-IIII-of-NNNN.parquet, with the settings, the model and the trial list's
    /// fingerprint in their metadata (`softspin merge` joins them). Without it, inside a
    /// Slurm array job the shard is SLURM_ARRAY_TASK_ID of SLURM_ARRAY_TASK_COUNT, and in a
    /// Kubernetes Indexed Job JOB_COMPLETION_INDEX of SOFTSPIN_SHARD_COUNT (printed at start).
    #[arg(long, value_name = "I/N", value_parser = Shard::parse, conflicts_with = "no_shard")]
    pub shard: Option<Shard>,
    /// The number of shards N when the index comes from the scheduler (default:
    /// SOFTSPIN_SHARD_COUNT, else SLURM_ARRAY_TASK_COUNT); needed when only some of an
    /// array's tasks are resubmitted.
    #[arg(long, value_name = "N", value_parser = at_least(1), conflicts_with = "shard")]
    pub shard_count: Option<usize>,
    /// Score the whole list even inside a Slurm array or Kubernetes Indexed Job.
    #[arg(long)]
    pub no_shard: bool,
    #[command(flatten)]
    pub segmenter: SegmenterArgs,
}

/// The shard this run scores, and where that came from.
fn which_shard(
    shard: Option<Shard>,
    shard_count: Option<usize>,
    no_shard: bool,
) -> anyhow::Result<Option<(Shard, String)>> {
    if let Some(s) = shard {
        return Ok(Some((s, format!("shard {s} (--shard)"))));
    }
    if no_shard {
        return Ok(None);
    }
    let found = Shard::from_scheduler(&|k| std::env::var(k).ok(), shard_count)?;
    if found.is_none() && shard_count.is_some() {
        anyhow::bail!(
            "--shard-count is the count of shards whose index comes from SLURM_ARRAY_TASK_ID or \
             JOB_COMPLETION_INDEX, and neither is set; use --shard I/N"
        );
    }
    Ok(found)
}

/// Where a shard's tables go and what they must say about themselves.
struct ShardOutput {
    shard: Shard,
    trials: PathBuf,
    frames: Option<PathBuf>,
}

impl ShardOutput {
    /// The shard's tables exist, hold its rows and were made as this run would make them:
    /// its failed rows (the run's outcome) when so.
    fn finished(&self, expected: &Provenance) -> Option<Vec<String>> {
        let want = self.shard.len_of(expected.trial_count);
        let matches = |path: &Path, kind: TableKind| -> Option<usize> {
            let (df, kv) = read_table_with_metadata(path).ok()?;
            let p = Provenance::from_metadata(path, &kv).ok()??;
            (p.kind == kind && p.shard == Some(self.shard) && p.same_making(expected))
                .then_some(df.height())
                .filter(|_| kind == TableKind::Frames || df.height() == want)
        };
        if let Some(f) = &self.frames {
            matches(f, TableKind::Frames)?;
        }
        matches(&self.trials, TableKind::Trials)?;
        let rows = read_trial_rows(&self.trials).ok()?;
        Some(rows.into_iter().filter_map(|r| r.error).collect())
    }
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
        shard,
        shard_count,
        no_shard,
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
    let shard = which_shard(shard, shard_count, no_shard)?;
    if let Some((_, from)) = &shard {
        eprintln!("{from}");
    }
    let segmenters = segmenter.segmenters(jobs);
    let list = TrialList::find(&paths)?;
    if list.paths.is_empty() {
        anyhow::bail!("no .mcap trial files under {paths:?}");
    }
    let model = segmenters.id();
    let provenance = |kind| -> Option<Provenance> {
        Some(Provenance {
            kind,
            settings: settings_json(&config, allow_damaged),
            model: model.as_ref().ok()?.clone(),
            trial_list: list.fingerprint.clone(),
            trial_count: list.paths.len(),
            shard: shard.as_ref().map(|(s, _)| *s),
            frame_counts: None,
        })
    };
    let output = match &shard {
        None => None,
        Some((s, _)) => {
            for p in std::iter::once(&out).chain(&frames) {
                if is_csv(p) {
                    anyhow::bail!(
                        "{}: a shard's tables are Parquet (their metadata says how they were \
                         made, for `softspin merge`); name it .parquet",
                        p.display()
                    );
                }
            }
            if let Err(e) = &model {
                anyhow::bail!("cannot identify the segmenter for the shard's metadata: {e}");
            }
            Some(ShardOutput {
                shard: *s,
                trials: s.table_path(&out),
                frames: frames.as_ref().map(|f| s.table_path(f)),
            })
        }
    };
    if let (Some(o), Some(expected)) = (&output, provenance(TableKind::Trials))
        && let Some(failed) = o.finished(&expected)
    {
        for e in &failed {
            eprintln!("failed: {e}");
        }
        eprintln!(
            "shard {}: finished earlier ({}, {} trial(s), {} failed); nothing to do",
            o.shard,
            o.trials.display(),
            o.shard.len_of(list.paths.len()),
            failed.len()
        );
        return Ok(failed.is_empty());
    }
    let trials = match &output {
        Some(o) => o.shard.select(&list.paths),
        None => list.paths.clone(),
    };
    let (out, frames) = match &output {
        Some(o) => (o.trials.clone(), o.frames.clone()),
        None => (out, frames),
    };
    // The tables' folders exist before any work is done (a shard's may be new).
    for p in std::iter::once(&out).chain(&frames) {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create the folder of {}", p.display()))?;
        }
    }
    let label = output
        .as_ref()
        .map(|o| format!("shard {}: ", o.shard))
        .unwrap_or_default();

    // A shard's log is a file: a line per trial instead of a progress bar.
    let bar = if output.is_some() {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(trials.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let cache_dir = (!no_cache).then_some(cache.as_path());
    if let Some(dir) = cache_dir {
        sweep_stale_temporaries(dir, std::time::Duration::from_secs(3600));
    }
    if no_cache {
        // Every trial needs the model: fail once, clearly, if it cannot run.
        segmenters.check().map_err(anyhow::Error::msg)?;
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = trials.len();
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
            if output.is_some() {
                let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                eprintln!("{label}{n}/{total} {}", trial_line(r));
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
    // Frames first: a shard is finished once its trials table is there.
    if let Some(fpath) = &frames {
        let per: Vec<_> = results
            .iter()
            .map(|r| (r.row.trial_id.clone(), r.frames.clone()))
            .collect();
        let mut df = frames_frame(&per).context("building the frames table")?;
        let meta = provenance(TableKind::Frames).map(|p| Provenance {
            frame_counts: Some(results.iter().map(|r| r.frames.len()).collect()),
            ..p
        });
        write_table_with_metadata(&mut df, fpath, &metadata(meta))?;
    }
    let rows: Vec<_> = results.iter().map(|r| r.row.clone()).collect();
    let mut df = trials_frame(&rows).context("building the trials table")?;
    write_table_with_metadata(&mut df, &out, &metadata(provenance(TableKind::Trials)))?;
    report(&results, &label, &out)
}

fn metadata(p: Option<Provenance>) -> Vec<(String, String)> {
    p.map(|p| p.to_metadata()).unwrap_or_default()
}

/// One trial's line in a shard's log.
fn trial_line(r: &TrialResult) -> String {
    match (&r.row.error, r.row.reward) {
        (Some(e), _) => format!("failed: {e}"),
        (None, reward) => format!(
            "{} scored (reward {}; masks {})",
            r.row.path,
            reward.map_or("none".into(), |x| format!("{x:.3}")),
            if r.masks_from_cache {
                "from cache"
            } else {
                "segmented"
            }
        ),
    }
}

/// The console's account of the run; `Ok(false)` when a trial failed.
fn report(results: &[TrialResult], label: &str, out: &Path) -> anyhow::Result<bool> {
    let failed = results.iter().filter(|r| r.row.error.is_some()).count();
    let cached = results.iter().filter(|r| r.masks_from_cache).count();
    let wins = results
        .iter()
        .filter(|r| r.row.success == Some(true))
        .count();
    // The console lists what went wrong by trial, not only how many (the progress bar's
    // lines are not shown when the output is not a terminal).
    for r in results {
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
    for r in results {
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
        "{label}scored {} trial(s): {wins} successes, {failed} failed{}; masks: {} segmented, {cached} from cache; wrote {}",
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
