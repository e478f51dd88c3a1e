//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A binary of the workspace, built next to this test executable.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} not found: build the binaries first (`cargo build --release --bins`, as scripts/test.sh does)",
        path.display()
    );
    path
}

/// Runs a binary with arguments and returns its output.
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(bin(name)).args(args).output().unwrap()
}

/// Standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The project's Python (in `.venv`, made by `scripts/setup.sh`).
pub fn venv_python() -> PathBuf {
    let p = workspace_root().join(".venv/bin/python");
    assert!(
        p.exists(),
        "{} not found: run scripts/setup.sh first",
        p.display()
    );
    p
}

/// Writes a plan file with the given candidates `(id, servo deltas, d, g)`.
pub fn write_plan(path: &Path, object: &str, candidates: &[(&str, [f64; 6], f64, f64)]) {
    let cands: Vec<serde_json::Value> = candidates
        .iter()
        .map(|(id, s, d, g)| {
            serde_json::json!({
                "id": id,
                "action": {"servo_deltas_deg": s, "catch_delay_secs": d, "grasp_offset_mm": g}
            })
        })
        .collect();
    let plan = serde_json::json!({
        "campaign": "test", "generation": 0, "object": object, "space": "full",
        "candidates": cands,
    });
    std::fs::write(path, serde_json::to_string_pretty(&plan).unwrap()).unwrap();
}

/// Every message of an MCAP file as (topic, log time, payload), in file order.
pub fn messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time, m.data.into_owned())
        })
        .collect()
}

/// A spin that the simulated rig's pen 1 completes (see sim_search for how such actions are
/// found).
pub const GOOD_PEN1: ([f64; 6], f64, f64) = ([-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0);
