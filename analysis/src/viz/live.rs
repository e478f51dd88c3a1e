//! A campaign watched live: what lands in its folder (each generation's scores and trials,
//! the CMA-ES state, the loop's phase read from which files exist) streamed to a Rerun viewer
//! as it lands, with the same entities as `softspin viz`, and teed to a file. One thread polls
//! the folder and logs; a second forwards to the viewer through a bounded queue, so a slow,
//! absent or vanished viewer drops live messages (counted, warned about) and never blocks the
//! campaign, the file, or memory.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::time::{Duration, Instant};

use rerun::external::re_log_encoding;
use rerun::{RecordingStream, RecordingStreamBuilder};

use super::output::RrdWriter;
use super::paths::*;
use super::{CAMPAIGN_APP_ID, TRIAL_APP_ID, VizError, rerun_err};
use crate::optimize::campaign::generation_dir;
use crate::optimize::confirm::round_dir;
use crate::score::batch::Segmenters;
use crate::score::config::ScoreConfig;
use crate::score::tables::read_trial_rows;

/// A viewer's default gRPC address (`rerun` listens there unless told otherwise).
pub const DEFAULT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";
/// The file in a campaign folder that `--live` tees the stream to.
pub const LIVE_FILE: &str = "live.rrd";
/// Frames per second of images, masks and clouds sent by default (plots keep every frame).
pub const DEFAULT_FPS: f64 = 10.0;
/// How often the folder is looked at.
const POLL: Duration = Duration::from_millis(500);
/// Messages waiting for the viewer at most, and their bytes at most; past either, live
/// messages are dropped (counted, and kept in the file): this bounds the sender's memory.
const VIEWER_QUEUE: usize = 64;
const VIEWER_QUEUE_BYTES: usize = 8 << 20;
/// Bytes handed to the gRPC client and not yet known to be sent; past that, the forwarding
/// thread waits for the viewer ([`FLUSH_WAIT`] at most) and drops what it cannot send (the
/// client's own queue is a hundred messages of any size).
const CLIENT_BYTES: usize = 4 << 20;
/// Bytes a recording's batcher holds at most before logging waits for the sink (the SDK's
/// default is 100 MB, more than the rest of the live view together).
const BATCHER_BYTES: usize = 8 << 20;
/// How long the live view's logging waits for room in the queue before dropping.
const QUEUE_WAIT: Duration = Duration::from_secs(1);
/// How long the forwarding thread waits for a slow viewer before dropping.
const FLUSH_WAIT: Duration = Duration::from_secs(2);

/// Which viewer to stream to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Viewer {
    /// A running viewer's gRPC proxy address (`rerun+http://HOST:PORT/proxy`).
    Connect(String),
    /// A new viewer started here (`rerun` on `PATH`), on the default port.
    Spawn,
}

/// What to stream and where.
#[derive(Debug)]
pub struct LiveOptions {
    /// The viewer.
    pub viewer: Viewer,
    /// Frames per second of images sent (the plots keep every frame).
    pub fps: f64,
    /// The file the stream is teed to (`None`: the viewer only). An existing one of ours is
    /// kept: its recordings are copied ahead of this run's.
    pub save: Option<PathBuf>,
    /// Scoring settings the trials' views are drawn with.
    pub config: ScoreConfig,
    /// The segmenter, for a trial whose masks are not in the campaign's cache.
    pub segmenters: Segmenters,
}

/// What a live view did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LiveReport {
    /// Generations (and confirmation rounds) whose curves were sent.
    pub generations: usize,
    /// Trials whose views were sent.
    pub trials: usize,
    /// Messages the viewer did not take in time (dropped from the live stream, kept in the
    /// file).
    pub dropped: u64,
    /// The file written, if any.
    pub saved: Option<PathBuf>,
    /// What went wrong without stopping anything.
    pub warnings: Vec<String>,
}

/// The sink every recording of a live view logs to: the file (synchronously, everything)
/// and the viewer's queue (never blocking; what does not fit is dropped and counted).
#[derive(Clone)]
struct LiveSink {
    file: Option<RrdWriter>,
    viewer: SyncSender<(rerun::log::LogMsg, usize)>,
    /// Bytes of the messages in the queue.
    queued_bytes: Arc<AtomicUsize>,
    /// The last message found the queue full for [`QUEUE_WAIT`]: the next ones do not wait.
    stalled: Arc<AtomicBool>,
    dropped: Arc<AtomicU64>,
}

/// The memory a message holds (its Arrow data; the others are small).
fn message_bytes(msg: &rerun::log::LogMsg) -> usize {
    match msg {
        rerun::log::LogMsg::ArrowMsg(_, m) => m.batch.get_array_memory_size(),
        _ => 1024,
    }
}

impl rerun::sink::LogSink for LiveSink {
    fn send(&self, msg: rerun::log::LogMsg) {
        if let Some(f) = &self.file {
            f.send(msg.clone());
        }
        let bytes = message_bytes(&msg);
        // A full queue is waited on a moment (this is the live view's own logging, never the
        // campaign's loop), then, while the viewer stays behind, not waited on at all.
        let until = Instant::now() + QUEUE_WAIT;
        while self.queued_bytes.load(Ordering::Relaxed) + bytes > VIEWER_QUEUE_BYTES {
            if self.stalled.load(Ordering::Relaxed) || Instant::now() > until {
                self.stalled.store(true, Ordering::Relaxed);
                self.dropped.fetch_add(1, Ordering::Relaxed);
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        self.stalled.store(false, Ordering::Relaxed);
        self.queued_bytes.fetch_add(bytes, Ordering::Relaxed);
        match self.viewer.try_send((msg, bytes)) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.queued_bytes.fetch_sub(bytes, Ordering::Relaxed);
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), rerun::sink::SinkFlushError> {
        match &self.file {
            Some(f) => f.flush_blocking(timeout),
            None => Ok(()),
        }
    }
}

/// What the forwarding thread saw of the viewer.
#[derive(Debug, Default)]
struct ViewerSeen {
    /// Connected at least once.
    connected: AtomicBool,
    /// The queue closed and what was in it was sent or given up on.
    done: AtomicBool,
}

/// Forwards the queue to the viewer on its own thread (the gRPC client blocks when the
/// viewer is slow; only this thread waits), with at most [`CLIENT_BYTES`] in the client:
/// past that it waits for the viewer to take them, and drops what comes meanwhile.
fn forward(
    url: String,
    queue: Receiver<(rerun::log::LogMsg, usize)>,
    sink_state: &LiveSink,
    seen: Arc<ViewerSeen>,
) -> Result<(), VizError> {
    let queued_bytes = sink_state.queued_bytes.clone();
    let dropped = sink_state.dropped.clone();
    use std::str::FromStr as _;
    let uri = rerun::external::re_uri::ProxyUri::from_str(&url).map_err(|e| {
        VizError::Rerun(format!(
            "{url} is not a viewer's address ({e}); give one like {DEFAULT_URL}"
        ))
    })?;
    std::thread::Builder::new()
        .name("live-viewer".into())
        .spawn(move || {
            let sink = rerun::sink::GrpcSink::new(uri);
            let connected = |sink: &rerun::sink::GrpcSink| {
                if sink.status() == rerun::sink::GrpcSinkConnectionState::Connected {
                    seen.connected.store(true, Ordering::SeqCst);
                }
            };
            let mut unsent_bytes = 0_usize;
            for (msg, bytes) in queue {
                queued_bytes.fetch_sub(bytes, Ordering::Relaxed);
                if unsent_bytes >= CLIENT_BYTES
                    && sink.status() == rerun::sink::GrpcSinkConnectionState::Connected
                    && rerun::sink::LogSink::flush_blocking(&sink, FLUSH_WAIT).is_ok()
                {
                    unsent_bytes = 0;
                }
                if unsent_bytes >= CLIENT_BYTES {
                    // The viewer is slow, absent or gone.
                    dropped.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                rerun::sink::LogSink::send(&sink, msg);
                unsent_bytes += bytes;
                connected(&sink);
            }
            let _ = rerun::sink::LogSink::flush_blocking(&sink, Duration::from_secs(2));
            connected(&sink);
            seen.done.store(true, Ordering::SeqCst);
        })
        .map(drop)
        .map_err(rerun_err)
}

/// The viewer's address: the one given, or that of a viewer started now.
fn viewer_url(viewer: &Viewer) -> Result<String, VizError> {
    match viewer {
        Viewer::Connect(url) => Ok(url.clone()),
        Viewer::Spawn => {
            let opts = rerun::SpawnOptions::default();
            rerun::spawn(&opts).map_err(|e| {
                VizError::Rerun(format!(
                    "cannot start a viewer: {e}; install it (`pip install rerun-sdk==0.36.3`, as \
                     scripts/setup.sh does into .venv) and put it on PATH, or start one yourself \
                     and give its address to --live"
                ))
            })?;
            Ok(format!("rerun+http://127.0.0.1:{}/proxy", opts.port))
        }
    }
}

/// Copies the recordings of an existing file of ours into `writer`, so a resumed run's
/// file holds the earlier runs too; returns the trial files whose views it holds already (not
/// sent again). A file that cannot be read is moved aside, never lost.
fn carry_over(path: &Path, writer: &RrdWriter, warnings: &mut Vec<String>) -> BTreeSet<String> {
    let mut trials = BTreeSet::new();
    if !path.is_file() {
        return trials;
    }
    let copied = std::fs::File::open(path)
        .map_err(|e| e.to_string())
        .and_then(|f| {
            let reader = std::io::BufReader::new(f);
            let mut n = 0usize;
            for msg in re_log_encoding::DecoderApp::decode_lazy(reader) {
                let msg = msg.map_err(|e| e.to_string())?;
                let store = msg.store_id();
                if store.application_id().as_str() == TRIAL_APP_ID
                    && let Some(file) = store.recording_id().as_str().rsplit(TRIAL_SEP).next()
                {
                    trials.insert(file.to_owned());
                }
                rerun::sink::LogSink::send(writer, msg);
                n += 1;
            }
            Ok(n)
        });
    if let Err(e) = copied {
        let aside = (1..)
            .map(|k| path.with_extension(format!("rrd.unreadable-{k}")))
            .find(|p| !p.exists())
            .unwrap_or_else(|| path.with_extension("rrd.unreadable"));
        let moved = std::fs::rename(path, &aside);
        warnings.push(format!(
            "{}: cannot read the earlier live recording ({e}); {}",
            path.display(),
            match moved {
                Ok(()) => format!("kept as {}", aside.display()),
                Err(m) => format!("left in place ({m})"),
            }
        ));
        trials.clear();
    }
    trials
}

/// Between a trial recording's run id and the trial's file name in its recording id.
const TRIAL_SEP: &str = "--";

/// A campaign being watched on a thread of its own; see [`LiveView::start`].
pub struct LiveView {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<LiveReport>>,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView").finish_non_exhaustive()
    }
}

impl LiveView {
    /// Starts watching `campaign` and streaming what lands there (what is there already
    /// first). Fails only on what the caller should fix (a bad address, a file it may not
    /// write); an absent viewer is a warning in the report.
    pub fn start(campaign: &Path, opts: LiveOptions) -> Result<LiveView, VizError> {
        let mut poller = Poller::new(campaign, opts)?;
        let stop = Arc::new(AtomicBool::new(false));
        let thread_stop = stop.clone();
        let thread = std::thread::Builder::new()
            .name("live-view".into())
            .spawn(move || {
                while !thread_stop.load(Ordering::SeqCst) {
                    poller.poll();
                    let until = Instant::now() + POLL;
                    while Instant::now() < until && !thread_stop.load(Ordering::SeqCst) {
                        std::thread::sleep(Duration::from_millis(20));
                    }
                }
                // What landed last.
                poller.poll();
                poller.finish()
            })
            .map_err(rerun_err)?;
        Ok(LiveView {
            stop,
            thread: Some(thread),
        })
    }

    /// Stops after a last look at the folder, and writes the file; waits `within` at most
    /// (a view still busy then is left behind with a warning, and its file is not written).
    pub fn finish(mut self, within: Duration) -> LiveReport {
        self.stop.store(true, Ordering::SeqCst);
        let Some(thread) = self.thread.take() else {
            return LiveReport::default();
        };
        let until = Instant::now() + within;
        while !thread.is_finished() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(20));
        }
        if !thread.is_finished() {
            return LiveReport {
                warnings: vec![format!(
                    "the live view was still sending after {} s; left behind (the campaign is \
                     complete; its live file was not finished)",
                    within.as_secs()
                )],
                ..Default::default()
            };
        }
        thread.join().unwrap_or_else(|_| LiveReport {
            warnings: vec!["the live view's thread panicked".into()],
            ..Default::default()
        })
    }
}

/// Watches a campaign another process runs (it writes nothing into the folder) until that
/// process has ended (the folder's lock is free) and everything that landed was sent.
pub fn watch(campaign: &Path, opts: LiveOptions) -> Result<LiveReport, VizError> {
    if !campaign.join("campaign.json").is_file() && !campaign.join(".lock").is_file() {
        return Err(VizError::Input {
            path: campaign.into(),
            message: "is neither a campaign's folder (campaign.json) nor an evaluation's; give \
                      the --out of a `softspin campaign` or `softspin eval`"
                .into(),
        });
    }
    let mut poller = Poller::new(campaign, opts)?;
    let lock = campaign.join(".lock");
    loop {
        let running = softspin_schemas::held_lock::holder_of(&lock).is_some();
        poller.poll();
        if !running {
            break;
        }
        std::thread::sleep(POLL);
    }
    Ok(poller.finish())
}

/// The folder-watching state: what was sent already.
struct Poller {
    dir: PathBuf,
    opts: LiveOptions,
    sink: LiveSink,
    writer: Option<RrdWriter>,
    campaign: RecordingStream,
    generations_sent: BTreeSet<(u64, usize)>,
    trials_sent: BTreeSet<PathBuf>,
    /// File names of trials whose views an earlier run's file holds.
    trials_in_file: BTreeSet<String>,
    best_so_far: f64,
    layout_sent: bool,
    phase: String,
    report: LiveReport,
    frame_every: u32,
    url: String,
    seen: Arc<ViewerSeen>,
}

impl Poller {
    fn new(dir: &Path, opts: LiveOptions) -> Result<Poller, VizError> {
        let mut report = LiveReport::default();
        let mut trials_in_file = BTreeSet::new();
        let writer = match &opts.save {
            Some(path) => {
                let w = RrdWriter::create(path)?;
                trials_in_file = carry_over(path, &w, &mut report.warnings);
                Some(w)
            }
            None => None,
        };
        let url = viewer_url(&opts.viewer)?;
        let (tx, rx) = std::sync::mpsc::sync_channel(VIEWER_QUEUE);
        let seen = Arc::new(ViewerSeen::default());
        let sink = LiveSink {
            file: writer.clone(),
            viewer: tx,
            queued_bytes: Arc::new(AtomicUsize::new(0)),
            stalled: Arc::new(AtomicBool::new(false)),
            dropped: Arc::new(AtomicU64::new(0)),
        };
        forward(url.clone(), rx, &sink, seen.clone())?;
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let campaign = open(
            &sink,
            CAMPAIGN_APP_ID,
            &format!("live-{}", run_id(dir)),
            &format!("campaign {name}"),
        )?;
        // A trial at 30 fps sent at `fps`.
        let frame_every = (30.0 / opts.fps.max(0.1)).round().max(1.0) as u32;
        Ok(Poller {
            dir: dir.into(),
            opts,
            sink,
            writer,
            campaign,
            generations_sent: BTreeSet::new(),
            trials_sent: BTreeSet::new(),
            trials_in_file,
            best_so_far: f64::NEG_INFINITY,
            layout_sent: false,
            phase: String::new(),
            report,
            frame_every,
            url,
            seen,
        })
    }

    /// Sends what landed since the last look; a failure is a warning, once per cause.
    fn poll(&mut self) {
        if !self.layout_sent {
            // The layout first: the viewer takes a blueprint that precedes the data.
            let names = super::campaign::parameter_names_in(&self.dir);
            if let Err(e) =
                super::send_blueprint(&self.campaign, &super::blueprint::live_campaign(&names))
            {
                self.warn(format!("the campaign's layout: {e}"));
            }
            self.layout_sent = true;
        }
        let phase = phase_of(&self.dir);
        if phase != self.phase {
            self.phase = phase.clone();
            let _ = self
                .campaign
                .log(LIVE_PHASE, &rerun::TextLog::new(phase.clone()));
        }
        for (g, round, scores, trials) in scored_steps(&self.dir) {
            if self.generations_sent.contains(&(g, round)) {
                continue;
            }
            let rows = match read_trial_rows(&scores) {
                Ok(r) => r,
                // Written atomically: a table that does not read is damaged, not half written.
                Err(e) => {
                    self.warn(format!("{e}; generation {g} not shown"));
                    self.generations_sent.insert((g, round));
                    continue;
                }
            };
            for row in &rows {
                let trial = softspin_schemas::plan::trial_path(&trials, &row.candidate);
                let name = trial
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                if !trial.is_file()
                    || self.trials_sent.contains(&trial)
                    || self.trials_in_file.contains(&name)
                {
                    continue;
                }
                self.trials_sent.insert(trial.clone());
                if let Err(e) = self.send_trial(&trial) {
                    self.warn(format!("trial {}: {e}", trial.display()));
                }
            }
            if let Err(e) = self.send_generation(g, round, &rows) {
                self.warn(format!("generation {g}: {e}"));
            }
            self.generations_sent.insert((g, round));
            self.report.generations += 1;
        }
    }

    fn warn(&mut self, w: String) {
        if !self.report.warnings.contains(&w) {
            self.report.warnings.push(w);
        }
    }

    fn send_trial(&mut self, trial: &Path) -> Result<(), VizError> {
        let id = trial
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let rec = open(
            &self.sink,
            TRIAL_APP_ID,
            &format!("live-{}{TRIAL_SEP}{id}", run_id(&self.dir)),
            id.strip_suffix(".mcap").unwrap_or(&id),
        )?;
        super::trial::log_trial_every(
            &rec,
            trial,
            &self.opts.config,
            &self.opts.segmenters,
            Some(&self.dir.join("cache")),
            self.frame_every,
        )?;
        rec.flush_blocking().map_err(rerun_err)?;
        drop(rec);
        give_back_freed_memory();
        self.report.trials += 1;
        Ok(())
    }

    fn send_generation(
        &mut self,
        g: u64,
        round: usize,
        rows: &[crate::score::tables::TrialRow],
    ) -> Result<(), VizError> {
        let rec = &self.campaign;
        // Confirmation rounds come after the last generation, one step each.
        let step = g as i64 + round as i64;
        rec.reset_time();
        rec.set_time_sequence(GENERATION, step);
        let rewards: Vec<f64> = rows.iter().filter_map(|r| r.reward).collect();
        rec.log(
            CANDIDATE_REWARDS,
            &rerun::Scalars::new(rewards.iter().copied()),
        )
        .map_err(rerun_err)?;
        let best = rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if best.is_finite() {
            self.best_so_far = self.best_so_far.max(best);
            rec.log(BEST_REWARD, &rerun::Scalars::single(best))
                .map_err(rerun_err)?;
            rec.log(BEST_SO_FAR, &rerun::Scalars::single(self.best_so_far))
                .map_err(rerun_err)?;
            let mean = rewards.iter().sum::<f64>() / rewards.len() as f64;
            rec.log(MEAN_REWARD, &rerun::Scalars::single(mean))
                .map_err(rerun_err)?;
        }
        let successes = rows.iter().filter(|r| r.success == Some(true)).count();
        rec.log(SUCCESSES, &rerun::Scalars::single(successes as f64))
            .map_err(rerun_err)?;
        // The CMA-ES mean and step size each generation was sampled with, from the
        // campaign's replayed history once the state has it.
        if round == 0
            && let Ok(data) = super::campaign::load(&self.dir)
            && let Some(h) = data.history.iter().find(|h| h.generation == g)
        {
            rec.log(SIGMA, &rerun::Scalars::single(h.sigma))
                .map_err(rerun_err)?;
            for (k, name) in super::campaign::parameter_names(&data.settings)
                .iter()
                .enumerate()
            {
                if let Some(v) = h.mean.get(k) {
                    rec.log(format!("{MEAN}/{name}"), &rerun::Scalars::single(*v))
                        .map_err(rerun_err)?;
                }
            }
        }
        rec.flush_blocking().map_err(rerun_err)
    }

    fn finish(mut self) -> LiveReport {
        let _ = self.campaign.flush_blocking();
        drop(self.campaign);
        // Every stream is dropped: the queue closes once the sink's last clone goes.
        let dropped = self.sink.dropped.load(Ordering::Relaxed);
        drop(self.sink);
        self.report.dropped = dropped;
        // The forwarding thread gets a moment to send the rest (never waited on for long).
        let until = Instant::now() + Duration::from_secs(3);
        while !self.seen.done.load(Ordering::SeqCst) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(20));
        }
        if !self.seen.connected.load(Ordering::SeqCst) {
            self.report.warnings.push(format!(
                "no viewer was reached at {}: start one there (`rerun`, or .venv/bin/rerun), or \
                 pass --live spawn",
                self.url
            ));
        } else if dropped > 0 {
            self.report.warnings.push(format!(
                "{dropped} live message(s) did not reach the viewer at {} in time (it is slow, \
                 gone, or was never there); {}",
                self.url,
                if self.writer.is_some() {
                    "the file has everything"
                } else {
                    "run `softspin viz` on the campaign to see it all"
                }
            ));
        }
        if let Some(w) = self.writer.take() {
            match w.finish() {
                Ok(p) => self.report.saved = Some(p),
                Err(e) => self.report.warnings.push(e.to_string()),
            }
        }
        self.report
    }
}

/// Returns the memory a trial's view freed to the system (its frames and chunks were freed
/// on the batcher's, the encoder's and the gRPC client's threads too), so that the campaign's
/// own scoring does not find it still resident beside its frames.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn give_back_freed_memory() {
    // SAFETY: malloc_trim only returns free memory of the allocator's arenas to the system;
    // it takes the arenas' locks and touches no memory in use.
    unsafe {
        libc::malloc_trim(0);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn give_back_freed_memory() {}

/// A recording of `app` logging to `sink`, named `name` in the viewer's list.
fn open(
    sink: &LiveSink,
    app: &'static str,
    id: &str,
    name: &str,
) -> Result<RecordingStream, VizError> {
    let rec = RecordingStreamBuilder::new(app)
        .recording_id(id)
        .recording_name(name)
        .batcher_config(rerun::log::ChunkBatcherConfig {
            max_bytes_in_flight: BATCHER_BYTES as u64,
            ..rerun::log::ChunkBatcherConfig::DEFAULT
        })
        .buffered()
        .map_err(rerun_err)?;
    rec.set_sink(Box::new(sink.clone()));
    Ok(rec)
}

/// This run's name in recording ids: the campaign's folder and the time it started, so a
/// resumed run's recordings sit beside the earlier ones.
fn run_id(dir: &Path) -> String {
    static STARTED: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    let t = STARTED.get_or_init(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs())
    });
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    format!("{name}-{t}")
}

/// The scored steps in the folder, in order: `(generation, confirmation round (0 for a
/// generation), scores table, trials folder)`.
fn scored_steps(dir: &Path) -> Vec<(u64, usize, PathBuf, PathBuf)> {
    let mut out = Vec::new();
    // An evaluation's folder: its trials and table at the top.
    let scores = dir.join("scores.parquet");
    if scores.is_file() {
        out.push((0, 0, scores, dir.join("trials")));
    }
    let mut last = 0;
    for g in 0.. {
        let gen_dir = generation_dir(dir, g);
        if !gen_dir.is_dir() {
            break;
        }
        last = g;
        let scores = gen_dir.join("scores.parquet");
        if scores.is_file() {
            out.push((g, 0, scores, gen_dir.join("trials")));
        }
    }
    for round in 1.. {
        let r = round_dir(dir, round);
        if !r.is_dir() {
            break;
        }
        let scores = r.join("scores.parquet");
        if scores.is_file() {
            out.push((last, round, scores, r.join("trials")));
        }
    }
    out
}

/// What the loop is doing, read from which files exist: recording trial k of n of a
/// generation (or confirmation round), scoring it, or done.
pub fn phase_of(dir: &Path) -> String {
    let step = |d: &Path, what: &str| -> Option<String> {
        let plan = softspin_schemas::plan::Plan::load(&d.join("plan.json")).ok()?;
        if d.join("scores.parquet").is_file() {
            return None;
        }
        let n = plan.candidates.len();
        let done = plan
            .candidates
            .iter()
            .filter(|c| softspin_schemas::plan::trial_path(&d.join("trials"), &c.id).is_file())
            .count();
        Some(if done < n {
            format!("recording trial {}/{n} of {what}", done + 1)
        } else {
            format!("scoring {what}")
        })
    };
    if !generation_dir(dir, 0).is_dir() && !dir.join("campaign.json").is_file() {
        // An evaluation: its trials at the top.
        if dir.join("scores.parquet").is_file() {
            return "the evaluation scored".into();
        }
        let n = std::fs::read_dir(dir.join("trials"))
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(".mcap"))
            .count();
        return format!("the evaluation: {n} trial(s) recorded");
    }
    let mut g = 0;
    while generation_dir(dir, g + 1).is_dir() {
        g += 1;
    }
    for round in (1..=64).rev() {
        let r = round_dir(dir, round);
        if r.is_dir() {
            return step(&r, &format!("confirmation round {round}"))
                .unwrap_or_else(|| format!("confirmation round {round} scored"));
        }
    }
    step(&generation_dir(dir, g), &format!("generation {g}"))
        .unwrap_or_else(|| format!("generation {g} scored"))
}
