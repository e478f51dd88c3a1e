//! `softspin viz`: a trial or a learning campaign as a Rerun recording, written to an `.rrd`
//! file (atomically; by default next to the input) or streamed to a spawned viewer, with a
//! blueprint that opens it laid out. A trial is scored by the same loop as `softspin score`,
//! so its plots equal the scoring tables. A campaign's file holds two recordings: the
//! campaign's plots, and the view of its best trial.

pub mod blueprint;
pub mod calibration;
pub mod campaign;
pub mod live;
pub mod output;
pub mod paths;
mod streamed;
pub mod topics;
pub mod trial;

use std::path::PathBuf;

use rerun::blueprint::BlueprintActivation;
use rerun::{RecordingStream, RecordingStreamBuilder};

use crate::score::batch::Segmenters;
use crate::score::config::ScoreConfig;

/// Application id of a trial's recording (its blueprint is stored per application).
pub const TRIAL_APP_ID: &str = "softspin_trial";
/// Application id of a campaign's recording.
pub const CAMPAIGN_APP_ID: &str = "softspin_campaign";

/// Why a visualisation failed.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// A trial file could not be read.
    #[error(transparent)]
    Read(#[from] softspin_trial::ReadError),
    /// A campaign's scores table could not be read.
    #[error(transparent)]
    Table(#[from] crate::score::tables::TableError),
    /// The input cannot be read, or is neither a trial nor a campaign.
    #[error("{path}: {message}")]
    Input {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// The output cannot or must not be written.
    #[error("{path}: {message}")]
    Output {
        /// The output file.
        path: PathBuf,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A message that names its file already (from the trial reader).
    #[error("{0}")]
    Message(String),
    /// The Rerun SDK refused (logging, encoding, spawning the viewer).
    #[error("Rerun: {0}")]
    Rerun(String),
}

/// Maps a Rerun SDK error.
pub(crate) fn rerun_err(e: impl std::fmt::Display) -> VizError {
    VizError::Rerun(e.to_string())
}

/// Where the recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// An `.rrd` file, replaced atomically.
    File(PathBuf),
    /// A new Rerun viewer (`rerun` on `PATH`, or the executable given).
    Spawn(Option<PathBuf>),
}

/// What `softspin viz` was asked to show.
#[derive(Debug)]
pub struct Request {
    /// A trial file or a campaign folder.
    pub input: PathBuf,
    /// Output file (`None`: next to the input) or `--spawn`.
    pub target: Option<Target>,
    /// Replace an output file softspin did not write.
    pub force: bool,
    /// Scoring settings (as `softspin score --config`).
    pub config: ScoreConfig,
    /// The segmenter (as `softspin score --segmenter ...`).
    pub segmenters: Segmenters,
    /// `softspin score`'s segment cache to take masks from.
    pub cache: Cache,
}

/// Where cached masks are looked up (read only).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Cache {
    /// `.softspin-cache` for a trial (as `softspin score`), `CAMPAIGN/cache` for a campaign
    /// (as `softspin campaign`).
    Default,
    /// This folder.
    Dir(PathBuf),
    /// Always segment.
    Off,
}

impl Cache {
    fn dir(&self, campaign: Option<&std::path::Path>) -> Option<PathBuf> {
        match (self, campaign) {
            (Cache::Default, Some(c)) => Some(c.join("cache")),
            (Cache::Default, None) => Some(PathBuf::from(".softspin-cache")),
            (Cache::Dir(d), _) => Some(d.clone()),
            (Cache::Off, _) => None,
        }
    }
}

/// What was shown.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The file written (none when streamed to a viewer).
    pub written: Option<PathBuf>,
    /// The trial shown (a campaign's best trial), if any.
    pub trial: Option<trial::TrialView>,
    /// The campaign shown, if any.
    pub campaign: Option<campaign::CampaignData>,
}

/// The recordings of one run and where they go.
struct Recordings {
    target: Target,
    writer: Option<output::RrdWriter>,
    streams: Vec<RecordingStream>,
}

impl Recordings {
    fn new(target: Target) -> Result<Recordings, VizError> {
        let writer = match &target {
            Target::File(path) => Some(output::RrdWriter::create(path)?),
            Target::Spawn(_) => None,
        };
        Ok(Recordings {
            target,
            writer,
            streams: Vec::new(),
        })
    }

    fn open(&mut self, app_id: &'static str) -> Result<RecordingStream, VizError> {
        let builder = RecordingStreamBuilder::new(app_id);
        let rec = match (&self.target, &self.writer) {
            (Target::File(_), Some(w)) => {
                let rec = builder.buffered().map_err(rerun_err)?;
                rec.set_sink(Box::new(w.clone()));
                rec
            }
            (Target::Spawn(exe), _) => {
                let opts = rerun::SpawnOptions {
                    executable_path: exe.as_ref().map(|p| p.display().to_string()),
                    ..Default::default()
                };
                builder.spawn_opts(&opts).map_err(|e| {
                    VizError::Rerun(format!(
                        "{e}; install the viewer (`pip install rerun-sdk==0.36.3`, as \
                         scripts/setup.sh does into .venv) and put it on PATH, or write a file \
                         with --out"
                    ))
                })?
            }
            (Target::File(_), None) => return Err(rerun_err("no file to write to")),
        };
        self.streams.push(rec.clone());
        Ok(rec)
    }

    /// Flushes every recording; writes the file into place or removes it on failure.
    fn finish(self, ok: bool) -> Result<Option<PathBuf>, VizError> {
        let mut flushed = Ok(());
        for rec in &self.streams {
            if let Err(e) = rec.flush_blocking() {
                flushed = Err(rerun_err(e));
            }
        }
        // Dropping the streams joins their threads: every message has reached the writer.
        drop(self.streams);
        match self.writer {
            Some(w) if ok && flushed.is_ok() => w.finish().map(Some),
            Some(w) => {
                w.abandon();
                flushed.map(|()| None)
            }
            None => flushed.map(|()| None),
        }
    }
}

/// Sends a layout as the recording's active and default blueprint. The viewer takes it when
/// it comes before the data (as the Python SDK's `default_blueprint` does).
pub(crate) fn send_blueprint(
    rec: &RecordingStream,
    bp: &rerun::blueprint::Blueprint,
) -> Result<(), VizError> {
    bp.send(
        rec,
        BlueprintActivation {
            make_active: true,
            make_default: true,
        },
    )
    .map_err(rerun_err)
}

/// Shows a trial or a campaign.
pub fn run(req: &Request) -> Result<Outcome, VizError> {
    let input = &req.input;
    let is_campaign = if input.is_dir() {
        if !input.join("campaign.json").is_file() {
            return Err(VizError::Input {
                path: input.clone(),
                message: "is a folder without campaign.json; give a trial file (.mcap) or a \
                          campaign folder (softspin campaign / optimize init)"
                    .into(),
            });
        }
        true
    } else if input.is_file() {
        false
    } else {
        return Err(VizError::Input {
            path: input.clone(),
            message: "no such file or folder".into(),
        });
    };
    let target = req
        .target
        .clone()
        .unwrap_or_else(|| Target::File(output::default_path(input, is_campaign)));
    if let Target::File(path) = &target {
        output::check_target(path, req.force)?;
    }
    let mut recs = Recordings::new(target)?;
    let mut outcome = Outcome {
        written: None,
        trial: None,
        campaign: None,
    };
    match log_all(&mut recs, req, is_campaign, &mut outcome) {
        Ok(()) => {
            outcome.written = recs.finish(true)?;
            Ok(outcome)
        }
        Err(e) => {
            // The temporary file goes; the error is the first one.
            let _ = recs.finish(false);
            Err(e)
        }
    }
}

fn log_all(
    recs: &mut Recordings,
    req: &Request,
    is_campaign: bool,
    outcome: &mut Outcome,
) -> Result<(), VizError> {
    let input = &req.input;
    if is_campaign {
        let data = campaign::load(input)?;
        // The best trial first: the viewer opens a file on its last recording, the campaign.
        if let Some(best) = &data.best_trial {
            let rec = recs.open(TRIAL_APP_ID)?;
            let view = trial::log_trial(
                &rec,
                best,
                &req.config,
                &req.segmenters,
                req.cache.dir(Some(input)).as_deref(),
            )?;
            outcome.trial = Some(view);
        }
        let rec = recs.open(CAMPAIGN_APP_ID)?;
        send_blueprint(
            &rec,
            &blueprint::campaign(&campaign::parameter_names(&data.settings)),
        )?;
        campaign::log_campaign(&rec, &data)?;
        outcome.campaign = Some(data);
    } else {
        let rec = recs.open(TRIAL_APP_ID)?;
        let view = trial::log_trial(
            &rec,
            input,
            &req.config,
            &req.segmenters,
            req.cache.dir(None).as_deref(),
        )?;
        outcome.trial = Some(view);
    }
    Ok(())
}

/// What a run did, for the terminal: the file, the trial's score or why scoring failed, and
/// the campaign's notes.
pub fn describe(o: &Outcome) -> String {
    let mut s = String::new();
    if let Some(c) = &o.campaign {
        s += &format!(
            "campaign {}: {} generation(s) scored{}\n",
            c.settings.name,
            c.generations.len(),
            if c.history_verified {
                ", CMA-ES history replayed and checked against state.json"
            } else {
                ""
            }
        );
        for n in &c.notes {
            s += &format!("note: {n}\n");
        }
    }
    if let Some(t) = &o.trial {
        match (&t.reward, &t.score_error) {
            (Some(r), _) => {
                s += &format!(
                    "trial {}: {} frames, reward {r:.3}, success {}; masks {}\n",
                    t.trial_id,
                    t.frames,
                    t.success.unwrap_or(false),
                    if t.masks_from_cache {
                        "from the segment cache"
                    } else {
                        "segmented"
                    }
                )
            }
            (None, Some(e)) => {
                s += &format!(
                    "trial {}: {} frames shown without estimates: scoring failed: {e}\n",
                    t.trial_id, t.frames
                )
            }
            (None, None) => {}
        }
    }
    match &o.written {
        Some(p) => {
            s += &format!(
                "wrote {} (open it with `rerun {}`)\n",
                p.display(),
                p.display()
            )
        }
        None => s += "streamed to the viewer\n",
    }
    s
}
