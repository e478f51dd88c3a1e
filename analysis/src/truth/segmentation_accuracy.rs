//! Mask accuracy of a segmenter against the simulated rig's ground truth: IoU per frame,
//! summarised over all frames with the object in view, fast-spin frames and frames where
//! fingers hide part of the object. Used by the tests and `softspin-bench segment`.

use std::path::Path;
use std::time::Instant;

use crate::score::batch::Segmenters;
use crate::score::config::FingertipBox;
use crate::score::markers::find_prompts;
use crate::segment::Segmenter;
use crate::truth::AccuracyError;
use crate::truth::sim_truth::read_truth;
use softspin_trial::Trial;

/// Rotation between consecutive frames above this is a fast-spin frame, degrees (240
/// degrees per second at 30 fps).
pub const FAST_DEG_PER_FRAME: f64 = 8.0;
/// A frame is occluded when at least this share of the object is hidden.
pub const OCCLUDED_FRACTION: f64 = 0.05;

/// One frame's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameIou {
    /// Frame index.
    pub index: u32,
    /// Intersection over union with the true visible mask.
    pub iou: f64,
    /// A fast-spin frame.
    pub fast_spin: bool,
    /// An occluded frame.
    pub occluded: bool,
}

/// Mean IoU over a set of frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IouSummary {
    /// Frames counted.
    pub frames: usize,
    /// Their mean IoU (NaN when there are none).
    pub mean_iou: f64,
}

/// The three summaries.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IouReport {
    /// Every frame with the object in view.
    pub all: IouSummary,
    /// Fast-spin frames.
    pub fast_spin: IouSummary,
    /// Occluded frames.
    pub occluded: IouSummary,
}

fn summary<'a>(it: impl Iterator<Item = &'a FrameIou>) -> IouSummary {
    let (n, s) = it.fold((0usize, 0.0f64), |(n, s), f| (n + 1, s + f.iou));
    IouSummary {
        frames: n,
        mean_iou: if n == 0 { f64::NAN } else { s / n as f64 },
    }
}

/// Summarises frames of any number of trials.
pub fn report(frames: &[FrameIou]) -> IouReport {
    IouReport {
        all: summary(frames.iter()),
        fast_spin: summary(frames.iter().filter(|f| f.fast_spin)),
        occluded: summary(frames.iter().filter(|f| f.occluded)),
    }
}

fn iou(a: &[bool], b: &[bool]) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&x, &y) in a.iter().zip(b) {
        inter += usize::from(x && y);
        union += usize::from(x || y);
    }
    if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    }
}

/// Segments one simulated trial as scoring does (markers on frame 0, then propagation) and
/// compares every frame with the truth. Also returns the seconds spent in the segmenter.
pub fn measure_trial(
    path: &Path,
    segmenters: &Segmenters,
) -> Result<(Vec<FrameIou>, f64), AccuracyError> {
    let truth = read_truth(path)?;
    let trial = Trial::open(path)?;
    let k = trial.calibration;
    let mut seg: Option<Box<dyn Segmenter>> = None;
    let mut out = Vec::new();
    let mut secs = 0.0;
    let mut previous_theta: Option<f64> = None;
    let segment_err = |source| AccuracyError::Segment {
        path: path.into(),
        source,
    };
    trial.for_each_frame(&mut |frame| -> Result<(), AccuracyError> {
        let t = Instant::now();
        let mask = match seg.as_mut() {
            None => {
                let prompts = find_prompts(&frame, k.width, k.height).map_err(|source| {
                    AccuracyError::Markers {
                        path: path.into(),
                        source,
                    }
                })?;
                let mut s = segmenters
                    .make(&k, &FingertipBox::default(), trial.color_readout_ms())
                    .map_err(|source| AccuracyError::Model {
                        path: path.into(),
                        source,
                    })?;
                let m = s.prompt(&frame, &prompts).map_err(segment_err)?;
                seg = Some(s);
                m
            }
            Some(s) => s.propagate(&frame).map_err(segment_err)?,
        };
        secs += t.elapsed().as_secs_f64();
        let Some(gt) = truth.frames.iter().find(|f| f.index == frame.index) else {
            return Ok(());
        };
        let dtheta = previous_theta.map_or(0.0, |p| (gt.theta_z_unwrapped_rad - p).abs());
        previous_theta = Some(gt.theta_z_unwrapped_rad);
        let visible = gt.mask.iter().filter(|m| **m).count();
        if visible == 0 {
            return Ok(());
        }
        let hidden = f64::from(gt.occluded_pixels);
        out.push(FrameIou {
            index: frame.index,
            iou: iou(&mask, &gt.mask),
            fast_spin: dtheta.to_degrees() > FAST_DEG_PER_FRAME,
            occluded: hidden >= OCCLUDED_FRACTION * (visible as f64 + hidden),
        });
        Ok(())
    })?;
    Ok((out, secs))
}
