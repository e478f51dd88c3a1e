//! Benchmarks of the analysis crate (run on demand, prints figures).
//! `cmaes [SEEDS]`: this CMA-ES and pycma side by side on the 8-D sphere (x0 = 1,
//! sigma0 = 0.5), Rosenbrock (x0 = 0, sigma0 = 0.5) and ellipsoid (condition 1e6, x0 = 1,
//! sigma0 = 0.5) to f <= 1e-8, median evaluations over SEEDS runs (default 25). pycma runs in
//! the project's venv (`.venv/bin/python tests/python/pycma_bench.py`).
//! `score [TRIALS]`: frames per second of `softspin score`'s pipeline with segmentation and
//! from the mask cache, over TRIALS simulated trials (default 8) with 2 jobs, and the peak
//! resident memory.

use std::process::Command;

use softspin_analysis::cmaes::{Cmaes, CmaesConfig};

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

fn main() -> anyhow::Result<()> {
    let what = std::env::args().nth(1).unwrap_or_else(|| "cmaes".into());
    if what == "score" {
        return score_bench();
    }
    if what != "cmaes" {
        anyhow::bail!("unknown benchmark {what:?}; try `cmaes [SEEDS]` or `score [TRIALS]`");
    }
    let seeds: u64 = std::env::args()
        .nth(2)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(25);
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
fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Scoring throughput with and without the mask cache.
fn score_bench() -> anyhow::Result<()> {
    use softspin_analysis::config::ScoreConfig;
    use softspin_analysis::score::score_all;
    use softspin_recorder::plan::{Candidate, Plan};
    use softspin_recorder::record_plan::record_plan_sim;
    let n: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(8);
    let dir = std::env::temp_dir().join(format!("softspin-score-bench-{}", std::process::id()));
    let mut action = softspin_recorder::action::Action::INITIAL;
    action.servo_deltas_deg = [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0];
    action.catch_delay_secs = 0.4;
    let plan = Plan {
        campaign: "bench".into(),
        generation: 0,
        object: "pen1".into(),
        space: softspin_recorder::action::SearchSpace::Full,
        candidates: (0..n)
            .map(|i| Candidate {
                id: format!("t{i:03}"),
                action,
            })
            .collect(),
    };
    record_plan_sim(&plan, &dir.join("trials"), 1, |_, _| {})?;
    let trials: Vec<_> = (0..n)
        .map(|i| dir.join("trials").join(format!("t{i:03}.mcap")))
        .collect();
    let config = ScoreConfig::default();
    let cache = dir.join("cache");
    let frames = (n * 120) as f64;
    let t = std::time::Instant::now();
    let a = score_all(&trials, &config, Some(&cache), 2, &|_| {})?;
    let with_model = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let b = score_all(&trials, &config, Some(&cache), 2, &|_| {})?;
    let cached = t.elapsed().as_secs_f64();
    let failed = a.iter().chain(&b).filter(|r| r.row.error.is_some()).count();
    println!(
        "score: {n} trials x 120 frames, 2 jobs, region segmenter (no ONNX model yet); {failed} failed"
    );
    println!(
        "score: with segmentation {:.0} frames/s ({with_model:.2} s); from the mask cache {:.0} frames/s ({cached:.2} s)",
        frames / with_model,
        frames / cached
    );
    println!("score: peak resident memory {:.0} MB", peak_rss_mb());
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
