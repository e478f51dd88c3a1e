//! ROS 2 bags as trials: a rosbag2 MCAP written by the Python `rosbags` package (a writer
//! other than softspin's) from a simulated trial's frames, with realsense-ros's topics, scores
//! as the trial does; bad bags are rows with clear errors and the batch goes on.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use polars::prelude::*;

use crate::common::*;

/// One recorded trial (a spin pen 1 completes), shared by the tests of this module.
fn source_trial() -> &'static Path {
    static TRIAL: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &TRIAL
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let plan = dir.path().join("plan.json");
            let (s, d, g) = GOOD_PEN1;
            write_plan(&plan, "pen1", &[("spin", s, d, g)]);
            let out = dir.path().join("trials");
            record("pen1", &plan, &out, 5);
            (dir, out.join("spin.mcap"))
        })
        .1
}

/// Writes `trial`'s frames as a bag in `out` (a rosbag2 folder) with `write_rosbag.py`'s
/// options; returns the bag's `.mcap` file.
fn write_bag(trial: &Path, out: &Path, options: &[&str]) -> PathBuf {
    let py = Command::new(venv_python())
        .arg(workspace_root().join("tests/python/write_rosbag.py"))
        .arg(trial)
        .arg(out)
        .args(options)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "write_rosbag.py failed: {}",
        stderr(&py)
    );
    let summary: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let files = summary["files"].as_array().unwrap();
    assert_eq!(files.len(), 1, "{summary}");
    PathBuf::from(files[0].as_str().unwrap())
}

/// The scores table's rows by file stem: (reward, success, frame count, error, candidate,
/// servo delta 0).
type Row = (
    Option<f64>,
    Option<bool>,
    Option<u32>,
    Option<String>,
    String,
    Option<f64>,
);

fn rows(table: &Path) -> std::collections::BTreeMap<String, Row> {
    let df = ParquetReader::new(std::fs::File::open(table).unwrap())
        .finish()
        .unwrap();
    let text = |c: &str| df.column(c).unwrap().str().unwrap().clone();
    let (paths, errors, candidates) = (text("path"), text("error"), text("candidate"));
    let reward = df.column("reward").unwrap().f64().unwrap().clone();
    let s0 = df.column("s0_deg").unwrap().f64().unwrap().clone();
    let success = df.column("success").unwrap().bool().unwrap().clone();
    let frames = df.column("frame_count").unwrap().u32().unwrap().clone();
    (0..df.height())
        .map(|i| {
            let stem = Path::new(paths.get(i).unwrap())
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .into_owned();
            (
                stem,
                (
                    reward.get(i),
                    success.get(i),
                    frames.get(i),
                    errors.get(i).map(str::to_string),
                    candidates.get(i).unwrap_or("").to_string(),
                    s0.get(i),
                ),
            )
        })
        .collect()
}

#[test]
fn a_rosbags_bag_of_a_trials_frames_scores_to_the_trials_reward_and_label() {
    let trial = source_trial();
    let dir = tempfile::tempdir().unwrap();
    let bags = dir.path().join("bags");
    std::fs::create_dir(&bags).unwrap();
    // Image colour (bgr8, then rgb8) and depth (16UC1 mm, then 32FC1 m), with and without
    // realsense-ros's doubled namespace; then CompressedImage colour (png, jpeg) with
    // compressedDepth depth.
    let variants: [(&str, &[&str]); 4] = [
        ("raw_bgr8", &["--colour", "bgr8", "--depth", "16UC1"]),
        (
            "raw_32fc1",
            &[
                "--colour",
                "rgb8",
                "--depth",
                "32FC1",
                "--namespace",
                "single",
            ],
        ),
        (
            "png_cdepth",
            &["--colour", "png", "--depth", "compressedDepth"],
        ),
        (
            "jpeg_cdepth",
            &["--colour", "jpeg", "--depth", "compressedDepth"],
        ),
    ];
    for (name, options) in variants {
        write_bag(trial, &bags.join(name), options);
    }
    // The action of each bag from a sidecar table, keyed by the bag file's stem.
    let actions = dir.path().join("actions.csv");
    let mut csv = String::from("file_stem,candidate,s0_deg,s1_deg,s2_deg,s3_deg,s4_deg,s5_deg\n");
    for (name, _) in variants {
        csv.push_str(&format!("{name},bag-{name},-20,0,14,0,0,0\n"));
    }
    std::fs::write(&actions, csv).unwrap();
    let out = dir.path().join("scores.parquet");
    let cache = dir.path().join("cache");
    let o = score(
        &[trial, &bags],
        &out,
        &[
            "--jobs",
            "2",
            "--cache",
            cache.to_str().unwrap(),
            "--actions",
            actions.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = rows(&out);
    let (want_reward, want_success, want_frames, _, _, _) = rows["spin"].clone();
    let want_reward = want_reward.unwrap();
    assert!(want_frames.unwrap() > 100, "{:?}", rows["spin"]);
    for (name, _) in variants {
        let (reward, success, frames, error, candidate, s0) = rows[name].clone();
        assert_eq!(error, None, "{name}");
        assert_eq!(success, want_success, "{name}: label");
        assert_eq!(frames, want_frames, "{name}: frames");
        assert_eq!(candidate, format!("bag-{name}"), "{name}: sidecar");
        assert_eq!(s0, Some(-20.0), "{name}: sidecar");
        let reward = reward.unwrap();
        eprintln!("{name}: reward {reward:.6}, trial {want_reward:.6}");
        if name != "jpeg_cdepth" {
            assert!(
                (reward - want_reward).abs() <= 1e-3,
                "{name}: reward {reward} against the trial's {want_reward}"
            );
        }
    }
}

/// Scores `bad` (a bag) beside the good trial with the model-free segmenter; asserts exit 1,
/// the good trial scored, and returns the bad row's error.
fn bad_row(bad: &Path) -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scores.parquet");
    let o = score(
        &[source_trial(), bad],
        &out,
        &["--segmenter", "region", "--no-cache"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let rows = rows(&out);
    assert_eq!(rows.len(), 2);
    assert!(
        rows["spin"].0.is_some(),
        "the batch went on: {:?}",
        rows["spin"]
    );
    let stem = bad.file_stem().unwrap().to_string_lossy().into_owned();
    let error = rows[&stem].3.clone().expect("an error row");
    assert!(
        error.contains(&bad.display().to_string()),
        "names the file: {error}"
    );
    assert!(
        stderr(&o).contains(&error),
        "the console lists it: {}",
        stderr(&o)
    );
    error
}

#[test]
fn a_bag_without_camera_info_is_a_row_naming_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag(
        source_trial(),
        &dir.path().join("noinfo"),
        &["--no-camera-info"],
    );
    let e = bad_row(&bag);
    assert!(
        e.contains("no camera info topic") && e.contains("/camera/camera/color/camera_info"),
        "{e}"
    );
}

#[test]
fn a_depth_encoding_softspin_does_not_read_is_a_row_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag(
        source_trial(),
        &dir.path().join("mono16"),
        &["--depth", "16SC1"],
    );
    let e = bad_row(&bag);
    assert!(
        e.contains("\"16SC1\" is not supported")
            && e.contains("/camera/camera/aligned_depth_to_color/image_raw"),
        "{e}"
    );
}

#[test]
fn colour_and_depth_with_no_matching_stamps_are_a_row_saying_so() {
    let dir = tempfile::tempdir().unwrap();
    // Depth 20 s after its colour: no pair within half a frame (16.7 ms).
    let bag = write_bag(
        source_trial(),
        &dir.path().join("apart"),
        &["--depth-offset-ms", "20000"],
    );
    let e = bad_row(&bag);
    assert!(e.contains("no matching stamps"), "{e}");
    assert!(e.contains("more than half a frame (16.7 ms)"), "{e}");
}

#[test]
fn a_truncated_bag_is_a_damaged_row() {
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag(source_trial(), &dir.path().join("cut"), &[]);
    let bytes = std::fs::read(&bag).unwrap();
    std::fs::write(&bag, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let e = bad_row(&bag);
    assert!(e.contains("is damaged"), "{e}");
}

#[test]
fn colour_frames_without_depth_are_counted_and_reported_and_the_rest_scored() {
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag(
        source_trial(),
        &dir.path().join("gaps"),
        &["--drop-depth", "5,6,40"],
    );
    let out = dir.path().join("scores.parquet");
    let o = score(&[&bag], &out, &["--segmenter", "region", "--no-cache"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("3 colour and 0 depth frame(s) had no partner"),
        "{}",
        stderr(&o)
    );
    let rows = rows(&out);
    assert_eq!(rows["gaps"].2, Some(117), "{:?}", rows["gaps"]);
}
