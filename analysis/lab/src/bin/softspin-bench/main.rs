//! Benchmarks of the analysis side, run on demand, each printing its figures: [`USAGE`] lists
//! them and their arguments (`softspin-bench --help` prints it).

mod calibrate;
mod export;
mod live;
mod sam2;
mod score;

use std::process::Command;

use softspin_analysis::optimize::cmaes::{Cmaes, CmaesConfig};

const DIM: usize = 8;

/// A test function with its name, start point and initial step size.
type Problem = (&'static str, fn(&[f64]) -> f64, f64, f64);
const TARGET: f64 = 1e-8;

fn sphere(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum()
}

fn rosenbrock(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
        .sum()
}

fn ellipsoid(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    x.iter()
        .enumerate()
        .map(|(i, v)| 1e6f64.powf(i as f64 / (n - 1.0)) * v * v)
        .sum()
}

/// Evaluations until f <= TARGET (None if the run stopped first).
fn run(f: fn(&[f64]) -> f64, x0: f64, sigma0: f64, seed: u64) -> anyhow::Result<Option<u64>> {
    let mut config = CmaesConfig::new(vec![x0; DIM], sigma0);
    config.seed = seed;
    let mut es = Cmaes::new(config)?;
    while es.should_stop().is_none() {
        let cands = es.ask()?;
        let mut told = Vec::with_capacity(cands.len());
        for (k, c) in cands.iter().enumerate() {
            let v = f(&c.x);
            if v <= TARGET {
                return Ok(Some(es.evaluations() + k as u64 + 1));
            }
            told.push((c.id.clone(), v));
        }
        es.tell(&told)?;
    }
    Ok(None)
}

fn median(mut v: Vec<u64>) -> f64 {
    v.sort_unstable();
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2] as f64
    } else {
        (v[n / 2 - 1] + v[n / 2]) as f64 / 2.0
    }
}

/// `softspin-bench --help`: the benchmarks and their arguments.
const USAGE: &str = "softspin-bench BENCHMARK [ARGS]: benchmarks of the analysis side, run on demand; each prints its figures.\n\n\
`cmaes [SEEDS]`: this CMA-ES and pycma side by side on the 8-D sphere (x0 = 1,\n\
sigma0 = 0.5), Rosenbrock (x0 = 0, sigma0 = 0.5) and ellipsoid (condition 1e6, x0 = 1,\n\
sigma0 = 0.5) to f <= 1e-8, median evaluations over SEEDS runs (default 25). pycma runs in\n\
the project's venv (`.venv/bin/python tests/python/pycma_bench.py`).\n\
`score [TRIALS]`: frames per second of `softspin score`'s pipeline with segmentation and\n\
from the mask cache, over TRIALS simulated trials (default 8) with 2 jobs, and the peak\n\
resident memory.\n\
`segment [TRIALS] [off]`: milliseconds per frame (encoder, decoder, preprocessing and upsampling\n\
measured apart over propagated frames; one segmenter on 2 cores) of\n\
the shipped ONNX model and its mean IoU against the ground truth on TRIALS held-out\n\
simulated trials (default 10, rig seed 7_100_000: never used in training), over all frames,\n\
fast-spin frames and occluded frames; with the region of interest (the default) or, with\n\
`off`, whole frames.\n\
`accuracy [TRIALS]`: the whole pipeline with the shipped model against the ground truth on\n\
TRIALS simulated trials (default 100) of all five objects with varied actions: theta_z\n\
error median and 95th percentile over held frames, r_rot error per trial, success labels;\n\
`--warmup-gain G` renders every trial's first 5 frames under-exposed (gain G rising to 1).\n\
`sam2 [TRIALS] [DIR]`: a full-size SAM 2 export (stand-in graphs) in `softspin score` with\n\
and without the region of interest, against the plain Python pipeline (`sam2.rs`).\n\
`calibrate [TRIALS]`: for each moved simulated camera (6 cm further, 3 cm to the side, 10\n\
degrees of tilt, 848x480, all of them at once; and the default), `softspin calibrate` on 5\n\
bring-up trials, then TRIALS mixed trials (default 40) scored with the default config and\n\
with the calibrated one: label agreement with the truth and the r_rot error on the trials\n\
the object stayed in; and the scoring's time per pixel at 848x480 against 640x480\n\
(`calibrate.rs`).\n\
`viz`: seconds `softspin viz` takes to write one 120-frame simulated trial's `.rrd`\n\
(reading, masks, logging, encoding and the atomic write; goal <= 2 s) with the masks from\n\
the segment cache and segmenting with the shipped model, scoring alone, and the file size.\n\
`live [GENERATIONS] [POPSIZE]`: peak memory and time of a campaign with `--live` against\n\
one without (`live.rs`).\n\
`export [TRIALS] [JOBS]`: `softspin export lerobot`'s frames per second and MB per trial,\n\
with and without depth (`export.rs`).\n";

/// Argument `k` of the command line (0 is the binary) as a number, `default` when absent; an
/// argument that is not one names itself and the benchmark.
pub(crate) fn number_arg<T>(k: usize, name: &str, default: T) -> anyhow::Result<T>
where
    T: std::str::FromStr,
    T::Err: std::error::Error + Send + Sync + 'static,
{
    number(std::env::args().nth(k).as_deref(), name, default)
}

/// `text` as a number, `default` when absent (see [`number_arg`]).
pub(crate) fn number<T>(text: Option<&str>, name: &str, default: T) -> anyhow::Result<T>
where
    T: std::str::FromStr,
    T::Err: std::error::Error + Send + Sync + 'static,
{
    let bench = std::env::args().nth(1).unwrap_or_default();
    match text {
        None => Ok(default),
        Some(t) => t.parse().map_err(|e| {
            anyhow::anyhow!(
                "softspin-bench {bench}: {name} must be a number, got {t:?} ({e}); see softspin-bench --help"
            )
        }),
    }
}

fn main() -> anyhow::Result<()> {
    if std::env::args().skip(1).any(|a| a == "--help" || a == "-h") {
        print!("{USAGE}");
        return Ok(());
    }
    let what = std::env::args().nth(1).unwrap_or_else(|| "cmaes".into());
    if what == "score" {
        return score::score_bench();
    }
    if what == "score-memory" {
        return score::memory_bench();
    }
    if what == "segment" {
        return segment_bench();
    }
    if what == "sam2" {
        return sam2::sam2_bench();
    }
    if what == "accuracy" {
        return accuracy_bench();
    }
    if what == "viz" {
        return viz_bench();
    }
    if what == "live" {
        return live::live_bench();
    }
    if what == "calibrate" {
        return calibrate::calibrate_bench();
    }
    if what == "export" {
        return export::export_bench();
    }
    if what != "cmaes" {
        anyhow::bail!("unknown benchmark {what:?}; `softspin-bench --help` lists them");
    }
    let seeds: u64 = number_arg(2, "SEEDS", 25)?;
    let problems: [Problem; 3] = [
        ("sphere", sphere, 1.0, 0.5),
        ("rosenbrock", rosenbrock, 0.0, 0.5),
        ("ellipsoid", ellipsoid, 1.0, 0.5),
    ];
    let py = Command::new(".venv/bin/python")
        .args(["tests/python/pycma_bench.py", &seeds.to_string()])
        .output();
    let pycma: serde_json::Value = match py {
        Ok(o) if o.status.success() => serde_json::from_slice(&o.stdout)?,
        Ok(o) => anyhow::bail!("pycma side failed: {}", String::from_utf8_lossy(&o.stderr)),
        Err(e) => anyhow::bail!("cannot run .venv/bin/python (run scripts/setup.sh): {e}"),
    };
    println!("cmaes: 8-D, f <= 1e-8, {seeds} seeds, default population; median evaluations");
    println!(
        "cmaes: {:<11} {:>8} {:>8} {:>7}  failed runs (ours/pycma)",
        "problem", "ours", "pycma", "ratio"
    );
    for (name, f, x0, s0) in problems {
        let mut ours = Vec::new();
        let mut failed = 0;
        for seed in 1..=seeds {
            match run(f, x0, s0, seed)? {
                Some(e) => ours.push(e),
                None => failed += 1,
            }
        }
        let ours_med = median(ours);
        let theirs = pycma[name]["median_evals"].as_f64().unwrap_or(f64::NAN);
        let their_failed = pycma[name]["failed"].as_u64().unwrap_or(0);
        println!(
            "cmaes: {name:<11} {ours_med:>8.0} {theirs:>8.0} {:>7.3}  {failed}/{their_failed}",
            ours_med / theirs
        );
    }
    Ok(())
}

/// Peak resident memory of this process, megabytes (Linux `VmHWM`).
pub(crate) fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| score::vm_hwm_kb(&s))
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Seconds to write a 120-frame trial's `.rrd` with `softspin viz`'s code: segmenting, and
/// with the masks from the segment cache (a trial `softspin score` or a campaign scored).
fn viz_bench() -> anyhow::Result<()> {
    use softspin_analysis::score::config::ScoreConfig;
    use softspin_analysis::viz;
    let dir = std::env::temp_dir().join(format!("softspin-viz-bench-{}", std::process::id()));
    let result = (|| -> anyhow::Result<()> {
        let trial = score::bench_trials(&dir, 1)?.remove(0);
        let config = ScoreConfig::default();
        let cache = dir.join("cache");
        // Load the model and ONNX Runtime first: their start-up is not the visualisation's.
        let segmenters = softspin_analysis::score::batch::default_segmenters(1);
        segmenters.check().map_err(anyhow::Error::msg)?;
        let t = std::time::Instant::now();
        let scored = softspin_analysis::score::batch::score_trial(
            &trial,
            &config,
            Some(&cache),
            &segmenters,
        );
        let score_secs = t.elapsed().as_secs_f64();
        if let Some(e) = &scored.row.error {
            anyhow::bail!("the benchmark trial did not score: {e}");
        }
        let out = dir.join("t000.rrd");
        let run = |cache: viz::Cache| -> anyhow::Result<(f64, usize, bool)> {
            let t = std::time::Instant::now();
            let o = viz::run(&viz::Request {
                input: trial.clone(),
                target: Some(viz::Target::File(out.clone())),
                force: false,
                config: config.clone(),
                segmenters: softspin_analysis::score::batch::default_segmenters(1),
                cache,
            })?;
            let secs = t.elapsed().as_secs_f64();
            let view = o.trial.as_ref();
            Ok((
                secs,
                view.map_or(0, |t| t.frames),
                view.is_some_and(|t| t.masks_from_cache),
            ))
        };
        let (fresh, frames, _) = run(viz::Cache::Off)?;
        let (cached, _, from_cache) = run(viz::Cache::Dir(cache.clone()))?;
        let mb = std::fs::metadata(&out).map_or(0.0, |m| m.len() as f64 / 1e6);
        println!(
            "viz: {frames}-frame trial to .rrd: {cached:.2} s with the masks from the segment cache{} (goal <= 2 s), {fresh:.2} s segmenting with the shipped model (scoring alone {score_secs:.2} s); file {mb:.0} MB",
            if from_cache { "" } else { " (cache MISSED)" }
        );
        println!("viz: peak resident memory {:.0} MB", peak_rss_mb());
        Ok(())
    })();
    if std::env::var_os("SOFTSPIN_BENCH_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}

/// `--camera ideal|d435` and any `--camera-param NAME=VALUE` taken out of `args`: the
/// simulated camera they describe (the simulated rig's default, the D435, without them), and
/// the other arguments.
fn camera_flag(args: Vec<String>) -> anyhow::Result<(Vec<String>, softspin_sim::view::SimCamera)> {
    let (mut rest, mut name, mut params) = (Vec::new(), None, Vec::new());
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--camera" => {
                name = Some(
                    it.next()
                        .ok_or_else(|| anyhow::anyhow!("--camera needs ideal or d435"))?,
                )
            }
            "--camera-param" => {
                let p = it
                    .next()
                    .ok_or_else(|| anyhow::anyhow!("--camera-param needs NAME=VALUE"))?;
                let (k, v) = p
                    .split_once('=')
                    .ok_or_else(|| anyhow::anyhow!("--camera-param {p}: expected NAME=VALUE"))?;
                params.push((
                    k.to_string(),
                    number(Some(v), "--camera-param's VALUE", 0.0)?,
                ));
            }
            _ => rest.push(a),
        }
    }
    let model = softspin_sim::d435::CameraModel::from_flags(
        Some(
            name.as_deref()
                .unwrap_or(softspin_sim::d435::DEFAULT_SIM_CAMERA),
        ),
        &params,
    )?;
    Ok((
        rest,
        softspin_sim::view::SimCamera {
            model,
            ..Default::default()
        },
    ))
}

/// Records `n` trials of varied actions over the five objects (rig seed `seed`), including
/// known spins, seen by `camera`, into `dir`; returns their paths.
fn record_varied_on(
    dir: &std::path::Path,
    n: usize,
    seed: u64,
    warmup: Option<softspin_sim::exposure::ExposureWarmup>,
    camera: softspin_sim::view::SimCamera,
) -> anyhow::Result<Vec<std::path::PathBuf>> {
    use softspin_schemas::action::{Action, SearchSpace};
    use softspin_schemas::plan::trial_path;
    use softspin_schemas::plan::{Candidate, Plan};
    use softspin_schemas::rng::SplitMix64;
    use softspin_sim::record::{SimRecording, record_plan_sim_with};
    let objects = ["pen1", "pen2", "pen3", "brush", "screwdriver"];
    // Spins found by the simulator's search (recorder/sim/SIMULATION.md), per object.
    let spins: [([f64; 6], f64, f64); 5] = [
        ([-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0),
        ([-17.0, 0.0, 18.0, 0.0, 0.0, 0.0], 0.5, 24.0),
        ([-17.0, 0.0, 18.0, 0.0, 0.0, 0.0], 0.5, -8.0),
        ([-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.5, 28.0),
        ([-14.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.1, 16.0),
    ];
    let mut rng = SplitMix64::new(seed);
    let mut between = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
    let mut paths = Vec::new();
    for (o, object) in objects.iter().enumerate() {
        let count = n / objects.len() + usize::from(o < n % objects.len());
        let candidates = (0..count)
            .map(|i| {
                let mut a = Action::INITIAL;
                let (s, d, g) = spins[o];
                match i % 3 {
                    // A known spin, jittered.
                    0 => {
                        a.servo_deltas_deg = s;
                        a.servo_deltas_deg[0] += between(-2.0, 2.0);
                        a.servo_deltas_deg[2] = (s[2] + between(-2.0, 2.0)).min(20.0);
                        a.catch_delay_secs = (d + between(-0.05, 0.05)).clamp(0.0, 0.5);
                        a.grasp_offset_mm = g + between(-4.0, 4.0);
                    }
                    // Pushes hard enough to drop or partly spin.
                    1 => {
                        a.servo_deltas_deg = [
                            between(-20.0, -10.0),
                            between(-5.0, 5.0),
                            between(10.0, 20.0),
                            between(-5.0, 5.0),
                            between(-5.0, 5.0),
                            between(-5.0, 5.0),
                        ];
                        a.catch_delay_secs = between(0.0, 0.5);
                        a.grasp_offset_mm = between(-30.0, 30.0);
                    }
                    // Anywhere in the bounds.
                    _ => {
                        for v in &mut a.servo_deltas_deg {
                            *v = between(-20.0, 20.0);
                        }
                        a.catch_delay_secs = between(0.0, 0.5);
                        a.grasp_offset_mm = between(-40.0, 40.0);
                    }
                }
                Candidate {
                    id: format!("{object}-{i:03}"),
                    action: a,
                }
            })
            .collect();
        let plan = Plan {
            campaign: "accuracy".into(),
            generation: 0,
            object: (*object).into(),
            space: SearchSpace::Full,
            candidates,
        };
        let out = dir.join(object);
        let settings = SimRecording {
            seed,
            warmup,
            camera,
            ..SimRecording::default()
        };
        record_plan_sim_with(&plan, &out, &settings, |_, _| {})?;
        paths.extend(plan.candidates.iter().map(|c| trial_path(&out, &c.id)));
    }
    Ok(paths)
}

/// Milliseconds per frame and held-out IoU of the shipped segmenter.
fn segment_bench() -> anyhow::Result<()> {
    use softspin_analysis::score::batch::{SegmenterSpec, Segmenters};
    use softspin_analysis::truth::segmentation_accuracy::{measure_trial, report};
    let (args, camera) = camera_flag(std::env::args().skip(2).collect())?;
    let n: usize = number(args.first().map(String::as_str), "TRIALS", 10)?;
    // `segment TRIALS off`: whole frames (no region of interest), for comparison.
    let roi = match args.get(1).map(String::as_str) {
        Some("off") => softspin_analysis::segment::sam::RoiMode::Off,
        _ => Default::default(),
    };
    println!("segment: camera {}", camera.model.name());
    let dir = std::env::temp_dir().join(format!("softspin-segment-bench-{}", std::process::id()));
    let result = (|| -> anyhow::Result<()> {
        let paths = record_varied_on(&dir, n, 7_100_000, None, camera)?;
        let segmenters = Segmenters::new(
            SegmenterSpec::Shipped,
            softspin_analysis::segment::sam::RuntimeOptions {
                threads: 2,
                roi,
                ..Default::default()
            },
        );
        segmenters.check().map_err(anyhow::Error::msg)?;
        let (mut frames, mut secs, mut count, mut failed) = (Vec::new(), 0.0, 0usize, 0usize);
        for p in &paths {
            match measure_trial(p, &segmenters) {
                Ok((f, s)) => {
                    count += 120;
                    secs += s;
                    frames.extend(f);
                }
                Err(e) => {
                    failed += 1;
                    eprintln!("segment: {e}");
                }
            }
        }
        let r = report(&frames);
        println!(
            "segment: shipped model, {n} held-out trials (rig seed 7100000), 2 ORT threads; {failed} not segmented"
        );
        println!(
            "segment: {:.2} ms per frame over all {count} frames (first frames included: markers, prompt, session start)",
            secs * 1e3 / count as f64
        );
        for (name, s) in [
            ("all", r.all),
            ("fast-spin", r.fast_spin),
            ("occluded", r.occluded),
        ] {
            println!(
                "segment: mean IoU {name:>9} frames {:.3} over {}",
                s.mean_iou, s.frames
            );
        }
        let t = steady_state_times(&paths, roi)?;
        let per = |secs: f64| secs * 1e3 / t.frames.max(1) as f64;
        println!(
            "segment: steady state over {} propagated frames, ms per frame: encoder {:.2}, decoder {:.2}, encoder + decoder {:.2}; preprocess {:.2}, upsample {:.2}; all four {:.2}",
            t.frames,
            per(t.encoder_secs),
            per(t.decoder_secs),
            per(t.encoder_secs + t.decoder_secs),
            per(t.preprocess_secs),
            per(t.upsample_secs),
            per(t.encoder_secs + t.decoder_secs + t.preprocess_secs + t.upsample_secs)
        );
        println!(
            "segment: region of interest: {:.1}% of the propagated frames' pixels encoded, {} of {} frames encoded whole (the object reached a crop's edge, or was lost)",
            100.0 * t.encoded_px as f64 / (t.frames.max(1) * 320 * 240) as f64,
            t.whole_frames,
            t.frames
        );
        Ok(())
    })();
    if std::env::var_os("SOFTSPIN_BENCH_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}

/// Per-stage times of the shipped segmenter over every frame but each trial's first (the
/// first also finds the markers and starts the sessions), one segmenter on 2 ORT threads.
fn steady_state_times(
    paths: &[std::path::PathBuf],
    roi: softspin_analysis::segment::sam::RoiMode,
) -> anyhow::Result<softspin_analysis::segment::sam::StageTimes> {
    use softspin_analysis::score::markers::find_prompts;
    use softspin_analysis::segment::Segmenter;
    use softspin_analysis::segment::sam::{RuntimeOptions, SamModel, StageTimes};
    use softspin_trial::Trial;
    let model = SamModel::shipped(&RuntimeOptions {
        threads: 2,
        roi,
        ..Default::default()
    })?;
    let mut total = StageTimes::default();
    for p in paths {
        let trial = Trial::open(p)?;
        let k = trial.calibration;
        let mut seg = softspin_analysis::segment::rolling_shutter::RollingShutter::for_trial(
            model.segmenter(
                &k,
                &softspin_analysis::score::config::FingertipBox::default(),
            )?,
            &trial,
        );
        let mut prompted = false;
        trial.for_each_frame(&mut |frame| -> anyhow::Result<()> {
            if prompted {
                seg.propagate(&frame)?;
            } else {
                let prompts = find_prompts(&frame, k.width, k.height)?;
                seg.prompt(&frame, &prompts)?;
                let _first = seg.inner_mut().take_stage_times();
                prompted = true;
            }
            Ok(())
        })?;
        total += seg.inner_mut().take_stage_times();
    }
    Ok(total)
}

/// The whole pipeline against the ground truth on many trials.
fn accuracy_bench() -> anyhow::Result<()> {
    use softspin_analysis::score::batch::{default_segmenters, score_all};
    use softspin_analysis::score::config::ScoreConfig;
    use softspin_analysis::truth::scoring_accuracy::{compare, summarise};
    let (args, camera) = camera_flag(std::env::args().skip(2).collect())?;
    println!("accuracy: camera {}", camera.model.name());
    // `--warmup-gain G`: every trial's first 5 frames under-exposed, from gain G up to 1.
    let mut warmup = None;
    let mut rest = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == "--warmup-gain" {
            let g: f64 = it
                .next()
                .ok_or_else(|| anyhow::anyhow!("--warmup-gain needs a gain from 0 to 1"))
                .and_then(|g| number(Some(g), "--warmup-gain", 1.0))?;
            anyhow::ensure!(
                (0.0..=1.0).contains(&g),
                "--warmup-gain {g}: not from 0 to 1"
            );
            warmup = Some(softspin_sim::exposure::ExposureWarmup {
                first_gain: g,
                frames: 5,
            });
        } else {
            rest.push(a.clone());
        }
    }
    let n: usize = number(rest.first().map(String::as_str), "TRIALS", 100)?;
    if let Some(w) = warmup {
        println!(
            "accuracy: first {} frames of every trial under-exposed, gain {} rising to 1",
            w.frames, w.first_gain
        );
    }
    let dir = std::env::temp_dir().join(format!("softspin-accuracy-bench-{}", std::process::id()));
    let result = (|| -> anyhow::Result<()> {
        let mut acc = Vec::new();
        let mut failed = 0;
        // In batches of 20 so the disk holds at most 20 trials at a time.
        let config = ScoreConfig::default();
        let segmenters = default_segmenters(2);
        segmenters.check().map_err(anyhow::Error::msg)?;
        let batches = n.div_ceil(20);
        for b in 0..batches {
            let m = (n - 20 * b).min(20);
            let bdir = dir.join(format!("b{b:02}"));
            let paths = record_varied_on(&bdir, m, 7_200_000 + b as u64, warmup, camera)?;
            let results = score_all(&paths, &config, None, &segmenters, 2, &|_| {})?;
            for (p, r) in paths.iter().zip(&results) {
                match compare(p, r, &config) {
                    Ok(a) => {
                        if a.r_rot_error_turns > 0.05 {
                            eprintln!(
                                "accuracy: {}: r_rot {:.3} vs truth {:.3} ({:?})",
                                p.display(),
                                a.r_rot_turns,
                                a.true_r_rot_turns,
                                a.outcome
                            );
                        }
                        acc.push(a)
                    }
                    Err(e) => {
                        failed += 1;
                        eprintln!("accuracy: {e}");
                    }
                }
            }
            if std::env::var_os("SOFTSPIN_BENCH_KEEP").is_none() {
                let _ = std::fs::remove_dir_all(&bdir);
            }
        }
        let s = summarise(&acc);
        println!(
            "accuracy: {} trials ({} successes, {} drops, {} partial spins by the truth), {failed} failed to score",
            s.trials, s.outcomes.0, s.outcomes.1, s.outcomes.2
        );
        println!(
            "accuracy: theta_z error over held frames: median {:.2} deg, 95th percentile {:.2} deg",
            s.theta_median_deg, s.theta_p95_deg
        );
        println!(
            "accuracy: r_rot error: max {:.4} turn, {} trial(s) over 0.05",
            s.r_rot_max_error_turns, s.r_rot_over_005
        );
        println!(
            "accuracy: success label agrees with the truth on {:.1}% of trials",
            100.0 * s.label_agreement
        );
        Ok(())
    })();
    if std::env::var_os("SOFTSPIN_BENCH_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}
