//! A camera's first frames are dark while its auto exposure settles (a RealSense's are: Intel's
//! examples drop the first 30). Trials whose first frames are under-exposed score as the same
//! trials recorded in steady light: the markers are looked for, the exposure normalised, in
//! each frame of the prompt window until they are found, and the row names the prompt frame.

use std::collections::BTreeMap;
use std::path::Path;

use crate::common::*;
use crate::damage::read_csv;

/// A spin, a drop and a hold of pen 1, and a spin of the screwdriver.
const PEN1: [(&str, [f64; 6], f64, f64); 3] = [
    ("spin", [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0),
    ("drop", [-20.0, 0.0, -20.0, 0.0, 0.0, 0.0], 0.1, 0.0),
    ("hold", [0.0; 6], 0.25, 0.0),
];

/// Records the plan on the simulated rig with `--warmup-gain` (none: steady light) and scores
/// it; the rows by candidate.
fn record_and_score(
    dir: &Path,
    plan: &Path,
    object: &str,
    gain: Option<&str>,
    extra_score: &[&str],
) -> BTreeMap<String, BTreeMap<String, String>> {
    let name = format!("{object}-{}", gain.unwrap_or("steady"));
    let out = dir.join(&name);
    let mut cmd = TestCommand::new("softspin-record");
    cmd.args(["run", "--object", object, "--seed", "11", "--plan"])
        .arg(plan)
        .arg("--out")
        .arg(&out);
    if let Some(g) = gain {
        cmd.args(["--warmup-gain", g, "--warmup-frames", "5"]);
    }
    cmd.assert_ok();
    let table = dir.join(format!("{name}.csv"));
    let mut args = vec!["--no-cache"];
    args.extend_from_slice(extra_score);
    let o = score(&[&out], &table, &args);
    assert!(
        o.status.code() == Some(0) || o.status.code() == Some(1),
        "{}",
        stderr(&o)
    );
    read_csv(&table)
        .into_iter()
        .map(|r| (r["candidate"].clone(), r))
        .collect()
}

#[test]
fn trials_whose_first_frames_are_under_exposed_score_as_in_steady_light() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(&plan, "pen1", &PEN1);
    let steady = record_and_score(dir.path(), &plan, "pen1", None, &[]);
    for gain in ["0.35", "0.2"] {
        let dark = record_and_score(dir.path(), &plan, "pen1", Some(gain), &[]);
        for (candidate, clean) in &steady {
            let row = &dark[candidate];
            assert_eq!(row["error"], "", "gain {gain}, {candidate}: {row:?}");
            assert_eq!(row["success"], clean["success"], "gain {gain}, {candidate}");
            let reward = |r: &BTreeMap<String, String>| r["reward"].parse::<f64>().unwrap();
            assert!(
                (reward(row) - reward(clean)).abs() <= 0.02,
                "gain {gain}, {candidate}: reward {} against {} in steady light",
                reward(row),
                reward(clean)
            );
            // Brought up to the exposed level, frame 0 shows its markers and prompts.
            assert_eq!(row["prompt_frame"], "0", "gain {gain}, {candidate}");
        }
    }
    // Black at first: no marker can be seen in frame 0, so frame 1 prompts and scoring starts
    // there, one frame fewer.
    let black = record_and_score(dir.path(), &plan, "pen1", Some("0"), &[]);
    for (candidate, clean) in &steady {
        let row = &black[candidate];
        assert_eq!(row["error"], "", "{candidate}: {row:?}");
        assert_eq!(row["prompt_frame"], "1", "{candidate}");
        assert_eq!(row["success"], clean["success"], "{candidate}");
        let frames = |r: &BTreeMap<String, String>| r["frame_count"].parse::<u32>().unwrap();
        assert_eq!(frames(row) + 1, frames(clean), "{candidate}");
    }
}

#[test]
fn a_trial_dark_for_longer_than_the_prompt_window_is_an_error_row_naming_the_window() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(&plan, "pen1", &PEN1[..1]);
    let config = dir.path().join("score.toml");
    std::fs::write(&config, "[markers]\nprompt_window_frames = 1\n").unwrap();
    let config = config.to_string_lossy().into_owned();
    let rows = record_and_score(dir.path(), &plan, "pen1", Some("0"), &["--config", &config]);
    let row = &rows["spin"];
    assert!(
        row["error"].contains("no red or green marker found in the first 1 frames")
            && row["error"].contains("prompt_window_frames"),
        "{row:?}"
    );
    assert_eq!(row["prompt_frame"], "", "{row:?}");
    // A window of 0 frames cannot prompt at all: the config is refused, naming the key.
    let zero = dir.path().join("zero.toml");
    std::fs::write(&zero, "[markers]\nprompt_window_frames = 0\n").unwrap();
    let o = score(
        &[&dir.path().join("pen1-0")],
        &dir.path().join("zero.csv"),
        &["--config", &zero.to_string_lossy()],
    );
    assert!(!o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("prompt_window_frames = 0"),
        "{}",
        stderr(&o)
    );
}
