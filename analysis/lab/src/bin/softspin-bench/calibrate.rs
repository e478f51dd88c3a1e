//! `softspin-bench calibrate [TRIALS]`: the scoring's calibration on moved simulated cameras
//! (labels and r_rot against the truth, before and after) and the scoring's speed per pixel
//! at 848x480 against 640x480.

use std::path::{Path, PathBuf};
use std::time::Instant;

use softspin_analysis::score::batch::{TrialResult, default_segmenters, score_all};
use softspin_analysis::score::calibrate::{CalibrationSettings, calibrate};
use softspin_analysis::score::config::ScoreConfig;
use softspin_analysis::truth::sim_truth::read_outcome;
use softspin_schemas::action::{Action, SearchSpace};
use softspin_schemas::plan::{Candidate, Plan, trial_path};
use softspin_sim::record::{SimRecording, record_plan_sim_with};
use softspin_sim::view::{D435_848X480, SimCamera};

/// The bring-up trials an operator records on a new rig: pen 1 grasped at its centre, held
/// still until the spin at 0.5 s, then three spins and two hard pushes.
pub fn bring_up_plan() -> Plan {
    let actions = [
        ([-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4),
        ([-19.0, 0.0, 15.0, 0.0, 0.0, 0.0], 0.38),
        ([-20.0, 0.0, 13.0, 0.0, 0.0, 0.0], 0.42),
        ([-20.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.0),
        ([-20.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.1),
    ];
    Plan {
        campaign: "bring-up".into(),
        generation: 0,
        object: "pen1".into(),
        space: SearchSpace::Full,
        candidates: actions
            .iter()
            .enumerate()
            .map(|(i, (s, d))| Candidate {
                id: format!("bring-up-{i}"),
                action: Action {
                    servo_deltas_deg: *s,
                    catch_delay_secs: *d,
                    grasp_offset_mm: 0.0,
                },
            })
            .collect(),
    }
}

/// Label agreement and the r_rot error on trials the object stayed in, against the truth.
#[derive(Debug, Clone, Copy, Default)]
struct Agreement {
    trials: usize,
    labels_agree: usize,
    held: usize,
    r_rot_max_error_turns: f64,
    r_rot_over_005: usize,
    failed: usize,
}

fn agreement(paths: &[PathBuf], results: &[TrialResult]) -> anyhow::Result<Agreement> {
    let mut a = Agreement::default();
    for (p, r) in paths.iter().zip(results) {
        let Some(truth) = read_outcome(p)? else {
            anyhow::bail!("{}: no /sim/outcome", p.display());
        };
        if r.row.error.is_some() {
            a.failed += 1;
        }
        a.trials += 1;
        if r.row.success == Some(truth.success) {
            a.labels_agree += 1;
        }
        if !truth.dropped {
            a.held += 1;
            let err = (r.row.r_rot_turns.unwrap_or(0.0) - truth.total_rotation_turns).abs();
            a.r_rot_max_error_turns = a.r_rot_max_error_turns.max(err);
            a.r_rot_over_005 += usize::from(err > 0.05);
        }
    }
    Ok(a)
}

fn show(a: &Agreement) -> String {
    format!(
        "labels agree {}/{} ({:.1}%), r_rot max error {:.3} turn on {} held ({} over 0.05){}",
        a.labels_agree,
        a.trials,
        100.0 * a.labels_agree as f64 / a.trials.max(1) as f64,
        a.r_rot_max_error_turns,
        a.held,
        a.r_rot_over_005,
        if a.failed > 0 {
            format!(", {} failed to score", a.failed)
        } else {
            String::new()
        }
    )
}

fn record(dir: &Path, plan: &Plan, seed: u64, camera: SimCamera) -> anyhow::Result<Vec<PathBuf>> {
    let settings = SimRecording {
        seed,
        camera,
        ..SimRecording::default()
    };
    record_plan_sim_with(plan, dir, &settings, |_, _| {})?;
    Ok(plan
        .candidates
        .iter()
        .map(|c| trial_path(dir, &c.id))
        .collect())
}

/// Seconds to score `paths` with one job, and the pixels of their frames.
fn timed_score(paths: &[PathBuf], config: &ScoreConfig) -> anyhow::Result<(f64, f64, usize)> {
    let segmenters = default_segmenters(1);
    segmenters.check().map_err(anyhow::Error::msg)?;
    let start = Instant::now();
    let results = score_all(paths, config, None, &segmenters, 1, &|_| {})?;
    let secs = start.elapsed().as_secs_f64();
    let frames: usize = results.iter().map(|r| r.frames.len()).sum();
    let mut pixels = 0.0;
    for (p, r) in paths.iter().zip(&results) {
        let k = softspin_trial::Trial::open(p)?.calibration;
        pixels += f64::from(k.width) * f64::from(k.height) * r.frames.len() as f64;
    }
    Ok((secs, pixels, frames))
}

/// Runs the benchmark.
pub fn calibrate_bench() -> anyhow::Result<()> {
    let n: usize = crate::number_arg(2, "TRIALS", 40)?;
    let at = |shift_m: [f64; 3], tilt_deg: [f64; 3], intrinsics| SimCamera {
        intrinsics,
        shift_m,
        tilt_deg,
        ..SimCamera::default()
    };
    let k640 = SimCamera::default().intrinsics;
    let settings: [(&str, SimCamera); 6] = [
        ("default camera", SimCamera::default()),
        ("6 cm further", at([0.0, 0.0, -0.06], [0.0; 3], k640)),
        ("3 cm to the side", at([0.03, 0.0, 0.0], [0.0; 3], k640)),
        ("10 degrees of tilt", at([0.0; 3], [10.0, 0.0, 0.0], k640)),
        ("848x480", at([0.0; 3], [0.0; 3], D435_848X480)),
        (
            "all at once: 848x480, 6 cm further, 3 cm to the side, 10 degrees of tilt",
            at([0.03, 0.0, -0.06], [10.0, 0.0, 0.0], D435_848X480),
        ),
    ];
    let dir = std::env::temp_dir().join(format!("softspin-calibrate-bench-{}", std::process::id()));
    let result = (|| -> anyhow::Result<()> {
        let segmenters = default_segmenters(2);
        segmenters.check().map_err(anyhow::Error::msg)?;
        let default = ScoreConfig::default();
        let mut speed_trials: Vec<(&str, Vec<PathBuf>)> = Vec::new();
        for (i, (name, camera)) in settings.iter().enumerate() {
            let sdir = dir.join(format!("setting-{i}"));
            let bring_up = record(&sdir.join("bring-up"), &bring_up_plan(), 31, *camera)?;
            let cal = calibrate(
                &bring_up,
                &default,
                &segmenters,
                &CalibrationSettings::default(),
                2,
            )?;
            let paths = super::record_varied_on(&sdir.join("trials"), n, 7_300_000, None, *camera)?;
            let before = agreement(
                &paths,
                &score_all(&paths, &default, None, &segmenters, 2, &|_| {})?,
            )?;
            let after = agreement(
                &paths,
                &score_all(&paths, &cal.config, None, &segmenters, 2, &|_| {})?,
            )?;
            let b = cal.config.fingertip_box;
            println!("calibrate: {name}:");
            println!(
                "  calibrated box min {:?} max {:?} m, n_points {}",
                b.min_m, b.max_m, cal.config.n_points
            );
            println!("  default config:    {}", show(&before));
            println!("  calibrated config: {}", show(&after));
            if i == 0 || i == 4 {
                speed_trials.push((name, paths));
            } else if std::env::var_os("SOFTSPIN_BENCH_KEEP").is_none() {
                let _ = std::fs::remove_dir_all(&sdir);
            }
        }
        // The same scenes at 640x480 and 848x480, one job each, twice in turn.
        let mut per_pixel = vec![Vec::new(); speed_trials.len()];
        for _ in 0..2 {
            for (j, (_, paths)) in speed_trials.iter().enumerate() {
                let (secs, pixels, frames) = timed_score(paths, &default)?;
                per_pixel[j].push((secs / pixels * 1e9, secs / frames.max(1) as f64 * 1e3));
            }
        }
        for ((name, _), runs) in speed_trials.iter().zip(&per_pixel) {
            let best = runs
                .iter()
                .copied()
                .fold((f64::INFINITY, f64::INFINITY), |a, b| {
                    (a.0.min(b.0), a.1.min(b.1))
                });
            println!(
                "calibrate: speed at {name}: {:.2} ns per pixel, {:.2} ms per frame (best of 2, one job)",
                best.0, best.1
            );
        }
        if let [a, b] = &per_pixel[..] {
            let best = |r: &Vec<(f64, f64)>| r.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
            println!(
                "calibrate: 848x480 takes {:.2} times the time per pixel of 640x480",
                best(b) / best(a)
            );
        }
        Ok(())
    })();
    if std::env::var_os("SOFTSPIN_BENCH_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}
