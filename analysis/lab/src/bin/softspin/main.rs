//! `softspin`: offline analysis of recorded trials and the learning loop; one module per
//! subcommand, the options they share (segmenter, trial retention, device) here.

mod calibrate;
mod campaign;
mod convert;
mod eval;
mod export;
mod inspect;
mod live;
mod merge;
mod optimize;
mod report;
mod score;
mod segment;
mod table1;
mod viz;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use softspin_analysis::optimize::campaign::CampaignSettings;
use softspin_analysis::score::config::ScoreConfig;

/// Score, optimise and visualise soft-hand pen-spinning trials, and run the learning loop.
///
/// Offline analysis of softspin trials: `inspect` a trial, `segment` it with the ONNX model,
/// `score` trials into tables (or one shard of them per cluster task, and `merge` the shards),
/// `optimize` the action with CMA-ES one generation at a time or run the whole `campaign` on
/// a rig (the simulated one, or a real one with --rig RIG.toml), `eval` an action, regenerate
/// the paper's `table1` on the simulated rig, `viz` a trial or campaign in Rerun, `convert`
/// trials' frames, `export` them as a LeRobot dataset, and `report` campaigns as plots.
#[derive(Parser, Debug)]
#[command(name = "softspin", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Write a report of one or more campaigns to OUT: learning curves, theta_z traces of the
    /// initial and the best action (one fresh trial each on the simulated rig), success against
    /// the grasp offset g, Table I with 95% Wilson intervals (with --table1) and the
    /// sensitivity of labels and rewards to lambda and n (the campaigns re-scored on a grid).
    /// Plots are PNG and SVG; OUT/index.md embeds them with the numbers behind them; the
    /// tables made for it are in OUT/inputs/.
    Report(report::Args),
    /// Regenerate the paper's Table I on the simulated rig (runs eight campaigns and fourteen
    /// evaluations; resumable) and write OUT/table1.md.
    Table1(table1::Args),
    /// Evaluate an action: record TRIALS trials on a rig (the simulated one, or a real one:
    /// --rig RIG.toml), score them, and report successes (by the analysis label, by ground
    /// truth on the simulated rig, by the operator with --confirm-by-operator) with 95% Wilson
    /// intervals.
    Eval(eval::Args),
    /// The learning loop on a rig (the simulated one, or a real one: --rig RIG.toml): record,
    /// score and step each generation. Killed and run again, it continues and ends as an
    /// uninterrupted run would.
    Campaign(campaign::Args),
    /// CMA-ES over the action, one generation at a time.
    Optimize {
        #[command(subcommand)]
        command: optimize::OptimizeCommand,
    },
    /// Segment one trial with the ONNX model (markers on frame 0 as prompts, then mask
    /// propagation) and write each frame's mask as OUT/mask_NNN.png; with --logits also the
    /// low-resolution logits (OUT/logits_NNN.npy, numpy's format) and the decoder calls
    /// (OUT/calls.json), so another runtime can repeat them.
    Segment(segment::Args),
    /// Score trials: reward (r_rot - lambda p_fall) and success label per trial, and the pen's
    /// state per frame. A failed trial becomes a row with its error; the exit code is 1 when
    /// any trial failed. A damaged trial file fails unless --allow-damaged. With --shard I/N
    /// (or inside a Slurm array or Kubernetes Indexed Job) it scores one shard of the trial
    /// list into tables of its own, for `softspin merge`.
    Score(score::Args),
    /// Merge the shard tables of a `softspin score` split over a cluster's tasks (--shard, a
    /// Slurm array, a Kubernetes Indexed Job) into one table in single-machine order; refused,
    /// naming the files, for a missing shard, a duplicated trial, or shards made with other
    /// settings, another model or another trial list.
    Merge(merge::Args),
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
    Viz(viz::Args),
    /// Show a campaign another process runs in a Rerun viewer as it runs (reads its folder,
    /// never writes there).
    Watch(live::WatchArgs),
    /// Find the fingertip box and n_points for this rig's camera from a few bring-up trials
    /// (held still, then spun or dropped) and write them as a scoring config (run it before
    /// the first campaign on a real rig).
    Calibrate(calibrate::Args),
    /// Print a trial file's topics, message counts, duration and metadata, and check all of it
    /// (every chunk's CRC and declared size, the data section's CRC, the summary's and the
    /// metadata's counts); a damaged file exits 1.
    Inspect(inspect::Args),
    /// Re-encode trials' frames into another folder (`--images png|jpeg|raw`), every other
    /// message byte for byte; atomic and resumable.
    Convert(convert::Args),
    /// Export trials, campaigns or ROS 2 bags as a dataset for other tools (`lerobot`: a
    /// LeRobot v3.0 dataset, RGB-D included).
    Export {
        #[command(subcommand)]
        command: export::ExportCommand,
    },
    /// The command-line reference of this binary as Markdown (what docs/cli.md is made of).
    #[command(hide = true)]
    HelpMarkdown,
}

/// A count given on the command line that must be at least `min` (`--jobs`, `--trials`,
/// `--popsize`): 0 is refused by clap with the range in the message.
/// A finite number above zero (a step multiplier).
fn positive_f64(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} must be a finite number above 0")),
        Err(e) => Err(format!("{text:?} is not a number: {e}")),
    }
}

fn at_least(min: u64) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(min..)
}

/// `--jobs`: at least one trial at a time.
fn jobs_parser() -> clap::builder::RangedU64ValueParser<usize> {
    at_least(1)
}

/// `--keep-trials` values: which trial files a loop keeps once scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum KeepTrialsArg {
    /// Every trial.
    All,
    /// The best-rewarded trial of each generation (or evaluation).
    Best,
    /// None.
    None,
}

impl From<KeepTrialsArg> for softspin_lab::campaign_loop::KeepTrials {
    fn from(k: KeepTrialsArg) -> Self {
        use softspin_lab::campaign_loop::KeepTrials;
        match k {
            KeepTrialsArg::All => KeepTrials::All,
            KeepTrialsArg::Best => KeepTrials::Best,
            KeepTrialsArg::None => KeepTrials::None,
        }
    }
}

/// `--confirmation` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ConfirmationArg {
    /// The mean and the top 3 twice each, the 2 leading twice more, the leader once more.
    Race,
    /// The top 3 four times each and the mean once (what campaigns made before the race ran).
    Fixed,
}

impl From<ConfirmationArg> for softspin_analysis::optimize::campaign::Confirmation {
    fn from(c: ConfirmationArg) -> Self {
        use softspin_analysis::optimize::campaign::Confirmation;
        match c {
            ConfirmationArg::Race => Confirmation::Race,
            ConfirmationArg::Fixed => Confirmation::Fixed,
        }
    }
}

/// `--score` values: how a simulated campaign's or evaluation's trials get their rewards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ScoreArg {
    /// Record every trial and score it from the camera's frames (the real loop).
    Camera,
    /// Record nothing: the camera's reward modelled from the simulator's ground truth and
    /// the simulator's success, hundreds of times faster, to study the search over many seeds.
    Seen,
}

impl From<ScoreArg> for softspin_analysis::optimize::campaign::Scoring {
    fn from(s: ScoreArg) -> Self {
        use softspin_analysis::optimize::campaign::Scoring;
        match s {
            ScoreArg::Camera => Scoring::Camera,
            ScoreArg::Seen => Scoring::Seen,
        }
    }
}

/// `--device` values: the ONNX Runtime execution provider.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum DeviceArg {
    /// The CPU.
    Cpu,
    /// An NVIDIA GPU through CUDA (a GPU build of ONNX Runtime).
    Cuda,
}

impl From<DeviceArg> for softspin_analysis::segment::runtime::Device {
    fn from(d: DeviceArg) -> Self {
        use softspin_analysis::segment::runtime::Device;
        match d {
            DeviceArg::Cpu => Device::Cpu,
            DeviceArg::Cuda => Device::Cuda,
        }
    }
}

/// Where `campaign` and `eval` record: the simulated rig or a real one, and who resets the
/// object on a real rig.
#[derive(Debug, Clone, clap::Args)]
struct RigArgs {
    /// Rig to record on: `sim` (the built-in simulated rig) or a rig file (`RIG.toml`,
    /// see docs/real-rig.md). On a real rig each plan is recorded by
    /// `softspin-record run --rig RIG.toml` (found beside this program, or SOFTSPIN_RECORD),
    /// which tells the operator what to do at each reset and stops the arm and the hand on
    /// every way out; the success label is the analysis's (a real rig has no ground truth).
    #[arg(long, default_value = "sim", value_parser = rig_parser)]
    rig: RigArg,
    /// On a real rig, who resets the object: `prompt` (a person, asked at each reset) or
    /// `auto` (an automatic fixture, tests, dry runs).
    #[arg(long, value_parser = ["prompt", "auto"], default_value = "prompt")]
    operator: String,
    /// On a real rig, how long to wait for the operator at a reset, seconds.
    #[arg(long, default_value_t = 600.0)]
    operator_timeout_s: f64,
}

/// `--rig`: the simulated rig or a rig file.
#[derive(Debug, Clone, PartialEq, Eq)]
enum RigArg {
    /// The simulated rig.
    Sim,
    /// A real rig's file.
    File(PathBuf),
}

fn rig_parser(s: &str) -> Result<RigArg, String> {
    if s == "sim" {
        Ok(RigArg::Sim)
    } else if s.ends_with(".toml") {
        Ok(RigArg::File(PathBuf::from(s)))
    } else {
        Err(format!(
            "{s:?} is neither `sim` nor a rig file (RIG.toml); see docs/real-rig.md"
        ))
    }
}

impl RigArgs {
    /// Refuses `--score seen` on a real rig, before anything is opened.
    fn check_scoring(&self, score: ScoreArg) -> anyhow::Result<()> {
        if let (RigArg::File(path), ScoreArg::Seen) = (&self.rig, score) {
            anyhow::bail!(
                "--score seen reads the simulator's ground truth, and {} is a real rig: score \
                 its trials from the camera (--score camera)",
                path.display()
            );
        }
        Ok(())
    }

    /// The recorder of a real rig; `None` for the simulated rig.
    fn real(&self, seed: u64) -> anyhow::Result<Option<softspin_lab::rig_recorder::RigRecorder>> {
        match &self.rig {
            RigArg::Sim => Ok(None),
            RigArg::File(path) => {
                if !path.is_file() {
                    anyhow::bail!(
                        "rig file {} not found; see docs/real-rig.md",
                        path.display()
                    );
                }
                if !(self.operator_timeout_s.is_finite() && self.operator_timeout_s > 0.0) {
                    anyhow::bail!("--operator-timeout-s must be a positive number of seconds");
                }
                Ok(Some(softspin_lab::rig_recorder::RigRecorder::new(
                    path,
                    &self.operator,
                    self.operator_timeout_s,
                    seed,
                )?))
            }
        }
    }
}

/// `--space` values: which action parameters CMA-ES searches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SpaceArg {
    /// (s, d, g): all eight parameters.
    Full,
    /// (s, d): the grasp stays at the centre.
    Sd,
}

impl From<SpaceArg> for softspin_schemas::action::SearchSpace {
    fn from(s: SpaceArg) -> Self {
        match s {
            SpaceArg::Full => softspin_schemas::action::SearchSpace::Full,
            SpaceArg::Sd => softspin_schemas::action::SearchSpace::Sd,
        }
    }
}

/// The search's step sizes, shared by `campaign` and `optimize init`.
#[derive(Debug, clap::Args)]
pub struct StepArgs {
    /// Initial step size, as a fraction of each parameter's range.
    #[arg(long, default_value_t = 0.05)]
    pub sigma: f64,
    /// The grasp offset's initial step as a multiple of --sigma (`full` only): its 80 mm range
    /// is another scale than the servos', and an unbalanced object's grasp lies centimetres
    /// from the centre (3 by the study over 40 seeds per object; 1 is the step before).
    #[arg(long, default_value_t = softspin_analysis::optimize::campaign::GRASP_STEP, value_parser = positive_f64)]
    pub grasp_step: f64,
    /// The six servos' initial step as a multiple of --sigma. Wider (2) finds a narrow
    /// success region more often on the Python mirror, such as the screwdriver's, but on the
    /// real loop it costs pen 1 even with --narrow-at-first-success (docs/learning-loop.md).
    #[arg(long, default_value_t = 1.0, value_parser = positive_f64)]
    pub servo_step: f64,
    /// Each servo's initial step as a multiple of --servo-step, by servo id 0 to 5 (six
    /// numbers; a restart keeps the proportions). Servo 4 (m3's first) looks 1.5 times wider:
    /// the screwdriver's successes lie on a ridge across the grasp and servo 4, found in 131
    /// of 160 seeds against 114 with 1 everywhere (docs/learning-loop.md).
    #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = softspin_analysis::optimize::campaign::SERVO_STEP_BY_ID.to_vec(), value_parser = positive_f64)]
    pub servo_step_by_id: Vec<f64>,
    /// Multiply the step size by this once, when the first generation with a success is told
    /// (1: never): search wide until something works, then close in on it (0.8 by the real
    /// loop over 80 seeds per object, docs/learning-loop.md; CAMPAIGN/narrowed.json records
    /// when).
    #[arg(long, default_value_t = softspin_analysis::optimize::campaign::NARROW_AT_FIRST_SUCCESS, value_parser = positive_f64)]
    pub narrow_at_first_success: f64,
    /// Start the search afresh from its best trial held throughout when this many generations
    /// have been told and none had a success, and again at each further count given (`5,8`;
    /// 0: never): another look for a run stuck on a plateau beside a narrow success region
    /// (docs/learning-loop.md has the real loop's study; CAMPAIGN/restarted.json records each).
    #[arg(long, value_delimiter = ',', default_values_t = softspin_analysis::optimize::campaign::RESTART_AFTER.to_vec())]
    pub restart_after: Vec<u64>,
    /// The grasp offset's step on a restart, as a multiple of --sigma (`full` only): the first
    /// search has climbed to the grasp by then, so the restart looks closer there (1 by the
    /// real loop over 80 seeds, docs/learning-loop.md; --grasp-step restarts as wide as the
    /// start).
    #[arg(long, default_value_t = softspin_analysis::optimize::campaign::RESTART_GRASP_STEP, value_parser = positive_f64)]
    pub restart_grasp_step: f64,
    /// The six servos' step on a restart, as a multiple of --sigma: the first search settled
    /// beside the success region, so the restart looks wider around it (1.5 by the real loop
    /// over 80 seeds, docs/learning-loop.md).
    #[arg(long, default_value_t = softspin_analysis::optimize::campaign::RESTART_SERVO_STEP, value_parser = positive_f64)]
    pub restart_servo_step: f64,
}

/// `--servo-step-by-id`'s six numbers.
pub fn servo_step_by_id(
    asked: &[f64],
) -> anyhow::Result<[f64; softspin_schemas::action::SERVO_COUNT]> {
    asked.try_into().map_err(|_| {
        anyhow::anyhow!(
            "--servo-step-by-id takes {} numbers, one per servo id 0 to {}, not {}",
            softspin_schemas::action::SERVO_COUNT,
            softspin_schemas::action::SERVO_COUNT - 1,
            asked.len()
        )
    })
}

/// Campaign settings from the command line, scored from the camera; the folder's name is the
/// campaign's name.
fn campaign_settings(
    object: String,
    space: SpaceArg,
    popsize: usize,
    steps: &StepArgs,
    confirmation: ConfirmationArg,
    seed: u64,
    out: &std::path::Path,
) -> anyhow::Result<CampaignSettings> {
    let objects = softspin_schemas::plan::OBJECTS;
    if !objects.contains(&object.as_str()) {
        anyhow::bail!(
            "unknown object {object:?}; expected one of {}",
            objects.join(", ")
        );
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| softspin_schemas::plan::is_valid_id(n))
        .with_context(|| {
            format!(
                "campaign folder {} must end in a name of letters, digits, '-' or '_'",
                out.display()
            )
        })?;
    let space = space.into();
    Ok(CampaignSettings {
        name,
        object,
        space,
        popsize,
        sigma0: steps.sigma,
        grasp_step: steps.grasp_step,
        servo_step: steps.servo_step,
        servo_step_by_id: servo_step_by_id(&steps.servo_step_by_id)?,
        narrow_at_first_success: steps.narrow_at_first_success,
        restart_after: softspin_analysis::optimize::campaign::restart_generations(
            &steps.restart_after,
        ),
        restart_grasp_step: Some(steps.restart_grasp_step),
        restart_servo_step: Some(steps.restart_servo_step),
        confirmation: confirmation.into(),
        scoring: Default::default(),
        camera: String::new(),
        seed,
    })
}

fn run(cli: Cli) -> anyhow::Result<bool> {
    match cli.command {
        Command::HelpMarkdown => {
            let options = clap_markdown::MarkdownOptions::new()
                .title("`softspin`".into())
                .show_footer(false);
            print!("{}", clap_markdown::help_markdown_custom::<Cli>(&options));
            Ok(true)
        }
        Command::Report(args) => report::run(args),
        Command::Table1(args) => table1::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Campaign(args) => campaign::run(args),
        Command::Optimize { command } => optimize::run(command),
        Command::Segment(args) => segment::run(args),
        Command::Score(args) => score::run(args),
        Command::Merge(args) => merge::run(args),
        Command::Viz(args) => viz::run(args),
        Command::Watch(args) => live::watch(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Export { command } => export::run(command),
    }
}

/// Which segmenter `softspin score` (and `softspin viz`) runs, and how.
#[derive(Debug, clap::Args)]
struct SegmenterArgs {
    /// Segmenter: `onnx` (the SAM-style ONNX model; the shipped one unless --model) or
    /// `region` (model-free region growing; needs no ONNX Runtime).
    #[arg(long, value_enum, default_value = "onnx")]
    segmenter: SegmenterKind,
    /// Model manifest (TOML) of your own ONNX export, e.g. SAM 2's encoder and decoder; see
    /// models/segmenter/softspin-seg.toml for the format. Default: the shipped model.
    #[arg(long)]
    model: Option<PathBuf>,
    /// ONNX Runtime library (libonnxruntime.so, 1.24 or newer). Default: ORT_DYLIB_PATH, else
    /// the onnxruntime wheel in the project's .venv.
    #[arg(long)]
    ort_lib: Option<PathBuf>,
    /// Execution provider: `cpu`, or `cuda` with a GPU build of ONNX Runtime.
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceArg,
    #[command(flatten)]
    roi: RoiArgs,
}

/// Which part of each frame the model encodes.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct RoiArgs {
    /// Region of interest. `follow`: each frame after the first only around the object (the
    /// last mask's box and --roi-margin-px; the whole frame again when the mask is lost), for
    /// models made for crops (a manifest's [region_of_interest] without input_size, like the
    /// shipped one). `fingertip`: a square around the fingertip box's projection with
    /// --roi-margin-px, the same for every frame of a trial, resized to the model's input
    /// (SAM 2's 1024-pixel exports: more pixels on the pen; and fewer to encode when the
    /// graphs take any size). `auto`: follow where the model can, else fingertip. `off`:
    /// whole frames, resized to the model's input.
    #[arg(long, value_enum, default_value = "auto")]
    pub roi: RoiKind,
    /// Margin of the region of interest, frame pixels.
    #[arg(long, default_value_t = softspin_analysis::segment::sam::DEFAULT_ROI_MARGIN_PX)]
    pub roi_margin_px: u32,
}

impl RoiArgs {
    /// The segmenter's setting.
    pub fn mode(&self) -> softspin_analysis::segment::sam::RoiMode {
        use softspin_analysis::segment::sam::RoiMode;
        let margin_px = self.roi_margin_px;
        match self.roi {
            RoiKind::Auto => RoiMode::Auto { margin_px },
            RoiKind::Follow => RoiMode::Follow { margin_px },
            RoiKind::Fingertip => RoiMode::Fingertip { margin_px },
            RoiKind::Off => RoiMode::Off,
        }
    }
}

/// `--roi` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RoiKind {
    /// Follow where the model can, else the fingertip square.
    Auto,
    /// Around the object.
    Follow,
    /// The fingertip box's square.
    Fingertip,
    /// Whole frames.
    Off,
}

/// `--segmenter` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SegmenterKind {
    /// The ONNX model.
    Onnx,
    /// Region growing.
    Region,
}

impl SegmenterArgs {
    fn segmenters(&self, jobs: usize) -> softspin_analysis::score::batch::Segmenters {
        use softspin_analysis::score::batch::{SegmenterSpec, Segmenters, threads_per_job};
        let spec = match (self.segmenter, &self.model) {
            (SegmenterKind::Region, _) => SegmenterSpec::Region,
            (SegmenterKind::Onnx, Some(m)) => SegmenterSpec::Manifest(m.clone()),
            (SegmenterKind::Onnx, None) => SegmenterSpec::Shipped,
        };
        Segmenters::new(
            spec,
            softspin_analysis::segment::sam::RuntimeOptions {
                library: self.ort_lib.clone(),
                device: self.device.into(),
                threads: threads_per_job(jobs),
                roi: self.roi.mode(),
            },
        )
    }
}

/// At most two glibc arenas: the scoring, live-view, logging and gRPC threads allocate frames
/// and chunks and free them on one another's threads, and an arena per thread keeps hundreds
/// of megabytes of freed frames resident.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn bound_the_allocators_arenas() {
    const ARENAS: libc::c_int = 2;
    // SAFETY: mallopt only sets an allocator parameter; it is called before any other thread
    // exists, and a value it does not take is refused by returning 0, which changes nothing.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, ARENAS);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn bound_the_allocators_arenas() {}

fn main() -> ExitCode {
    bound_the_allocators_arenas();
    match run(Cli::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            // Each cause once: many errors already include their source in their message.
            let chain = softspin_schemas::error_chain::error_chain(e.as_ref());
            eprintln!("error: {chain}");
            ExitCode::FAILURE
        }
    }
}
