//! `--score seen` (campaign, eval, table1): trials scored from the simulator's ground truth by
//! the camera's modelled reward, nothing recorded. The same trials as the camera-scored loop's
//! (seeds, actions, labels), their rewards within the model's error; bit-for-bit repeatable;
//! never mixed with camera-scored results in one folder; refused on a real rig.

use std::path::Path;

use softspin_analysis::score::tables::{TrialRow, read_trial_rows};

use crate::common::*;

fn campaign(out: &Path, extra: &[&str]) -> std::process::Output {
    TestCommand::new("softspin")
        .args([
            "campaign",
            "--object",
            "pen1",
            "--popsize",
            "4",
            "--seed",
            "3",
        ])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
}

fn files_named(dir: &Path, ext: &str) -> usize {
    let mut n = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == ext) {
                n += 1;
            }
        }
    }
    n
}

#[test]
fn a_seen_generation_holds_the_camera_scored_generations_trials_and_records_none() {
    let dir = tempfile::tempdir().unwrap();
    // The same campaign name, so the same trial seeds.
    let (cam, seen) = (
        dir.path().join("cam/full-pen1"),
        dir.path().join("seen/full-pen1"),
    );
    let o = campaign(&cam, &["--generations", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = campaign(&seen, &["--generations", "1", "--score", "seen"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c = read_trial_rows(&cam.join("gen000/scores.parquet")).unwrap();
    let s = read_trial_rows(&seen.join("gen000/scores.parquet")).unwrap();
    assert_eq!(c.len(), 4);
    assert_eq!(s.len(), 4);
    for (c, s) in c.iter().zip(&s) {
        assert_eq!(c.candidate, s.candidate);
        assert_eq!(c.servo_deltas_deg, s.servo_deltas_deg, "the same actions");
        assert_eq!(c.grasp_offset_mm, s.grasp_offset_mm);
        assert_eq!(c.success, s.success, "{}: label", c.candidate);
        let (rc, rs) = (c.reward.unwrap(), s.reward.unwrap());
        assert!(
            (rc - rs).abs() <= 0.05,
            "{}: camera reward {rc}, seen {rs}",
            c.candidate
        );
    }
    assert_eq!(
        files_named(&seen, "mcap"),
        0,
        "a seen campaign recorded trials"
    );
    assert!(files_named(&cam, "mcap") > 0);
    let settings: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(seen.join("campaign.json")).unwrap())
            .unwrap();
    assert_eq!(settings["scoring"], "seen");
    // The camera-scored folder resumed as seen is refused, naming both, and left alone.
    let before = std::fs::read(cam.join("state.json")).unwrap();
    let o = campaign(&cam, &["--generations", "2", "--score", "seen"]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains("scored from the camera") && err.contains("scored from the ground truth"),
        "{err}"
    );
    assert_eq!(std::fs::read(cam.join("state.json")).unwrap(), before);
}

#[test]
fn a_seen_campaign_and_its_evaluation_repeat_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str| {
        let out = dir.path().join(name).join("full-screwdriver");
        TestCommand::new("softspin")
            .args(["campaign", "--object", "screwdriver", "--generations", "9"])
            .args(["--confirm", "--score", "seen", "--seed", "2", "--out"])
            .arg(&out)
            .assert_ok();
        let eval = TestCommand::new("softspin")
            .args(["eval", "--object", "screwdriver", "--action", "chosen"])
            .args(["--score", "seen", "--trials", "10", "--campaign"])
            .arg(&out)
            .assert_ok();
        (out, String::from_utf8_lossy(&eval.stdout).into_owned())
    };
    let (a, eval_a) = run("a");
    let (b, eval_b) = run("b");
    for f in ["state.json", "chosen.json", "best.json"] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
    // The counts (the last line names the folder).
    assert_eq!(
        eval_a.lines().take(2).collect::<Vec<_>>(),
        eval_b.lines().take(2).collect::<Vec<_>>()
    );
    // Label and truth are the simulator's success: the same count twice.
    let label: Vec<&str> = eval_a.lines().collect();
    assert!(label[0].contains("by the analysis label"), "{eval_a}");
    let count = |l: &str| {
        l.split(" / ")
            .next()
            .unwrap()
            .rsplit(' ')
            .next()
            .unwrap()
            .to_string()
    };
    assert_eq!(count(label[0]), count(label[1]), "{eval_a}");
    // A camera-scored evaluation into the seen one's folder is refused, not mixed in.
    let eval_dir = a.join("eval-screwdriver");
    let before = std::fs::read(eval_dir.join("scores.parquet")).unwrap();
    let o = TestCommand::new("softspin")
        .args(["eval", "--object", "screwdriver", "--action", "chosen"])
        .args(["--trials", "10", "--campaign"])
        .arg(&a)
        .assert_fails();
    let err = stderr(&o);
    assert!(
        err.contains("an evaluation scored from the ground truth")
            && err.contains("an evaluation scored from the camera"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(eval_dir.join("scores.parquet")).unwrap(),
        before
    );
}

#[test]
fn seen_scoring_is_refused_on_a_real_rig_before_anything_opens() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("RIG.toml");
    let action = dir.path().join("action.json");
    std::fs::write(
        &action,
        r#"{"servo_deltas_deg": [-12, 0, 12, 0, 0, 0], "catch_delay_secs": 0.25, "grasp_offset_mm": 0}"#,
    )
    .unwrap();
    let out = dir.path().join("out");
    let action = action.to_str().unwrap();
    for sub in [
        &["campaign", "--object", "pen1"][..],
        &["eval", "--object", "pen1", "--action", action],
    ] {
        let o = TestCommand::new("softspin")
            .args(sub)
            .args(["--rig", rig.to_str().unwrap(), "--score", "seen", "--out"])
            .arg(&out)
            .assert_fails();
        let err = stderr(&o);
        assert!(
            err.contains("--score seen reads the simulator's ground truth")
                && err.contains("RIG.toml is a real rig"),
            "{err}"
        );
        assert!(!out.exists(), "{} made {}", sub[0], out.display());
    }
}

#[test]
fn table1_over_seeds_scored_by_the_seen_model_says_so_and_records_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t");
    let args = [
        "table1",
        "--generations",
        "3",
        "--popsize",
        "4",
        "--trials",
        "3",
        "--seeds",
        "2",
        "--score",
        "seen",
    ];
    let o = TestCommand::new("softspin")
        .args(args)
        .arg("--out")
        .arg(&out)
        .assert_ok();
    let md = std::fs::read_to_string(out.join("table1-seeds.md")).unwrap();
    assert!(md.contains("Scored with `--score seen`"), "{md}");
    assert!(
        std::fs::read_to_string(out.join("seed-1/table1.md"))
            .unwrap()
            .contains("Scored with `--score seen`")
    );
    assert_eq!(files_named(&out, "mcap"), 0);
    let again = TestCommand::new("softspin")
        .args(args)
        .arg("--out")
        .arg(&out)
        .assert_ok();
    assert_eq!(again.stdout, o.stdout);
}

#[test]
fn a_campaign_closes_in_by_the_default_factor_once_its_first_success_is_told() {
    let dir = tempfile::tempdir().unwrap();
    let factor = softspin_analysis::optimize::campaign::NARROW_AT_FIRST_SUCCESS;
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name).join("full-pen1");
        let o = TestCommand::new("softspin")
            .args(["campaign", "--object", "pen1", "--seed", "1"])
            .args(["--generations", "1", "--score", "seen"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output();
        assert!(o.status.success(), "{}", stderr(&o));
        out
    };
    let json = |path: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let default = run("default", &[]);
    let never = run("never", &["--narrow-at-first-success", "1"]);
    // Seed 1's first generation on pen 1 has a success (the same trials in both runs).
    let told = read_trial_rows(&default.join("gen000/scores.parquet")).unwrap();
    assert!(told.iter().any(|r| r.success == Some(true)));
    let outcomes = |rows: &[softspin_analysis::score::tables::TrialRow]| {
        rows.iter()
            .map(|r| (r.candidate.clone(), r.reward, r.success))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        outcomes(&told),
        outcomes(&read_trial_rows(&never.join("gen000/scores.parquet")).unwrap())
    );
    assert_eq!(
        json(default.join("campaign.json"))["narrow_at_first_success"].as_f64(),
        Some(factor)
    );
    assert_eq!(json(default.join("narrowed.json"))["generation"], 0);
    assert!(!never.join("narrowed.json").exists());
    // The next generation is sampled with the step closed in by the factor.
    let sigma = |d: &Path| json(d.join("state.json"))["sigma"].as_f64().unwrap();
    let ratio = sigma(&default) / sigma(&never);
    assert!(
        (ratio - factor).abs() < 1e-12,
        "step ratio {ratio}, not {factor}"
    );
}

#[test]
fn a_search_without_a_success_restarts_at_each_asked_generation_with_the_restart_steps() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, generations: &str, extra: &[&str]| {
        let out = dir.path().join(name).join("full-screwdriver");
        let o = TestCommand::new("softspin")
            .args(["campaign", "--object", "screwdriver", "--seed", "2"])
            .args(["--generations", generations, "--score", "seen"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output();
        assert!(o.status.success(), "{}", stderr(&o));
        out
    };
    let json = |path: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    // The defaults are the studied ones.
    let default = json(run("default", "1", &[]).join("campaign.json"));
    let after: Vec<u64> = serde_json::from_value(default["restart_after"].clone()).unwrap();
    assert_eq!(after, softspin_analysis::optimize::campaign::RESTART_AFTER);
    assert_eq!(
        default["restart_grasp_step"].as_f64(),
        Some(softspin_analysis::optimize::campaign::RESTART_GRASP_STEP)
    );
    assert_eq!(
        default["restart_servo_step"].as_f64(),
        Some(softspin_analysis::optimize::campaign::RESTART_SERVO_STEP)
    );
    // Seed 2's screwdriver has no success in its first two generations: asked to restart after
    // 1 and 2 generations, it restarts twice, each time with the initial step size.
    let twice = run("twice", "2", &["--restart-after", "2,1"]);
    let never = run("never", "2", &["--restart-after", "0"]);
    for g in 0..2 {
        let rows = read_trial_rows(&twice.join(format!("gen00{g}/scores.parquet"))).unwrap();
        assert!(
            rows.iter().all(|r| r.success == Some(false)),
            "generation {g}"
        );
    }
    assert_eq!(
        json(twice.join("campaign.json"))["restart_after"],
        serde_json::json!([1, 2])
    );
    assert_eq!(
        json(never.join("campaign.json"))["restart_after"],
        serde_json::json!([])
    );
    let restarts = json(twice.join("restarted.json"));
    let generations: Vec<u64> = restarts
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["generation"].as_u64().unwrap())
        .collect();
    assert_eq!(generations, [0, 1]);
    assert!(!never.join("restarted.json").exists());
    let sigma = |d: &Path| json(d.join("state.json"))["sigma"].as_f64().unwrap();
    assert_eq!(sigma(&twice), 0.05);
    assert_ne!(sigma(&never), 0.05);
    // The same restarts at the initial steps (grasp 3, servos 1) sample the same directions:
    // about the same mean, the grasps lie a third as far out and the servos 1.5 times as far.
    let wide = run(
        "wide",
        "2",
        &[
            "--restart-after",
            "1,2",
            "--restart-grasp-step",
            "3",
            "--restart-servo-step",
            "1",
        ],
    );
    let spread = |d: &Path, column: fn(&TrialRow) -> f64| {
        let v: Vec<f64> = read_trial_rows(&d.join("gen001/scores.parquet"))
            .unwrap()
            .iter()
            .map(column)
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let grasp = |r: &TrialRow| r.grasp_offset_mm.unwrap();
    let servo = |r: &TrialRow| r.servo_deltas_deg.unwrap()[0];
    let grasp_ratio = spread(&twice, grasp) / spread(&wide, grasp);
    let servo_ratio = spread(&twice, servo) / spread(&wide, servo);
    assert!(
        (grasp_ratio - 1.0 / 3.0).abs() < 0.02,
        "grasp {grasp_ratio}"
    );
    assert!((servo_ratio - 1.5).abs() < 0.05, "servo {servo_ratio}");
}

/// `--servo-step-by-id` widens one servo's first look and no other's, is kept in
/// campaign.json, and a resume that asks for other factors, or a list of the wrong length, is
/// refused with what it holds.
#[test]
fn a_servo_s_own_step_widens_its_first_look_alone_and_is_kept() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, by_id: &str| {
        let out = dir.path().join(name);
        let o = campaign(
            &out,
            &[
                "--generations",
                "1",
                "--score",
                "seen",
                "--servo-step-by-id",
                by_id,
            ],
        );
        (out, o)
    };
    let servo_deltas = |out: &Path| -> Vec<[f64; 6]> {
        let plan: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("gen000/plan.json")).unwrap()).unwrap();
        plan["candidates"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                let s = &c["action"]["servo_deltas_deg"];
                std::array::from_fn(|i| s[i].as_f64().unwrap())
            })
            .collect()
    };
    let (even, o) = run("even", "1,1,1,1,1,1");
    assert!(o.status.success(), "{}", stderr(&o));
    let (wide, o) = run("wide", "1,1,1,1,3,1");
    assert!(o.status.success(), "{}", stderr(&o));
    let initial = softspin_schemas::action::Action::INITIAL.servo_deltas_deg;
    for (e, w) in servo_deltas(&even).iter().zip(servo_deltas(&wide)) {
        for i in [0, 1, 2, 3, 5] {
            assert_eq!(e[i].to_bits(), w[i].to_bits(), "servo {i}: {e:?} {w:?}");
        }
        // The same draw, three times as far from the initial action (the bounds' transform
        // is close to linear within a few steps of the centre).
        let ratio = (w[4] - initial[4]) / (e[4] - initial[4]);
        assert!((ratio - 3.0).abs() < 0.05, "servo 4: {e:?} {w:?}");
    }
    let settings: serde_json::Value =
        serde_json::from_slice(&std::fs::read(wide.join("campaign.json")).unwrap()).unwrap();
    assert_eq!(
        settings["servo_step_by_id"],
        serde_json::json!([1.0, 1.0, 1.0, 1.0, 3.0, 1.0])
    );
    let o = campaign(
        &wide,
        &[
            "--generations",
            "2",
            "--score",
            "seen",
            "--servo-step-by-id",
            "1,1,1,1,1,1",
        ],
    );
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(err.contains("[1.0, 1.0, 1.0, 1.0, 3.0, 1.0]"), "{err}");
    let (_, o) = run("short", "1,2");
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("--servo-step-by-id takes 6 numbers") && err.contains("not 2"),
        "{err}"
    );
}
