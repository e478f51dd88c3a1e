//! Offline analysis of recorded trials: inspecting a trial file; scoring (markers, the
//! SAM-style ONNX segmenter, point cloud, PCA, reward, polars tables, the segment cache); the
//! CMA-ES optimiser and the learning loop; evaluation and Table I; Rerun visualisation; and
//! the inputs of the notebooks' report.

pub mod campaign;
pub mod cloud;
pub mod cmaes;
pub mod config;
pub mod confirm;
pub mod evaluate;
pub mod inspect;
pub mod markers;
pub mod model_manifest;
pub mod onnx_runtime;
pub mod orientation;
pub mod pipeline;
pub mod region_segmenter;
pub mod report_inputs;
pub mod reward;
pub mod sam_segmenter;
pub mod score;
pub mod scoring_accuracy;
pub mod segment;
pub mod segment_cache;
pub mod segment_export;
pub mod segmentation_accuracy;
pub mod segmented;
pub mod sim_truth;
pub mod table1;
pub mod tables;
pub mod trial_reader;
pub mod viz;
