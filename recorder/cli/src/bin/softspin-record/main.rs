//! `softspin-record`: runs a plan's trials on the rig and writes one MCAP file per trial; and
//! the real rig's bring-up commands (`doctor`, `hand`, `emulate-hand`, `emulate-arm`).

use std::path::PathBuf;
use std::process::ExitCode;

mod hand_commands;
mod rig_choice;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use rig_choice::RigChoice;
use softspin_recorder::contact_sheet::{SheetFrame, write_contact_sheet};
use softspin_recorder::operator::{Operator, OperatorMode};
use softspin_recorder::record_plan::TrialStatus;
use softspin_schemas::action::{Action, SearchSpace};
use softspin_schemas::plan::{Candidate, OBJECTS, Plan};
use softspin_trial::image_encoding::ImageFormat;

/// Record pen-spinning trials on the soft-hand rig (or the built-in simulated rig), one MCAP
/// file per trial. Trials already finished in the output folder are skipped, so a killed run
/// is resumed by running the same command again.
///
/// On the real rig: describe it in a rig file (see recorder/rig/RIG.example.toml), check it
/// with `doctor`, try the hand with `hand`, then `run --rig RIG.toml`. `emulate-hand` and
/// `emulate-arm` serve an emulated bus and xArm controller to rehearse all of this with
/// nothing attached.
#[derive(Parser, Debug)]
#[command(name = "softspin-record", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Record every candidate of a plan (on the simulated rig, or a real one: --rig RIG.toml).
    Run {
        /// Which rig to run on: `sim` (the built-in simulated rig: physics plus a ray-traced
        /// RGB-D camera) or a rig file (`RIG.toml`) describing a real one. A rig file with
        /// only a `[hand]` table runs the hand-only bring-up rig: the real hand in real time,
        /// no arm (the object is placed by hand), no camera (no frames: the trials cannot be
        /// scored). With `[arm]` (an xArm) and `[camera]` too it runs the full rig (`kind =
        /// "replay"` plays a trial's frames; `kind = "realsense"` streams a RealSense camera
        /// through librealsense2, loaded at run time); one of them without the other is
        /// refused.
        /// The whole plan is checked against the servo limits before anything moves; a hand
        /// fault stops the trial, keeps its `.partial` file (metadata `complete = false` and
        /// the fault) and exits 1; running the same command again records it again.
        #[arg(long, default_value = "sim")]
        rig: RigChoice,
        /// Object in the slot; must match the plan's object.
        #[arg(long)]
        object: String,
        /// The generation's plan (JSON, as written by `softspin optimize`).
        #[arg(long)]
        plan: PathBuf,
        /// Folder for the trial files (`CANDIDATE.mcap`).
        #[arg(long)]
        out: PathBuf,
        /// Seed of the simulated rig's noise; the same seed and plan give the same trials (a
        /// real rig only writes it into each trial's metadata).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// How frames are stored: `raw` (RawImage rgb8 and 16UC1; about 85 MB a simulated
        /// trial), `png` (CompressedImage, colour and depth lossless) or `jpeg` (colour JPEG at
        /// --jpeg-quality, depth lossless PNG; about 26 MB, a third of raw). Every softspin
        /// reader takes all three.
        #[arg(long, default_value = "raw", value_parser = ["raw", "png", "jpeg"])]
        images: String,
        /// JPEG quality of `--images jpeg`, 1 to 100 (below 90 chroma is subsampled 2x2; 85
        /// keeps the scores of raw trials, see docs/images-benchmark.md).
        #[arg(long, default_value_t = softspin_trial::image_encoding::DEFAULT_JPEG_QUALITY,
              value_parser = clap::value_parser!(u8).range(1..=100))]
        jpeg_quality: u8,
        /// On a real rig, who resets the object before each trial: `prompt` (a person: the
        /// recorder says what to do, "place pen2 in the slot with the red marker to the
        /// left, then press Enter", and waits) or `auto` (an automatic fixture, tests, dry
        /// runs: it goes on at once). Ignored on the simulated rig.
        #[arg(long, value_enum, default_value = "prompt")]
        operator: OperatorArg,
        /// How long to wait for the operator at a reset, seconds; then the run stops (the
        /// arm stopped, torque off, finished trials kept; run the same command to go on).
        #[arg(long, default_value_t = 600.0, value_parser = positive_seconds)]
        operator_timeout_s: f64,
        /// On a real rig, ask the operator "success? [y/n]" after each trial and keep the
        /// answers in OUT/operator_labels.json (what `softspin eval --confirm-by-operator`
        /// counts beside the analysis label).
        #[arg(long)]
        ask_success: bool,
        /// On the simulated rig, render each trial's first frames under-exposed, as a
        /// RealSense's auto exposure gives them: frame 0 at this gain (0..1), rising linearly
        /// to 1 at frame --warmup-frames. Off by default; refused on a real rig.
        #[arg(long, value_parser = gain_0_to_1)]
        warmup_gain: Option<f64>,
        /// Frames the --warmup-gain ramp lasts.
        #[arg(long, default_value_t = 5, requires = "warmup_gain")]
        warmup_frames: u32,
        /// On the simulated rig, move the camera from its default place (0.42 m above m3,
        /// looking straight down it) by X,Y,Z millimetres along its own axes (x right, y down,
        /// z forward: `0,0,-60` is 6 cm further away), as a lab's mount might. Refused on a
        /// real rig (its pose is the rig file's `[camera] camera_from_base`).
        #[arg(long, value_parser = three_numbers, allow_hyphen_values = true)]
        camera_shift_mm: Option<[f64; 3]>,
        /// On the simulated rig, turn the camera about its own x, y and z axes by these
        /// degrees, after --camera-shift-mm (`10,0,0` tilts it by 10 degrees).
        #[arg(long, value_parser = three_numbers, allow_hyphen_values = true)]
        camera_tilt_deg: Option<[f64; 3]>,
        /// On the simulated rig, the image size WIDTHxHEIGHT (default 640x480; `848x480` is
        /// the D435's default depth mode), with a D435's focal length for that height.
        #[arg(long, value_parser = image_size)]
        camera_size: Option<(u32, u32)>,
        /// On the simulated rig, how the camera makes its frames: `d435` as a RealSense D435
        /// at 30 fps does (colour blurred over its exposure by a rolling shutter, depth from
        /// the left stereo imager 8 ms later with the stereo shadow, flying pixels, 1 mm
        /// noise, aligned to colour; YUYV colour; the first frames dark), the default, or
        /// `ideal` (colour and depth of one instant, mild noise). The trial's metadata names
        /// it.
        #[arg(long, value_parser = ["ideal", "d435"])]
        camera: Option<String>,
        /// With `--camera d435`, change one of its parameters, NAME=VALUE (repeatable), e.g.
        /// `color_exposure_ms=33` or `depth_after_color_ms=16.7`; the names, units, defaults
        /// and sources are in recorder/sim/SIMULATION.md.
        #[arg(long, value_parser = name_equals_number)]
        camera_param: Vec<(String, f64)>,
    },
    /// Write a plan that repeats one action (the hand-crafted initial action by default).
    InitPlan {
        /// Object to spin.
        #[arg(long)]
        object: String,
        /// Campaign name.
        #[arg(long, default_value = "manual")]
        campaign: String,
        /// Number of trials (at least 1).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
        trials: u32,
        /// Action JSON file (`servo_deltas_deg`, `catch_delay_secs`, `grasp_offset_mm`).
        #[arg(long)]
        action: Option<PathBuf>,
        /// Plan file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Check the real rig's hand, arm and camera without moving anything (exit 1 naming each
    /// problem).
    ///
    /// The hand (`[hand]`): pings every servo and reads model, firmware, operating mode,
    /// torque, position (degrees from neutral), temperature, input voltage and hardware error
    /// status; only pings and reads go on the bus. The arm (`[arm]`, when the rig file has
    /// one): connects and reads version, state, mode, error and warning codes and the pose,
    /// without enabling the motors. The camera (`[camera]`, when given): a replayed trial is
    /// read and checked; a RealSense's library, device and streams are started and stopped.
    /// One line per reading on standard output; exits 0 when every device is healthy, 1 with
    /// each problem (naming its device) on standard error.
    Doctor {
        /// The rig file (`RIG.toml`; see recorder/rig/RIG.example.toml).
        #[arg(long)]
        rig: PathBuf,
    },
    /// Stop the real rig now: torque off on every servo and the arm stopped (state 4).
    ///
    /// Sent directly, with no start-up and no check that could refuse, to the devices the rig
    /// file names (their locks taken first, as for any driver). `softspin campaign`, `eval`
    /// and `table1` run it when the recorder they started died without stopping the rig
    /// itself (killed with SIGKILL); run it by hand after such a death too.
    Stop {
        /// The rig file (`RIG.toml`).
        #[arg(long)]
        rig: PathBuf,
    },
    /// Bring-up move: every servo by its delta from neutral and back, then torque off.
    ///
    /// Torque on, move every servo by its delta from neutral, hold, move back to neutral,
    /// settle, torque off; prints target, reached and back per servo. Deltas
    /// beyond a servo's limits are refused before anything moves. Ctrl-C turns torque off.
    Hand {
        /// The rig file (`RIG.toml`).
        #[arg(long)]
        rig: PathBuf,
        /// Six deltas from neutral, degrees, in the action's order (ids of m1, m2, m3), comma
        /// separated, e.g. `--deltas-deg -5,0,5,0,0,0`.
        #[arg(long, allow_hyphen_values = true)]
        deltas_deg: String,
        /// How long to hold the deltas, seconds.
        #[arg(long, default_value_t = 1.0)]
        hold_s: f64,
        /// How long to let the servos settle back at neutral before torque off, seconds.
        #[arg(long, default_value_t = 1.0)]
        settle_s: f64,
    },
    /// Serve an emulated MOE hand on a pseudo-terminal linked at PATH, until Ctrl-C.
    ///
    /// Six XL330-M288 at ids 0..5, Protocol 2.0, replies paced at the baud rate; SIGTERM
    /// stops it too. Point a
    /// rig file's `hand.port` at PATH to try `doctor`, `hand` and `run` without servos.
    EmulateHand {
        /// Where to put the symlink to the pseudo-terminal (an existing symlink there is
        /// replaced; any other file is left alone and refused). Removed on exit.
        #[arg(long)]
        link: PathBuf,
        /// Baud rate the emulated bus answers at, bits per second.
        #[arg(long, default_value_t = 57_600)]
        baud: u32,
    },
    /// Serve an emulated xArm controller on 127.0.0.1 until Ctrl-C or SIGTERM.
    ///
    /// The controller's command protocol and its real report stream (87-byte frames every
    /// 10 ms), motors off at start, timed linear moves, as `xarm-python-sdk` sees it. Point a
    /// rig file's `[arm]` at it (`host = "127.0.0.1"`, `port`, `report_port`) and, with
    /// `emulate-hand` and a `[camera] kind = "replay"`, rehearse `doctor` and `run` of the full
    /// rig with nothing attached.
    EmulateArm {
        /// Command port (the controller's is 502; 0 picks a free one, printed at start).
        #[arg(long, default_value_t = 5502)]
        port: u16,
        /// Real report stream port (the controller's is 30003; 0 picks a free one).
        #[arg(long, default_value_t = 30_003)]
        report_port: u16,
    },
    /// The command-line reference of this binary as Markdown (what docs/cli.md is made of).
    #[command(hide = true)]
    HelpMarkdown,
    /// Write a contact sheet PNG of a trial's colour (top) and depth (bottom) frames.
    ContactSheet {
        /// Trial file.
        trial: PathBuf,
        /// PNG to write.
        #[arg(long)]
        out: PathBuf,
        /// Put every Nth frame on the sheet.
        #[arg(long, default_value_t = 8)]
        every: usize,
    },
}

/// Who answers the recorder's prompts (`--operator`).
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum OperatorArg {
    /// A person at the terminal.
    Prompt,
    /// Nobody: every prompt is answered at once.
    Auto,
}

impl From<OperatorArg> for OperatorMode {
    fn from(a: OperatorArg) -> Self {
        match a {
            OperatorArg::Prompt => OperatorMode::Prompt,
            OperatorArg::Auto => OperatorMode::Auto,
        }
    }
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1e9 => Ok(v),
        _ => Err(format!("{s:?} is not a positive number of seconds")),
    }
}

/// `frames F, dropped D` of a finished trial, from its last metadata.
fn frame_counts(path: &std::path::Path) -> String {
    let read = softspin_trial::TrialFile::open(path).and_then(|mut f| {
        f.read_last::<softspin_schemas::softspin::TrialMetadata>(softspin_schemas::topics::METADATA)
    });
    match read {
        Ok(Some((_, m))) => format!("{} frames, {} dropped", m.frame_count, m.dropped_frames),
        Ok(None) => "no metadata".to_owned(),
        Err(e) => format!("unreadable: {}", error_text(&anyhow::anyhow!(e))),
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::HelpMarkdown => {
            print!("{}", markdown_reference::<Cli>("softspin-record"));
            Ok(())
        }
        Command::Run {
            rig,
            object,
            plan,
            out,
            seed,
            images,
            jpeg_quality,
            operator,
            operator_timeout_s,
            ask_success,
            warmup_gain,
            warmup_frames,
            camera_shift_mm,
            camera_tilt_deg,
            camera_size,
            camera,
            camera_param,
        } => {
            let images = match images.as_str() {
                "png" => ImageFormat::Png,
                "jpeg" => ImageFormat::Jpeg {
                    quality: jpeg_quality,
                },
                _ => ImageFormat::Raw,
            };
            let p = Plan::load(&plan)?;
            if p.object != object {
                bail!(
                    "plan {} is for object {:?} but --object is {:?}; put the right object in the slot",
                    plan.display(),
                    p.object,
                    object
                );
            }
            let total = p.candidates.len();
            let started = std::time::Instant::now();
            let mut operator = Operator::new(
                operator.into(),
                std::time::Duration::from_secs_f64(operator_timeout_s),
            );
            let run = rig_choice::RunSettings {
                plan: &p,
                out: &out,
                seed,
                images,
                ask_success,
                warmup: warmup_gain.map(|g| (g, warmup_frames)),
                sim_camera: rig_choice::SimCameraFlags {
                    shift_mm: camera_shift_mm.unwrap_or_default(),
                    tilt_deg: camera_tilt_deg.unwrap_or_default(),
                    size: camera_size.filter(|s| *s != (640, 480)),
                    model: camera,
                    params: camera_param,
                },
            };
            let statuses = rig_choice::record(&rig, &run, &mut operator, |i, status| {
                let (what, path) = match status {
                    TrialStatus::Recorded(path) => ("recorded", path),
                    TrialStatus::Skipped(path) => ("skipped (already recorded)", path),
                };
                eprintln!(
                    "[{:>3}/{total}] {what}: {}  ({}; {:.1} s)",
                    i + 1,
                    path.display(),
                    frame_counts(path),
                    started.elapsed().as_secs_f64()
                );
            })?;
            let recorded = statuses
                .iter()
                .filter(|s| matches!(s, TrialStatus::Recorded(_)))
                .count();
            eprintln!(
                "{recorded} trial(s) recorded, {} skipped, in {}",
                total - recorded,
                out.display()
            );
            Ok(())
        }
        Command::InitPlan {
            object,
            campaign,
            trials,
            action,
            out,
        } => {
            if !OBJECTS.contains(&object.as_str()) {
                bail!(
                    "unknown object {object:?}; expected one of {}",
                    OBJECTS.join(", ")
                );
            }
            let action = match action {
                None => Action::INITIAL,
                Some(path) => {
                    let text = std::fs::read_to_string(&path)
                        .with_context(|| format!("cannot read action file {}", path.display()))?;
                    serde_json::from_str(&text)
                        .with_context(|| format!("{} is not a valid action", path.display()))?
                }
            };
            let plan = Plan {
                campaign,
                generation: 0,
                object,
                space: SearchSpace::Full,
                candidates: (0..trials)
                    .map(|i| Candidate {
                        id: format!("t{i:03}"),
                        action,
                    })
                    .collect(),
            };
            plan.validate(&out)?;
            plan.save(&out)?;
            eprintln!(
                "wrote {} with {} candidate(s)",
                out.display(),
                plan.candidates.len()
            );
            Ok(())
        }
        Command::Doctor { rig } => hand_commands::doctor(&rig),
        Command::Hand {
            rig,
            deltas_deg,
            hold_s,
            settle_s,
        } => hand_commands::bring_up(&rig, &deltas_deg, hold_s, settle_s),
        Command::EmulateHand { link, baud } => hand_commands::emulate(&link, baud),
        Command::Stop { rig } => hand_commands::stop(&rig),
        Command::EmulateArm { port, report_port } => hand_commands::emulate_arm(port, report_port),
        Command::ContactSheet { trial, out, every } => {
            let t = softspin_trial::Trial::open(&trial)?;
            let (width, height) = (t.calibration.width, t.calibration.height);
            let step = every.max(1);
            let mut kept = Vec::new();
            let mut index = 0usize;
            t.for_each_frame(&mut |f| {
                if index.is_multiple_of(step) {
                    kept.push(f);
                }
                index += 1;
                Ok::<(), softspin_trial::ReadError>(())
            })?;
            let frames: Vec<SheetFrame<'_>> = kept
                .iter()
                .map(|f| SheetFrame {
                    rgb: &f.rgb,
                    depth_mm: &f.depth_mm,
                })
                .collect();
            write_contact_sheet(&out, &frames, width, height, 5, 4, (350, 800))
                .with_context(|| format!("contact sheet of {}", trial.display()))?;
            eprintln!("wrote {} ({} frames)", out.display(), frames.len());
            Ok(())
        }
    }
}

/// An error and its causes on one line, each cause once (the shared `error_chain`).
pub fn error_text(e: &anyhow::Error) -> String {
    softspin_schemas::error_chain::error_chain(e.as_ref())
}

fn main() -> ExitCode {
    let result = run(Cli::parse());
    if let Err(e) = &result {
        // Each cause once: many errors already include their source in their message.
        eprintln!("error: {}", error_text(e));
    }
    // A run a signal stopped (the rig stopped, its trial closed naming the signal) ends by that
    // signal, as it would have without the handler, so whoever started it sees how it ended.
    softspin_rig::end_by_stop_signal();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(_) => ExitCode::FAILURE,
    }
}

/// `help-markdown`: the reference of every subcommand and option, without the generator's
/// footer, titled with the binary's name.
fn markdown_reference<C: clap::CommandFactory>(name: &str) -> String {
    let options = clap_markdown::MarkdownOptions::new()
        .title(format!("`{name}`"))
        .show_footer(false);
    clap_markdown::help_markdown_custom::<C>(&options)
}

/// `--warmup-gain`: a gain from 0 to 1.
fn gain_0_to_1(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(g) if (0.0..=1.0).contains(&g) => Ok(g),
        _ => Err(format!("{s:?} is not a gain from 0 to 1")),
    }
}

/// `--camera-shift-mm`, `--camera-tilt-deg`: three finite numbers, comma-separated.
fn three_numbers(s: &str) -> Result<[f64; 3], String> {
    let values: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{s:?}: {e} (want three numbers, e.g. 0,0,-60)"))?;
    match values[..] {
        [x, y, z] if values.iter().all(|v| v.is_finite()) => Ok([x, y, z]),
        _ => Err(format!("{s:?} is not three finite numbers (e.g. 0,0,-60)")),
    }
}

/// `--camera-param`: NAME=VALUE with a finite number.
fn name_equals_number(s: &str) -> Result<(String, f64), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: expected NAME=VALUE, e.g. color_exposure_ms=33"))?;
    let v: f64 = value
        .trim()
        .parse()
        .map_err(|_| format!("{s:?}: {value:?} is not a number"))?;
    if !v.is_finite() {
        return Err(format!("{s:?}: the value must be finite"));
    }
    Ok((name.trim().to_string(), v))
}

/// `--camera-size`: WIDTHxHEIGHT, each from 16 to 4096 pixels.
fn image_size(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("{s:?} is not an image size WIDTHxHEIGHT (e.g. 848x480)");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h) = (
        w.trim().parse::<u32>().map_err(|_| bad())?,
        h.trim().parse::<u32>().map_err(|_| bad())?,
    );
    if !(16..=4096).contains(&w) || !(16..=4096).contains(&h) {
        return Err(format!("{s:?}: width and height must be 16 to 4096 pixels"));
    }
    Ok((w, h))
}
