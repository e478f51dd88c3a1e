//! softspin's recorder: the thin, real-time side of the toolkit.
//!
//! It runs the trial procedure of the SWIFT paper on any rig that implements the [`rig`]
//! traits (the simulated rig in `softspin-sim`, the real MOE hand, xArm and RealSense in
//! `softspin-rig`) and writes one crash-safe MCAP file per trial with `softspin-trial`'s writer. It holds no simulator
//! and never depends on polars, OpenCV, Rerun or an ONNX runtime: heavy work is offline.

pub mod child_recorder;
pub mod contact_sheet;
pub mod operator;
pub mod procedure;
pub mod record_plan;
pub mod rig;
pub mod schedule;
