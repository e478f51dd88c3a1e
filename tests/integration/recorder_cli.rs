//! The recorder binary: plans in, one MCAP file per trial out, crash safety, bad input,
//! determinism and interoperability with the Python `mcap` package.

use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::*;

/// The hand-crafted initial action's servo deltas.
const INITIAL: [f64; 6] = [-12.0, 0.0, 12.0, 0.0, 0.0, 0.0];

#[test]
fn recorder_depends_on_no_heavy_crate() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "tree",
            "-p",
            "softspin-recorder",
            "-e",
            "normal,build",
            "--prefix",
            "none",
        ])
        .current_dir(workspace_root())
        .output()
        .unwrap();
    assert!(out.status.success(), "cargo tree failed: {}", stderr(&out));
    let tree = String::from_utf8_lossy(&out.stdout);
    assert!(
        tree.contains("mcap"),
        "cargo tree output looks wrong:\n{tree}"
    );
    for line in tree.lines() {
        let name = line.split_whitespace().next().unwrap_or("");
        for banned in [
            "polars",
            "opencv",
            "rerun",
            "re_",
            "ort",
            "ort-sys",
            "onnxruntime",
            "tract",
        ] {
            let hit = if banned.ends_with('_') {
                name.starts_with(banned)
            } else {
                name == banned || name.starts_with(&format!("{banned}-"))
            };
            assert!(
                !hit,
                "softspin-recorder pulls {name}: the recorder must stay thin"
            );
        }
    }
}

#[test]
fn python_mcap_reads_every_topic_of_a_recorded_trial() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(
        &plan,
        "pen2",
        &[("c00", [-20.0, 1.5, 14.0, -2.0, 0.5, 0.0], 0.3, 12.5)],
    );
    let out_dir = dir.path().join("trials");
    let o = run(
        "softspin-record",
        &[
            "run",
            "--rig",
            "sim",
            "--object",
            "pen2",
            "--plan",
            plan.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--seed",
            "3",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let trial = out_dir.join("c00.mcap");
    let py = Command::new(venv_python())
        .arg(workspace_root().join("tests/python/read_trial.py"))
        .arg(&trial)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "Python could not read the trial: {}",
        stderr(&py)
    );
    let summary: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(summary["counts"]["/camera/color/image_raw"], 120);
    assert_eq!(summary["counts"]["/camera/depth/image_raw"], 120);
    assert_eq!(summary["frame_count"], 120);
    assert_eq!(summary["object"], "pen2");
    assert_eq!(summary["candidate_id"], "c00");
    assert_eq!(
        summary["action"]["servo_deltas_deg"],
        serde_json::json!([-20.0, 1.5, 14.0, -2.0, 0.5, 0.0])
    );
    assert_eq!(summary["action"]["catch_delay_secs"], 0.3);
    assert_eq!(summary["action"]["grasp_offset_mm"], 12.5);
    assert_eq!(
        summary["metadata_records"],
        serde_json::json!(["softspin.trial"])
    );
}

#[test]
fn sigkill_mid_trial_keeps_finished_trials_and_rerun_completes_the_plan() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let (s, d, g) = GOOD_PEN1;
    write_plan(
        &plan,
        "pen1",
        &[("a", s, d, g), ("b", INITIAL, 0.15, 0.0), ("c", s, d, 2.0)],
    );
    let out_dir = dir.path().join("trials");
    let args = [
        "run",
        "--rig",
        "sim",
        "--object",
        "pen1",
        "--plan",
        plan.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--seed",
        "9",
    ];
    let mut child = Command::new(bin("softspin-record"))
        .args(args)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let partial = out_dir.join("b.mcap.partial");
    let started = Instant::now();
    // Kill once trial b has flushed some of its frames.
    loop {
        let size = std::fs::metadata(&partial).map(|m| m.len()).unwrap_or(0);
        if size > 8_000_000 {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "trial b never got going"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "recorder exited before the kill"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    let finished = out_dir.join("a.mcap");
    let before = std::fs::read(&finished).unwrap();
    let msgs = messages(&finished);
    assert_eq!(
        msgs.iter()
            .filter(|m| m.0 == "/camera/color/image_raw")
            .count(),
        120
    );
    assert!(
        !out_dir.join("b.mcap").exists(),
        "an unfinished trial must not look finished"
    );

    // The partial file's flushed chunks still read, up to where the crash cut it.
    let mut file = softspin_trial::TrialFile::open(&partial).unwrap();
    assert!(!file.has_summary(), "a cut trial has no summary");
    let mut frames = 0;
    file.for_each_message(Some(&["/camera/color/image_raw"]), &mut |_| {
        frames += 1;
        Ok::<(), softspin_trial::ReadError>(())
    })
    .unwrap();
    assert!(
        frames >= 5,
        "only {frames} frames readable from the partial trial"
    );

    let o = run("softspin-record", &args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("skipped"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&finished).unwrap(),
        before,
        "a finished trial was rewritten"
    );
    for name in ["b.mcap", "c.mcap"] {
        let msgs = messages(&out_dir.join(name));
        assert_eq!(
            msgs.iter()
                .filter(|m| m.0 == "/camera/depth/image_raw")
                .count(),
            120
        );
    }
    assert!(!partial.exists(), "the stale partial file was left behind");
}

#[test]
fn malformed_plan_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("broken.json");
    std::fs::write(&plan, "{\"campaign\": \"x\", \"candidates\": [").unwrap();
    let o = run(
        "softspin-record",
        &[
            "run",
            "--object",
            "pen1",
            "--plan",
            plan.to_str().unwrap(),
            "--out",
            dir.path().join("t").to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("broken.json") && e.contains("not a valid plan"),
        "{e}"
    );
    assert!(
        !dir.path().join("t").exists(),
        "nothing should be written for a bad plan"
    );
}

#[test]
fn action_outside_bounds_is_refused_naming_the_parameter() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(
        &plan,
        "pen1",
        &[("ok", INITIAL, 0.1, 0.0), ("bad", INITIAL, 0.1, 55.0)],
    );
    let o = run(
        "softspin-record",
        &[
            "run",
            "--object",
            "pen1",
            "--plan",
            plan.to_str().unwrap(),
            "--out",
            dir.path().join("t").to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("candidate bad") && e.contains("grasp_offset_mm = 55"),
        "{e}"
    );
    assert!(e.contains("[-40, 40]"), "{e}");
}

#[test]
fn plan_for_another_object_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(&plan, "pen3", &[("c", INITIAL, 0.1, 0.0)]);
    let o = run(
        "softspin-record",
        &[
            "run",
            "--object",
            "pen1",
            "--plan",
            plan.to_str().unwrap(),
            "--out",
            dir.path().join("t").to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("\"pen3\""), "{}", stderr(&o));
}

#[test]
fn unwritable_output_folder_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(&plan, "pen1", &[("c", INITIAL, 0.1, 0.0)]);
    let blocker = dir.path().join("a-file");
    std::fs::write(&blocker, "not a folder").unwrap();
    let out = blocker.join("trials");
    let o = run(
        "softspin-record",
        &[
            "run",
            "--object",
            "pen1",
            "--plan",
            plan.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("output folder") && e.contains("a-file/trials"),
        "{e}"
    );
}

#[test]
fn full_disk_mid_trial_fails_cleanly_and_keeps_earlier_trials() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(
        &plan,
        "pen1",
        &[("first", INITIAL, 0.1, 0.0), ("second", INITIAL, 0.2, 0.0)],
    );
    let out = dir.path().join("trials");
    let out_s = out.to_str().unwrap();
    let plan_s = plan.to_str().unwrap();
    // Record the first trial normally, then make the file-size limit fail the second one
    // the way a full disk does (the write returns an error; SIGXFSZ is ignored).
    write_plan(
        &dir.path().join("one.json"),
        "pen1",
        &[("first", INITIAL, 0.1, 0.0)],
    );
    let o = run(
        "softspin-record",
        &[
            "run",
            "--object",
            "pen1",
            "--plan",
            dir.path().join("one.json").to_str().unwrap(),
            "--out",
            out_s,
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let first = std::fs::read(out.join("first.mcap")).unwrap();
    let script = format!(
        "trap '' XFSZ; ulimit -f 20000; exec '{}' run --object pen1 --plan '{plan_s}' --out '{out_s}'",
        bin("softspin-record").display()
    );
    let o = Command::new("bash").args(["-c", &script]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("second.mcap.partial"), "{e}");
    assert_eq!(std::fs::read(out.join("first.mcap")).unwrap(), first);
    assert!(!out.join("second.mcap").exists());
    assert!(
        !out.join("second.mcap.partial").exists(),
        "damaged partial file left behind"
    );
}

#[test]
fn same_seed_same_plan_gives_byte_identical_payloads() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let (s, d, g) = GOOD_PEN1;
    write_plan(&plan, "pen1", &[("x", s, d, g)]);
    let mut runs = Vec::new();
    for (name, seed) in [("one", 5), ("two", 5), ("other", 6)] {
        let out = dir.path().join(name);
        record("pen1", &plan, &out, seed);
        runs.push(messages(&out.join("x.mcap")));
    }
    assert!(runs[0].len() > 1000);
    assert!(runs[0] == runs[1], "same seed, different payloads");
    assert!(
        runs[0] != runs[2],
        "a different seed should change the noise"
    );
}

#[test]
fn a_rig_file_that_is_not_there_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let (s, d, g) = GOOD_PEN1;
    write_plan(&plan, "pen1", &[("x", s, d, g)]);
    let rig = dir.path().join("missing-rig.toml");
    let o = TestCommand::new("softspin-record")
        .args(["run", "--object", "pen1", "--plan"])
        .arg(&plan)
        .arg("--out")
        .arg(dir.path().join("out"))
        .arg("--rig")
        .arg(&rig)
        .assert_fails();
    assert!(stderr(&o).contains("missing-rig.toml"), "{}", stderr(&o));
    assert!(!dir.path().join("out").exists(), "nothing may be written");
}

/// `--camera d435` records a D435's frames: the metadata and `softspin inspect` name the
/// model, the Python `mcap` package reads the trial (depth's own time in the truth), and
/// `softspin score` scores it; the ideal camera's trial is named too, and a parameter out of
/// range or unknown is refused naming it, before anything is written.
#[test]
fn a_d435_trial_names_its_camera_model_reads_in_python_and_scores() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(
        &plan,
        "pen1",
        &[("spin", [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0], 0.4, 0.0)],
    );
    for camera in ["d435", "ideal"] {
        let out = dir.path().join(camera);
        TestCommand::new("softspin-record")
            .args([
                "run", "--rig", "sim", "--object", "pen1", "--camera", camera,
            ])
            .arg("--plan")
            .arg(&plan)
            .arg("--out")
            .arg(&out)
            .assert_ok();
        let trial = out.join("spin.mcap");
        let inspect = TestCommand::new("softspin")
            .arg("inspect")
            .arg(&trial)
            .assert_ok();
        let text = String::from_utf8_lossy(&inspect.stdout);
        assert!(text.contains(&format!("camera model {camera}")), "{text}");
        // The readout scoring turns a spinning object's mask back to mid-exposure with.
        assert_eq!(
            text.contains("rolling shutter read out in 11 ms"),
            camera == "d435",
            "{text}"
        );
        let py = Command::new(venv_python())
            .arg(workspace_root().join("tests/python/read_trial.py"))
            .arg(&trial)
            .output()
            .unwrap();
        assert!(py.status.success(), "{}", stderr(&py));
        let summary: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
        assert_eq!(summary["frame_count"], 120);
        assert_eq!(summary["camera_model"], camera);
        let readout_ms = if camera == "d435" { 11.0 } else { 0.0 };
        assert_eq!(summary["color_readout_ms"], readout_ms, "{summary}");
        let lag_ns = if camera == "d435" { 8_000_000 } else { 0 };
        assert_eq!(summary["depth_after_color_ns"], lag_ns, "{summary}");
        let scores = dir.path().join(format!("{camera}.parquet"));
        let o = score(&[&out], &scores, &["--no-cache"]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    for (param, named) in [
        ("color_exposure_ms=50", "color_exposure_ms"),
        ("shutter=1", "no such parameter"),
    ] {
        let out = dir.path().join("refused");
        let o = run(
            "softspin-record",
            &[
                "run",
                "--rig",
                "sim",
                "--object",
                "pen1",
                "--camera",
                "d435",
                "--camera-param",
                param,
                "--plan",
                plan.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
        );
        assert!(!o.status.success());
        assert!(stderr(&o).contains(named), "{}", stderr(&o));
        assert!(!out.join("spin.mcap").exists());
    }
}
