//! `softspin campaign --live` and `softspin watch`: a campaign streamed to a Rerun viewer as
//! it runs (a headless `rerun --test-receive` from the venv says whether it got the stream),
//! teed to `CAMPAIGN/live.rrd`, which `rerun rrd verify` accepts and whose trial recordings
//! hold the scoring tables' values; the loop never waits on, or dies with, its viewer.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;

/// SIGKILL to the process group `child` leads (the launcher and the viewer it started).
fn kill_group(child: &mut Child) {
    let status = Command::new("kill")
        .args(["-KILL", "--", &format!("-{}", child.id())])
        .status()
        .unwrap();
    assert!(status.success(), "kill of the viewer's group failed");
    let _ = child.wait();
}

fn wait_ok(mut child: Child, limit: Duration, what: &str) -> Output {
    let deadline = Instant::now() + limit;
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("{what} did not end in {limit:?}: {}", stderr(&o));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = child.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "{what} failed ({}): {}",
        o.status,
        stderr(&o)
    );
    o
}

/// `softspin campaign` on the simulated rig, 2 generations of 3, with `extra` arguments.
fn campaign(out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(bin("softspin"));
    c.args([
        "campaign",
        "--rig",
        "sim",
        "--object",
        "pen1",
        "--generations",
        "2",
    ])
    .args(["--popsize", "3", "--jobs", "1", "--seed", "4", "--out"])
    .arg(out)
    .args(extra)
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    c
}

fn check_live(rrd: &Path, camp: &Path) -> serde_json::Value {
    let v = Command::new(rerun_cli())
        .args(["rrd", "verify"])
        .arg(rrd)
        .output()
        .unwrap();
    assert!(
        v.status.success(),
        "rerun rrd verify refused {}: {}{}",
        rrd.display(),
        String::from_utf8_lossy(&v.stdout),
        stderr(&v)
    );
    let py = Command::new(venv_python())
        .arg(workspace_root().join("tests/python/check_viz_rrd.py"))
        .arg("live")
        .arg(rrd)
        .arg(camp)
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    serde_json::from_slice(&py.stdout).unwrap()
}

/// Every file under `dir`, relative, sorted; the segment cache's by their folder only (their
/// names hash the trials' paths).
fn files(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.push(match rel.rsplit_once('/') {
                    Some((folder, _)) if folder.starts_with("cache") => format!("{folder}/*"),
                    _ => rel,
                });
            }
        }
    }
    out.sort();
    out
}

#[test]
fn a_live_campaign_reaches_the_viewer_and_its_file_holds_each_trials_scores_and_a_rerun_keeps_them()
{
    let dir = tempfile::tempdir().unwrap();
    let camp = dir.path().join("pen1");
    let port = free_port();
    let rx = rerun_receiver(port);
    let o = campaign(&camp, &["--live", &viewer_url(port)])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(!err.contains("warning: live view"), "{err}");
    wait_ok(rx, Duration::from_secs(60), "rerun --test-receive");

    let rrd = camp.join("live.rrd");
    let first = check_live(&rrd, &camp);
    assert_eq!(first["trials_compared"], 6, "{first}");
    assert_eq!(first["trials_scored"], 6, "{first}");
    assert_eq!(first["generations_sent"], 2, "{first}");

    // Run again (nothing left to record), streaming to a port where nothing listens: it
    // ends as before, with a warning, and the file still holds the first run's recordings.
    let o = campaign(&camp, &["--live", &viewer_url(free_port())])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning: live view: no viewer was reached"),
        "{}",
        stderr(&o)
    );
    let again = check_live(&rrd, &camp);
    assert_eq!(again["trials_compared"], 6, "{again}");
    assert_eq!(again["campaign_recordings"], 2, "one per run: {again}");
}

#[test]
fn without_a_viewer_a_live_campaign_scores_as_without_live_and_watch_writes_nothing_in_the_folder()
{
    let dir = tempfile::tempdir().unwrap();
    // Same folder name (the campaign's name is in its tables), different parents.
    let plain = dir.path().join("a").join("pen1");
    let live = dir.path().join("b").join("pen1");
    std::fs::create_dir_all(plain.parent().unwrap()).unwrap();
    std::fs::create_dir_all(live.parent().unwrap()).unwrap();

    // The plain campaign, watched from another process; beside it, one streaming to a port
    // where nothing listens.
    let port = free_port();
    let rx = rerun_receiver(port);
    let plain_run = campaign(&plain, &[]).spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !plain.join("campaign.json").is_file() {
        assert!(Instant::now() < deadline, "the campaign never started");
        std::thread::sleep(Duration::from_millis(50));
    }
    let watch = Command::new(bin("softspin"))
        .arg("watch")
        .arg(&plain)
        .args(["--live", &viewer_url(port)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let o = campaign(&live, &["--live", &viewer_url(free_port())])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning: live view: no viewer was reached"),
        "{}",
        stderr(&o)
    );
    wait_ok(plain_run, Duration::from_secs(600), "the watched campaign");
    let w = wait_ok(watch, Duration::from_secs(120), "softspin watch");
    assert!(stderr(&w).contains("2 generation(s)"), "{}", stderr(&w));
    wait_ok(rx, Duration::from_secs(60), "rerun --test-receive");

    for g in ["gen000", "gen001"] {
        // Every column but the trial files' paths (under two different folders).
        let rows = |camp: &Path| {
            let mut rows = softspin_analysis::score::tables::read_trial_rows(
                &camp.join(g).join("scores.parquet"),
            )
            .unwrap();
            for r in &mut rows {
                r.path.clear();
            }
            rows
        };
        assert_eq!(rows(&plain), rows(&live), "{g}: scores differ with --live");
    }
    // The watched folder holds what the campaign wrote and nothing else: the same files as
    // the other campaign's, less its live file.
    let mut want = files(&live);
    want.retain(|f| f != "live.rrd");
    assert_eq!(files(&plain), want);
}

#[test]
fn a_viewer_killed_mid_campaign_costs_a_warning_never_a_trial() {
    let dir = tempfile::tempdir().unwrap();
    let camp = dir.path().join("pen1");
    let port = free_port();
    let mut viewer = rerun_receiver(port);
    let mut run = campaign(&camp, &["--live", &viewer_url(port)])
        .spawn()
        .unwrap();
    // Killed once the first generation is scored and being sent.
    let deadline = Instant::now() + Duration::from_secs(300);
    while !camp.join("gen000").join("scores.parquet").is_file() {
        assert!(Instant::now() < deadline, "generation 0 never scored");
        assert!(
            run.try_wait().unwrap().is_none(),
            "the campaign ended early"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    kill_group(&mut viewer);
    // The viewer is gone: nothing listens on its port any more.
    let gone_by = Instant::now() + Duration::from_secs(10);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
        assert!(
            Instant::now() < gone_by,
            "the viewer still listens after its kill"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let deadline = Instant::now() + Duration::from_secs(600);
    while run.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "the campaign never ended");
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(camp.join("gen001").join("scores.parquet").is_file());
    let rrd = camp.join("live.rrd");
    let v = check_live(&rrd, &camp);
    assert_eq!(v["trials_compared"], 6, "{v}");
}

#[test]
fn table1_with_live_follows_each_run_to_the_viewer_and_tees_each_runs_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t1");
    let port = free_port();
    let rx = rerun_receiver(port);
    // Scored from the simulator's truth (nothing recorded): the runs' curves, quickly.
    let o = Command::new(bin("softspin"))
        .args([
            "table1",
            "--score",
            "seen",
            "--generations",
            "2",
            "--popsize",
            "3",
        ])
        .args(["--trials", "2", "--live", &viewer_url(port), "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(!err.contains("warning: live view"), "{err}");
    wait_ok(rx, Duration::from_secs(60), "rerun --test-receive");
    // Every campaign and evaluation of the table was followed, each into its own file.
    let runs: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    assert_eq!(runs.len(), 22, "{runs:?}");
    for run in &runs {
        assert!(
            run.join("live.rrd").is_file(),
            "{} has no live.rrd",
            run.display()
        );
    }
    for obj in ["pen1", "screwdriver"] {
        let camp = out.join(format!("full-{obj}"));
        let v = check_live(&camp.join("live.rrd"), &camp);
        assert_eq!(v["generations_sent"], 2, "{obj}: {v}");
        assert_eq!(v["campaign_recordings"], 1, "{obj}: {v}");
    }
}
