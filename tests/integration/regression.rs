//! One test per bug fixed, named after the bug, so it stays fixed.

use softspin_recorder::rig::{Arm, Clock, Hand};
use softspin_sim::SimRig;
use softspin_sim::objects;

use crate::common::*;

/// Fixed in 8267f60: the closing fingers divided by `|dir_x|` where they meant `dir_x`, so a pen put
/// in the slot the other way round (pen 3) had its yaw error mirrored: one finger pressed about
/// 0.9 mm and the other barely touched. Both must close with the same 0.5 mm preload.
#[test]
fn flipped_pen_had_its_yaw_error_mirrored_by_the_closing_fingers() {
    // Pen 3 is pen 2 turned end for end in the slot (yaw pi plus the placement's yaw error);
    // the closing fingers once mirrored its yaw error across the axis there, so one pressed
    // nearly 1 mm and the other barely touched.
    for (name, grasp_mm) in [("pen2", 16.0), ("pen3", -16.0), ("pen3", 0.0)] {
        let obj = objects::by_name(name).unwrap();
        for seed in 0..10 {
            let mut rig = SimRig::new(obj.clone(), seed, false);
            rig.grasp(grasp_mm).unwrap();
            let p = rig.physics().unwrap();
            let dir = p.axis_dir();
            let com = p.body.com_m;
            for f in 0..2 {
                let tip = p.hand.tip_m(&p.hand_params, f);
                let s = (tip[0] - com[0]) * dir[0] + (tip[1] - com[1]) * dir[1];
                let on_axis = [com[0] + dir[0] * s, com[1] + dir[1] * s];
                let d = ((tip[0] - on_axis[0]).powi(2) + (tip[1] - on_axis[1]).powi(2)).sqrt();
                let dz = p.axis_z_at(s) - tip[2];
                let r = obj.radius_at(s + p.mass.com_u_m);
                // Horizontal overlap of the tip with the object's side at the tip's height.
                let touch = ((p.hand_params.tip_radius_m + r).powi(2) - dz * dz).sqrt();
                let preload_mm = (touch - d) * 1e3;
                assert!(
                    (preload_mm - 0.5).abs() < 0.02,
                    "{name} at g={grasp_mm}, seed {seed}: m{} presses {preload_mm:.3} mm",
                    f + 1
                );
            }
        }
    }
}

/// Fixed in 54261d2: the fingers' friction held a tilt only when it was exactly 0; a sagged pen
/// (pens 2 and 3 grasped at their centre) chattered and crept down under sliding friction with
/// `signum(0) = 1` at rest. The static lock must hold it at its sagged tilt.
#[test]
fn sagged_pen_crept_down_because_the_tilt_lock_held_only_a_flat_one() {
    for name in ["pen2", "pen3"] {
        let obj = objects::by_name(name).unwrap();
        for seed in 0..4 {
            let mut rig = SimRig::new(obj.clone(), seed, false);
            rig.grasp(0.0).unwrap();
            rig.command(&[0.0; 6]).unwrap();
            rig.sleep_until_ns(600_000_000).unwrap();
            let start = rig.physics().unwrap().body.tilt_rad;
            assert!(
                start.abs().to_degrees() > 0.5,
                "{name} seed {seed}: grasped at the centre it should sag, tilt {start}"
            );
            for k in 61..=400u64 {
                rig.sleep_until_ns(k * 10_000_000).unwrap();
                let b = &rig.physics().unwrap().body;
                let crept_deg = (b.tilt_rad - start).abs().to_degrees();
                assert!(
                    b.supported && crept_deg < 0.1,
                    "{name} seed {seed}: tilt crept {crept_deg} deg by t = {} s",
                    k as f64 / 100.0
                );
            }
        }
    }
}

/// Fixed in 30c3616: the screwdriver's green marker sat inside its end piece and was never
/// visible, and scoring refused every screwdriver trial for want of two markers. One visible
/// marker is enough to prompt the segmenter (`markers::tests::one_marker_is_enough_...`); now
/// the screwdriver shows both, and its trial must still score.
#[test]
fn screwdriver_trial_failed_to_score_with_only_one_marker_visible() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(&plan, "screwdriver", &[("hold", [0.0; 6], 0.25, 0.0)]);
    let trials = dir.path().join("trials");
    record("screwdriver", &plan, &trials, 5);
    let out = dir.path().join("scores.csv");
    let o = score(&[&trials], &out, &["--no-cache"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = std::fs::read_to_string(&out).unwrap();
    let row = table.lines().nth(1).unwrap();
    assert!(row.ends_with(','), "the error column must be empty: {row}");
}

/// Fixed: the marker detector's red was a channel's excess over the mean of the
/// other two, so the screwdriver's yellow handle (red and green both high) was "redder" than
/// the red marker and its round end was taken for it, 187 px off. Red is now the excess over
/// the stronger of the other two.
#[test]
fn screwdriver_yellow_handle_was_taken_for_the_red_marker() {
    let (frame, truth) = crate::sim_render::first_frame("screwdriver");
    let [red, _] = softspin_analysis::score::markers::detect_markers(&frame, 640, 480).unwrap();
    let red = red.expect("the red marker on the shaft is in view");
    let off = ((red.center_px[0] - truth.red_px[0]).powi(2)
        + (red.center_px[1] - truth.red_px[1]).powi(2))
    .sqrt();
    assert!(
        off < 3.0 && red.radius_px < 15.0,
        "red found {off:.0} px from the marker, radius {:.1} px",
        red.radius_px
    );
}

/// Fixed: a chunk whose declared `uncompressed_size` is smaller than its data (one
/// flipped bit) made every reader spin at 100% CPU forever inside the `mcap` crate's streaming
/// zstd decompression: its remaining-size counter wrapped below zero, and with the chunk's
/// compressed bytes used up it kept asking zstd for output from an empty input, counting the
/// file's bytes after the chunk as input it had. Chunks are now decompressed by the trial
/// reader into at most their declared size; the trial must be an error row, quickly.
#[test]
fn chunk_declaring_fewer_uncompressed_bytes_than_it_holds_hung_zstd_decompression() {
    use crate::damage::{chunk_fields, op, record_one, records, run_limited};
    use std::time::Duration;

    let dir = tempfile::tempdir().unwrap();
    let clean = record_one(dir.path());
    let mut bytes = std::fs::read(&clean).unwrap();
    // The first image chunk's uncompressed size with its highest set bit cleared.
    let chunk = records(&bytes)
        .into_iter()
        .filter(|r| r.opcode == op::CHUNK)
        .nth(1)
        .unwrap();
    let (fields, _) = chunk_fields(&bytes, chunk);
    let (_, at, _) = fields
        .into_iter()
        .find(|f| f.0 == "uncompressed size")
        .unwrap();
    let size = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    let top = 63 - size.leading_zeros() as usize;
    bytes[at + top / 8] ^= 1 << (top % 8);
    let smaller = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    assert!(smaller < size);
    let trials = dir.path().join("flipped");
    std::fs::create_dir_all(&trials).unwrap();
    std::fs::write(trials.join("flipped.mcap"), &bytes).unwrap();

    let out = dir.path().join("scores.csv");
    let mut cmd = std::process::Command::new(bin("softspin"));
    cmd.arg("score")
        .arg(&trials)
        .arg("--out")
        .arg(&out)
        .arg("--no-cache");
    let (o, took) = run_limited(&mut cmd, Duration::from_secs(60));
    assert!(
        took < Duration::from_secs(5),
        "took {took:?}: {}",
        stderr(&o)
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let table = std::fs::read_to_string(&out).unwrap();
    let row = table.lines().nth(1).unwrap();
    assert!(
        row.contains("flipped.mcap is damaged")
            && row.contains(&format!("chunk 2 at offset {}", chunk.offset))
            && row.contains(&format!("more than the {smaller} bytes"))
            && row.contains("uncompressed_size"),
        "{row}"
    );
    // inspect and the indexed reader end too.
    let mut cmd = std::process::Command::new(bin("softspin"));
    cmd.arg("inspect").arg(trials.join("flipped.mcap"));
    let (o, took) = run_limited(&mut cmd, Duration::from_secs(60));
    assert!(took < Duration::from_secs(5), "inspect took {took:?}");
    assert_eq!(o.status.code(), Some(1));
}

/// Fixed: `XArmClient::wait_until_reached` took any new report in state 4 for
/// a stop, so a report still in flight from before `SET_STATE 0` ended a move the arm was
/// making with "stopped (state 4)" (a full test run on a loaded machine, in
/// `a_target_not_reached_in_time_is_a_timeout_with_the_last_pose`).
/// The state asked on the command connection now decides, as the official SDK's `wait_move`.
#[test]
fn stale_stopped_report_in_flight_ended_a_move_as_stopped() {
    use softspin_emulators::xarm::{XArmEmulator, XArmEmulatorConfig};
    use softspin_rig::arm::{ClientConfig, Pose, Tolerance, XArmClient};
    use std::time::Duration;
    let emulator = XArmEmulator::start(XArmEmulatorConfig::default()).unwrap();
    let mut config = ClientConfig::new("127.0.0.1");
    config.port = emulator.port();
    config.report_port = emulator.report_port();
    let mut client = XArmClient::connect(&config).unwrap();
    // Captured while the controller is stopped (state 4, motors off), sent after the move.
    emulator.queue_stale_report();
    client.clean_error().unwrap();
    client.motion_enable(true).unwrap();
    client.set_mode(0).unwrap();
    client.set_state(0).unwrap();
    let target = Pose {
        x_mm: 320.0,
        y_mm: 0.0,
        z_mm: 300.0,
        roll_deg: 180.0,
        pitch_deg: 0.0,
        yaw_deg: 0.0,
    };
    client.move_line(&target, 100.0, 1000.0).unwrap();
    let tol = Tolerance {
        position_mm: 0.5,
        angle_deg: 0.1,
    };
    let report = client
        .wait_until_reached(&target, tol, Duration::from_secs(3))
        .unwrap();
    assert!(report.pose.distance_mm(&target) <= 0.5);
    // A real stop is still a stop.
    client
        .move_line(
            &Pose {
                x_mm: 500.0,
                ..target
            },
            100.0,
            1000.0,
        )
        .unwrap();
    client.set_state(4).unwrap();
    let err = client
        .wait_until_reached(&target, tol, Duration::from_secs(1))
        .unwrap_err();
    assert!(err.to_string().contains("state 4"), "{err}");
}

/// Fixed: `scripts/slurm/local-cluster.sh` trusted the pid files it left in
/// `/tmp/softspin-slurm`. On a machine where the daemons had gone but the files stayed (a CI
/// run sharing `/tmp`, a reboot), the numbers named other processes, and "stop what is left
/// of an earlier start" sent SIGTERM to the test binary itself. A pid is now stopped only when
/// it is the daemon of that name started for that state folder.
#[test]
fn slurm_stop_killed_whatever_process_a_stale_pid_file_named() {
    use std::process::{Command, Stdio};
    let state = tempfile::tempdir().unwrap();
    let mut bystander = Command::new("sleep")
        .arg("60")
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    for daemon in ["slurmd", "slurmctld", "munged"] {
        std::fs::write(
            state.path().join(format!("{daemon}.pid")),
            bystander.id().to_string(),
        )
        .unwrap();
    }
    let o = Command::new(workspace_root().join("scripts/slurm/local-cluster.sh"))
        .arg("stop")
        .env("SOFTSPIN_SLURM_DIR", state.path())
        .output()
        .unwrap();
    let alive = bystander.try_wait().unwrap().is_none();
    let _ = bystander.kill();
    let _ = bystander.wait();
    assert!(o.status.success(), "stop failed: {}", stderr(&o));
    assert!(
        alive,
        "stop killed a process that was no Slurm daemon of its state folder"
    );
    for daemon in ["slurmd", "slurmctld", "munged"] {
        assert!(
            !state.path().join(format!("{daemon}.pid")).exists(),
            "the stale {daemon}.pid was kept"
        );
    }
}

/// A `softspin table1 --seed 3` beside a `--seeds 3` run on the same
/// folder recorded the same confirmation trials over each other, and a trial file came out
/// damaged. A campaign or evaluation folder is now locked (`DIR/.lock`) while a run uses it;
/// a second run is refused, naming the folder, and writes nothing there.
#[test]
fn two_runs_on_one_campaign_folder_at_once_recorded_over_each_others_trials() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("full-pen1");
    std::fs::create_dir_all(&out).unwrap();
    let held = std::fs::File::create(out.join(".lock")).unwrap();
    held.lock().unwrap();
    let run = |args: &[&str]| {
        TestCommand::new("softspin")
            .args(["campaign", "--object", "pen1", "--popsize", "4"])
            .args(["--generations", "1", "--score", "seen"])
            .args(args)
            .arg("--out")
            .arg(&out)
            .output()
    };
    let o = run(&[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("in use by another softspin run") && err.contains("full-pen1"),
        "{err}"
    );
    assert!(!out.join("campaign.json").exists(), "the refused run wrote");
    // An evaluation's folder likewise.
    let eval = out.join("eval-pen1");
    std::fs::create_dir_all(&eval).unwrap();
    let held_eval = std::fs::File::create(eval.join(".lock")).unwrap();
    held_eval.lock().unwrap();
    drop(held);
    assert!(run(&[]).status.success());
    let o = TestCommand::new("softspin")
        .args([
            "eval", "--object", "pen1", "--action", "best", "--score", "seen",
        ])
        .arg("--campaign")
        .arg(&out)
        .output();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("in use by another softspin run"));
    assert!(!eval.join("scores.parquet").exists());
    drop(held_eval);
}

/// `table1.md` gave the first success's generation counted from 0
/// ("trial 40 (generation 3)") beside the paper's count from 1 ("generation 4, trials 40 to
/// 52"), so a table matching the paper read as one generation early; and a `--score seen`
/// table's header still said its labels came from the camera.
#[test]
fn table1_counted_the_first_successs_generation_from_0_against_the_papers_count_from_1() {
    use softspin_analysis::optimize::campaign::Scoring;
    let firsts = [
        ("brush".to_string(), Some(40)),
        ("screwdriver".to_string(), Some(39)),
        ("pen1".to_string(), Some(1)),
    ];
    let md = softspin_lab::table1::markdown(&[], &firsts, 10, 13, Scoring::Camera);
    assert!(md.contains("| brush | trial 40 (generation 4) |"), "{md}");
    assert!(
        md.contains("| screwdriver | trial 39 (generation 3) |"),
        "{md}"
    );
    assert!(md.contains("| pen1 | trial 1 (generation 1) |"), "{md}");
    assert!(md.contains("label from the camera"), "{md}");
    let seen = softspin_lab::table1::markdown(&[], &firsts, 10, 13, Scoring::Seen);
    assert!(
        !seen.contains("from the camera") && seen.contains("`--score seen`"),
        "{seen}"
    );
}

/// With ONNX Runtime missing, every trial of `softspin table1`'s
/// initialisation evaluations failed to score, yet each evaluation was written as finished
/// ("0/10", which meets the initialisation's bar) and its trials deleted, so the table run
/// again after the fix reused three false rows. An evaluation with a trial that failed to
/// score is now not finished: its trials stay, the next run scores them, and `table1` stops
/// on it naming its scores.
#[test]
fn evaluation_whose_trials_failed_to_score_was_kept_as_finished_and_its_trials_deleted() {
    let dir = tempfile::tempdir().unwrap();
    let action = dir.path().join("action.json");
    std::fs::write(
        &action,
        r#"{"servo_deltas_deg": [-20, 0, 14, 0, 0, 0], "catch_delay_secs": 0.4, "grasp_offset_mm": 0}"#,
    )
    .unwrap();
    let out = dir.path().join("eval");
    let eval = |broken: bool| {
        let mut c = TestCommand::new("softspin");
        c.args(["eval", "--object", "pen1", "--trials", "2"])
            .args(["--keep-trials", "none", "--action"])
            .arg(&action)
            .arg("--out")
            .arg(&out);
        if broken {
            c.env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so");
        }
        c.output()
    };
    let o = eval(true);
    assert_ne!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("pen1: 2 trial(s) failed to score"), "{text}");
    assert!(
        !out.join("evaluation.json").exists(),
        "an evaluation with unscored trials was written as finished"
    );
    assert_eq!(
        std::fs::read_dir(out.join("trials")).unwrap().count(),
        2,
        "the unscored trials were deleted"
    );
    let o = eval(false);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("pen1: 2 / 2 by the analysis label"), "{text}");
    assert!(!text.contains("failed to score"), "{text}");
    assert!(out.join("evaluation.json").is_file());
    let left = std::fs::read_dir(out.join("trials")).map_or(0, |d| d.count());
    assert_eq!(
        left, 0,
        "--keep-trials none kept trials of a finished evaluation"
    );
}

/// Fixed: the markers were looked for in frame 0 only, by a detector with a brightness cliff,
/// so trials whose first frames were under-exposed (a camera's auto exposure settling, a gain
/// of 0.35 on frame 0 rising to 1 at frame 5) all failed with "no red or green marker found in
/// the first frame". The scorer now searches a prompt window, under-exposed frames brought up.
#[test]
fn dark_first_frame_failed_every_trial_for_want_of_markers() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(
        &plan,
        "pen2",
        &[("spin", [-17.0, 0.0, 18.0, 0.0, 0.0, 0.0], 0.5, 24.0)],
    );
    let trials = dir.path().join("trials");
    TestCommand::new("softspin-record")
        .args([
            "run",
            "--object",
            "pen2",
            "--seed",
            "4",
            "--warmup-gain",
            "0.35",
        ])
        .arg("--plan")
        .arg(&plan)
        .arg("--out")
        .arg(&trials)
        .assert_ok();
    let out = dir.path().join("scores.csv");
    let o = score(&[&trials], &out, &["--no-cache"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = crate::damage::read_csv(&out);
    assert_eq!(rows[0]["error"], "", "{:?}", rows[0]);
    assert_eq!(rows[0]["prompt_frame"], "0");
}

/// Fixed: `softspin viz` plotted a trial whose scoring starts after frame 0 (its first frames
/// too dark for the markers) with each value at the time of the frame before: the rows from
/// the prompt frame on were paired with the frames' times from frame 0.
#[test]
fn late_prompt_trial_was_plotted_a_frame_early_on_the_time_timeline() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let (s, d, g) = GOOD_PEN1;
    write_plan(&plan, "pen1", &[("spin", s, d, g)]);
    let trials = dir.path().join("trials");
    TestCommand::new("softspin-record")
        .args(["run", "--object", "pen1", "--seed", "3"])
        .args(["--warmup-gain", "0", "--warmup-frames", "5"])
        .arg("--plan")
        .arg(&plan)
        .arg("--out")
        .arg(&trials)
        .assert_ok();
    let trial = trials.join("spin.mcap");
    let rrd = dir.path().join("spin.rrd");
    let o = run(
        "softspin",
        &[
            "viz",
            trial.to_str().unwrap(),
            "--out",
            rrd.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let (scores, frames) = (dir.path().join("s.parquet"), dir.path().join("f.parquet"));
    let o = score(
        &[&trial],
        &scores,
        &["--frames", frames.to_str().unwrap(), "--no-cache"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v = crate::viz_cli::check_rrd(&[std::path::Path::new("trial"), &rrd, &scores, &frames]);
    // Frame 0 is black: scoring starts at frame 1, and the plots are at each frame's time.
    assert_eq!(v["frames"], 120, "{v}");
    assert_eq!(v["prompt_frame"], 1, "{v}");
    assert_eq!(
        v["theta_z_compared"].as_u64().map(|n| n > 100),
        Some(true),
        "{v}"
    );
}

/// Fixed: `softspin-bench segment --help` failed with "invalid digit found in string" (the flag
/// read as the trial count), and `softspin-record-bench --help` or a misspelt benchmark ran
/// nothing and exited 0. Both now print their benchmarks on `--help`, and a bad argument or
/// benchmark fails naming itself.
#[test]
fn bench_help_was_read_as_a_trial_count() {
    for (bin, bench) in [
        ("softspin-bench", "segment"),
        ("softspin-record-bench", "d435"),
    ] {
        let o = TestCommand::new(bin).args([bench, "--help"]).assert_ok();
        let help = String::from_utf8_lossy(&o.stdout);
        assert!(
            help.contains("`d435`") || help.contains("`segment"),
            "{help}"
        );
        assert!(
            help.contains("`accuracy") || help.contains("`raw-write`"),
            "{help}"
        );
        let o = TestCommand::new(bin).arg("segmnet").assert_fails();
        assert!(
            stderr(&o).contains("unknown benchmark \"segmnet\""),
            "{}",
            stderr(&o)
        );
    }
    let o = TestCommand::new("softspin-bench")
        .args(["segment", "ten"])
        .assert_fails();
    let e = stderr(&o);
    assert!(e.contains("TRIALS must be a number, got \"ten\""), "{e}");
}
