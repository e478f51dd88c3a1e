//! Trials with compressed frames: `softspin-record run --images png|jpeg` and `softspin
//! convert`. PNG is lossless (the decoded pixels are the raw trial's), every other message is
//! the raw trial's byte for byte, Python's `mcap` + Pillow read the frames by Foxglove's
//! convention, and a converted trial scores as its source.

use std::path::{Path, PathBuf};
use std::process::Command;

use polars::prelude::*;

use crate::common::*;

const IMAGE_TOPICS: [&str; 2] = ["/camera/color/image_raw", "/camera/depth/image_raw"];

/// Records the same plan and seed with `--images images` (plus `extra`) into `dir/NAME`.
fn record_as(dir: &Path, images: &str, extra: &[&str]) -> PathBuf {
    let plan = dir.join("plan.json");
    if !plan.exists() {
        let (s, d, g) = GOOD_PEN1;
        write_plan(&plan, "pen1", &[("spin", s, d, g)]);
    }
    let out = dir.join(images);
    TestCommand::new("softspin-record")
        .args(["run", "--rig", "sim", "--object", "pen1", "--seed", "11"])
        .arg("--plan")
        .arg(&plan)
        .arg("--out")
        .arg(&out)
        .args(["--images", images])
        .args(extra)
        .assert_ok();
    out.join("spin.mcap")
}

/// Every message but the frames, as (topic, log time, payload).
fn other_messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    messages(path)
        .into_iter()
        .filter(|(t, _, _)| !IMAGE_TOPICS.contains(&t.as_str()))
        .collect()
}

fn schemas_of(path: &Path) -> Vec<(String, String)> {
    let f = softspin_trial::TrialFile::open(path).unwrap();
    f.topics()
        .unwrap()
        .into_iter()
        .filter(|t| IMAGE_TOPICS.contains(&t.topic.as_str()))
        .map(|t| (t.topic, t.schema))
        .collect()
}

#[test]
fn a_png_trial_holds_the_raw_trials_pixels_and_every_other_message() {
    let dir = tempfile::tempdir().unwrap();
    let raw = record_as(dir.path(), "raw", &[]);
    let png = record_as(dir.path(), "png", &[]);
    let raw_frames = softspin_trial::Trial::open(&raw).unwrap().frames().unwrap();
    let png_frames = softspin_trial::Trial::open(&png).unwrap().frames().unwrap();
    assert_eq!(raw_frames.len(), 120);
    assert!(
        png_frames == raw_frames,
        "decoded PNG frames differ from the raw ones"
    );
    assert_eq!(other_messages(&png), other_messages(&raw));
    for (_, schema) in schemas_of(&png) {
        assert_eq!(schema, "foxglove.CompressedImage");
    }
    let (r, p) = (
        std::fs::metadata(&raw).unwrap().len(),
        std::fs::metadata(&png).unwrap().len(),
    );
    assert!(p < r, "png {p} bytes, raw {r}");
    // The inspector reads it as intact and counts its frames.
    let o = TestCommand::new("softspin")
        .arg("inspect")
        .arg(&png)
        .assert_ok();
    assert!(String::from_utf8_lossy(&o.stdout).contains("complete"));
}

#[test]
fn python_mcap_and_pillow_decode_a_png_trials_compressed_images_to_its_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let raw = record_as(dir.path(), "raw", &[]);
    let png = record_as(dir.path(), "png", &[]);
    let jpeg = record_as(dir.path(), "jpeg", &["--jpeg-quality", "90"]);
    let read = |p: &Path| -> serde_json::Value {
        let py = Command::new(venv_python())
            .arg(workspace_root().join("tests/python/read_compressed.py"))
            .arg(p)
            .arg(&raw)
            .output()
            .unwrap();
        assert!(py.status.success(), "read_compressed.py: {}", stderr(&py));
        serde_json::from_slice(&py.stdout).unwrap()
    };
    let v = read(&png);
    assert_eq!(v["color_frames"], 120, "{v}");
    assert_eq!(v["depth_frames"], 120, "{v}");
    assert_eq!(v["formats"], serde_json::json!(["png"]), "{v}");
    assert_eq!(
        v["schemas"]["/camera/color/image_raw"], "foxglove.CompressedImage",
        "{v}"
    );
    assert_eq!(v["color_equal"], true, "{v}");
    assert_eq!(v["depth_equal"], true, "{v}");
    let v = read(&jpeg);
    assert_eq!(v["formats"], serde_json::json!(["jpeg", "png"]), "{v}");
    assert_eq!(v["depth_equal"], true, "{v}");
    assert_eq!(v["color_equal"], false, "JPEG is lossy: {v}");
}

/// (reward bits, success, frames) per trial id.
fn scores(table: &Path) -> Vec<(String, u64, Option<bool>, Option<u32>)> {
    let df = ParquetReader::new(std::fs::File::open(table).unwrap())
        .finish()
        .unwrap();
    let ids = df.column("trial_id").unwrap().str().unwrap().clone();
    let reward = df.column("reward").unwrap().f64().unwrap().clone();
    let success = df.column("success").unwrap().bool().unwrap().clone();
    let frames = df.column("frame_count").unwrap().u32().unwrap().clone();
    (0..df.height())
        .map(|i| {
            (
                ids.get(i).unwrap().to_string(),
                reward.get(i).unwrap().to_bits(),
                success.get(i),
                frames.get(i),
            )
        })
        .collect()
}

#[test]
fn convert_keeps_every_other_message_byte_for_byte_and_the_scores_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let raw = record_as(dir.path(), "raw", &[]);
    // A damaged trial beside it: reported, the other converted.
    let bad_dir = dir.path().join("bad");
    std::fs::create_dir(&bad_dir).unwrap();
    let bytes = std::fs::read(&raw).unwrap();
    let bad = bad_dir.join("cut.mcap");
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let out = dir.path().join("converted");
    let convert = || {
        TestCommand::new("softspin")
            .arg("convert")
            .arg(&raw)
            .arg(&bad)
            .args(["--images", "png", "--out"])
            .arg(&out)
            .output()
    };
    let o = convert();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("cut.mcap") && stderr(&o).contains("damaged"),
        "{}",
        stderr(&o)
    );
    let png = out.join("spin.mcap");
    assert!(!out.join("cut.mcap").exists() && !out.join("cut.mcap.partial").exists());
    assert_eq!(other_messages(&png), other_messages(&raw));
    assert_eq!(
        softspin_trial::Trial::open(&png).unwrap().frames().unwrap(),
        softspin_trial::Trial::open(&raw).unwrap().frames().unwrap()
    );
    // Run again: the converted trial is kept as it is.
    let before = std::fs::read(&png).unwrap();
    let o = convert();
    assert!(
        stderr(&o).contains("skipped (already converted)"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(&png).unwrap(), before);
    // Scores identical, bit for bit.
    let (a, b) = (
        dir.path().join("raw.parquet"),
        dir.path().join("png.parquet"),
    );
    for (trial, table) in [(&raw, &a), (&png, &b)] {
        let o = score(&[trial], table, &["--no-cache"]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(scores(&a), scores(&b));
}
