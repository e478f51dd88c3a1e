//! softspin's workspace integration tests: one test binary, modules by area. They run the real
//! binaries (built by `cargo build --release --bins`, which `scripts/test.sh` does first) and
//! read the real files they write.

mod common;
mod recorder_cli;
mod sim_physics;
mod sim_render;
mod sim_search;
