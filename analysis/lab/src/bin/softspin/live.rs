//! `--live` of `softspin campaign` and `softspin eval`, and `softspin watch`: a campaign shown
//! in a Rerun viewer as it runs.

use super::*;
use softspin_analysis::viz::live::{self, LiveOptions, LiveView, Viewer};

/// How long a finished campaign waits for its live view to send what is left.
const FINISH_WITHIN: std::time::Duration = std::time::Duration::from_secs(30);

/// Streaming a run to a Rerun viewer as it goes.
#[derive(Debug, Clone, clap::Args)]
pub struct LiveArgs {
    /// Stream the campaign to a Rerun viewer as it runs: each trial as its generation is
    /// scored (frames, mask, clouds, box, axis, theta_z, reward), every candidate's reward, the
    /// best so far, the CMA-ES mean and step size, successes, and the loop's phase; teed to
    /// CAMPAIGN/live.rrd (a resumed run adds its recordings to the file). The value is the
    /// viewer's address (default rerun+http://127.0.0.1:9876/proxy, where `rerun` listens), or
    /// `spawn` to start one. A slow, absent or vanished viewer costs a warning, never a trial.
    /// `table1` streams each of its campaigns and evaluations as it starts, each teed to its
    /// own folder's live.rrd.
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = live::DEFAULT_URL)]
    pub live: Option<String>,
    /// Frames per second of images sent live (the plots keep every frame).
    #[arg(long, default_value_t = live::DEFAULT_FPS, value_parser = positive_fps, requires = "live")]
    pub live_fps: f64,
}

fn positive_fps(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v),
        _ => Err(format!("{s:?} is not a positive rate (frames per second)")),
    }
}

fn viewer_of(url: &str) -> Viewer {
    if url == "spawn" {
        Viewer::Spawn
    } else {
        Viewer::Connect(url.to_owned())
    }
}

impl LiveArgs {
    /// Starts the live view of `campaign` when asked for.
    pub fn start(&self, campaign: &std::path::Path) -> anyhow::Result<Option<LiveView>> {
        let Some(url) = &self.live else {
            return Ok(None);
        };
        std::fs::create_dir_all(campaign)
            .with_context(|| format!("cannot create {}", campaign.display()))?;
        let view = LiveView::start(
            campaign,
            LiveOptions {
                viewer: viewer_of(url),
                fps: self.live_fps,
                save: Some(campaign.join(live::LIVE_FILE)),
                config: softspin_lab::campaign_loop::score_config(campaign)?,
                segmenters: softspin_analysis::score::batch::default_segmenters(1),
            },
        )?;
        eprintln!(
            "live: streaming to {url} (and {})",
            campaign.join(live::LIVE_FILE).display()
        );
        Ok(Some(view))
    }
}

/// A live view that follows a sequence of runs (`softspin table1`'s campaigns and
/// evaluations): told each run's folder as it starts, it ends the previous run's view and
/// starts one of the new run, on a thread of its own, so each run's folder gets its own
/// `live.rrd` and the viewer a recording per run.
pub struct Follower {
    runs: std::sync::mpsc::Sender<PathBuf>,
    thread: std::thread::JoinHandle<()>,
}

impl LiveArgs {
    /// A follower when asked for.
    pub fn follower(&self) -> anyhow::Result<Option<Follower>> {
        if self.live.is_none() {
            return Ok(None);
        }
        let (runs, queue) = std::sync::mpsc::channel::<PathBuf>();
        let args = self.clone();
        let thread = std::thread::Builder::new()
            .name("live-follow".into())
            .spawn(move || {
                let mut current: Option<LiveView> = None;
                for run in queue {
                    finish(current.take());
                    match args.start(&run) {
                        Ok(view) => current = view,
                        Err(e) => eprintln!("warning: live view of {}: {e:#}", run.display()),
                    }
                }
                finish(current);
            })
            .context("cannot start the live view's thread")?;
        Ok(Some(Follower { runs, thread }))
    }
}

impl Follower {
    /// The run in `dir` has started.
    pub fn started(&self, dir: &std::path::Path) {
        // The thread only ends once this follower is finished.
        let _ = self.runs.send(dir.to_path_buf());
    }

    /// Ends the last run's view (after a last look at its folder), saying what it did.
    pub fn finish(self) {
        drop(self.runs);
        if self.thread.join().is_err() {
            eprintln!("warning: live view: its thread panicked");
        }
    }
}

/// Ends a live view, saying what it did.
pub fn finish(view: Option<LiveView>) {
    let Some(view) = view else { return };
    let report = view.finish(FINISH_WITHIN);
    describe(&report);
}

fn describe(report: &live::LiveReport) {
    for w in &report.warnings {
        eprintln!("warning: live view: {w}");
    }
    eprintln!(
        "live: {} generation(s) and {} trial(s) sent{}",
        report.generations,
        report.trials,
        match &report.saved {
            Some(p) => format!("; saved to {}", p.display()),
            None => String::new(),
        }
    );
}

/// Show a campaign that another process is running in a Rerun viewer, as it runs.
///
/// It reads what lands in the folder (each generation's scores and trials, the CMA-ES state,
/// the phase the loop is in from the files it has written) and never writes there, so the
/// folder may be a read-only mount of the machine at the rig. It ends once the campaign's
/// process has ended and everything that landed was sent.
#[derive(Debug, clap::Args)]
pub struct WatchArgs {
    /// The campaign folder (the --out of `softspin campaign`).
    pub campaign: PathBuf,
    /// The viewer's address, or `spawn` to start one.
    #[arg(long, value_name = "URL", default_value = live::DEFAULT_URL)]
    pub live: String,
    /// Frames per second of images sent (the plots keep every frame).
    #[arg(long, default_value_t = live::DEFAULT_FPS, value_parser = positive_fps)]
    pub live_fps: f64,
    /// Also write what is sent to this .rrd file (outside the campaign folder).
    #[arg(long)]
    pub save: Option<PathBuf>,
}

/// Runs `softspin watch`.
pub fn watch(args: WatchArgs) -> anyhow::Result<bool> {
    let WatchArgs {
        campaign,
        live: url,
        live_fps,
        save,
    } = args;
    if let Some(s) = &save
        && let (Ok(a), Some(Ok(b))) = (
            campaign.canonicalize(),
            s.parent()
                .map(|p| {
                    if p.as_os_str().is_empty() {
                        std::path::Path::new(".")
                    } else {
                        p
                    }
                })
                .map(std::path::Path::canonicalize),
        )
        && b.starts_with(&a)
    {
        anyhow::bail!(
            "{}: watch writes nothing into the campaign folder; save it elsewhere",
            s.display()
        );
    }
    eprintln!("watch: {} to {url}", campaign.display());
    let report = live::watch(
        &campaign,
        LiveOptions {
            viewer: viewer_of(&url),
            fps: live_fps,
            save,
            config: softspin_lab::campaign_loop::score_config(&campaign)?,
            segmenters: softspin_analysis::score::batch::default_segmenters(1),
        },
    )?;
    describe(&report);
    Ok(true)
}
