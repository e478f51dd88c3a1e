//! softspin's workspace integration tests: one test binary, modules by area. They run the real
//! binaries (built by `cargo build --release --bins`, which `scripts/test.sh` does first) and
//! read the real files they write.

// Test helpers panic on failure by design: a failed set-up step is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod analysis_cli;
mod architecture;
mod arguments_cli;
mod calibrate_cli;
mod campaign_cli;
mod cli_reference;
mod common;
mod compressed_trials;
mod damage;
mod eval_cli;
mod golden;
mod lerobot_export;
mod live_cli;
mod optimize_cli;
mod recorder_cli;
mod regression;
mod report_cli;
mod rosbag_input;
mod sam2_layouts;
mod score_cli;
mod scoring;
mod seen_cli;
mod segmenter;
mod shard_cli;
mod shared_trials;
mod sim_physics;
mod sim_render;
mod sim_search;
mod slurm_cli;
mod table1_cli;
mod trial_reader;
mod underexposed_start;
mod viz_cli;
