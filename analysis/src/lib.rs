//! Offline analysis of recorded trials: inspecting a trial file, the scoring pipeline's
//! geometry (reader, point cloud, PCA, reward; segmentation behind a trait), and the CMA-ES
//! optimiser. Marker detection, the ONNX segmenter, tables, the learning loop and Rerun
//! visualisation land here in their own issues.

pub mod cloud;
pub mod cmaes;
pub mod config;
pub mod inspect;
pub mod orientation;
pub mod pipeline;
pub mod reward;
pub mod segment;
pub mod trial_reader;
