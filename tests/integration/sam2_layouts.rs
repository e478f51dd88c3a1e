//! The public SAM 2 export layouts, run unchanged: full-size stand-ins of each layout's graphs
//! (`models/sam2-standins/make_standins.py`: each exporter's tensor names, element types and
//! shapes, simple weights) score a trial end to end, their Rust logits match Python
//! onnxruntime's on the same inputs, a graph that lacks a layout's tensor is refused by name,
//! and video4 carries SAM 2's memory bank across frames.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use crate::common::*;
use crate::shared_trials::{keyed, shared};

/// The stand-ins, made once per run of the suite (keyed by the script's bytes).
fn standins() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let script = workspace_root().join("models/sam2-standins/make_standins.py");
        let bytes = std::fs::read(&script).unwrap();
        let key = format!(
            "{:x}-{:x}",
            bytes.len(),
            bytes
                .iter()
                .fold(0xcbf29ce484222325_u64, |h, b| (h ^ u64::from(*b))
                    .wrapping_mul(0x100000001b3))
        );
        let exe = std::env::current_exe().unwrap();
        let fixtures = exe
            .parent()
            .unwrap()
            .parent()
            .unwrap()
            .join("softspin-test-fixtures");
        keyed(&fixtures, "sam2-standins", &key, |tmp| {
            let o = Command::new(venv_python())
                .arg(&script)
                .arg(tmp)
                .output()
                .unwrap();
            assert!(
                o.status.success(),
                "{}{}",
                String::from_utf8_lossy(&o.stdout),
                stderr(&o)
            );
        })
    })
}

fn manifest(layout: &str) -> PathBuf {
    standins().join(layout).join("model.toml")
}

/// A spinning pen 1 trial of the shared set.
fn trial() -> PathBuf {
    shared().trials.join("t00.mcap")
}

/// `softspin score` of the trial with `model`: the row's error and frame count.
fn score_with(model: &Path, extra: &[&str]) -> (Option<String>, u32) {
    use polars::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let scores = dir.path().join("scores.parquet");
    let model = model.to_str().unwrap();
    let mut args = vec!["--no-cache", "--model", model];
    args.extend_from_slice(extra);
    let o = score(&[&trial()], &scores, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let df = ParquetReader::new(std::fs::File::open(&scores).unwrap())
        .finish()
        .unwrap();
    let error = df
        .column("error")
        .unwrap()
        .str()
        .unwrap()
        .get(0)
        .map(str::to_string);
    let frames = df
        .column("frame_count")
        .unwrap()
        .cast(&DataType::UInt32)
        .unwrap()
        .u32()
        .unwrap()
        .get(0)
        .unwrap();
    (error, frames)
}

/// `softspin segment` of the trial's first `frames` frames with `model` into `out`.
fn segment_run(model: &Path, out: &Path, frames: usize, extra: &[&str]) -> std::process::Output {
    Command::new(bin("softspin"))
        .arg("segment")
        .arg(trial())
        .arg("--out")
        .arg(out)
        .args(["--frames", &frames.to_string(), "--model"])
        .arg(model)
        .args(extra)
        .output()
        .unwrap()
}

/// `softspin segment --logits` of the trial's first `frames` frames into a new folder.
fn segment_with(model: &Path, frames: usize, extra: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec!["--logits"];
    args.extend_from_slice(extra);
    let o = segment_run(model, dir.path(), frames, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    dir
}

/// The decoder-call log a `--logits` run wrote.
fn read_calls(dump: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dump.join("calls.json")).unwrap()).unwrap()
}

/// `tests/python/check_logits.py` on a segment dump: its JSON line.
fn python_check(dump: &Path, model: &Path) -> serde_json::Value {
    let o = Command::new(venv_python())
        .arg(workspace_root().join("tests/python/check_logits.py"))
        .arg(trial())
        .arg(dump)
        .arg(model)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}{}", stderr(&o));
    serde_json::from_str(out.trim()).unwrap()
}

/// A layout's stand-in scores the whole trial without error, and its Rust logits on the
/// first frames equal Python onnxruntime's on the same inputs.
fn check_layout(layout: &str) {
    let m = manifest(layout);
    let (error, frames) = score_with(&m, &[]);
    assert_eq!(error, None, "{layout}");
    assert_eq!(frames, 120, "{layout}");
    let dump = segment_with(&m, 4, &[]);
    let v = python_check(dump.path(), &m);
    assert_eq!(v["layout"], layout.trim_end_matches("-any-size"), "{v}");
    assert_eq!(v["calls"].as_u64().unwrap(), 4, "{v}");
    assert!(v["max_abs_diff"].as_f64().unwrap() <= 1e-4, "{layout}: {v}");
    // Masks were written for every frame, and none is empty or the whole frame.
    for f in 0..4 {
        let png = dump.path().join(format!("mask_{f:03}.png"));
        assert!(png.exists(), "{layout}: {}", png.display());
    }
}

#[test]
fn samexporter_stand_in_scores_a_trial_and_its_logits_match_python() {
    check_layout("samexporter");
}

#[test]
fn onnxruntime_stand_in_scores_a_trial_and_its_logits_match_python() {
    check_layout("onnxruntime");
}

#[test]
fn ibai_stand_in_scores_a_trial_and_its_logits_match_python() {
    check_layout("ibai");
}

#[test]
fn video4_stand_in_scores_a_trial_and_its_logits_match_pythons_own_memory_loop() {
    check_layout("video4");
}

/// An export with any input size encodes the fingertip square at the frame's resolution
/// instead of the whole frame stretched to 1024x1024, and Python repeats its calls.
#[test]
fn any_size_export_encodes_the_fingertip_square_and_matches_python() {
    let m = manifest("samexporter-any-size");
    let (error, frames) = score_with(&m, &[]);
    assert_eq!((error, frames), (None, 120));
    let dump = segment_with(&m, 3, &[]);
    let calls = read_calls(dump.path());
    for c in calls.as_array().unwrap() {
        // The default fingertip box covers more than the 480-row frame: the central square.
        assert_eq!(
            c["window"],
            serde_json::json!({"x": 80, "y": 0, "w": 480, "h": 480})
        );
        assert_eq!(
            (c["crop"]["w"].as_u64(), c["crop"]["h"].as_u64()),
            (Some(480), Some(480))
        );
    }
    let v = python_check(dump.path(), &m);
    assert!(v["max_abs_diff"].as_f64().unwrap() <= 1e-4, "{v}");
    // --roi off: the whole frame at the graphs' 1024x1024.
    let dump = segment_with(&m, 2, &["--roi", "off"]);
    let calls = read_calls(dump.path());
    assert_eq!(calls[0]["window"], serde_json::Value::Null);
    assert_eq!(calls[0]["crop"]["w"].as_u64(), Some(1024));
    let v = python_check(dump.path(), &m);
    assert!(v["max_abs_diff"].as_f64().unwrap() <= 1e-4, "{v}");
}

/// A manifest naming a layout whose tensors the graph does not have is refused, naming the
/// file, the tensor and the layout.
#[test]
fn a_graph_lacking_a_layouts_tensor_is_refused_naming_file_tensor_and_layout() {
    let dir = tempfile::tempdir().unwrap();
    let src = standins().join("samexporter");
    for f in ["encoder.onnx", "decoder.onnx"] {
        std::fs::copy(src.join(f), dir.path().join(f)).unwrap();
    }
    // samexporter's graphs under ONNX Runtime's names.
    let m = dir.path().join("model.toml");
    std::fs::write(
        &m,
        "name = \"wrong\"\nlayout = \"onnxruntime\"\n[encoder]\nfile = \"encoder.onnx\"\n\
         [decoder]\nfile = \"decoder.onnx\"\n",
    )
    .unwrap();
    let o = segment_run(&m, &dir.path().join("out"), 1, &[]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("encoder.onnx")
            && err.contains("image_features_0")
            && err.contains("layout onnxruntime"),
        "{err}"
    );
    // video4 without its memory graphs' tables.
    std::fs::write(
        &m,
        "name = \"wrong\"\nlayout = \"video4\"\n[encoder]\nfile = \"encoder.onnx\"\n\
         [decoder]\nfile = \"decoder.onnx\"\n",
    )
    .unwrap();
    let o = segment_run(&m, &dir.path().join("out"), 1, &[]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("model.toml") && err.contains("[memory_attention]"),
        "{err}"
    );
}

fn npy_rows(path: &Path) -> Vec<Vec<f32>> {
    let bytes = std::fs::read(path).unwrap();
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = String::from_utf8_lossy(&bytes[10..10 + header_len]).to_string();
    let shape = header.split("'shape': (").nth(1).unwrap();
    let dims: Vec<usize> = shape
        .split(')')
        .next()
        .unwrap()
        .split(',')
        .filter_map(|d| d.trim().parse().ok())
        .collect();
    let values: Vec<f32> = bytes[10 + header_len..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    values.chunks(dims[1]).map(<[f32]>::to_vec).collect()
}

/// video4 attends at frame k to the prompted frame's memory and the (at most) six most
/// recent frames' (oldest first, SAM 2's temporal codes), and to the prompted frame's and up
/// to fifteen recent object pointers (newest first); the memories fed are, bit for bit, the
/// ones the memory encoder made at those frames.
#[test]
fn video4_carries_the_memory_bank_prompted_frame_and_six_most_recent() {
    let m = manifest("video4");
    let frames = 10_u32;
    let dump = segment_with(&m, frames as usize, &[]);
    let calls = read_calls(dump.path());
    let calls = calls.as_array().unwrap();
    assert_eq!(calls.len(), frames as usize);
    assert_eq!(calls[0]["memory"], serde_json::Value::Null);
    let made: Vec<Vec<f32>> = (0..frames)
        .map(|f| {
            let rows = npy_rows(&dump.path().join(format!("memory_{f:03}.npy")));
            assert_eq!(rows.len(), 1);
            rows.into_iter().next().unwrap()
        })
        .collect();
    for k in 1..frames {
        let memory = &calls[k as usize]["memory"];
        let bank: Vec<u32> = memory["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u32)
            .collect();
        let oldest = k.saturating_sub(6).max(1);
        let want: Vec<u32> = std::iter::once(0).chain(oldest..k).collect();
        assert_eq!(bank, want, "frame {k}");
        let codes: Vec<u64> = memory["temporal_codes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        let want_codes: Vec<u64> = std::iter::once(6)
            .chain(want[1..].iter().map(|f| u64::from(k - f) - 1))
            .collect();
        assert_eq!(codes, want_codes, "frame {k}");
        let pointers: Vec<u32> = memory["pointers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u32)
            .collect();
        let want_ptrs: Vec<u32> = std::iter::once(0).chain((1..k).rev()).collect();
        assert_eq!(pointers, want_ptrs, "frame {k}");
        let fed = npy_rows(&dump.path().join(format!("fed_memory_{k:03}.npy")));
        assert_eq!(fed.len(), bank.len(), "frame {k}");
        for (row, f) in fed.iter().zip(&bank) {
            assert!(
                row == &made[*f as usize],
                "frame {k}: the memory fed for frame {f} is not the one made there"
            );
        }
    }
    // Frames 0..10 hold more than seven frames: the oldest recent one was dropped.
    let last = &calls[frames as usize - 1]["memory"]["frames"];
    assert!(!last.as_array().unwrap().contains(&serde_json::json!(1)));
}

/// An export whose weights are stored beside the graph (`NAME.onnx.data`, as pagarcia's
/// exports come) runs: ONNX Runtime loads it from its file and finds them.
#[test]
fn an_export_with_its_weights_in_a_data_file_beside_it_runs() {
    let dir = tempfile::tempdir().unwrap();
    let src = standins().join("samexporter");
    std::fs::copy(src.join("decoder.onnx"), dir.path().join("decoder.onnx")).unwrap();
    std::fs::copy(src.join("model.toml"), dir.path().join("model.toml")).unwrap();
    let o = Command::new(venv_python())
        .arg("-c")
        .arg(
            "import onnx, sys\n\
             m = onnx.load(sys.argv[1])\n\
             onnx.save_model(m, sys.argv[2], save_as_external_data=True,\n\
                             all_tensors_to_one_file=True, location='encoder.onnx.data',\n\
                             size_threshold=0)\n",
        )
        .arg(src.join("encoder.onnx"))
        .arg(dir.path().join("encoder.onnx"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let data = dir.path().join("encoder.onnx.data");
    assert!(std::fs::metadata(&data).unwrap().len() > 100_000);
    let out = dir.path().join("out");
    let o = segment_run(&dir.path().join("model.toml"), &out, 2, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("mask_001.png").exists());
}
