//! Runs one trial on a rig and logs everything it does and sees.

use std::path::{Path, PathBuf};

use softspin_schemas::foxglove::{Pose, PoseInFrame};
use softspin_schemas::softspin::sim::{ObjectMask, ObjectState, TrialOutcome};
use softspin_schemas::softspin::{
    PhaseEvent, ServoCommand, ServoReading, ServoState, ServoTarget, TrialMetadata, TrialPhase,
};
use softspin_schemas::{timestamp_from_ns, topics};

use crate::rig::{Intrinsics, Rig, RigError};
use crate::schedule::{Step, Timeline, ns, schedule};
use softspin_schemas::action::{Action, SERVO_FINGERS};
use softspin_trial::image_encoding::ImageFormat;
use softspin_trial::writer::{TrialWriter, WriteError, quaternion, vector3};

/// Why a trial could not be recorded.
#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    /// The rig failed (a hand fault, a device that stopped answering): the trial stopped
    /// there. Its file was closed at its `.partial` path with a last `/trial/metadata`
    /// message `complete = false` whose `fault` is this error's source.
    #[error("rig failure during trial {trial}: {source}")]
    Rig {
        /// Trial id.
        trial: String,
        /// The unfinished trial's file (`NAME.mcap.partial`), when it could be closed.
        partial: Option<PathBuf>,
        /// Underlying error.
        #[source]
        source: RigError,
    },
    /// The file could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// Identity of a trial, written into its metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialInfo {
    /// Campaign name.
    pub campaign: String,
    /// Generation index.
    pub generation: u32,
    /// Candidate id (also the file stem).
    pub candidate_id: String,
    /// Object name.
    pub object: String,
    /// The action to execute.
    pub action: Action,
    /// Seed of the trial's noise.
    pub seed: u64,
}

/// What the metadata says about the camera.
struct CameraInfo {
    model: String,
    color_readout_ms: f64,
}

impl TrialInfo {
    /// `campaign/candidate`, the trial's id.
    pub fn trial_id(&self) -> String {
        format!("{}/{}", self.campaign, self.candidate_id)
    }

    fn metadata(
        &self,
        rig: &str,
        camera: &CameraInfo,
        fps: f64,
        counts: &Counts,
        complete: bool,
        fault: &str,
    ) -> TrialMetadata {
        TrialMetadata {
            trial_id: self.trial_id(),
            object: self.object.clone(),
            campaign: self.campaign.clone(),
            generation: self.generation,
            candidate_id: self.candidate_id.clone(),
            action: Some(self.action.to_proto()),
            seed: self.seed,
            rig: rig.into(),
            software_version: format!("softspin {}", env!("CARGO_PKG_VERSION")),
            frame_count: counts.frames,
            dropped_frames: counts.dropped,
            fps,
            complete,
            fault: fault.into(),
            warmup_frames_dropped: counts.warmup_dropped,
            camera_model: camera.model.clone(),
            color_readout_ms: camera.color_readout_ms,
        }
    }
}

/// Records one trial to `path` (via `path.partial`), returning the finished file's path.
///
/// A rig failure stops the trial where it happened: the file is closed at its `.partial`
/// path, readable by index, with a last `/trial/metadata` message `complete = false` whose
/// `fault` names what failed, and the error ([`TrialError::Rig`]) says where it is.
pub fn record_trial<R: Rig>(
    rig: &mut R,
    info: &TrialInfo,
    timeline: &Timeline,
    path: &Path,
) -> Result<PathBuf, TrialError> {
    record_trial_with(rig, info, timeline, path, ImageFormat::Raw)
}

/// [`record_trial`] storing the frames as `images` says.
pub fn record_trial_with<R: Rig>(
    rig: &mut R,
    info: &TrialInfo,
    timeline: &Timeline,
    path: &Path,
    images: ImageFormat,
) -> Result<PathBuf, TrialError> {
    let sim = rig.name() == "sim";
    let mut w = TrialWriter::create_with_images(path, sim, images)?;
    let k = rig.intrinsics();
    let fps = rig.fps();
    let rig_name = rig.name();
    let camera = CameraInfo {
        model: rig.model(),
        color_readout_ms: rig.color_readout_ms(),
    };
    w.write(
        topics::METADATA,
        0,
        &info.metadata(&rig_name, &camera, fps, &Counts::default(), false, ""),
    )?;
    w.write_calibration(0, &k)?;
    w.write_transform(
        0,
        "world",
        softspin_trial::writer::CAMERA_FRAME,
        &rig.world_from_camera(),
    )?;
    // The trial's header (metadata, calibration, camera pose) in a chunk of its own, so a
    // reader finds it by index without decompressing images.
    w.flush_chunk()?;

    let steps = schedule(&info.action, timeline);
    let end_ns = ns(timeline.duration_secs);
    let mut counts = Counts::default();
    match run_timeline(rig, info, timeline, &steps, &k, &mut w, &mut counts) {
        Ok(()) => {}
        Err(Stop::Write(e)) => return Err(e.into()),
        Err(Stop::Rig(source)) => {
            let fault = source.to_string();
            let meta = info.metadata(&rig_name, &camera, fps, &counts, false, &fault);
            let time_ns = rig.now_ns().max(counts.last_tick_ns);
            // When the file cannot be closed either, the rig's failure is still the error to
            // report; the file then holds what its last flush wrote.
            let partial = w.abandon(time_ns, &meta).ok();
            return Err(TrialError::Rig {
                trial: info.trial_id(),
                partial,
                source,
            });
        }
    }
    // The end-of-trial messages go in a chunk of their own (see `TrialWriter::flush_chunk`).
    w.flush_chunk()?;
    if let Some(o) = rig.outcome() {
        let msg = TrialOutcome {
            timestamp: Some(timestamp_from_ns(end_ns)),
            total_rotation_turns: o.total_rotation_turns,
            held_rotation_turns: o.held_rotation_turns,
            dropped: o.dropped,
            drop_time_secs: o.drop_time_secs.unwrap_or(-1.0),
            success: o.success,
        };
        w.write(topics::SIM_OUTCOME, end_ns, &msg)?;
    }
    let meta = info.metadata(&rig_name, &camera, fps, &counts, true, "");
    Ok(w.finish(end_ns, &meta)?)
}

/// What the timeline wrote so far (for the metadata of a trial that stops early).
#[derive(Debug, Default)]
struct Counts {
    frames: u32,
    dropped: u32,
    last_tick_ns: u64,
    /// Frames the camera dropped before the trial while its exposure settled.
    warmup_dropped: u32,
}

/// Why the timeline stopped early.
enum Stop {
    Rig(RigError),
    Write(WriteError),
}

impl From<WriteError> for Stop {
    fn from(e: WriteError) -> Stop {
        Stop::Write(e)
    }
}

/// Runs the timeline's control ticks on the rig, logging every command, state, pose and
/// frame.
fn run_timeline<R: Rig>(
    rig: &mut R,
    info: &TrialInfo,
    timeline: &Timeline,
    steps: &[Step],
    k: &Intrinsics,
    w: &mut TrialWriter,
    counts: &mut Counts,
) -> Result<(), Stop> {
    let end_ns = ns(timeline.duration_secs);
    let period_ns = ns(timeline.control_period_secs).max(1);
    rig.prepare_trial(steps).map_err(Stop::Rig)?;
    // The camera's warm-up happens as the trial is prepared.
    counts.warmup_dropped = rig.warmup_frames_dropped();
    let mut next_step = 0;
    let mut last_seq: Option<u32> = None;
    let mut theta0: Option<f64> = None;
    let mut tick = 0u64;
    loop {
        let t = (tick * period_ns).min(end_ns);
        rig.sleep_until_ns(t).map_err(Stop::Rig)?;
        counts.last_tick_ns = t;
        while next_step < steps.len() && steps[next_step].time_ns <= t {
            let step = steps[next_step];
            next_step += 1;
            match step.phase {
                TrialPhase::Grasp => rig.grasp(info.action.grasp_offset_mm).map_err(Stop::Rig)?,
                TrialPhase::PreSpin => rig.move_to_pre_spin().map_err(Stop::Rig)?,
                _ => {}
            }
            // The goals go out before anything is written: a write can end a chunk (every
            // 0.5 s of recorded time, the spin's time with the default timeline), and a real
            // hand's goal must not wait for its compression.
            if let Some(targets) = &step.targets_deg {
                rig.command(targets).map_err(Stop::Rig)?;
            }
            let event = PhaseEvent {
                timestamp: Some(timestamp_from_ns(t)),
                phase: step.phase as i32,
                note: String::new(),
            };
            w.write(topics::PHASE, t, &event)?;
            if let Some(targets) = step.targets_deg {
                let cmd = ServoCommand {
                    timestamp: Some(timestamp_from_ns(t)),
                    phase: step.phase as i32,
                    targets: targets
                        .iter()
                        .enumerate()
                        .map(|(i, &d)| ServoTarget {
                            servo_id: i as u32,
                            finger: SERVO_FINGERS[i].into(),
                            target_deg: d,
                        })
                        .collect(),
                };
                w.write(topics::SERVO_COMMAND, t, &cmd)?;
            }
            if step.phase == TrialPhase::Release {
                rig.release().map_err(Stop::Rig)?;
            }
        }
        if let Some(state) = rig.poll_state(t).map_err(Stop::Rig)? {
            let msg = ServoState {
                timestamp: Some(timestamp_from_ns(state.time_ns)),
                servos: state
                    .samples
                    .iter()
                    .enumerate()
                    .filter_map(|(i, s)| {
                        s.map(|s| ServoReading {
                            servo_id: i as u32,
                            finger: SERVO_FINGERS[i].into(),
                            position_deg: s.position_deg,
                            current_ma: s.current_ma,
                        })
                    })
                    .collect(),
            };
            w.write(topics::SERVO_STATE, state.time_ns, &msg)?;
        }
        if tick.is_multiple_of(3) {
            let hand = rig.world_from_hand().map_err(Stop::Rig)?;
            let pose = PoseInFrame {
                timestamp: Some(timestamp_from_ns(t)),
                frame_id: "world".into(),
                pose: Some(Pose {
                    position: Some(vector3(hand.translation_m)),
                    orientation: Some(quaternion(hand.rotation_xyzw)),
                }),
            };
            w.write(topics::ARM_POSE, t, &pose)?;
            w.write_transform(t, "world", "hand", &hand)?;
        }
        // Frames from 0 up to, not including, the end: 4 s at 30 fps is 120 frames.
        let new_frames = rig.poll_frames().map_err(Stop::Rig)?;
        let mut truths = rig.take_frame_truth();
        truths.retain(|t| t.time_ns < end_ns);
        for frame in new_frames.into_iter().filter(|f| f.time_ns < end_ns) {
            if let Some(prev) = last_seq {
                counts.dropped += frame.sequence.saturating_sub(prev + 1);
            }
            last_seq = Some(frame.sequence);
            counts.frames += 1;
            w.write_frame(frame, k)?;
        }
        for truth in truths {
            let t_f = truth.time_ns;
            let theta = *theta0.get_or_insert(0.0) + truth.theta_z_unwrapped_rad;
            let state = ObjectState {
                timestamp: Some(timestamp_from_ns(t_f)),
                frame_index: truth.sequence,
                camera_from_object: Some(Pose {
                    position: Some(vector3(truth.camera_from_object.translation_m)),
                    orientation: Some(quaternion(truth.camera_from_object.rotation_xyzw)),
                }),
                theta_z_unwrapped_rad: theta,
                supported: truth.supported,
                red_u_px: truth.red_px[0],
                red_v_px: truth.red_px[1],
                green_u_px: truth.green_px[0],
                green_v_px: truth.green_px[1],
                depth_timestamp: Some(timestamp_from_ns(truth.depth_time_ns)),
                depth_camera_from_object: Some(Pose {
                    position: Some(vector3(truth.depth_camera_from_object.translation_m)),
                    orientation: Some(quaternion(truth.depth_camera_from_object.rotation_xyzw)),
                }),
                depth_theta_z_unwrapped_rad: theta0.unwrap_or(0.0)
                    + truth.depth_theta_z_unwrapped_rad,
            };
            w.write(topics::SIM_OBJECT_STATE, t_f, &state)?;
            let mask = ObjectMask {
                timestamp: Some(timestamp_from_ns(t_f)),
                frame_index: truth.sequence,
                width: k.width,
                height: k.height,
                runs: truth.mask_runs,
                occluded_pixels: truth.occluded_pixels,
            };
            w.write(topics::SIM_OBJECT_MASK, t_f, &mask)?;
        }
        if t >= end_ns {
            break;
        }
        tick += 1;
    }
    Ok(())
}
