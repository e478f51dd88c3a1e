//! `softspin viz`: the `.rrd` files of a trial and of a campaign are accepted by the Rerun
//! CLI of the matching version (`rerun rrd verify`), read back with rerun-sdk they hold the
//! expected entities, frames and the scoring tables' values, and bad inputs or outputs are
//! refused with the file and the fix named.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common::*;

/// Records one successful pen 1 trial (`spin.mcap`) into `dir/trials`.
fn record_spin(dir: &Path) -> PathBuf {
    let plan = dir.join("plan.json");
    let (s, d, g) = GOOD_PEN1;
    write_plan(&plan, "pen1", &[("spin", s, d, g)]);
    let out = dir.join("trials");
    record("pen1", &plan, &out, 3);
    out.join("spin.mcap")
}

fn rrd_verify(file: &Path) -> Output {
    Command::new(rerun_cli())
        .args(["rrd", "verify"])
        .arg(file)
        .output()
        .unwrap()
}

/// `check_viz_rrd.py` on `args`; its JSON summary (it fails on any difference).
pub(crate) fn check_rrd(args: &[&Path]) -> serde_json::Value {
    let py = Command::new(venv_python())
        .arg(workspace_root().join("tests/python/check_viz_rrd.py"))
        .args(args)
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", stderr(&py));
    serde_json::from_slice(&py.stdout).unwrap()
}

#[test]
fn a_trial_rrd_passes_rerun_verify_and_its_series_equal_the_scoring_tables() {
    let dir = tempfile::tempdir().unwrap();
    let trial = record_spin(dir.path());
    let o = run("softspin", &["viz", trial.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Default output: next to the trial.
    let rrd = trial.with_file_name("spin.rrd");
    assert!(
        rrd.is_file(),
        "{} not written: {}",
        rrd.display(),
        stderr(&o)
    );
    let v = rrd_verify(&rrd);
    assert!(
        v.status.success(),
        "rerun rrd verify refused {}: {}{}",
        rrd.display(),
        String::from_utf8_lossy(&v.stdout),
        stderr(&v)
    );
    // Colour as JPEG: the recording is smaller than the raw trial it shows.
    let (rrd_bytes, mcap_bytes) = (
        std::fs::metadata(&rrd).unwrap().len(),
        std::fs::metadata(&trial).unwrap().len(),
    );
    eprintln!("rrd {rrd_bytes} bytes, raw trial {mcap_bytes} bytes");
    assert!(
        rrd_bytes < mcap_bytes,
        "rrd {rrd_bytes} bytes, raw trial {mcap_bytes}"
    );

    let scores = dir.path().join("s.parquet");
    let frames = dir.path().join("f.parquet");
    let o = run(
        "softspin",
        &[
            "score",
            trial.to_str().unwrap(),
            "--out",
            scores.to_str().unwrap(),
            "--frames",
            frames.to_str().unwrap(),
            "--no-cache",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // The script compares every series with the tables and fails on a difference.
    let s = check_rrd(&[Path::new("trial"), &rrd, &scores, &frames]);
    assert_eq!(s["frames"], 120, "{s}");
    assert_eq!(s["images"], 120, "{s}");
    assert!(s["theta_z_compared"].as_u64().unwrap() > 100, "{s}");
    assert!(
        s["success"].as_bool().unwrap(),
        "the trial should spin: {s}"
    );
    assert!(s["has_truth"].as_bool().unwrap(), "{s}");
    assert!(s["has_blueprint"].as_bool().unwrap(), "{s}");

    // Run again: the file is ours, so it is replaced without --force.
    let o = run("softspin", &["viz", trial.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_campaign_rrd_passes_rerun_verify_with_rewards_history_and_the_best_trial() {
    let dir = tempfile::tempdir().unwrap();
    let camp = dir.path().join("vizcamp");
    let o = run(
        "softspin",
        &[
            "campaign",
            "--object",
            "pen1",
            "--generations",
            "2",
            "--popsize",
            "3",
            "--space",
            "sd",
            "--out",
            camp.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run("softspin", &["viz", camp.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("checked against state.json"),
        "the CMA-ES history should replay: {}",
        stderr(&o)
    );
    let rrd = camp.join("campaign.rrd");
    let v = rrd_verify(&rrd);
    assert!(
        v.status.success(),
        "rerun rrd verify refused {}: {}{}",
        rrd.display(),
        String::from_utf8_lossy(&v.stdout),
        stderr(&v)
    );
    let s = check_rrd(&[Path::new("campaign"), &rrd, &camp]);
    assert_eq!(s["generations"], 2, "{s}");
    assert_eq!(s["candidates"], 6, "{s}");
    // Mean and step size of generations 0, 1 and the pending 2.
    assert_eq!(s["sigma_points"], 3, "{s}");
    assert_eq!(s["mean_parameters"], 7, "{s}");
    assert_eq!(s["recordings"], 2, "campaign and best trial: {s}");
    assert_eq!(s["best_trial_frames"], 120, "{s}");
}

#[test]
fn an_existing_file_softspin_did_not_write_is_not_replaced() {
    let dir = tempfile::tempdir().unwrap();
    // The output is checked before the input is read, so any file serves as the trial here.
    let trial = dir.path().join("t.mcap");
    std::fs::write(&trial, "not read").unwrap();
    let theirs = dir.path().join("t.rrd");
    std::fs::write(&theirs, "someone's notes").unwrap();
    let o = run("softspin", &["viz", trial.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains(theirs.to_str().unwrap()) && e.contains("--force"),
        "{e}"
    );
    assert_eq!(std::fs::read_to_string(&theirs).unwrap(), "someone's notes");
    // Nor is a name that the viewer would not open.
    let o = run(
        "softspin",
        &["viz", trial.to_str().unwrap(), "--out", "x.txt"],
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains(".rrd"), "{}", stderr(&o));
}

#[test]
fn bad_inputs_are_refused_with_the_file_named_and_no_panic() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.mcap");
    let not_mcap = dir.path().join("junk.mcap");
    std::fs::write(&not_mcap, "this is not a trial").unwrap();
    let plain_dir = dir.path().join("folder");
    std::fs::create_dir_all(&plain_dir).unwrap();
    for (input, needle) in [
        (&missing, "no such file"),
        (&not_mcap, "not an MCAP file"),
        (&plain_dir, "campaign.json"),
    ] {
        let o = run("softspin", &["viz", input.to_str().unwrap()]);
        let e = stderr(&o);
        assert!(!o.status.success(), "{} accepted", input.display());
        assert!(e.contains(input.to_str().unwrap()), "{e}");
        assert!(e.contains(needle), "{e}");
        assert!(!e.contains("panicked"), "{e}");
    }
    // Nothing was left behind.
    assert!(!dir.path().join("junk.rrd").exists());
}
