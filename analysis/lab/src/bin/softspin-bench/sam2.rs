//! `sam2 [TRIALS] [DIR]`: a full-size SAM 2 export in `softspin score` with and without the
//! region of interest, side by side with the plain Python pipeline on the same graphs and
//! trials (default 2 trials of pen 1 spinning). The graphs are the samexporter-layout
//! stand-ins of `models/sam2-standins/make_standins.py` (SAM 2's 1024x1024 input and tensor
//! shapes, simple weights), exported with any input size: `--roi fingertip` encodes the square
//! around the fingertip box at the frame's resolution (480x480), `--roi off` the whole frame
//! stretched to 1024x1024 as SAM 2's predictors do, and the Python pipeline
//! (`tests/python/score_pipeline.py`: mcap, OpenCV, onnxruntime with 2 threads, numpy) the
//! same whole frame. Also the fixed-size export (samexporter's own: 1024x1024 only), where the
//! square is resized to 1024x1024 (more pixels on the pen, the same work).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context;

use crate::score::{BenchDir, bench_trials, median, run_python_with, run_softspin_score_with};

/// Frames per trial of the benchmark's plan.
const FRAMES_PER_TRIAL: usize = 120;

/// The stand-ins under `dir` (made by the script unless there).
fn standins(dir: &Path) -> anyhow::Result<PathBuf> {
    let out = dir.join("sam2-standins");
    let wanted = ["samexporter", "samexporter-any-size"];
    if wanted
        .iter()
        .all(|l| out.join(l).join("model.toml").exists())
    {
        return Ok(out);
    }
    let o = Command::new(".venv/bin/python")
        .arg("models/sam2-standins/make_standins.py")
        .arg(&out)
        .args(["--layouts", &wanted.join(",")])
        .output()
        .context("cannot run .venv/bin/python (run scripts/setup.sh from the repository root)")?;
    anyhow::ensure!(
        o.status.success(),
        "make_standins.py failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    Ok(out)
}

/// Runs the benchmark.
pub(crate) fn sam2_bench() -> anyhow::Result<()> {
    let n = crate::number_arg(2, "TRIALS", 2)?;
    let dir = BenchDir::from_args("softspin-sam2-bench");
    let paths = bench_trials(&dir.path, n)?;
    let models = standins(&dir.path)?;
    let any_size = models.join("samexporter-any-size/model.toml");
    let fixed = models.join("samexporter/model.toml");
    let frames = (n * FRAMES_PER_TRIAL) as f64;
    println!(
        "sam2: {n} simulated trials x {FRAMES_PER_TRIAL} frames (640x480), samexporter-layout stand-ins at SAM 2's full size, on {} cores",
        std::thread::available_parallelism().map_or(1, usize::from)
    );
    let table = dir.path.join("sam2-scores.parquet");
    let model_args = |m: &Path, roi: &'static str| -> Vec<String> {
        vec![
            "--model".into(),
            m.display().to_string(),
            "--roi".into(),
            roi.into(),
        ]
    };
    let run = |m: &Path, roi: &'static str| -> anyhow::Result<f64> {
        let args = model_args(m, roi);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        Ok(run_softspin_score_with(&paths, &table, &args)?.secs)
    };
    // Alternating so a slow spell of a shared machine falls on all three; medians compared.
    let (mut roi, mut whole, mut python) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..2 {
        roi.push(run(&any_size, "fingertip")?);
        whole.push(run(&any_size, "off")?);
        python.push(frames / run_python_with(&any_size, &paths)?.frames_per_s);
    }
    let ms = |secs: &[f64]| 1000.0 * median(secs) / frames;
    let fps = |secs: &[f64]| frames / median(secs);
    let list = |v: &[f64]| {
        v.iter()
            .map(|s| format!("{s:.1}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "sam2: softspin score --jobs 2 --roi fingertip (480x480 square at the frame's resolution): {:.1} ms/frame, {:.1} frames/s (runs: {} s)",
        ms(&roi),
        fps(&roi),
        list(&roi)
    );
    println!(
        "sam2: softspin score --jobs 2 --roi off (whole frame stretched to 1024x1024): {:.1} ms/frame, {:.1} frames/s (runs: {} s)",
        ms(&whole),
        fps(&whole),
        list(&whole)
    );
    println!(
        "sam2: Python pipeline (mcap + OpenCV + onnxruntime 2 threads + numpy, whole frame resized to 1024x1024): {:.1} ms/frame, {:.1} frames/s (runs: {} s)",
        ms(&python),
        fps(&python),
        list(&python)
    );
    println!(
        "sam2: region of interest {:.2}x faster than the whole frame; softspin score (region of interest) {:.2}x the Python pipeline's frames/s; whole frame against Python {:.2}x",
        median(&whole) / median(&roi),
        median(&python) / median(&roi),
        median(&python) / median(&whole)
    );
    let fixed_roi = run(&fixed, "fingertip")?;
    let fixed_whole = run(&fixed, "off")?;
    println!(
        "sam2: the fixed 1024x1024 export (samexporter's own): --roi fingertip {:.1} ms/frame (the square resized to 1024x1024: more pixels on the pen, the same work), --roi off {:.1} ms/frame",
        1000.0 * fixed_roi / frames,
        1000.0 * fixed_whole / frames
    );
    Ok(())
}
