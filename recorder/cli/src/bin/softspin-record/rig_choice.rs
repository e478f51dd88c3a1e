//! The rig a run records on, from `--rig`: `sim` (the built-in simulated rig, when this binary
//! is built with the `sim` feature) or the path of a lab's rig file (`RIG.toml`). A rig file
//! with only a `[hand]` table gives the hand-only bring-up rig (`softspin_rig::hand_rig`);
//! one with `[hand]`, `[arm]` and `[camera]` the full rig (`softspin_rig::full_rig`); one
//! of `[arm]` and `[camera]` without the other is refused before anything moves.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow, bail};
use softspin_recorder::child_recorder::{PARENT_PID_ENV, RECORDER_LOCK};
use softspin_recorder::operator::{Operator, slot_instruction};
use softspin_recorder::procedure::TrialError;
use softspin_recorder::record_plan::{RecordError, TrialStatus, record_plan_on_with};
use softspin_recorder::rig::Rig;
use softspin_recorder::rig::RigError;
use softspin_rig::{
    AfterStop, EmergencyStop, HandError, HandOnlyRig, RealRig, RigFile, RigKind, RigLocks,
    check_plan, install_stop_on_panic, install_stop_on_signals, refuse_missing_drivers, rig_kind,
    stop_when_parent_dies,
};
use softspin_schemas::plan::Plan;
use softspin_trial::image_encoding::ImageFormat;

/// How long a run stopped by SIGINT, SIGTERM or its parent's death gets to close its trial as
/// `.partial` naming the stop (the rig is stopped at once; this is only the file).
const STOP_GRACE: std::time::Duration = std::time::Duration::from_millis(1500);

/// What `--rig` named.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RigChoice {
    /// The built-in simulated rig.
    Sim,
    /// A real rig described by this rig file.
    File(PathBuf),
}

impl std::str::FromStr for RigChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "sim" {
            Ok(RigChoice::Sim)
        } else if s.ends_with(".toml") {
            Ok(RigChoice::File(PathBuf::from(s)))
        } else {
            Err(format!(
                "{s:?} is neither `sim` nor a rig file (RIG.toml); see docs/real-rig.md"
            ))
        }
    }
}

/// What a run records and how: the plan, where its trials go, the seed, how frames are
/// stored, and whether the operator labels each trial.
#[derive(Debug, Clone)]
pub struct RunSettings<'a> {
    /// The generation's plan.
    pub plan: &'a Plan,
    /// The trials folder.
    pub out: &'a Path,
    /// The run's seed (the simulated rig's noise; recorded in each trial's metadata).
    pub seed: u64,
    /// How frames are stored (`--images`).
    pub images: ImageFormat,
    /// `--ask-success`: ask the operator after each trial whether it succeeded.
    pub ask_success: bool,
    /// `--warmup-gain` and `--warmup-frames`: the simulated camera's first frames
    /// under-exposed (the gain of the first frame, the frames until it is 1).
    pub warmup: Option<(f64, u32)>,
    /// `--camera-shift-mm`, `--camera-tilt-deg`, `--camera-size`: the simulated camera moved
    /// or at another resolution.
    pub sim_camera: SimCameraFlags,
}

/// The simulated camera's placement, image size and model as the command line gives them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimCameraFlags {
    /// Shift from the default placement along the camera's own axes, millimetres.
    pub shift_mm: [f64; 3],
    /// Rotation about the camera's own x, y, z axes, degrees.
    pub tilt_deg: [f64; 3],
    /// Image size, when not 640x480.
    pub size: Option<(u32, u32)>,
    /// `--camera`: the camera model's name, when given.
    pub model: Option<String>,
    /// `--camera-param NAME=VALUE`: the D435 model's parameters changed.
    pub params: Vec<(String, f64)>,
}

/// Records the run's plan on the chosen rig; `on_trial` reports each candidate. On a real rig
/// `operator` is told what to do at each reset and waited for.
pub fn record(
    rig: &RigChoice,
    run: &RunSettings<'_>,
    operator: &mut Operator,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> anyhow::Result<Vec<TrialStatus>> {
    match rig {
        RigChoice::Sim => record_sim(run, on_trial),
        RigChoice::File(path) => {
            if run.sim_camera != SimCameraFlags::default() {
                bail!(
                    "--camera, --camera-param, --camera-shift-mm, --camera-tilt-deg and \
                     --camera-size set the simulated camera; a real camera's stream and pose \
                     are the rig file's [camera] width, height, fps and camera_from_base"
                );
            }
            if run.warmup.is_some() {
                bail!(
                    "--warmup-gain sets the simulated camera's exposure; a real camera's first \
                     frames are its own (see the rig file's [camera] settle keys)"
                );
            }
            record_real(path, run, operator, on_trial)
        }
    }
}

/// Where `--ask-success` keeps the operator's answers in the trials folder (the file
/// `softspin eval` reads: `{"CANDIDATE": true|false}`).
pub const OPERATOR_LABELS: &str = "operator_labels.json";

/// Asks whether trial `candidate` succeeded and keeps the answer in `out`'s labels file
/// (rewritten atomically); a failure to ask or to write is reported, not fatal: the trial
/// itself is recorded.
fn ask_success_of(operator: &mut Operator, out: &Path, candidate: &str) {
    let answer = match operator.ask_yes_no(&format!(
        "trial {candidate}: success (the object spun and stayed in the hand)?"
    )) {
        Ok(Some(a)) => a,
        Ok(None) => return,
        Err(e) => {
            eprintln!("warning: no operator label for trial {candidate}: {e}");
            return;
        }
    };
    let path = out.join(OPERATOR_LABELS);
    let mut labels: std::collections::BTreeMap<String, bool> = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    labels.insert(candidate.to_owned(), answer);
    let written = serde_json::to_vec_pretty(&labels)
        .map_err(std::io::Error::other)
        .and_then(|bytes| softspin_schemas::atomic_file::write_atomically(&path, &bytes));
    if let Err(e) = written {
        eprintln!(
            "warning: cannot keep the operator's label of trial {candidate} in {}: {e}",
            path.display()
        );
    }
}

/// Records on the rig a rig file describes. Everything that can refuse the run does so before
/// anything moves: the rig file, a RealSense camera (not in this build), and every goal of the plan
/// against the servo limits. See [`run_on`] for how it stops.
fn record_real(
    path: &Path,
    run: &RunSettings<'_>,
    operator: &mut Operator,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> anyhow::Result<Vec<TrialStatus>> {
    let plan = run.plan;
    let rig_file = RigFile::load(path)?;
    // One driver per device: refused here, naming the holder, before a byte is sent.
    let _locks = RigLocks::take(&rig_file)?;
    // Started by `softspin campaign`, `eval` or `table1`: the run dies with its parent.
    if let Some(parent) = std::env::var(PARENT_PID_ENV)
        .ok()
        .and_then(|p| p.trim().parse::<u32>().ok())
    {
        stop_when_parent_dies(parent)?;
    }
    match rig_kind(&rig_file)? {
        RigKind::HandOnly => {
            refuse_missing_drivers(&rig_file)?;
            check_plan(&rig_file.hand, plan)?;
            let rig = HandOnlyRig::open(&rig_file)?;
            let _folder = hold_trials_folder(run.out)?;
            run_on(rig, run, operator, on_trial)
        }
        RigKind::Full => {
            check_plan(&rig_file.hand, plan)?;
            let rig = RealRig::open(&rig_file)?;
            let _folder = hold_trials_folder(run.out)?;
            run_on(rig, run, operator, on_trial)
        }
    }
}

/// One recorder per trials folder (what `softspin campaign` waits on before it starts another
/// after a crash); taken once the rig is up, so a refused run writes nothing there.
fn hold_trials_folder(out: &Path) -> anyhow::Result<softspin_schemas::held_lock::HeldLock> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the trials folder {}", out.display()))?;
    Ok(softspin_schemas::held_lock::try_hold(
        &out.join(RECORDER_LOCK),
        &format!("the trials folder {}", out.display()),
    )?)
}

/// What [`run_on`] needs of a real rig beyond [`Rig`]: its safety handles.
trait RealRun: Rig {
    /// Stops the arm and turns torque off from any thread.
    fn emergency_stop(&self) -> EmergencyStop;
    /// What the operator does before trial `trial` with `object`.
    fn reset_instruction(&self, object: &str, trial: &str) -> String;
    /// Turns torque off now.
    fn torque_off(&mut self) -> Result<(), HandError>;
    /// Stops the arm, if the rig has one; a failure is described.
    fn stop_arm(&mut self) -> Result<(), String>;
    /// For the operator.
    fn describe(&self) -> String;
}

impl RealRun for HandOnlyRig {
    fn emergency_stop(&self) -> EmergencyStop {
        HandOnlyRig::torque_off_handle(self).into()
    }
    fn reset_instruction(&self, object: &str, trial: &str) -> String {
        format!(
            "trial {trial}: hold {object} between the fingers with the red marker to the left \
             (no arm on this rig)"
        )
    }
    fn torque_off(&mut self) -> Result<(), HandError> {
        self.hand_mut().torque_off()
    }
    fn stop_arm(&mut self) -> Result<(), String> {
        Ok(())
    }
    fn describe(&self) -> String {
        HandOnlyRig::describe(self)
    }
}

impl RealRun for RealRig {
    fn emergency_stop(&self) -> EmergencyStop {
        RealRig::emergency_stop(self)
    }
    fn reset_instruction(&self, object: &str, trial: &str) -> String {
        slot_instruction(object, trial)
    }
    fn torque_off(&mut self) -> Result<(), HandError> {
        self.hand_mut().torque_off()
    }
    fn stop_arm(&mut self) -> Result<(), String> {
        self.arm_mut().stop().map_err(|e| e.to_string())
    }
    fn describe(&self) -> String {
        RealRig::describe(self)
    }
}

/// Records the plan on an opened real rig, the operator told and waited for at each reset.
/// Torque goes off and the arm stops at the end, on an error, on SIGINT/SIGTERM and on a
/// panic.
fn run_on<R: RealRun>(
    mut rig: R,
    run: &RunSettings<'_>,
    operator: &mut Operator,
    mut on_trial: impl FnMut(usize, &TrialStatus),
) -> anyhow::Result<Vec<TrialStatus>> {
    let RunSettings {
        plan,
        out,
        seed,
        images,
        ask_success,
        warmup: _,
        sim_camera: _,
    } = *run;
    // From here torque is on: every way out turns it off.
    let signals = match install_stop_on_signals(
        rig.emergency_stop(),
        AfterStop::LetTrialClose { grace: STOP_GRACE },
    ) {
        Ok(s) => s,
        Err(e) => {
            let _ = rig.torque_off();
            let _ = rig.stop_arm();
            return Err(anyhow!(e).context("cannot catch SIGINT/SIGTERM; torque turned off"));
        }
    };
    install_stop_on_panic(rig.emergency_stop());
    eprintln!("{}", rig.describe());
    let total = plan.candidates.len();
    let instructions: Vec<String> = plan
        .candidates
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let reset =
                rig.reset_instruction(&plan.object, &format!("{} ({}/{total})", c.id, i + 1));
            if plan.campaign == softspin_recorder::operator::BRING_UP_CAMPAIGN {
                format!(
                    "{reset}; {}",
                    softspin_recorder::operator::BRING_UP_INSTRUCTION
                )
            } else {
                reset
            }
        })
        .collect();
    let operator = std::cell::RefCell::new(operator);
    let mut before_trial = |i: usize, _: &softspin_recorder::procedure::TrialInfo| {
        let instruction = instructions.get(i).map_or("", String::as_str);
        operator
            .borrow_mut()
            .wait_for(instruction)
            .map_err(|e| RigError::Device {
                device: "operator",
                message: format!("{e}; nothing moved for this trial"),
                source: None,
            })
    };
    let after_trial = |i: usize, status: &TrialStatus| {
        on_trial(i, status);
        if ask_success
            && let TrialStatus::Recorded(_) = status
            && let Some(c) = plan.candidates.get(i)
        {
            ask_success_of(&mut operator.borrow_mut(), out, &c.id);
        }
    };
    let result = record_plan_on_with(
        plan,
        out,
        seed,
        images,
        &mut rig,
        &mut before_trial,
        after_trial,
    );
    let off = rig.torque_off();
    signals.uninstall();
    match result {
        Ok(statuses) => {
            off.context("turning torque off at the end of the run")?;
            eprintln!("torque off on every servo");
            Ok(statuses)
        }
        Err(e) => {
            let stopped = rig.stop_arm();
            // The failure is what to report; a torque-off that failed too (the bus lost) is
            // added to it.
            let mut text = match e {
                RecordError::Trial(TrialError::Rig {
                    trial,
                    partial,
                    source,
                }) => {
                    let kept = match partial {
                        Some(p) => format!(
                            "the unfinished trial is kept in {} (its last /trial/metadata has \
                             complete = false and the fault)",
                            p.display()
                        ),
                        None => "the unfinished trial's file could not be closed".into(),
                    };
                    format!(
                        "trial {trial} stopped: {source}\n{kept}; run the same command again \
                         to record it again (finished trials are skipped)"
                    )
                }
                other => crate::error_text(&anyhow!(other)),
            };
            if let Err(off) = off {
                text.push_str(&format!("\nalso: {off}"));
            }
            if let Err(stop) = stopped {
                text.push_str(&format!("\nalso: stopping the arm: {stop}"));
            }
            Err(anyhow!(text))
        }
    }
}

#[cfg(feature = "sim")]
fn record_sim(
    run: &RunSettings<'_>,
    on_trial: impl FnMut(usize, &TrialStatus),
) -> anyhow::Result<Vec<TrialStatus>> {
    let settings = softspin_sim::record::SimRecording {
        seed: run.seed,
        images: run.images,
        warmup: run.warmup.map(
            |(first_gain, frames)| softspin_sim::exposure::ExposureWarmup { first_gain, frames },
        ),
        camera: sim_camera(&run.sim_camera)?,
    };
    softspin_sim::record::record_plan_sim_with(run.plan, run.out, &settings, on_trial)
        .map_err(|e: RecordError| e.into())
}

/// The simulated camera the flags describe (the default one when none is given).
#[cfg(feature = "sim")]
fn sim_camera(flags: &SimCameraFlags) -> anyhow::Result<softspin_sim::view::SimCamera> {
    use softspin_sim::view::SimCamera;
    let default = SimCamera::default();
    let model = softspin_sim::d435::CameraModel::from_flags(
        Some(
            flags
                .model
                .as_deref()
                .unwrap_or(softspin_sim::d435::DEFAULT_SIM_CAMERA),
        ),
        &flags.params,
    )?;
    Ok(SimCamera {
        intrinsics: flags.size.map_or(default.intrinsics, |(w, h)| {
            SimCamera::d435_intrinsics(w, h)
        }),
        shift_m: flags.shift_mm.map(|v| v * 1e-3),
        tilt_deg: flags.tilt_deg,
        model,
    })
}

#[cfg(not(feature = "sim"))]
fn record_sim(
    _run: &RunSettings<'_>,
    _on_trial: impl FnMut(usize, &TrialStatus),
) -> anyhow::Result<Vec<TrialStatus>> {
    bail!(
        "this softspin-record was built without the simulated rig (feature `sim`); use --rig RIG.toml"
    )
}
