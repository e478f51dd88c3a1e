//! `softspin score`: tables that Python polars opens, a batch that survives bad files, and
//! re-scoring from the mask cache.

use std::path::Path;
use std::process::Command;

use prost::Message;
use softspin_schemas::foxglove::RawImage;
use softspin_schemas::softspin::sim::TrialOutcome;

use crate::common::*;

fn record_trials(
    dir: &Path,
    object: &str,
    cands: &[(&str, [f64; 6], f64, f64)],
) -> std::path::PathBuf {
    let plan = dir.join(format!("plan-{object}.json"));
    write_plan(&plan, object, cands);
    let out = dir.join("trials");
    crate::common::record(object, &plan, &out, 2);
    out
}

/// Copies a trial, dropping topics or rewriting messages.
fn rewrite(
    src: &Path,
    dst: &Path,
    keep: impl Fn(&str) -> bool,
    edit: impl Fn(&str, Vec<u8>) -> Vec<u8>,
) {
    let file = std::io::BufWriter::new(std::fs::File::create(dst).unwrap());
    let mut w = mcap::Writer::new(file).unwrap();
    let mut channels = std::collections::BTreeMap::new();
    let mut src = softspin_trial::TrialFile::open(src).unwrap();
    src.for_each_message(None, &mut |m| {
        if !keep(m.topic) {
            return Ok(());
        }
        let channel_id = match channels.get(m.topic) {
            Some(&id) => id,
            None => {
                let schema_id = w
                    .add_schema(m.schema, "protobuf", softspin_schemas::DESCRIPTOR_SET)
                    .unwrap();
                let id = w
                    .add_channel(schema_id, m.topic, m.message_encoding, &Default::default())
                    .unwrap();
                channels.insert(m.topic.to_string(), id);
                id
            }
        };
        let data = edit(m.topic, m.data.to_vec());
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: m.sequence,
            log_time: m.log_time_ns,
            publish_time: m.publish_time_ns,
        };
        w.write_to_known_channel(&header, &data).unwrap();
        Ok::<(), softspin_trial::ReadError>(())
    })
    .unwrap();
    w.finish().unwrap();
}

fn outcome(path: &Path) -> TrialOutcome {
    messages(path)
        .into_iter()
        .find(|m| m.0 == "/sim/outcome")
        .map(|m| TrialOutcome::decode(&*m.2).unwrap())
        .unwrap()
}

#[test]
fn score_writes_tables_python_polars_opens_with_labels_matching_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = record_trials(
        dir.path(),
        "pen1",
        &[
            ("spin", [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0),
            ("init", [-12.0, 0.0, 12.0, 0.0, 0.0, 0.0], 0.25, 0.0),
            ("drop", [-20.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.0, 0.0),
        ],
    );
    let scores = dir.path().join("scores.parquet");
    let frames = dir.path().join("frames.parquet");
    let o = run(
        "softspin",
        &[
            "score",
            out.to_str().unwrap(),
            "--out",
            scores.to_str().unwrap(),
            "--frames",
            frames.to_str().unwrap(),
            "--no-cache",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let py = Command::new(venv_python())
        .arg(workspace_root().join("tests/python/read_tables.py"))
        .args([&scores, &frames])
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    let s: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(s["trials"], 3);
    assert_eq!(s["frames"], 360);
    assert_eq!(s["frames_per_trial"], serde_json::json!([120, 120, 120]));
    // Sorted by file name: drop, init, spin.
    let truth: Vec<bool> = ["drop", "init", "spin"]
        .iter()
        .map(|n| outcome(&out.join(format!("{n}.mcap"))).success)
        .collect();
    let labels: Vec<bool> = s["success"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_bool().unwrap())
        .collect();
    assert_eq!(labels, truth, "labels vs ground truth");
    assert!(truth.contains(&true), "the set should hold a success");
}

#[test]
fn bad_trials_become_rows_with_errors_and_the_batch_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let out = record_trials(
        dir.path(),
        "pen1",
        &[("good", [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0)],
    );
    let good = out.join("good.mcap");
    let bad = dir.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(&good, bad.join("a-good.mcap")).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(bad.join("b-truncated.mcap"), &bytes[..bytes.len() / 3]).unwrap();
    std::fs::write(bad.join("c-not-mcap.mcap"), "this is not a trial").unwrap();
    rewrite(
        &good,
        &bad.join("d-no-depth.mcap"),
        |t| t != "/camera/depth/image_raw",
        |_, d| d,
    );
    rewrite(
        &good,
        &bad.join("e-no-calibration.mcap"),
        |t| t != "/camera/calibration",
        |_, d| d,
    );
    let blank = |topic: &str, data: Vec<u8>, value: u8| {
        let mut img = RawImage::decode(&*data).unwrap();
        img.data.iter_mut().for_each(|b| *b = value);
        let _ = topic;
        img.encode_to_vec()
    };
    rewrite(
        &good,
        &bad.join("f-zero-depth.mcap"),
        |_| true,
        |t, d| {
            if t == "/camera/depth/image_raw" {
                blank(t, d, 0)
            } else {
                d
            }
        },
    );
    rewrite(
        &good,
        &bad.join("g-no-markers.mcap"),
        |_| true,
        |t, d| {
            if t == "/camera/color/image_raw" {
                blank(t, d, 128)
            } else {
                d
            }
        },
    );
    let scores = dir.path().join("scores.csv");
    let o = run(
        "softspin",
        &[
            "score",
            bad.to_str().unwrap(),
            "--out",
            scores.to_str().unwrap(),
            "--no-cache",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let table = std::fs::read_to_string(&scores).unwrap();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 8, "{table}");
    let row = |name: &str| {
        lines
            .iter()
            .find(|l| l.contains(name))
            .copied()
            .unwrap_or("")
    };
    assert!(
        !row("a-good").is_empty() && row("a-good").trim_end().ends_with(','),
        "good row has no error: {}",
        row("a-good")
    );
    // A cut recording is damaged: an error row saying where it is cut, not a
    // reward from what was flushed before the cut (that takes --allow-damaged).
    assert!(
        row("b-truncated").contains("b-truncated.mcap is damaged")
            && row("b-truncated").contains("cut"),
        "{}",
        row("b-truncated")
    );
    assert!(
        row("c-not-mcap").contains("not an MCAP file"),
        "{}",
        row("c-not-mcap")
    );
    assert!(
        row("d-no-depth").contains("/camera/depth/image_raw"),
        "{}",
        row("d-no-depth")
    );
    assert!(
        row("e-no-calibration").contains("/camera/calibration"),
        "{}",
        row("e-no-calibration")
    );
    assert!(
        row("f-zero-depth").contains("no valid reading"),
        "{}",
        row("f-zero-depth")
    );
    assert!(
        row("g-no-markers").contains("no red or green marker found"),
        "{}",
        row("g-no-markers")
    );
    let e = stderr(&o);
    assert!(e.contains("6 failed"), "{e}");
    // The console names each failed trial and why, not only how many.
    for name in [
        "b-truncated",
        "c-not-mcap",
        "d-no-depth",
        "e-no-calibration",
        "f-zero-depth",
        "g-no-markers",
    ] {
        assert!(
            e.lines()
                .any(|l| l.starts_with("failed: ") && l.contains(&format!("{name}.mcap"))),
            "{name} not listed:\n{e}"
        );
    }
    assert!(!e.contains("a-good.mcap"), "{e}");
}

#[test]
fn rescoring_with_a_new_lambda_reads_masks_from_the_cache_and_matches_a_fresh_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = record_trials(
        dir.path(),
        "pen3",
        &[
            ("x", [-17.0, 0.0, 18.0, 0.0, 0.0, 0.0], 0.5, -8.0),
            // Grasped 26 mm from its centre of mass, pen 3 sags out of the grasp and drops,
            // so p_fall > 0 and lambda matters.
            ("y", [-20.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.0, 10.0),
        ],
    );
    let cache = dir.path().join("cache");
    let cfg = dir.path().join("score.toml");
    std::fs::write(&cfg, "lambda = 3.0\nn_points = 800\n").unwrap();
    let args = |csv: &Path, extra: &[&str]| {
        let mut v = vec![
            "score".to_string(),
            out.display().to_string(),
            "--out".into(),
            csv.display().to_string(),
            "--cache".into(),
            cache.display().to_string(),
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let first = dir.path().join("first.csv");
    let o = Command::new(bin("softspin"))
        .args(args(&first, &[]))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("masks: 2 segmented, 0 from cache"),
        "{}",
        stderr(&o)
    );
    // No ONNX Runtime can load now: the re-score succeeds only if no model runs.
    let cached = dir.path().join("cached.csv");
    let o = Command::new(bin("softspin"))
        .args(args(&cached, &["--config", cfg.to_str().unwrap()]))
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("masks: 0 segmented, 2 from cache"),
        "{}",
        stderr(&o)
    );
    let fresh = dir.path().join("fresh.csv");
    let o = Command::new(bin("softspin"))
        .args(args(
            &fresh,
            &["--config", cfg.to_str().unwrap(), "--no-cache"],
        ))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let strip = |p: &Path| std::fs::read_to_string(p).unwrap();
    assert_eq!(
        strip(&cached),
        strip(&fresh),
        "cached and fresh scoring differ"
    );
    assert_ne!(
        strip(&first),
        strip(&fresh),
        "lambda = 3 should change the rewards"
    );
}

/// The Python pipeline `softspin-bench score` compares against does the same work: on the
/// same trials, with the same graphs, it gives softspin's rotation, fall penalty and labels.
#[test]
fn the_python_baseline_pipeline_scores_like_softspin_score() {
    use polars::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let out = record_trials(
        dir.path(),
        "pen1",
        &[
            ("spin", [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0),
            ("drop", [-20.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.0, 0.0),
        ],
    );
    let scores = dir.path().join("scores.parquet");
    let o = score(&[&out], &scores, &["--no-cache"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let df = ParquetReader::new(std::fs::File::open(&scores).unwrap())
        .finish()
        .unwrap();
    let ids = df.column("trial_id").unwrap().str().unwrap().clone();
    let r_rot = df.column("r_rot_turns").unwrap().f64().unwrap().clone();
    let p_fall = df.column("p_fall").unwrap().f64().unwrap().clone();
    let success = df.column("success").unwrap().bool().unwrap().clone();
    let py = Command::new(venv_python())
        .arg(workspace_root().join("tests/python/score_pipeline.py"))
        .arg(workspace_root().join("models/segmenter/softspin-seg.toml"))
        .arg("1")
        .arg(out.join("spin.mcap"))
        .arg(out.join("drop.mcap"))
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    let v: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(v["frames"], 240, "{v}");
    for i in 0..df.height() {
        let id = ids.get(i).unwrap();
        let name = id.rsplit('/').next().unwrap();
        let theirs = &v["trials"][format!("{name}.mcap")];
        let (r, p) = (r_rot.get(i).unwrap(), p_fall.get(i).unwrap());
        let r_py = theirs["r_rot"].as_f64().unwrap();
        let p_py = theirs["p_fall"].as_f64().unwrap();
        assert!((r - r_py).abs() < 0.01, "{id}: r_rot {r} vs Python {r_py}");
        assert!((p - p_py).abs() < 0.02, "{id}: p_fall {p} vs Python {p_py}");
        assert_eq!(success.get(i), theirs["success"].as_bool(), "{id}");
    }
}
