//! Offline analysis of recorded trials: inspecting a trial file, the scoring pipeline's
//! geometry (reader, point cloud, PCA, reward; segmentation behind a trait), and the CMA-ES
//! optimiser. Marker detection, the ONNX segmenter, tables, the learning loop and Rerun
//! visualisation land here in their own issues.

pub mod campaign;
pub mod cloud;
pub mod cmaes;
pub mod config;
pub mod evaluate;
pub mod inspect;
pub mod markers;
pub mod mask_cache;
pub mod orientation;
pub mod pipeline;
pub mod region_segmenter;
pub mod reward;
pub mod score;
pub mod segment;
pub mod table1;
pub mod tables;
pub mod trial_reader;
