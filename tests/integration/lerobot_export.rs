//! `softspin export lerobot`: a campaign of two generations and a ROS 2 bag written by
//! `rosbags` export as LeRobot v3.0 datasets that `lerobot-doctor --ci` passes and that
//! `tests/python/check_lerobot.py` checks against the trials (read with the `mcap` package):
//! metadata, tasks (with pandas), the episodes table against `scores.parquet`, state and
//! action per frame, statistics, and the colour and depth frames decoded with PyAV where
//! LeRobot looks them up. Bad trials are refused naming the file, no dataset is left half
//! made (a killed export leaves none), and a second run reuses the finished episodes and
//! ends with the same bytes as an uninterrupted export.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use crate::common::*;

/// A campaign of two generations of two candidates, every trial kept.
fn campaign() -> &'static Path {
    static CAMPAIGN: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &CAMPAIGN
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let out = dir.path().join("camp");
            TestCommand::new("softspin")
                .args(["campaign", "--object", "pen1", "--generations", "2"])
                // The ideal camera: its frames hold the PSNR floor the checks ask of the
                // video; a D435's noise costs about 1 dB (docs/lerobot.md).
                .args(["--camera", "ideal"])
                .args(["--popsize", "2", "--keep-trials", "all", "--out"])
                .arg(&out)
                .assert_ok();
            (dir, out)
        })
        .1
}

fn campaign_trials() -> Vec<PathBuf> {
    let mut t: Vec<PathBuf> = (0..2)
        .flat_map(|g| {
            std::fs::read_dir(campaign().join(format!("gen{g:03}/trials")))
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect::<Vec<_>>()
        })
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    t.sort();
    t
}

/// A tool of the project's `.venv`, or a failure saying how to install it.
fn venv_tool(name: &str) -> PathBuf {
    let p = workspace_root().join(".venv/bin").join(name);
    assert!(
        p.exists(),
        "{} not found: run scripts/setup.sh (it installs lerobot-doctor, PyAV and pandas from scripts/requirements.txt, and ffmpeg)",
        p.display()
    );
    p
}

fn export(paths: &[&Path], out: &Path, extra: &[&str]) -> std::process::Output {
    TestCommand::new("softspin")
        .args(["export", "lerobot"])
        .args(paths)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
}

fn doctor_passes(dataset: &Path) {
    let o = Command::new(venv_tool("lerobot-doctor"))
        .arg(dataset)
        .arg("--ci")
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "lerobot-doctor --ci failed on {}: {}\n{report}",
        dataset.display(),
        stderr(&o)
    );
    eprintln!("{}", stderr(&o).trim());
}

/// Runs check_lerobot.py; returns its JSON summary.
fn check(dataset: &Path, trials: &[PathBuf], extra: &[&str]) -> serde_json::Value {
    let o = Command::new(venv_python())
        .arg(workspace_root().join("tests/python/check_lerobot.py"))
        .arg(dataset)
        .arg("--trials")
        .args(trials)
        .args(extra)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "check_lerobot.py failed on {}:\n{out}\n{}",
        dataset.display(),
        stderr(&o)
    );
    eprintln!("{out}");
    serde_json::from_str(out.trim()).unwrap()
}

/// The campaign exported with the default settings, uninterrupted.
fn campaign_export() -> &'static Path {
    static EXPORT: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &EXPORT
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let out = dir.path().join("dataset");
            let o = export(&[campaign()], &out, &[]);
            assert!(o.status.success(), "{}", stderr(&o));
            assert!(
                !dir.path().join("dataset.partial").exists(),
                "the staging folder is removed once the dataset is whole"
            );
            (dir, out)
        })
        .1
}

/// Every file under `dir` by its path relative to it, with its bytes.
fn files(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn a_campaign_of_two_generations_exports_and_passes_lerobot_doctor_and_the_trials_checks() {
    let out = campaign_export();
    assert!(out.join("meta/info.json").is_file());
    doctor_passes(out);
    let trials = campaign_trials();
    assert_eq!(trials.len(), 4);
    let scores: Vec<String> = (0..2)
        .map(|g| {
            campaign()
                .join(format!("gen{g:03}/scores.parquet"))
                .display()
                .to_string()
        })
        .collect();
    let mut extra = vec!["--scores"];
    extra.extend(scores.iter().map(String::as_str));
    let summary = check(out, &trials, &extra);
    assert!(summary["min_psnr_db"].as_f64().unwrap() >= 35.0);
    // A second export to the same folder is refused: nothing is replaced.
    let again = export(&[campaign()], out, &[]);
    assert_eq!(again.status.code(), Some(1));
    assert!(stderr(&again).contains("exists"), "{}", stderr(&again));
}

/// Writes `trial` as a rosbags bag in `out` with `options`; returns the bag's `.mcap`.
fn write_bag(trial: &Path, out: &Path, options: &[&str]) -> PathBuf {
    let py = Command::new(venv_python())
        .arg(workspace_root().join("tests/python/write_rosbag.py"))
        .arg(trial)
        .arg(out)
        .args(options)
        .output()
        .unwrap();
    assert!(py.status.success(), "write_rosbag.py: {}", stderr(&py));
    let summary: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    PathBuf::from(summary["files"][0].as_str().unwrap())
}

#[test]
fn a_rosbags_bag_with_actions_exports_and_the_same_checks_pass() {
    let trial = campaign_trials()[0].clone();
    let dir = tempfile::tempdir().unwrap();
    let bag = write_bag(&trial, &dir.path().join("lab_bag"), &["--joints"]);
    let stem = bag.file_stem().unwrap().to_string_lossy().into_owned();
    let actions = dir.path().join("actions.csv");
    std::fs::write(
        &actions,
        format!(
            "file_stem,object,campaign,generation,candidate,s0_deg,s1_deg,s2_deg,s3_deg,s4_deg,s5_deg,catch_delay_secs,grasp_offset_mm\n\
             {stem},pen1,lab,0,bag-0,-20,0,14,0,0,0,0.4,0\n"
        ),
    )
    .unwrap();
    let scores = dir.path().join("bag_scores.parquet");
    let s = score(
        &[&bag],
        &scores,
        &["--no-cache", "--actions", actions.to_str().unwrap()],
    );
    assert!(s.status.success(), "{}", stderr(&s));
    let out = dir.path().join("bag_dataset");
    let o = export(
        &[&bag],
        &out,
        &[
            "--actions",
            actions.to_str().unwrap(),
            "--scores",
            scores.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    doctor_passes(&out);
    check(
        &out,
        &[trial],
        &[
            "--scores",
            scores.to_str().unwrap(),
            "--stems",
            &stem,
            "--actions",
            actions.to_str().unwrap(),
            "--no-arm",
            "--robot-type",
            "unknown",
        ],
    );
}

#[test]
fn bad_trials_are_refused_naming_the_file_and_a_second_run_reuses_the_finished_episodes() {
    let good = campaign_trials()[1].clone();
    let dir = tempfile::tempdir().unwrap();
    let inputs = dir.path().join("inputs");
    std::fs::create_dir(&inputs).unwrap();
    // A trial cut in half (a recording that never finished).
    let cut = inputs.join("cut.mcap");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    // A bag whose frame 40 is stamped 12 ms late (off the 1/30 s grid).
    let jittery = write_bag(
        &good,
        &inputs.join("jittery"),
        &["--joints", "--jitter-frame", "40", "--jitter-ms", "12"],
    );
    // A bag without the joint topics.
    let no_joints = write_bag(&good, &inputs.join("images_only"), &[]);
    let out = dir.path().join("dataset");
    let args = ["--robot-type", "softspin_sim"];
    let o = export(&[&good, &inputs], &out, &args);
    let text = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(
        text.contains(&format!("{} is damaged", cut.display())),
        "{text}"
    );
    assert!(
        text.contains(&jittery.display().to_string()) && text.contains("frame 40"),
        "{text}"
    );
    assert!(
        text.contains(&format!(
            "{} has no /joint_states messages",
            no_joints.display()
        )),
        "{text}"
    );
    assert!(!out.exists(), "no dataset when trials failed");
    assert!(!dir.path().join("dataset.partial/dataset").exists());
    // The good trial's episode was finished and is reused; --skip-failed makes the dataset
    // of it alone (the run still exits 1: trials failed).
    let o = export(
        &[&good, &inputs],
        &out,
        &["--robot-type", "softspin_sim", "--skip-failed"],
    );
    let text = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(
        text.contains("1 reused from an earlier run") && text.contains("3 trial(s) failed"),
        "{text}"
    );
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["total_episodes"], 1);
    assert!(!dir.path().join("dataset.partial").exists());
}

#[test]
fn no_depth_leaves_the_depth_video_out() {
    let trial = campaign_trials()[2].clone();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("colour_only");
    let o = export(&[&trial], &out, &["--no-depth"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!out.join("videos/observation.images.depth").exists());
    let scores = campaign().join("gen001/scores.parquet");
    check(
        &out,
        &[trial],
        &["--no-depth", "--scores", scores.to_str().unwrap()],
    );
    doctor_passes(&out);
}

#[test]
fn a_killed_export_leaves_no_dataset_and_run_again_ends_as_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("dataset");
    let staging = dir.path().join("dataset.partial");
    let mut child = Command::new(bin("softspin"))
        .args(["export", "lerobot"])
        .arg(campaign())
        .arg("--out")
        .arg(&out)
        .args(["--jobs", "1"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Killed once its first episode is finished.
    let finished = || {
        std::fs::read_dir(staging.join("episodes"))
            .map(|d| d.flatten().any(|e| e.path().join("episode.json").is_file()))
            .unwrap_or(false)
    };
    let start = std::time::Instant::now();
    while !finished() {
        assert!(
            start.elapsed() < std::time::Duration::from_secs(300),
            "no episode finished"
        );
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the export ended ({status}) before it could be killed");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.exists(), "a killed export leaves no dataset");
    let o = export(&[campaign()], &out, &["--jobs", "1"]);
    let text = stderr(&o);
    assert!(o.status.success(), "{text}");
    assert!(!text.contains("(0 reused"), "{text}");
    assert!(!staging.exists());
    // Byte for byte the uninterrupted export (episode files, tables, statistics, info).
    let (resumed, whole) = (files(&out), files(campaign_export()));
    assert_eq!(
        resumed.keys().collect::<Vec<_>>(),
        whole.keys().collect::<Vec<_>>()
    );
    for (path, bytes) in &whole {
        assert!(resumed[path] == *bytes, "{} differs", path.display());
    }
}
