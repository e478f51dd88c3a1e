//! softspin's recorder: the thin, real-time side of the toolkit.
//!
//! It runs the trial procedure of the SWIFT paper on a rig (real drivers implement the
//! [`rig`] traits; [`sim`] is the built-in simulated rig) and writes one MCAP file per trial.
//! It never depends on polars, OpenCV, Rerun or an ONNX runtime: heavy work is offline.

pub mod action;
pub mod atomic_file;
pub mod plan;
pub mod procedure;
pub mod record_plan;
pub mod rig;
pub mod schedule;
pub mod sim;
pub mod trial_reader;
pub mod trial_writer;
