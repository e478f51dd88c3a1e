//! One trial made into one episode's parts, in its own folder of the staging area: the
//! colour and depth videos, and `episode.json` (the state and action per frame, the pixel
//! histograms, the trial's identity), written last, so a folder with it is finished.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use softspin_trial::{DamagePolicy, Frame, ReadError, Trial};

use super::depth_quant::DepthQuantisation;
use super::encode::{ColourEncoding, EncodeError, Encoder};
use super::grid::{self, OffGrid};
use super::source::{self, JointTopics, SignalError, Signals};
use super::stats::ChannelHistograms;

/// The file that marks an episode's folder finished.
pub const RECORD: &str = "episode.json";
/// The colour video in an episode's folder.
pub const COLOUR_VIDEO: &str = "color.mp4";
/// The depth video in an episode's folder.
pub const DEPTH_VIDEO: &str = "depth.mp4";

/// What identifies a trial, from its metadata (empty for a ROS 2 bag).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Identity {
    /// `trial_id`.
    pub trial_id: String,
    /// Object (`pen1`).
    pub object: String,
    /// Campaign.
    pub campaign: String,
    /// Generation.
    pub generation: Option<u32>,
    /// Candidate id.
    pub candidate: String,
    /// The action's servo deltas s, degrees.
    pub servo_deltas_deg: Option<[f64; 6]>,
    /// The action's catch delay d, seconds.
    pub catch_delay_secs: Option<f64>,
    /// The action's grasp offset g, millimetres.
    pub grasp_offset_mm: Option<f64>,
    /// The rig (`sim`, a real rig's name).
    pub rig: String,
}

/// One finished episode's parts (`episode.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// The trial file.
    pub source: PathBuf,
    /// Its size, bytes (with the settings, what makes a finished folder reusable).
    pub source_bytes: u64,
    /// The export settings it was made with.
    pub settings: String,
    /// Frames a second.
    pub fps: u32,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// `observation.state`'s names.
    pub state_names: Vec<String>,
    /// `action`'s names.
    pub action_names: Vec<String>,
    /// `observation.state` per frame.
    pub state: Vec<Vec<f32>>,
    /// `action` per frame.
    pub action: Vec<Vec<f32>>,
    /// Colour histograms (sparse, per channel).
    pub colour_histogram: Vec<Vec<(u32, u64)>>,
    /// Depth histogram in millimetres (sparse), when depth is exported.
    pub depth_histogram: Option<Vec<Vec<(u32, u64)>>>,
    /// The trial's identity.
    pub identity: Identity,
    /// The trial is a ROS 2 bag.
    pub is_bag: bool,
}

impl EpisodeRecord {
    /// Frames.
    pub fn length(&self) -> usize {
        self.state.len()
    }
}

/// Why a trial could not become an episode.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The trial file is damaged or unreadable.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// Its state or action topics are missing or inconsistent.
    #[error(transparent)]
    Signals(#[from] SignalError),
    /// A frame off the frame grid.
    #[error("{path}: cannot put the frames on one 1/fps grid: {problem}")]
    OffGrid {
        /// The trial.
        path: PathBuf,
        /// The frame.
        problem: OffGrid,
    },
    /// No usable frame rate.
    #[error("{path}: {problem}")]
    FrameRate {
        /// The trial.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// No frames.
    #[error("{path} has no RGB-D frames")]
    NoFrames {
        /// The trial.
        path: PathBuf,
    },
    /// Encoding failed.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// Writing the episode's files failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// How episodes are made.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSettings {
    /// The colour encoder.
    pub colour: ColourEncoding,
    /// Depth exported (as LeRobot 0.6's depth video).
    pub depth: Option<DepthQuantisation>,
    /// A bag's joint topics.
    pub joints: JointTopics,
    /// A bag's image topics.
    pub input: softspin_trial::InputTopics,
}

impl EpisodeSettings {
    /// The settings as text, recorded in each episode (a finished one is reused only when
    /// made the same way).
    pub fn key(&self) -> String {
        format!(
            "softspin {}; {:?}; {:?}; {:?}; {:?}",
            env!("CARGO_PKG_VERSION"),
            self.colour,
            self.depth,
            self.joints,
            self.input
        )
    }
}

/// The encoders of an episode, started once the frame rate is known.
struct Videos {
    colour: Encoder,
    depth: Option<Encoder>,
}

/// Makes `path`'s episode in `dir` (created; anything there is replaced).
pub fn make_episode(
    path: &Path,
    dir: &Path,
    settings: &EpisodeSettings,
) -> Result<EpisodeRecord, EpisodeError> {
    let write_err = |p: &Path| {
        let p = p.to_path_buf();
        move |source| EpisodeError::Write { path: p, source }
    };
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(write_err(dir))?;
    }
    std::fs::create_dir_all(dir).map_err(write_err(dir))?;
    let source_bytes = std::fs::metadata(path)
        .map_err(|source| ReadError::Io {
            path: path.into(),
            source,
        })?
        .len();
    let trial = Trial::open_input(path, DamagePolicy::Refuse, &settings.input)?;
    let is_bag = trial.is_ros2_bag();
    let identity = identity_of(&trial);
    let metadata_fps = trial.metadata.as_ref().map(|m| m.fps);
    let fps = match metadata_fps {
        Some(f) if f > 0.0 => {
            let whole = f.round();
            if (f - whole).abs() > 1e-6 {
                return Err(EpisodeError::FrameRate {
                    path: path.into(),
                    problem: format!(
                        "recorded at {f} frames a second; a LeRobot dataset's fps is a whole number"
                    ),
                });
            }
            Some(whole as u32)
        }
        _ => None,
    };
    // The streams are read before the frames (a bag without its joint topics is refused
    // before any encoding); a bag's are put on the frames' time base once the frames say
    // which stamp their times count from.
    let signals = if is_bag {
        source::bag_signals(path, &settings.joints)?
    } else {
        source::softspin_signals(path)?
    };
    let (width, height) = (trial.calibration.width, trial.calibration.height);
    let quant_table = settings.depth.map(|q| q.table());
    let mut colour_hist = ChannelHistograms::new(3, 256);
    let mut depth_hist = settings.depth.map(|_| ChannelHistograms::new(1, 1 << 16));
    let mut times: Vec<u64> = Vec::new();
    // A bag's rate comes from its first frames' times, held back until it is known.
    const RATE_FRAMES: usize = 8;
    let mut held_back: Vec<Frame> = Vec::new();
    let mut fps_known = fps;
    let mut videos: Option<Videos> = None;
    let mut depth_bytes: Vec<u8> = Vec::new();

    let start_videos = |fps: u32| -> Result<Videos, EpisodeError> {
        Ok(Videos {
            colour: Encoder::colour(
                &dir.join(COLOUR_VIDEO),
                (width, height),
                fps,
                settings.colour,
            )?,
            depth: match settings.depth {
                Some(_) => Some(Encoder::depth(
                    &dir.join(DEPTH_VIDEO),
                    (width, height),
                    fps,
                )?),
                None => None,
            },
        })
    };
    let mut feed = |f: Frame,
                    fps: u32,
                    videos: &mut Videos,
                    times: &mut Vec<u64>|
     -> Result<(), EpisodeError> {
        let first = times.first().copied().unwrap_or(f.time_ns);
        grid::check_on_grid(times.len(), f.time_ns, first, fps).map_err(|problem| {
            EpisodeError::OffGrid {
                path: path.into(),
                problem,
            }
        })?;
        times.push(f.time_ns);
        colour_hist.add_u8(&f.rgb);
        videos.colour.write(&f.rgb)?;
        if let (Some(enc), Some(table), Some(h)) = (
            videos.depth.as_mut(),
            quant_table.as_ref(),
            depth_hist.as_mut(),
        ) {
            h.add_u16(&f.depth_mm);
            depth_bytes.clear();
            for &mm in &f.depth_mm {
                depth_bytes.extend_from_slice(&table[usize::from(mm)].to_le_bytes());
            }
            enc.write(&depth_bytes)?;
        }
        Ok(())
    };
    let scan = trial.for_each_frame(&mut |f: Frame| -> Result<(), EpisodeError> {
        held_back.push(f);
        if fps_known.is_none() {
            if held_back.len() < RATE_FRAMES {
                return Ok(());
            }
            let t: Vec<u64> = held_back.iter().map(|f| f.time_ns).collect();
            fps_known = Some(rate_of(path, &t)?);
        }
        let fps = fps_known.unwrap_or(1);
        if videos.is_none() {
            videos = Some(start_videos(fps)?);
        }
        if let Some(v) = videos.as_mut() {
            for g in std::mem::take(&mut held_back) {
                feed(g, fps, v, &mut times)?;
            }
        }
        Ok(())
    })?;
    // A short bag: its rate from the frames it has.
    if !held_back.is_empty() {
        let t: Vec<u64> = held_back.iter().map(|f| f.time_ns).collect();
        let fps = rate_of(path, &t)?;
        fps_known = Some(fps);
        let mut v = start_videos(fps)?;
        for g in std::mem::take(&mut held_back) {
            feed(g, fps, &mut v, &mut times)?;
        }
        videos = Some(v);
    }
    let (Some(videos), Some(fps)) = (videos, fps_known) else {
        return Err(EpisodeError::NoFrames { path: path.into() });
    };
    videos.colour.finish()?;
    if let Some(d) = videos.depth {
        d.finish()?;
    }
    let signals: Signals = match scan.time_origin_ns {
        Some(origin) if is_bag => signals.rebased(origin.max(0) as u64),
        _ => signals,
    };
    let record = EpisodeRecord {
        source: path.into(),
        source_bytes,
        settings: settings.key(),
        fps,
        width,
        height,
        state_names: signals.state_names(),
        action_names: signals.goals.names.clone(),
        state: times.iter().map(|&t| signals.state_at(t)).collect(),
        action: times.iter().map(|&t| signals.action_at(t)).collect(),
        colour_histogram: colour_hist.to_sparse(),
        depth_histogram: depth_hist.map(|h| h.to_sparse()),
        identity,
        is_bag,
    };
    let json = serde_json::to_vec(&record).map_err(|e| EpisodeError::Write {
        path: dir.join(RECORD),
        source: std::io::Error::other(e),
    })?;
    softspin_schemas::atomic_file::write_atomically(&dir.join(RECORD), &json)
        .map_err(write_err(&dir.join(RECORD)))?;
    Ok(record)
}

fn rate_of(path: &Path, times: &[u64]) -> Result<u32, EpisodeError> {
    grid::frame_rate_of(times).ok_or_else(|| EpisodeError::FrameRate {
        path: path.into(),
        problem: format!(
            "the first {} frames' times give no whole frame rate (frames at irregular times)",
            times.len()
        ),
    })
}

fn identity_of(trial: &Trial) -> Identity {
    let Some(m) = &trial.metadata else {
        return Identity::default();
    };
    let action = m.action.as_ref();
    Identity {
        trial_id: m.trial_id.clone(),
        object: m.object.clone(),
        campaign: m.campaign.clone(),
        generation: Some(m.generation),
        candidate: m.candidate_id.clone(),
        servo_deltas_deg: action.and_then(|a| a.servo_deltas_deg.clone().try_into().ok()),
        catch_delay_secs: action.map(|a| a.catch_delay_secs),
        grasp_offset_mm: action.map(|a| a.grasp_offset_mm),
        rig: m.rig.clone(),
    }
}

/// A finished episode in `dir` made from `path` with `settings`, if there is one.
pub fn finished_episode(
    dir: &Path,
    path: &Path,
    settings: &EpisodeSettings,
) -> Option<EpisodeRecord> {
    let bytes = std::fs::read(dir.join(RECORD)).ok()?;
    let record: EpisodeRecord = serde_json::from_slice(&bytes).ok()?;
    let size = std::fs::metadata(path).ok()?.len();
    let videos_there = dir.join(COLOUR_VIDEO).is_file()
        && (settings.depth.is_none() || dir.join(DEPTH_VIDEO).is_file());
    (record.source == path
        && record.source_bytes == size
        && record.settings == settings.key()
        && videos_there)
        .then_some(record)
}
