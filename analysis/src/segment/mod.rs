//! The segmentation interface: prompt on the first frame with the marker centres, then
//! propagate the mask frame by frame (SAM 2 style). The ONNX model of the segmentation issue
//! implements it; tests implement it with the simulator's ground-truth masks to measure the
//! rest of the pipeline on its own.
//!
//! Submodules: [`sam`] (the SAM 2-layout ONNX model), [`crop`] (its region of interest),
//! [`region`] (model-free region growing), [`rolling_shutter`] (masks turned back to the
//! frame's mid-exposure),
//! [`manifest`] (model files and tensor names), [`runtime`] (finding and loading ONNX
//! Runtime), [`export`] (`softspin segment`).

pub mod crop;
pub mod export;
pub mod manifest;
pub mod region;
pub mod rolling_shutter;
pub mod runtime;
pub mod sam;

use softspin_trial::Frame;

/// A segmenter failure.
#[derive(Debug, thiserror::Error)]
#[error("segmentation failed at frame {frame}: {message}")]
pub struct SegmentError {
    /// Frame index.
    pub frame: u32,
    /// What went wrong.
    pub message: String,
}

/// Prompted, propagating object segmentation.
pub trait Segmenter {
    /// Segments the first frame from foreground points (the marker centres, pixels).
    fn prompt(&mut self, frame: &Frame, points_px: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError>;
    /// Segments the next frame, carrying the object over from the previous one.
    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError>;
}

impl<S: Segmenter + ?Sized> Segmenter for Box<S> {
    fn prompt(&mut self, frame: &Frame, points_px: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        (**self).prompt(frame, points_px)
    }

    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        (**self).propagate(frame)
    }
}
