//! The ONNX segmenter: mask accuracy of the shipped model on held-out trials, the Rust logits
//! against Python onnxruntime, and clear errors for bad manifests and model files.

use std::path::{Path, PathBuf};
use std::process::Command;

use softspin_analysis::score::batch::default_segmenters;
use softspin_analysis::truth::segmentation_accuracy::{measure_trial, report};

use crate::common::*;

/// Held-out seeds: the training script uses rig seeds 1001 and 2001 (campaigns `segtrain`,
/// `segval`); tests use 7_000_000 and up.
const HELD_OUT_SEED: u64 = 7_000_001;

fn record_trials(dir: &Path, object: &str, cands: &[(&str, [f64; 6], f64, f64)]) -> PathBuf {
    let plan = dir.join(format!("plan-{object}.json"));
    write_plan(&plan, object, cands);
    let out = dir.join(object);
    crate::common::record(object, &plan, &out, HELD_OUT_SEED);
    out
}

/// Pen 1 spinning (`spin.mcap`) and dropped (`drop.mcap`), held-out seed; returns the folder.
fn record_spin_and_drop(dir: &Path) -> PathBuf {
    let (s, d, g) = GOOD_PEN1;
    record_trials(
        dir,
        "pen1",
        &[
            ("spin", s, d, g),
            ("drop", [-20.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.0, 0.0),
        ],
    )
}

fn model_dir() -> PathBuf {
    workspace_root().join("models/segmenter")
}

#[test]
fn shipped_model_masks_match_ground_truth_on_held_out_trials() {
    let dir = tempfile::tempdir().unwrap();
    let pen1 = record_spin_and_drop(dir.path());
    let brush = record_trials(
        dir.path(),
        "brush",
        &[("partial", [-16.0, 2.0, 15.0, 0.0, -3.0, 0.0], 0.3, 10.0)],
    );
    let segmenters = default_segmenters(2);
    let mut frames = Vec::new();
    for t in [
        pen1.join("spin.mcap"),
        pen1.join("drop.mcap"),
        brush.join("partial.mcap"),
    ] {
        let (f, _) = measure_trial(&t, &segmenters).unwrap();
        frames.extend(f);
    }
    let r = report(&frames);
    eprintln!("held-out IoU: {r:?}");
    assert!(r.fast_spin.frames >= 5, "no fast-spin frames: {r:?}");
    assert!(r.occluded.frames >= 5, "no occluded frames: {r:?}");
    assert!(r.all.mean_iou >= 0.9, "mean IoU {r:?}");
    assert!(r.fast_spin.mean_iou >= 0.9, "fast-spin IoU {r:?}");
    assert!(r.occluded.mean_iou >= 0.9, "occluded IoU {r:?}");
}

/// On a D435 trial the masks of a fast spin are turned back from what the rolling shutter's
/// rows saw to the frame's mid-exposure, with the readout the trial's metadata keeps: without
/// that the tips lie a pen's width sideways and the fast-spin IoU is about 0.8.
#[test]
fn d435_fast_spin_masks_match_ground_truth_at_mid_exposure() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let (s, d, g) = GOOD_PEN1;
    write_plan(&plan, "pen1", &[("spin", s, d, g)]);
    let out = dir.path().join("d435");
    TestCommand::new("softspin-record")
        .args(["run", "--object", "pen1", "--camera", "d435"])
        .arg("--plan")
        .arg(&plan)
        .arg("--out")
        .arg(&out)
        .args(["--seed", &HELD_OUT_SEED.to_string()])
        .assert_ok();
    let trial = softspin_trial::Trial::open(&out.join("spin.mcap")).unwrap();
    assert_eq!(trial.color_readout_ms(), 11.0);
    let (frames, _) = measure_trial(&out.join("spin.mcap"), &default_segmenters(2)).unwrap();
    let r = report(&frames);
    eprintln!("D435 IoU: {r:?}");
    assert!(r.fast_spin.frames >= 5, "no fast-spin frames: {r:?}");
    assert!(r.all.mean_iou >= 0.9, "mean IoU {r:?}");
    assert!(r.fast_spin.mean_iou >= 0.87, "fast-spin IoU {r:?}");
}

#[test]
fn rust_logits_match_python_onnxruntime_on_prompted_and_propagated_frames() {
    let dir = tempfile::tempdir().unwrap();
    let (s, d, g) = GOOD_PEN1;
    let trials = record_trials(dir.path(), "pen1", &[("spin", s, d, g)]);
    let trial = trials.join("spin.mcap");
    // Following the pen (the default: frames after the first encoded in a crop) and whole
    // frames: Python onnxruntime repeats every decoder call on the same inputs.
    for (roi, want_cropped) in [("follow", 7), ("off", 0)] {
        let dump = dir.path().join(format!("dump-{roi}"));
        let o = run(
            "softspin",
            &[
                "segment",
                trial.to_str().unwrap(),
                "--out",
                dump.to_str().unwrap(),
                "--frames",
                "8",
                "--logits",
                "--roi",
                roi,
            ],
        );
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(dump.join("mask_007.png").exists());
        let o = Command::new(venv_python())
            .arg(workspace_root().join("tests/python/check_logits.py"))
            .arg(&trial)
            .arg(&dump)
            .arg(model_dir().join("softspin-seg.toml"))
            .output()
            .unwrap();
        let out = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(o.status.success(), "{out}{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
        assert_eq!(v["calls"], 8, "{roi}: {v}");
        assert_eq!(v["cropped_calls"], want_cropped, "{roi}: {v}");
        assert!(v["max_abs_diff"].as_f64().unwrap() <= 1e-4, "{roi}: {v}");
    }
}

/// A copy of the shipped model in `dir` with the manifest edited by `edit`.
fn model_copy(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    for f in ["encoder.onnx", "decoder.onnx"] {
        std::fs::copy(model_dir().join(f), dir.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(model_dir().join("softspin-seg.toml")).unwrap();
    let m = dir.join("model.toml");
    std::fs::write(&m, edit(text)).unwrap();
    m
}

fn segment_with(model: &Path, env: &[(&str, &str)]) -> (bool, String) {
    let dir = tempfile::tempdir().unwrap();
    let trials = record_trials(
        dir.path(),
        "pen1",
        &[("init", [-12.0, 0.0, 12.0, 0.0, 0.0, 0.0], 0.25, 0.0)],
    );
    let mut c = Command::new(bin("softspin"));
    c.args([
        "segment",
        trials.join("init.mcap").to_str().unwrap(),
        "--frames",
        "1",
    ])
    .arg("--out")
    .arg(dir.path().join("out"))
    .arg("--model")
    .arg(model);
    for (k, v) in env {
        c.env(k, v);
    }
    let o = c.output().unwrap();
    (o.status.success(), stderr(&o))
}

fn drop_line(text: &str, starts: &str) -> String {
    text.lines()
        .filter(|l| !l.starts_with(starts))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn manifest_naming_a_missing_tensor_is_refused_naming_file_and_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let m = model_copy(dir.path(), |t| {
        t.replace("masks = \"masks\"", "masks = \"low_res_masks\"")
    });
    let (ok, err) = segment_with(&m, &[]);
    assert!(!ok);
    assert!(
        err.contains("decoder.onnx") && err.contains("low_res_masks"),
        "{err}"
    );
    assert!(err.contains("decoder.masks"), "{err}");
}

#[test]
fn decoder_whose_shapes_do_not_match_the_encoder_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let m = model_copy(dir.path(), |t| {
        t.replacen(
            "encoder_output = \"high_res_feats_0\"",
            "encoder_output = \"high_res_feats_1\"",
            1,
        )
    });
    let (ok, err) = segment_with(&m, &[]);
    assert!(!ok);
    assert!(
        err.contains("high_res_feats_0") && err.contains("do not match"),
        "{err}"
    );
}

#[test]
fn corrupt_model_file_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let m = model_copy(dir.path(), |t| drop_line(&t, "sha256"));
    let dec = dir.path().join("decoder.onnx");
    let bytes = std::fs::read(&dec).unwrap();
    std::fs::write(&dec, &bytes[..bytes.len() / 3]).unwrap();
    let (ok, err) = segment_with(&m, &[]);
    assert!(!ok);
    assert!(
        err.contains("decoder.onnx") && err.contains("not a usable ONNX model"),
        "{err}"
    );
}

#[test]
fn model_file_that_is_not_the_manifests_is_refused_by_its_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let m = model_copy(dir.path(), |t| t);
    // The encoder where the decoder should be.
    std::fs::copy(
        dir.path().join("encoder.onnx"),
        dir.path().join("decoder.onnx"),
    )
    .unwrap();
    let (ok, err) = segment_with(&m, &[]);
    assert!(!ok);
    assert!(
        err.contains("decoder.onnx") && err.contains("wrong model file"),
        "{err}"
    );
}

#[test]
fn missing_onnx_runtime_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let m = model_copy(dir.path(), |t| t);
    let (ok, err) = segment_with(&m, &[("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")]);
    assert!(!ok);
    assert!(
        err.contains("/nonexistent/libonnxruntime.so") && err.contains("ONNX Runtime"),
        "{err}"
    );
}

#[test]
fn following_the_pen_encodes_a_fraction_of_each_frame_and_keeps_the_whole_frames_masks() {
    use softspin_analysis::score::markers::find_prompts;
    use softspin_analysis::segment::Segmenter;
    use softspin_analysis::segment::sam::{RoiMode, RuntimeOptions, SamModel, StageTimes};
    use softspin_trial::Trial;
    let dir = tempfile::tempdir().unwrap();
    let pen1 = record_spin_and_drop(dir.path());
    let masks = |trial: &Trial, roi: RoiMode| -> (Vec<Vec<bool>>, StageTimes) {
        let model = SamModel::shipped(&RuntimeOptions {
            threads: 1,
            roi,
            ..Default::default()
        })
        .unwrap();
        let k = trial.calibration;
        let mut seg = model
            .segmenter(
                &k,
                &softspin_analysis::score::config::FingertipBox::default(),
            )
            .unwrap();
        let mut out = Vec::new();
        for (i, f) in trial.frames().unwrap().iter().enumerate() {
            out.push(if i == 0 {
                seg.prompt(f, &find_prompts(f, k.width, k.height).unwrap())
                    .unwrap()
            } else {
                seg.propagate(f).unwrap()
            });
        }
        (out, seg.take_stage_times())
    };
    for name in ["spin", "drop"] {
        let trial = Trial::open(&pen1.join(format!("{name}.mcap"))).unwrap();
        let (whole, whole_times) = masks(&trial, RoiMode::Off);
        let (followed, times) = masks(&trial, RoiMode::default());
        let frame_px = (trial.calibration.width * trial.calibration.height / 4) as usize;
        assert_eq!(whole_times.encoded_px, whole_times.frames * frame_px);
        // Most frames encoded in a crop, and a crop is a small part of the frame.
        assert!(times.whole_frames <= 12, "{name}: {times:?}");
        let share = times.encoded_px as f64 / whole_times.encoded_px as f64;
        assert!(
            share < 0.6,
            "{name}: encoded {share:.2} of the whole frames' pixels"
        );
        let ious: Vec<f64> = whole
            .iter()
            .zip(&followed)
            .filter(|(a, _)| a.iter().filter(|v| **v).count() >= 200)
            .map(|(a, b)| {
                let inter = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
                let union = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
                inter as f64 / union as f64
            })
            .collect();
        let mean = ious.iter().sum::<f64>() / ious.len() as f64;
        let worst = ious.iter().copied().fold(1.0, f64::min);
        eprintln!(
            "{name}: crop share {share:.3}, IoU with whole frames mean {mean:.4} worst {worst:.3} over {} frames",
            ious.len()
        );
        assert!(
            ious.len() >= 60,
            "{name}: {} frames with a mask",
            ious.len()
        );
        assert!(
            mean >= 0.97,
            "{name}: mean IoU with whole-frame masks {mean:.4}"
        );
        assert!(
            worst >= 0.8,
            "{name}: worst IoU with whole-frame masks {worst:.3}"
        );
    }
}

/// `softspin segment` over a folder: a subfolder per trial with `segment.json` last, a
/// damaged trial reported while the others are written, and a second run skipping what is
/// finished (resumable) without touching it.
#[test]
fn segment_over_a_folder_writes_each_trial_resumes_and_reports_failures() {
    let dir = tempfile::tempdir().unwrap();
    let trials = dir.path().join("trials");
    std::fs::create_dir_all(trials.join("g000")).unwrap();
    let shared = &crate::shared_trials::shared().trials;
    std::os::unix::fs::symlink(shared.join("t00.mcap"), trials.join("g000/t00.mcap")).unwrap();
    std::os::unix::fs::symlink(shared.join("t01.mcap"), trials.join("t01.mcap")).unwrap();
    std::fs::write(trials.join("broken.mcap"), b"not an mcap file").unwrap();
    let out = dir.path().join("masks");
    let run = || {
        Command::new(bin("softspin"))
            .arg("segment")
            .arg(&trials)
            .arg("--out")
            .arg(&out)
            .args(["--truth", "--jobs", "2", "--frames", "5"])
            .output()
            .unwrap()
    };
    let o = run();
    let err = stderr(&o);
    assert!(!o.status.success(), "a failed trial is a failed run: {err}");
    assert!(
        err.contains("broken.mcap") && err.contains("1 failed"),
        "{err}"
    );
    for name in ["g000__t00", "t01"] {
        let done: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join(name).join("segment.json")).unwrap())
                .unwrap();
        assert_eq!(done["frames"], 5, "{name}: {done}");
        assert_eq!(done["model"], "sim-ground-truth");
        assert!(out.join(name).join("mask_004.png").exists());
        assert!(out.join(name).join("prompts.json").exists());
    }
    assert!(!out.join("broken").join("segment.json").exists());
    let before = std::fs::metadata(out.join("t01/mask_000.png"))
        .unwrap()
        .modified()
        .unwrap();
    let o = run();
    let err = stderr(&o);
    assert!(err.contains("2 already there"), "{err}");
    let after = std::fs::metadata(out.join("t01/mask_000.png"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after, "a finished trial was written again");
}
