//! `score [TRIALS] [DIR]`: `softspin score --no-cache --jobs 2` (the binary, as users run it)
//! on TRIALS simulated trials (default 8), side by side with the plain Python pipeline
//! (`tests/python/score_pipeline.py`: the whole frame resized to the model's input, the same
//! graphs, ONNX Runtime with the same 2 threads), the ratio, the Python pipeline's scores
//! against softspin's, then the mask cache, and where the time of one frame goes (one job,
//! one ONNX Runtime thread, stage by stage).
//! `score-memory [TRIALS] [DIR]`: peak resident memory of `softspin score --no-cache --jobs
//! 2` over TRIALS trials (default 200: links to 8 recorded trials, so the disk holds 8).
//! DIR keeps the recorded trials for the next run (else a temporary folder, removed).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::Context;

use softspin_analysis::score::config::ScoreConfig;

/// Frames per trial of the benchmark's plan (4 s at 30 fps).
const FRAMES_PER_TRIAL: usize = 120;

/// The benchmark's folder: DIR when given (kept), else a temporary one (removed).
pub(crate) struct BenchDir {
    pub(crate) path: PathBuf,
    keep: bool,
}

impl BenchDir {
    pub(crate) fn from_args(name: &str) -> BenchDir {
        match std::env::args().nth(3) {
            Some(d) => BenchDir {
                path: d.into(),
                keep: true,
            },
            None => BenchDir {
                path: std::env::temp_dir().join(format!("{name}-{}", std::process::id())),
                keep: std::env::var_os("SOFTSPIN_BENCH_KEEP").is_some(),
            },
        }
    }
}

impl Drop for BenchDir {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// `n` trials of pen 1 spinning (the simulator's known spin; rig seed 1) under `dir/trials`,
/// recorded unless already there.
pub(crate) fn bench_trials(dir: &Path, n: usize) -> anyhow::Result<Vec<PathBuf>> {
    use softspin_schemas::plan::{Candidate, Plan, trial_path};
    use softspin_sim::record_plan_sim;
    let mut action = softspin_schemas::action::Action::INITIAL;
    action.servo_deltas_deg = [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0];
    action.catch_delay_secs = 0.4;
    let plan = Plan {
        campaign: "bench".into(),
        generation: 0,
        object: "pen1".into(),
        space: softspin_schemas::action::SearchSpace::Full,
        candidates: (0..n)
            .map(|i| Candidate {
                id: format!("t{i:03}"),
                action,
            })
            .collect(),
    };
    let out = dir.join("trials");
    // Finished trials are skipped: a kept folder is reused.
    record_plan_sim(&plan, &out, 1, |_, _| {})?;
    Ok(plan
        .candidates
        .iter()
        .map(|c| trial_path(&out, &c.id))
        .collect())
}

/// The `softspin` binary beside this one.
fn softspin_binary() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let bin = exe.with_file_name("softspin");
    anyhow::ensure!(
        bin.exists(),
        "{} not found: build it (cargo build --release --workspace --bins)",
        bin.display()
    );
    Ok(bin)
}

/// What a run of the `softspin score` binary took.
pub(crate) struct CliRun {
    pub(crate) secs: f64,
    /// Highest `VmHWM` of the child, read every 20 ms, megabytes.
    peak_mb: f64,
}

fn run_softspin_score(paths: &[PathBuf], out: &Path) -> anyhow::Result<CliRun> {
    run_softspin_score_with(paths, out, &[])
}

pub(crate) fn run_softspin_score_with(
    paths: &[PathBuf],
    out: &Path,
    extra: &[&str],
) -> anyhow::Result<CliRun> {
    let started = Instant::now();
    let mut child = Command::new(softspin_binary()?)
        .args(["score", "--no-cache", "--jobs", "2", "--out"])
        .arg(out)
        .args(extra)
        .args(paths)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()?;
    let status_file = format!("/proc/{}/status", child.id());
    let mut peak_mb: f64 = 0.0;
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        if let Some(kb) = std::fs::read_to_string(&status_file)
            .ok()
            .and_then(|s| vm_hwm_kb(&s))
        {
            peak_mb = peak_mb.max(kb / 1024.0);
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let secs = started.elapsed().as_secs_f64();
    if !status.success() {
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut err);
        }
        anyhow::bail!("softspin score failed ({status}): {err}");
    }
    Ok(CliRun { secs, peak_mb })
}

/// `VmHWM` (peak resident memory) of a `/proc/PID/status` text, kilobytes.
pub(crate) fn vm_hwm_kb(status: &str) -> Option<f64> {
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
}

/// The Python pipeline's figures and scores.
pub(crate) struct PythonRun {
    pub(crate) frames_per_s: f64,
    r_rot_turns: Vec<(String, f64)>,
}

fn run_python(paths: &[PathBuf]) -> anyhow::Result<PythonRun> {
    run_python_with(Path::new("models/segmenter/softspin-seg.toml"), paths)
}

/// The Python pipeline with the model of `manifest`, 2 ONNX Runtime threads.
pub(crate) fn run_python_with(manifest: &Path, paths: &[PathBuf]) -> anyhow::Result<PythonRun> {
    let o = Command::new(".venv/bin/python")
        .arg("tests/python/score_pipeline.py")
        .arg(manifest)
        .arg("2")
        .args(paths)
        .output()
        .context("cannot run .venv/bin/python (run scripts/setup.sh from the repository root)")?;
    anyhow::ensure!(
        o.status.success(),
        "the Python pipeline failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout)?;
    let r_rot_turns = v["trials"]
        .as_object()
        .map(|t| {
            t.iter()
                .map(|(k, s)| (k.clone(), s["r_rot"].as_f64().unwrap_or(f64::NAN)))
                .collect()
        })
        .unwrap_or_default();
    Ok(PythonRun {
        frames_per_s: v["frames_per_s"].as_f64().unwrap_or(f64::NAN),
        r_rot_turns,
    })
}

/// Seconds per stage summed over frames, one job and one ONNX Runtime thread.
#[derive(Debug, Default)]
struct Stages {
    frames: usize,
    read_secs: f64,
    /// Of which opening (reading the file into memory, the summary).
    open_secs: f64,
    /// Making each trial's encoder and decoder sessions.
    sessions_secs: f64,
    trials: usize,
    markers_secs: f64,
    segment: softspin_analysis::segment::sam::StageTimes,
    geometry_secs: f64,
}

fn stage_breakdown(paths: &[PathBuf], config: &ScoreConfig) -> anyhow::Result<Stages> {
    use softspin_analysis::score::markers::find_prompts;
    use softspin_analysis::score::pipeline::Accumulator;
    use softspin_analysis::score::segmented::SegmentedFrame;
    use softspin_analysis::segment::Segmenter;
    use softspin_analysis::segment::sam::{RuntimeOptions, SamModel};
    use softspin_trial::{ReadError, Trial};
    let model = SamModel::shipped(&RuntimeOptions {
        threads: 1,
        ..Default::default()
    })?;
    let mut s = Stages::default();
    for p in paths {
        // Reading alone: open (the file, the summary), every chunk decompressed and checked,
        // every image decoded.
        let t = Instant::now();
        let trial = Trial::open(p)?;
        s.open_secs += t.elapsed().as_secs_f64();
        trial.for_each_frame(&mut |_| Ok::<(), ReadError>(()))?;
        s.read_secs += t.elapsed().as_secs_f64();
        let k = trial.calibration;
        let t = Instant::now();
        let mut seg = softspin_analysis::segment::rolling_shutter::RollingShutter::for_trial(
            model.segmenter(
                &k,
                &softspin_analysis::score::config::FingertipBox::default(),
            )?,
            &trial,
        );
        s.sessions_secs += t.elapsed().as_secs_f64();
        s.trials += 1;
        let mut acc = Accumulator::new(k, config);
        let mut first = true;
        trial.for_each_frame(&mut |frame| -> anyhow::Result<()> {
            let mask = if first {
                first = false;
                let t = Instant::now();
                let prompts = find_prompts(&frame, k.width, k.height)?;
                s.markers_secs += t.elapsed().as_secs_f64();
                seg.prompt(&frame, &prompts)?
            } else {
                seg.propagate(&frame)?
            };
            let t = Instant::now();
            acc.push(&SegmentedFrame::new(&frame, &mask));
            s.geometry_secs += t.elapsed().as_secs_f64();
            s.frames += 1;
            Ok(())
        })?;
        s.segment += seg.inner_mut().take_stage_times();
    }
    Ok(s)
}

/// `softspin-bench score [TRIALS] [DIR]`.
pub(crate) fn score_bench() -> anyhow::Result<()> {
    use softspin_analysis::score::batch::{default_segmenters, score_all};
    let n = crate::number_arg(2, "TRIALS", 8)?;
    let dir = BenchDir::from_args("softspin-score-bench");
    let paths = bench_trials(&dir.path, n)?;
    let frames = (n * FRAMES_PER_TRIAL) as f64;
    let config = ScoreConfig::default();
    println!(
        "score: {n} simulated trials x {FRAMES_PER_TRIAL} frames (pen 1 spinning, 640x480 RGB-D raw), on {} cores",
        std::thread::available_parallelism().map_or(1, usize::from)
    );

    // softspin and Python side by side, alternating (softspin, Python, softspin, Python,
    // softspin) so a slow spell of a shared machine falls on both; medians compared.
    let table = dir.path.join("bench-scores.parquet");
    let cpu_before = cpu_times();
    let mut ours_secs = Vec::new();
    let mut python_fps = Vec::new();
    let mut python_last = None;
    for round in 0..3 {
        ours_secs.push(run_softspin_score(&paths, &table)?.secs);
        if round < 2 {
            match run_python(&paths) {
                Ok(py) => {
                    python_fps.push(py.frames_per_s);
                    python_last = Some(py);
                }
                Err(e) => {
                    println!("score: Python pipeline not run: {e:#}");
                    break;
                }
            }
        }
    }
    let ours = frames / median(&ours_secs);
    if let (Some(a), Some(b)) = (cpu_before, cpu_times()) {
        let total = (b.0 - a.0).max(1) as f64;
        println!(
            "score: CPU time stolen by the hypervisor during these runs: {:.1}% (a shared virtual machine: figures vary from run to run)",
            100.0 * (b.1 - a.1) as f64 / total
        );
    }
    println!(
        "score: softspin score --no-cache --jobs 2: {ours:.0} frames/s (median of {} runs: {} s; process start and model load included; 10x real time is 300)",
        ours_secs.len(),
        ours_secs
            .iter()
            .map(|s| format!("{s:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    if let Some(py) = python_last {
        let theirs = median(&python_fps);
        println!(
            "score: Python pipeline (mcap + OpenCV + onnxruntime, 2 threads, whole frame resized): {theirs:.0} frames/s (median of {} runs: {}); softspin is {:.2}x",
            python_fps.len(),
            python_fps
                .iter()
                .map(|f| format!("{f:.0}"))
                .collect::<Vec<_>>()
                .join(", "),
            ours / theirs
        );
        let ours_r = read_r_rot(&table)?;
        let worst = py
            .r_rot_turns
            .iter()
            .filter_map(|(file, r)| {
                let stem = file.trim_end_matches(".mcap");
                ours_r
                    .iter()
                    .find(|(id, _)| id.ends_with(stem))
                    .map(|(_, o)| (o - r).abs())
            })
            .fold(0.0_f64, f64::max);
        println!(
            "score: the Python pipeline's r_rot against softspin's: largest difference {worst:.4} turn over {} trials",
            py.r_rot_turns.len()
        );
    }

    // Whole frames (no region of interest), the same binary and trials.
    let whole = run_softspin_score_with(
        &paths,
        &dir.path.join("bench-whole.parquet"),
        &["--roi", "off"],
    )?;
    println!(
        "score: softspin score --no-cache --jobs 2 --roi off (whole frames): {:.0} frames/s ({:.2} s); the region of interest is {:.2}x",
        frames / whole.secs,
        whole.secs,
        whole.secs / median(&ours_secs)
    );

    // The library with the mask cache (what re-scoring with other settings costs).
    let cache = dir.path.join("cache");
    let _ = std::fs::remove_dir_all(&cache);
    let segmenters = default_segmenters(2);
    segmenters.check().map_err(anyhow::Error::msg)?;
    let t = Instant::now();
    let a = score_all(&paths, &config, Some(&cache), &segmenters, 2, &|_| {})?;
    let with_model = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let b = score_all(&paths, &config, Some(&cache), &segmenters, 2, &|_| {})?;
    let cached = t.elapsed().as_secs_f64();
    let failed = a.iter().chain(&b).filter(|r| r.row.error.is_some()).count();
    println!(
        "score: in-process, 2 jobs: segmenting and filling the cache {:.0} frames/s; from the mask cache {:.0} frames/s; {failed} failed",
        frames / with_model,
        frames / cached
    );

    let s = stage_breakdown(&paths, &config)?;
    let per = |secs: f64| secs * 1e3 / s.frames.max(1) as f64;
    let seg = &s.segment;
    let total = s.read_secs
        + s.markers_secs
        + seg.preprocess_secs
        + seg.encoder_secs
        + seg.decoder_secs
        + seg.upsample_secs
        + s.geometry_secs;
    println!(
        "score: one frame on one core (1 job, 1 ONNX Runtime thread), ms: read {:.2} (opening {:.2}; decompress, check, decode), markers {:.2} (first frames, spread), preprocess {:.2}, encoder {:.2}, decoder {:.2}, upsample {:.2}, mask to cloud + PCA {:.2}; total {:.2} ({:.0} frames/s on 2 cores if nothing else)",
        per(s.read_secs),
        per(s.open_secs),
        per(s.markers_secs),
        per(seg.preprocess_secs),
        per(seg.encoder_secs),
        per(seg.decoder_secs),
        per(seg.upsample_secs),
        per(s.geometry_secs),
        per(total),
        2.0 * s.frames as f64 / total
    );
    println!(
        "score: fixed cost per trial: {:.1} ms making its two ONNX Runtime sessions",
        s.sessions_secs * 1e3 / s.trials.max(1) as f64
    );
    Ok(())
}

/// All CPU time and the time stolen by the hypervisor, in clock ticks (`/proc/stat`).
fn cpu_times() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let fields: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .filter_map(|v| v.parse().ok())
        .collect();
    Some((fields.iter().take(8).sum(), *fields.get(7)?))
}

/// The median (the mean of the middle two for an even count).
pub(crate) fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// `(trial_id, r_rot_turns)` of a per-trial table.
fn read_r_rot(path: &Path) -> anyhow::Result<Vec<(String, f64)>> {
    use polars::prelude::*;
    let df = ParquetReader::new(std::fs::File::open(path)?).finish()?;
    let ids = df.column("trial_id")?.str()?.clone();
    let r = df.column("r_rot_turns")?.f64()?.clone();
    Ok(ids
        .iter()
        .zip(r.iter())
        .filter_map(|(i, r)| Some((i?.to_string(), r?)))
        .collect())
}

/// `softspin-bench score-memory [TRIALS] [DIR]`.
pub(crate) fn memory_bench() -> anyhow::Result<()> {
    let n = crate::number_arg(2, "TRIALS", 200)?;
    let dir = BenchDir::from_args("softspin-score-memory-bench");
    let recorded = bench_trials(&dir.path, 8.min(n))?;
    let links = dir.path.join(format!("links-{n}"));
    let _ = std::fs::remove_dir_all(&links);
    std::fs::create_dir_all(&links)?;
    for i in 0..n {
        let target = std::fs::canonicalize(&recorded[i % recorded.len()])?;
        std::os::unix::fs::symlink(&target, links.join(format!("l{i:04}.mcap")))?;
    }
    let run = run_softspin_score(
        std::slice::from_ref(&links),
        &dir.path.join("memory-scores.parquet"),
    )?;
    println!(
        "score-memory: softspin score --no-cache --jobs 2 over {n} trials ({} frames): peak resident memory {:.0} MB (VmHWM, read every 20 ms), {:.1} s",
        n * FRAMES_PER_TRIAL,
        run.peak_mb,
        run.secs
    );
    Ok(())
}
