//! `softspin export lerobot`: trials, trial folders, campaign folders and ROS 2 bags as a
//! LeRobot v3.0 dataset (RGB-D included).

use super::*;
use softspin_analysis::export::depth_quant::DepthQuantisation;
use softspin_analysis::export::encode::{Codec, ColourEncoding};
use softspin_analysis::export::episode::EpisodeSettings;
use softspin_analysis::export::source::JointTopics;
use softspin_analysis::export::{ExportSettings, TrialEvent, export_lerobot};

/// The export formats.
#[derive(Debug, clap::Subcommand)]
pub enum ExportCommand {
    /// Write trials as a LeRobot v3.0 dataset in DIR: one episode per trial, with
    /// `observation.images.color` (AV1 video, LeRobot's default encoding),
    /// `observation.images.depth` (lossless HEVC of 12-bit log-quantised depth, as LeRobot
    /// 0.6 stores it; --no-depth leaves it out), `observation.state` (the six servos'
    /// positions m1a_deg..m3b_deg, then the arm pose when recorded) and `action` (the six
    /// servo goals), each sampled at the camera's frame times (the last reading or goal at
    /// or before each frame). The episodes table also holds each trial's action (s, d, g),
    /// reward, r_rot, p_fall and success label (from the scores.parquet beside it or
    /// --scores), object, generation and candidate; the task is "spin OBJECT one full turn".
    ///
    /// The dataset is built in DIR.partial and renamed to DIR when whole; run again after an
    /// interruption, it reuses the episodes it finished. A damaged trial, frames that are not
    /// on one 1/fps grid (dropped or irregular) and a bag without its topics are refused,
    /// naming the file; the others are still made (exit 1, no dataset unless --skip-failed).
    /// Encoding runs ffmpeg (scripts/setup.sh installs Debian's). docs/lerobot.md says how
    /// to load the result.
    Lerobot(LerobotArgs),
}

/// `softspin export lerobot`'s options.
#[derive(Debug, clap::Args)]
pub struct LerobotArgs {
    /// Trial files, folders of them, campaign folders (searched recursively for `.mcap`
    /// files) or ROS 2 bags (their `.mcap` files or folders).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// The dataset folder to create (must not exist).
    #[arg(long)]
    pub out: PathBuf,
    /// Colour codec: `av1` (libsvtav1, LeRobot's default), `h264` (libx264) or `hevc`
    /// (libx265).
    #[arg(long, value_parser = ["av1", "h264", "hevc"], default_value = "av1")]
    pub codec: String,
    /// Colour quality (constant rate factor; lower is better and larger). 30 is LeRobot's
    /// default.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(0..=63))]
    pub crf: u32,
    /// Export depth as `observation.images.depth` (the default).
    #[arg(long, overrides_with = "no_depth")]
    pub keep_depth: bool,
    /// Leave depth out (colour, state and action only; about a third of the size).
    #[arg(long, overrides_with = "keep_depth")]
    pub no_depth: bool,
    /// Scores tables (`softspin score`'s per-trial table) for the episodes' reward, r_rot,
    /// p_fall and label, besides the scores.parquet found next to each trial (a campaign's
    /// generation folders).
    #[arg(long)]
    pub scores: Vec<PathBuf>,
    /// Actions table for trials without softspin metadata (ROS 2 bags), as for `softspin
    /// score`: a `file_stem` column and any of `object`, `campaign`, `generation`,
    /// `candidate`, `trial_id`, `s0_deg`..`s5_deg`, `catch_delay_secs`, `grasp_offset_mm`.
    #[arg(long)]
    pub actions: Option<PathBuf>,
    /// Scoring settings (TOML) whose `[input]` table names a bag's colour, depth and
    /// camera-info topics when they are not realsense-ros's.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// A bag's `sensor_msgs/msg/JointState` topic of measured positions (observation.state).
    #[arg(long, default_value = "/joint_states")]
    pub joint_states: String,
    /// A bag's `sensor_msgs/msg/JointState` topic of goals (action).
    #[arg(long, default_value = "/joint_goals")]
    pub joint_goals: String,
    /// `robot_type` in info.json (default: `softspin_RIG` from the trials' metadata, e.g.
    /// `softspin_sim`; `unknown` for bags).
    #[arg(long)]
    pub robot_type: Option<String>,
    /// Trials encoded at once (at least 1); each runs two ffmpeg processes.
    #[arg(long, default_value_t = 2, value_parser = jobs_parser())]
    pub jobs: usize,
    /// Make the dataset of the trials that succeeded even when some failed (the exit code is
    /// still 1).
    #[arg(long)]
    pub skip_failed: bool,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(command: ExportCommand) -> anyhow::Result<bool> {
    let ExportCommand::Lerobot(a) = command;
    let codec = match a.codec.as_str() {
        "h264" => Codec::H264,
        "hevc" => Codec::Hevc,
        _ => Codec::Av1,
    };
    let input = match &a.config {
        Some(p) => ScoreConfig::load(p)?.input,
        None => Default::default(),
    };
    let actions = a
        .actions
        .as_ref()
        .map(|p| softspin_analysis::score::sidecar::Actions::load(p))
        .transpose()?;
    let settings = ExportSettings {
        episode: EpisodeSettings {
            colour: ColourEncoding { codec, crf: a.crf },
            depth: (!a.no_depth).then(DepthQuantisation::default),
            joints: JointTopics {
                states: a.joint_states,
                goals: a.joint_goals,
            },
            input,
        },
        jobs: a.jobs,
        robot_type: a.robot_type,
        scores: a.scores,
        actions,
        skip_failed: a.skip_failed,
    };
    let trials = softspin_analysis::score::batch::find_trials(&a.paths)?;
    if trials.is_empty() {
        anyhow::bail!("no .mcap trial files under {:?}", a.paths);
    }
    let bar = ProgressBar::new(trials.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let report = export_lerobot(&trials, &a.out, &settings, &|event| {
        bar.inc(1);
        match event {
            TrialEvent::Made(_) => {}
            TrialEvent::Reused(p) => {
                bar.println(format!("reused (finished earlier): {}", p.display()))
            }
            TrialEvent::Failed(e) => bar.println(format!("failed: {e}")),
        }
    })?;
    bar.finish_and_clear();
    for e in &report.failed {
        eprintln!("failed: {e}");
    }
    match &report.out {
        Some(out) => eprintln!(
            "exported {} episode(s), {} frames ({} reused from an earlier run{}), {:.1} MB, to {}",
            report.episodes,
            report.frames,
            report.reused,
            if report.failed.is_empty() {
                String::new()
            } else {
                format!(
                    "; {} trial(s) failed and were left out",
                    report.failed.len()
                )
            },
            report.bytes as f64 / 1e6,
            out.display()
        ),
        None => eprintln!(
            "{} trial(s) failed: no dataset written; the finished episodes are kept in {} for \
             the next run (or --skip-failed to export the others)",
            report.failed.len(),
            report.staging.display()
        ),
    }
    Ok(report.failed.is_empty())
}
