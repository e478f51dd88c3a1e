//! `softspin calibrate` on simulated rigs whose camera is not where the default fingertip box
//! assumes: the default config mislabels their trials, the calibrated one agrees with the
//! simulator's ground truth; trials without a held object are refused with the reason.

use std::path::{Path, PathBuf};

use softspin_analysis::score::batch::{default_segmenters, score_all};
use softspin_analysis::score::config::ScoreConfig;
use softspin_analysis::truth::sim_truth::read_outcome;

use crate::common::*;

/// The camera 6 cm further away, 3 cm to the side, tilted by 10 degrees, at 848x480.
const MOVED: [&str; 6] = [
    "--camera-shift-mm",
    "30,0,-60",
    "--camera-tilt-deg",
    "10,0,0",
    "--camera-size",
    "848x480",
];

/// Records `candidates` of `object` on the simulated rig with the camera flags `camera`.
fn record_on(
    dir: &Path,
    object: &str,
    candidates: &[(&str, [f64; 6], f64, f64)],
    seed: u64,
    camera: &[&str],
) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    let plan = dir.join(format!("{object}-{}.json", candidates[0].0));
    write_plan(&plan, object, candidates);
    let out = dir.join("trials");
    TestCommand::new("softspin-record")
        .arg("run")
        .args(["--object", object, "--seed", &seed.to_string()])
        .arg("--plan")
        .arg(&plan)
        .arg("--out")
        .arg(&out)
        .args(camera)
        .assert_ok();
    candidates
        .iter()
        .map(|c| out.join(format!("{}.mcap", c.0)))
        .collect()
}

/// The operator's bring-up trials: pen 1 held still until the spin, spun or pushed hard.
fn bring_up(dir: &Path, camera: &[&str]) -> Vec<PathBuf> {
    record_on(
        dir,
        "pen1",
        &[
            ("b0", [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0),
            ("b1", [-19.0, 0.0, 15.0, 0.0, 0.0, 0.0], 0.38, 0.0),
            ("b2", [-20.0, 0.0, 13.0, 0.0, 0.0, 0.0], 0.42, 0.0),
            ("b3", [-20.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.0, 0.0),
            ("b4", [-20.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.1, 0.0),
        ],
        5,
        camera,
    )
}

/// Label agreement with the truth, and the largest r_rot error on trials the object stayed in.
fn against_truth(paths: &[PathBuf], config: &ScoreConfig) -> (usize, f64, Vec<String>) {
    let results = score_all(paths, config, None, &default_segmenters(2), 2, &|_| {}).unwrap();
    let mut agree = 0;
    let mut worst: f64 = 0.0;
    let mut lines = Vec::new();
    for (p, r) in paths.iter().zip(&results) {
        assert!(r.row.error.is_none(), "{}: {:?}", p.display(), r.row.error);
        let truth = read_outcome(p).unwrap().unwrap();
        agree += usize::from(r.row.success == Some(truth.success));
        if !truth.dropped {
            worst = worst.max((r.row.r_rot_turns.unwrap() - truth.total_rotation_turns).abs());
        }
        lines.push(format!(
            "{}: label {:?} truth {}, r_rot {:.3} truth {:.3}",
            p.display(),
            r.row.success,
            truth.success,
            r.row.r_rot_turns.unwrap_or(f64::NAN),
            truth.total_rotation_turns
        ));
    }
    (agree, worst, lines)
}

#[test]
fn calibration_on_a_moved_camera_gives_the_labels_the_default_box_gets_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let bring = bring_up(&dir.path().join("bring-up"), &MOVED);
    // Mixed trials on the same rig: spins of two objects, a drop, a partial spin.
    let t = dir.path().join("mixed");
    let mut trials = record_on(
        &t,
        "pen1",
        &[
            ("s1", [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0),
            ("p1", [-12.0, 0.0, 12.0, 0.0, 0.0, 0.0], 0.25, 0.0),
        ],
        17,
        &MOVED,
    );
    trials.extend(record_on(
        &t,
        "pen2",
        &[
            ("s2", [-17.0, 0.0, 18.0, 0.0, 0.0, 0.0], 0.5, 24.0),
            ("d1", [-20.0, 0.0, 20.0, 0.0, 0.0, 0.0], 0.0, 0.0),
        ],
        17,
        &MOVED,
    ));
    let outcomes: Vec<_> = trials
        .iter()
        .map(|p| read_outcome(p).unwrap().unwrap())
        .collect();
    assert!(outcomes.iter().filter(|o| o.success).count() >= 2);
    assert!(outcomes.iter().any(|o| o.dropped));

    // The default box is in the wrong place for this camera: successes scored as failures.
    let (agree, _, lines) = against_truth(&trials, &ScoreConfig::default());
    assert!(
        agree < trials.len(),
        "the default config got them right:\n{lines:#?}"
    );

    let config = dir.path().join("score.toml");
    let rrd = dir.path().join("calibration.rrd");
    let o = TestCommand::new("softspin")
        .arg("calibrate")
        .args(&bring)
        .arg("--out")
        .arg(&config)
        .arg("--viz")
        .arg(&rrd)
        .assert_ok();
    let printed = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(printed.contains("848x480, held still for"), "{printed}");
    assert!(printed.contains("fingertip_box: min"), "{printed}");
    let calibrated = ScoreConfig::load(&config).unwrap();
    assert_ne!(
        calibrated.fingertip_box,
        ScoreConfig::default().fingertip_box
    );
    // The rest of the config is the default's.
    assert_eq!(calibrated.lambda, ScoreConfig::default().lambda);
    let (agree, worst, lines) = against_truth(&trials, &calibrated);
    assert_eq!(agree, trials.len(), "{lines:#?}");
    assert!(worst <= 0.05, "r_rot off by {worst} turn:\n{lines:#?}");

    // `softspin score --config` takes it.
    let scores = dir.path().join("scores.parquet");
    let o = score(
        &[trials[0].as_path()],
        &scores,
        &["--config", config.to_str().unwrap(), "--no-cache"],
    );
    assert!(o.status.success(), "{}", stderr(&o));

    // The recording shows the box over every bring-up trial's points.
    let py = std::process::Command::new(venv_python())
        .args([
            "-c",
            "import sys, json; from rerun.experimental import RrdReader; \
             r = RrdReader(sys.argv[1]); \
             print(json.dumps(sorted({c.entity_path for c in r.stream().to_chunks()})))",
        ])
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    let entities: Vec<String> = serde_json::from_slice(&py.stdout).unwrap();
    for e in [
        "/world/camera/fingertip_box",
        "/world/camera/default_fingertip_box",
        "/world/camera/trials/b0/inside",
    ] {
        assert!(entities.iter().any(|x| x == e), "{e} not in {entities:?}");
    }
    // Every bring-up trial the calibration used has its points there, inside the box or out
    // of it; one it left out says why, and most were used.
    let mut used = 0;
    for trial in ["b0", "b1", "b2", "b3", "b4"] {
        let under = format!("/world/camera/trials/{trial}/");
        if printed.contains(&format!("{trial}.mcap: left out: ")) {
            assert!(!entities.iter().any(|x| x.starts_with(&under)), "{trial}");
        } else {
            used += 1;
            assert!(
                entities.iter().any(|x| x.starts_with(&under)),
                "{trial} not in {entities:?}\n{printed}"
            );
        }
    }
    assert!(used >= 4, "{printed}");
}

#[test]
fn calibrate_refuses_trials_that_never_show_a_held_object() {
    let dir = tempfile::tempdir().unwrap();
    // The camera turned 45 degrees away from the fingertips: the object is never in view.
    let away = bring_up(&dir.path().join("away"), &["--camera-tilt-deg", "45,0,0"]);
    let out = dir.path().join("score.toml");
    let o = TestCommand::new("softspin")
        .arg("calibrate")
        .args(&away[..2])
        .arg("--out")
        .arg(&out)
        .assert_fails();
    let e = stderr(&o);
    assert!(e.contains("no trial shows a held object"), "{e}");
    assert!(e.contains("b0.mcap: no red and green marker"), "{e}");
    assert!(e.contains("no object in view"), "{e}");
    assert!(!out.exists());
}
