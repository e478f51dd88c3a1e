//! The hand's crate stays light, like the recorder it plugs into: none of the offline side's
//! heavy crates in its dependency tree.

#![allow(clippy::unwrap_used, missing_docs)]

use std::process::Command;

#[test]
fn the_hand_crate_depends_on_no_heavy_crate() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "tree",
            "-p",
            "softspin-rig-moe",
            "-e",
            "normal,build",
            "--prefix",
            "none",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tree = String::from_utf8_lossy(&out.stdout);
    assert!(tree.contains("dynamixel2"), "{tree}");
    for line in tree.lines() {
        let name = line.split_whitespace().next().unwrap_or("");
        for banned in [
            "polars",
            "opencv",
            "rerun",
            "ort",
            "ort-sys",
            "onnxruntime",
            "tract",
        ] {
            assert!(
                name != banned
                    && !name.starts_with(&format!("{banned}-"))
                    && !name.starts_with("re_"),
                "{name} in the hand crate's tree"
            );
        }
    }
}
