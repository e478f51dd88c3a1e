//! The simulated rig's ground truth (`/sim/...` topics) read back for measuring accuracy:
//! masks, occlusion, marker pixels, theta_z and the outcome. Scoring never reads these; the
//! accuracy benchmarks and tests do.

use std::path::Path;

use prost::Message;
use softspin_recorder::sim::render::decode_mask_runs;
use softspin_schemas::softspin::sim::{ObjectMask, ObjectState, TrialOutcome};
use softspin_schemas::topics;

/// Ground truth at one camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTruth {
    /// Frame index.
    pub index: u32,
    /// The object's visible pixels, row-major.
    pub mask: Vec<bool>,
    /// Object pixels hidden behind something nearer.
    pub occluded_pixels: u32,
    /// Unwrapped theta_z since the first frame, radians.
    pub theta_z_unwrapped_rad: f64,
    /// Still resting on the fingers.
    pub supported: bool,
    /// Red and green marker centres, pixels.
    pub markers_px: [[f64; 2]; 2],
    /// The object's centre in the camera frame, metres.
    pub position_m: [f64; 3],
}

/// A trial's ground truth.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrialTruth {
    /// Per frame, in order.
    pub frames: Vec<FrameTruth>,
    /// How it really ended.
    pub outcome: Option<TrialOutcome>,
}

/// Why the ground truth could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct TruthError {
    /// Trial file.
    pub path: std::path::PathBuf,
    /// What is wrong.
    pub message: String,
}

/// Reads the `/sim` topics of a simulated trial.
pub fn read_truth(path: &Path) -> Result<TrialTruth, TruthError> {
    let err = |message: String| TruthError {
        path: path.into(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| err(e.to_string()))?;
    let mut states: Vec<ObjectState> = Vec::new();
    let mut masks: Vec<ObjectMask> = Vec::new();
    let mut outcome = None;
    for m in stream {
        let Ok(m) = m else { break };
        let t = m.channel.topic.as_str();
        if t == topics::SIM_OBJECT_STATE.name {
            states.push(ObjectState::decode(&*m.data).map_err(|e| err(e.to_string()))?);
        } else if t == topics::SIM_OBJECT_MASK.name {
            masks.push(ObjectMask::decode(&*m.data).map_err(|e| err(e.to_string()))?);
        } else if t == topics::SIM_OUTCOME.name {
            outcome = Some(TrialOutcome::decode(&*m.data).map_err(|e| err(e.to_string()))?);
        }
    }
    if masks.is_empty() {
        return Err(err(format!(
            "no {} messages: not a simulated trial",
            topics::SIM_OBJECT_MASK.name
        )));
    }
    let mut frames = Vec::with_capacity(masks.len());
    for m in masks {
        let Some(s) = states.iter().find(|s| s.frame_index == m.frame_index) else {
            continue;
        };
        let n = (m.width * m.height) as usize;
        let mask = decode_mask_runs(&m.runs, n)
            .ok_or_else(|| err(format!("frame {}: mask runs do not add up", m.frame_index)))?;
        frames.push(FrameTruth {
            index: m.frame_index,
            mask,
            occluded_pixels: m.occluded_pixels,
            theta_z_unwrapped_rad: s.theta_z_unwrapped_rad,
            supported: s.supported,
            markers_px: [[s.red_u_px, s.red_v_px], [s.green_u_px, s.green_v_px]],
            position_m: s
                .camera_from_object
                .as_ref()
                .and_then(|p| p.position.as_ref())
                .map_or([0.0; 3], |p| [p.x, p.y, p.z]),
        });
    }
    frames.sort_by_key(|f| f.index);
    Ok(TrialTruth { frames, outcome })
}
