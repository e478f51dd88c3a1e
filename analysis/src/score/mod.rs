//! Scoring: the calibration of the box and threshold to a lab's rig, markers, point cloud,
//! orientation (the axis at the colour frame's instant), reward, the settings, the per-frame pipeline,
//! the tables, the segment cache, the batch over many trials, the actions sidecar of trials
//! without softspin metadata, and the shards of a batch split over a cluster's tasks (their
//! provenance, their merge).

pub mod batch;
pub mod cache;
pub mod calibrate;
pub mod cloud;
pub mod config;
pub mod markers;
pub mod mask_axis;
pub mod merge;
pub mod orientation;
pub mod pipeline;
pub mod provenance;
pub mod reward;
pub mod segmented;
pub mod shard;
pub mod sidecar;
pub mod tables;
