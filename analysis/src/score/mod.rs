//! Scoring: markers, point cloud, orientation, reward, the settings, the per-frame pipeline,
//! the tables, the segment cache, the batch over many trials and the actions sidecar of trials
//! without softspin metadata.

pub mod batch;
pub mod cache;
pub mod cloud;
pub mod config;
pub mod markers;
pub mod orientation;
pub mod pipeline;
pub mod reward;
pub mod segmented;
pub mod sidecar;
pub mod tables;
