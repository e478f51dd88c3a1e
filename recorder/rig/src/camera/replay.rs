//! `[camera] kind = "replay"`: an existing trial's frames played as the rig's camera, for
//! rehearsals of the full rig without a camera.

use std::path::{Path, PathBuf};

use softspin_recorder::rig::{Intrinsics, RgbdFrame};
use softspin_trial::{Frame, Trial};

use crate::full_rig::RealRigError;

/// `[camera] kind = "replay"`: an existing trial's colour and depth frames played at its
/// frame rate against the rig's clock (frame `i` is due `i / fps` seconds after the trial
/// starts), numbered from 0 in each trial, with the trial's intrinsics.
#[derive(Debug)]
pub struct ReplayCamera {
    file: PathBuf,
    frames: Vec<Frame>,
    /// Frames played per trial (all, or `stop_after_frames`).
    plays: usize,
    intrinsics: Intrinsics,
    fps: f64,
    next: usize,
}

impl ReplayCamera {
    /// Reads every frame of `file` (checked as it is read); plays at most `stop_after_frames`
    /// of them per trial.
    pub fn open(
        file: &Path,
        stop_after_frames: Option<usize>,
        rig_path: &Path,
    ) -> Result<ReplayCamera, RealRigError> {
        let replay = |source| RealRigError::Replay {
            path: rig_path.to_path_buf(),
            file: file.to_path_buf(),
            source,
        };
        let unusable = |problem: String| RealRigError::ReplayUnusable {
            path: rig_path.to_path_buf(),
            file: file.to_path_buf(),
            problem,
        };
        let trial = Trial::open(file).map_err(replay)?;
        let frames = trial.frames().map_err(replay)?;
        let fps = trial.metadata.as_ref().map_or(0.0, |m| m.fps);
        if !(fps.is_finite() && fps > 0.0) {
            return Err(unusable(format!(
                "its metadata gives no frame rate (fps = {fps})"
            )));
        }
        if frames.is_empty() {
            return Err(unusable("it holds no frames".into()));
        }
        let k = trial.calibration;
        let pixels = k.width as usize * k.height as usize;
        if let Some(f) = frames
            .iter()
            .find(|f| f.rgb.len() != pixels * 3 || f.depth_mm.len() != pixels)
        {
            return Err(unusable(format!(
                "frame {} does not fit its {}x{} intrinsics",
                f.index, k.width, k.height
            )));
        }
        Ok(ReplayCamera {
            file: file.to_path_buf(),
            plays: stop_after_frames.map_or(frames.len(), |n| n.min(frames.len())),
            frames,
            intrinsics: k,
            fps,
            next: 0,
        })
    }

    /// The trial played.
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// How many frames it plays per trial.
    pub fn frame_count(&self) -> usize {
        self.plays
    }

    /// The replayed trial's intrinsics.
    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    /// The replayed trial's frame rate, frames per second.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Plays from the first frame again (a new trial).
    pub fn restart(&mut self) {
        self.next = 0;
    }

    /// Whether a frame is still to come at `now_ns`: the replayed trial lasts as long as its
    /// frames (a frame period past the last), and a camera that plays fewer
    /// (`stop_after_frames`) has stopped before that.
    pub fn streaming_at(&self, now_ns: u64) -> bool {
        now_ns < self.due_ns(self.frames.len())
    }

    /// When frame `i` is due, nanoseconds from the trial's start.
    fn due_ns(&self, i: usize) -> u64 {
        (i as f64 * 1e9 / self.fps).round() as u64
    }

    /// The frames due by `now_ns` not yet played, oldest first.
    pub fn frames_until(&mut self, now_ns: u64) -> Vec<RgbdFrame> {
        let mut out = Vec::new();
        while self.next < self.plays && self.due_ns(self.next) <= now_ns {
            let f = &self.frames[self.next];
            out.push(RgbdFrame {
                time_ns: self.due_ns(self.next),
                sequence: u32::try_from(self.next).unwrap_or(u32::MAX),
                rgb: f.rgb.clone(),
                depth_mm: f.depth_mm.clone(),
            });
            self.next += 1;
        }
        out
    }
}
