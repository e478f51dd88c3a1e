//! The simulated rig's ground truth (`/sim/*`) read back from recorded trials, and the
//! accuracy of segmentation and scoring measured against it. Reading only: nothing here runs
//! the simulator.

pub mod scoring_accuracy;
pub mod segmentation_accuracy;
pub mod sim_truth;

use std::path::PathBuf;
use std::sync::Arc;

/// Why an accuracy measurement of one trial failed.
#[derive(Debug, thiserror::Error)]
pub enum AccuracyError {
    /// The trial could not be read.
    #[error(transparent)]
    Read(#[from] softspin_trial::ReadError),
    /// Its ground truth could not be read.
    #[error(transparent)]
    Truth(#[from] sim_truth::TruthError),
    /// The trial did not score, or holds no outcome.
    #[error("{path}: {problem}")]
    Invalid {
        /// Trial file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// No markers on the first frame.
    #[error("{path}: {source}")]
    Markers {
        /// Trial file.
        path: PathBuf,
        /// What the marker search said.
        #[source]
        source: crate::score::markers::MarkerError,
    },
    /// The segmenter could not be made.
    #[error("{path}: {source}")]
    Model {
        /// Trial file.
        path: PathBuf,
        /// What the model said.
        #[source]
        source: Arc<crate::segment::sam::ModelError>,
    },
    /// The segmenter failed on a frame.
    #[error("{path}: {source}")]
    Segment {
        /// Trial file.
        path: PathBuf,
        /// What the segmenter said.
        #[source]
        source: crate::segment::SegmentError,
    },
}
