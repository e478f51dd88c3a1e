//! `softspin campaign`: killed between and during generations (and during the confirmation
//! trials) and run again, it ends with the same state and chosen action as an uninterrupted
//! run; the chosen action is the confirmed candidate with the best success rate (Laplace's
//! rule); a folder of another object or space is refused.

use std::path::Path;

use polars::prelude::SerReader;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;

fn args(out: &Path) -> Vec<String> {
    [
        "campaign",
        "--object",
        "pen1",
        "--generations",
        "3",
        "--popsize",
        "4",
        "--confirm",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

/// Starts the campaign and kills it once `ready` holds; asserts that it was still running
/// then and that the kill, not the campaign, ended it (a campaign that finishes first would
/// make the resume test vacuous).
fn kill_when(out: &Path, ready: impl Fn() -> bool) {
    let mut child = Command::new(bin("softspin"))
        .args(args(out))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !ready() {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "campaign never reached the kill point"
        );
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the campaign ended ({status}) before the kill point");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    let status = child.wait().unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(
        status.signal(),
        Some(9),
        "the campaign was not killed at the kill point: {status}"
    );
}

#[test]
fn killed_between_and_during_generations_the_campaign_ends_as_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    // Same campaign name (it seeds the trials), two folders.
    let a = dir.path().join("a").join("camp");
    let o = Command::new(bin("softspin"))
        .args(args(&a))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));

    let b = dir.path().join("b").join("camp");
    // Between generations: as soon as generation 1's plan exists.
    kill_when(&b, || b.join("gen001/plan.json").exists());
    // During a generation: once generation 1 has started recording.
    kill_when(&b, || {
        std::fs::read_dir(b.join("gen001/trials"))
            .map(|d| {
                d.flatten()
                    .any(|e| e.file_name().to_string_lossy().contains(".mcap"))
            })
            .unwrap_or(false)
    });
    // During the confirmation trials.
    kill_when(&b, || {
        std::fs::read_dir(b.join("confirm/trials"))
            .map(|d| {
                d.flatten()
                    .any(|e| e.file_name().to_string_lossy().contains(".mcap"))
            })
            .unwrap_or(false)
    });
    let o = Command::new(bin("softspin"))
        .args(args(&b))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));

    let read = |p: &Path| std::fs::read_to_string(p).unwrap();
    assert_eq!(
        read(&a.join("state.json")),
        read(&b.join("state.json")),
        "final states differ"
    );
    assert_eq!(read(&a.join("best.json")), read(&b.join("best.json")));
    for g in 0..4 {
        let plan = format!("gen{g:03}/plan.json");
        assert_eq!(read(&a.join(&plan)), read(&b.join(&plan)), "{plan} differs");
    }
    assert_eq!(
        read(&a.join("confirm/plan.json")),
        read(&b.join("confirm/plan.json"))
    );
    assert_eq!(read(&a.join("chosen.json")), read(&b.join("chosen.json")));

    // The chosen action is the confirmed source with the best success rate, with its tally.
    let plan: serde_json::Value =
        serde_json::from_str(&read(&a.join("confirm/plan.json"))).unwrap();
    let ids: Vec<String> = plan["candidates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(ids.len(), 4, "one population of confirmation trials");
    assert!(
        ids.iter().any(|id| id.starts_with("confirm-mean-")),
        "{ids:?}"
    );
    let df = polars::prelude::ParquetReader::new(
        std::fs::File::open(a.join("confirm/scores.parquet")).unwrap(),
    )
    .finish()
    .unwrap();
    let cand = df.column("candidate").unwrap().str().unwrap().clone();
    let success = df.column("success").unwrap().bool().unwrap().clone();
    let mut tally: std::collections::BTreeMap<String, (usize, usize)> = Default::default();
    for i in 0..df.height() {
        let id = cand.get(i).unwrap();
        let source = id
            .strip_prefix("confirm-")
            .unwrap()
            .rsplit_once("-r")
            .unwrap()
            .0
            .to_string();
        let t = tally.entry(source).or_default();
        t.0 += usize::from(success.get(i) == Some(true));
        t.1 += 1;
    }
    let chosen: serde_json::Value = serde_json::from_str(&read(&a.join("chosen.json"))).unwrap();
    let source = chosen["source"].as_str().unwrap();
    let (wins, trials) = tally[source];
    assert_eq!(chosen["successes"], wins);
    assert_eq!(chosen["trials"], trials);
    // Laplace's rule: one lucky trial does not beat 3 of 4.
    let rate = |(w, t): (usize, usize)| (w as f64 + 1.0) / (t as f64 + 2.0);
    assert!(
        tally.values().all(|&t| rate(t) <= rate((wins, trials))),
        "{tally:?} chose {source}"
    );
    let planned = plan["candidates"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["id"].as_str().unwrap().contains(&format!("-{source}-r")))
        .unwrap();
    assert_eq!(chosen["action"], planned["action"]);

    // `optimize choose` gives the same file; an edited confirmation plan is refused.
    std::fs::remove_file(b.join("chosen.json")).unwrap();
    let o = run("softspin", &["optimize", "choose", b.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read(&a.join("chosen.json")), read(&b.join("chosen.json")));
    let edited = read(&b.join("confirm/plan.json")).replacen("confirm-", "confirm-x", 1);
    std::fs::write(b.join("confirm/plan.json"), edited).unwrap();
    let o = run("softspin", &["optimize", "confirm", b.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("confirm/plan.json") && stderr(&o).contains("differs"),
        "{}",
        stderr(&o)
    );

    // The same folder for another object or space is refused, and left alone.
    let before = read(&a.join("state.json"));
    let o = run(
        "softspin",
        &[
            "campaign",
            "--object",
            "pen2",
            "--generations",
            "4",
            "--popsize",
            "4",
            "--out",
            a.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("holds a campaign for pen1"),
        "{}",
        stderr(&o)
    );
    let o = run(
        "softspin",
        &[
            "campaign",
            "--object",
            "pen1",
            "--space",
            "sd",
            "--generations",
            "4",
            "--popsize",
            "4",
            "--out",
            a.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("Sd"), "{}", stderr(&o));
    assert_eq!(read(&a.join("state.json")), before);
}

/// The default confirmation is a race. With the paper's population of 13 the mean
/// and the top 3 candidates get 2 trials each (`confirm/`), the 2 leading 2 more
/// (`confirm/round-2/`), the leader 1 more (`confirm/round-3/`), leaders by Laplace's rate,
/// then trials, then mean reward, then the order first planned; every trial id is new, and
/// `chosen.json` is the leader over all 13 trials with its tally.
#[test]
fn the_confirmation_race_gives_its_later_rounds_to_the_leaders() {
    let dir = tempfile::tempdir().unwrap();
    let c = dir.path().join("race");
    let o = Command::new(bin("softspin"))
        .args([
            "campaign",
            "--object",
            "pen1",
            "--generations",
            "1",
            "--confirm",
            "--keep-trials",
            "none",
            "--out",
        ])
        .arg(&c)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let rounds = [
        c.join("confirm"),
        c.join("confirm/round-2"),
        c.join("confirm/round-3"),
    ];
    // (source, successes, trials, reward sum) in the order first planned.
    let mut tally: Vec<(String, usize, usize, f64)> = Vec::new();
    let mut ids = std::collections::BTreeSet::new();
    let rank = |tally: &[(String, usize, usize, f64)]| {
        let rate = |t: &(String, usize, usize, f64)| (t.1 as f64 + 1.0) / (t.2 as f64 + 2.0);
        let mut order: Vec<usize> = (0..tally.len()).collect();
        order.sort_by(|&i, &j| {
            let (a, b) = (&tally[i], &tally[j]);
            rate(b)
                .total_cmp(&rate(a))
                .then(b.2.cmp(&a.2))
                .then((b.3 / b.2 as f64).total_cmp(&(a.3 / a.2 as f64)))
                .then(i.cmp(&j))
        });
        order
            .into_iter()
            .map(|i| tally[i].0.clone())
            .collect::<Vec<_>>()
    };
    for (r, rdir) in rounds.iter().enumerate() {
        let plan: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(rdir.join("plan.json")).unwrap())
                .unwrap();
        let planned: Vec<String> = plan["candidates"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["id"].as_str().unwrap().to_string())
            .collect();
        let source = |id: &str| {
            id.strip_prefix("confirm-")
                .unwrap()
                .rsplit_once("-r")
                .unwrap()
                .0
                .to_string()
        };
        let mut sources: Vec<String> = planned.iter().map(|id| source(id)).collect();
        sources.dedup();
        match r {
            0 => {
                assert_eq!(planned.len(), 8, "{planned:?}");
                assert_eq!(sources.len(), 4);
                assert_eq!(sources[0], "mean", "the mean races first");
            }
            1 => assert_eq!(
                sources,
                rank(&tally)[..2].to_vec(),
                "round 2 = the 2 leading"
            ),
            _ => assert_eq!(sources, rank(&tally)[..1].to_vec(), "round 3 = the leader"),
        }
        assert_eq!(planned.len(), [8, 4, 1][r]);
        for id in &planned {
            assert!(ids.insert(id.clone()), "{id} planned twice");
        }
        let df = polars::prelude::ParquetReader::new(
            std::fs::File::open(rdir.join("scores.parquet")).unwrap(),
        )
        .finish()
        .unwrap();
        let cand = df.column("candidate").unwrap().str().unwrap().clone();
        let success = df.column("success").unwrap().bool().unwrap().clone();
        let reward = df.column("reward").unwrap().f64().unwrap().clone();
        for i in 0..df.height() {
            let s = source(cand.get(i).unwrap());
            let k = match tally.iter().position(|t| t.0 == s) {
                Some(k) => k,
                None => {
                    tally.push((s, 0, 0, 0.0));
                    tally.len() - 1
                }
            };
            tally[k].1 += usize::from(success.get(i) == Some(true));
            tally[k].2 += 1;
            tally[k].3 += reward.get(i).unwrap();
        }
    }
    let chosen: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(c.join("chosen.json")).unwrap()).unwrap();
    let leader = rank(&tally)[0].clone();
    let t = tally.iter().find(|t| t.0 == leader).unwrap();
    assert_eq!(chosen["source"], leader.as_str());
    assert_eq!(
        (chosen["successes"].clone(), chosen["trials"].clone()),
        (t.1.into(), t.2.into())
    );
    assert_eq!(tally.iter().map(|t| t.2).sum::<usize>(), 13);
}

/// The rewards of a scores table by candidate.
fn rewards_by_candidate(rows: &[std::collections::BTreeMap<String, String>]) -> Vec<(String, f64)> {
    let mut v: Vec<(String, f64)> = rows
        .iter()
        .map(|r| (r["candidate"].clone(), r["reward"].parse().unwrap()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn a_campaign_scores_with_its_config_keeps_it_and_refuses_another_on_resume() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pen1");
    // A held threshold no frame reaches: every trial is a fall, unlike with the defaults.
    let config = dir.path().join("lab.toml");
    std::fs::write(&config, "n_points = 1000000\n").unwrap();
    let campaign = |config: &Path| {
        TestCommand::new("softspin")
            .args([
                "campaign",
                "--object",
                "pen1",
                "--generations",
                "1",
                "--popsize",
                "2",
            ])
            .arg("--config")
            .arg(config)
            .arg("--out")
            .arg(&out)
            .output()
    };
    let o = campaign(&config);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(out.join("score.toml")).unwrap(),
        std::fs::read(&config).unwrap(),
        "the config is kept in the campaign"
    );
    // The campaign's table equals `softspin score --config` of its trials, not the defaults'.
    let trials = out.join("gen000").join("trials");
    let table = |name: &str, extra: &[&str]| {
        let csv = dir.path().join(name);
        let o = score(&[&trials], &csv, extra);
        assert!(o.status.success(), "{}", stderr(&o));
        rewards_by_candidate(&crate::damage::read_csv(&csv))
    };
    let with_config = table(
        "config.csv",
        &["--no-cache", "--config", config.to_str().unwrap()],
    );
    let with_defaults = table("defaults.csv", &["--no-cache"]);
    let scores = out.join("gen000").join("scores.parquet");
    let df = crate::shared_trials::read_parquet(&scores);
    let (cand, reward) = (
        df.column("candidate").unwrap().str().unwrap().clone(),
        df.column("reward").unwrap().f64().unwrap().clone(),
    );
    let mut campaign_rewards: Vec<(String, f64)> = (0..df.height())
        .map(|i| (cand.get(i).unwrap().to_string(), reward.get(i).unwrap()))
        .collect();
    campaign_rewards.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(campaign_rewards, with_config);
    assert_ne!(with_config, with_defaults, "the config changes nothing");
    // Resumed with other settings: refused, naming both files; with the same: it goes on.
    let other = dir.path().join("other.toml");
    std::fs::write(&other, "n_points = 300\n").unwrap();
    let o = campaign(&other);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("score.toml") && err.contains("other.toml"),
        "{err}"
    );
    let o = campaign(&config);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A campaign records with the simulated rig's default camera, the D435 model, unless
/// `--camera ideal`; it keeps its camera in campaign.json, goes on with it when resumed without
/// `--camera` (the ideal one too, as every campaign begun before the D435 was the default), and
/// refuses another.
#[test]
fn a_campaign_records_with_the_d435_by_default_and_keeps_its_camera_on_resume() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = |out: &Path, generations: &str, camera: Option<&str>| {
        let mut c = TestCommand::new("softspin");
        c.args([
            "campaign",
            "--object",
            "pen1",
            "--generations",
            generations,
            "--popsize",
            "2",
            "--keep-trials",
            "all",
        ]);
        if let Some(camera) = camera {
            c.args(["--camera", camera]);
        }
        c.arg("--out").arg(out).output()
    };
    let kept = |out: &Path| {
        let settings: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("campaign.json")).unwrap()).unwrap();
        settings.get("camera").cloned()
    };
    // `softspin inspect` of a generation's first trial names its camera model.
    let camera_of = |out: &Path, generation: &str| {
        let trial = std::fs::read_dir(out.join(generation).join("trials"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|e| e == "mcap"))
            .unwrap();
        let inspect = TestCommand::new("softspin")
            .arg("inspect")
            .arg(&trial)
            .assert_ok();
        let text = String::from_utf8_lossy(&inspect.stdout).into_owned();
        ["d435", "ideal"]
            .into_iter()
            .find(|m| text.contains(&format!("camera model {m}")))
            .unwrap_or_else(|| panic!("no camera model in: {text}"))
    };
    let d435 = dir.path().join("d435");
    let o = campaign(&d435, "1", None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(kept(&d435), Some(serde_json::json!("d435")));
    assert_eq!(camera_of(&d435, "gen000"), "d435");
    let o = campaign(&d435, "2", Some("ideal"));
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("the d435 camera") && err.contains("the ideal camera"),
        "{err}"
    );
    let o = campaign(&d435, "2", None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(camera_of(&d435, "gen001"), "d435");
    // An ideal campaign is kept as campaigns were before camera models: no camera named.
    let ideal = dir.path().join("ideal");
    let o = campaign(&ideal, "1", Some("ideal"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(kept(&ideal), None);
    let o = campaign(&ideal, "2", None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(camera_of(&ideal, "gen001"), "ideal");
}
