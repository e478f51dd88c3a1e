//! Notebooks: reproducible analyses of softspin campaigns, each a small module that reads the
//! tables (Parquet, JSON), computes, plots (PNG and SVG with plotters) and returns its part of
//! the Markdown report:
//!
//! - [`learning_curves`]: every candidate's reward and the best so far per generation;
//! - [`theta_traces`]: theta_z over time for the initial and the best action;
//! - [`grasp_offset`]: reward and success against the grasp offset g;
//! - [`table1`]: the paper's Table I with 95 % Wilson intervals;
//! - [`sensitivity`]: success labels and rewards re-scored over a grid of λ and n.
//!
//! [`report::write_report`] runs them all and writes `index.md`. The tables that a campaign
//! does not hold (traces, the sensitivity grid) are made by `softspin report` on the
//! analysis side; this crate only reads tables, so it needs neither OpenCV nor the rig.

pub mod campaign;
pub mod error;
pub mod grasp_offset;
pub mod io;
pub mod learning_curves;
pub mod markdown;
pub mod plot;
pub mod report;
pub mod sensitivity;
pub mod stats;
pub mod table1;
pub mod theta_traces;

pub use error::NotebookError;
pub use report::{Report, ReportInputs, write_report};
