//! The simulated rig's ground truth (`/sim/...` topics) read back for measuring accuracy:
//! masks, occlusion, marker pixels, theta_z and the outcome. Scoring never reads these; the
//! accuracy benchmarks and tests do.

use std::path::{Path, PathBuf};

use softspin_schemas::mask_runs::decode_mask_runs;
use softspin_schemas::softspin::sim::{ObjectMask, ObjectState, TrialOutcome};
use softspin_schemas::topics;
use softspin_trial::{ReadError, TrialFile};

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
pub enum TruthError {
    /// The trial file could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The file holds no ground truth, or it is inconsistent.
    #[error("{path}: {problem}")]
    Invalid {
        /// Trial file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

/// The true outcome of a simulated trial (`/sim/outcome`), read through the index: a few
/// kilobytes of an 85 MB trial. `None` when the trial has none (a real rig's, or a cut one).
pub fn read_outcome(path: &Path) -> Result<Option<TrialOutcome>, ReadError> {
    let mut file = TrialFile::open(path)?;
    Ok(file
        .read_last::<TrialOutcome>(topics::SIM_OUTCOME)?
        .map(|(_, o)| o))
}

/// Reads the `/sim` topics of a simulated trial.
pub fn read_truth(path: &Path) -> Result<TrialTruth, TruthError> {
    let invalid = |problem: String| TruthError::Invalid {
        path: path.into(),
        problem,
    };
    let mut file = TrialFile::open(path)?;
    let states: Vec<ObjectState> = file
        .read_all(topics::SIM_OBJECT_STATE)?
        .into_iter()
        .map(|(_, m)| m)
        .collect();
    let masks: Vec<ObjectMask> = file
        .read_all(topics::SIM_OBJECT_MASK)?
        .into_iter()
        .map(|(_, m)| m)
        .collect();
    let outcome = file
        .read_last::<TrialOutcome>(topics::SIM_OUTCOME)?
        .map(|(_, o)| o);
    if masks.is_empty() {
        return Err(invalid(format!(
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
            .ok_or_else(|| invalid(format!("frame {}: mask runs do not add up", m.frame_index)))?;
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
