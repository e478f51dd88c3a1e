//! Arguments that make no sense are refused with a message naming the argument and a non-zero
//! exit, before anything is written; a command never names a file it did not write.

use crate::common::*;

/// Runs `name args`, asserts it is refused (exit 2, clap's) with a message naming `arg`.
fn assert_refused(name: &str, args: &[&str], arg: &str) -> String {
    let o = run(name, args);
    let e = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{name} {args:?} was accepted:\n{e}"
    );
    assert!(
        e.contains(arg) && e.contains("invalid value '0'"),
        "{name} {args:?}: {e}"
    );
    e
}

#[test]
fn init_plan_refuses_zero_trials() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let p = plan.to_str().unwrap();
    assert_refused(
        "softspin-record",
        &["init-plan", "--object", "pen1", "--trials", "0", "--out", p],
        "--trials",
    );
    assert!(!plan.exists(), "a plan was written");
    // One trial is fine, and is what the plan holds.
    TestCommand::new("softspin-record")
        .args(["init-plan", "--object", "pen1", "--trials", "1", "--out", p])
        .assert_ok();
    let text = std::fs::read_to_string(&plan).unwrap();
    assert_eq!(text.matches("\"id\"").count(), 1, "{text}");
}

#[test]
fn campaign_refuses_zero_generations_and_claims_no_best_json() {
    let dir = tempfile::tempdir().unwrap();
    let camp = dir.path().join("c0");
    let e = assert_refused(
        "softspin",
        &[
            "campaign",
            "--object",
            "pen1",
            "--generations",
            "0",
            "--out",
            camp.to_str().unwrap(),
        ],
        "--generations",
    );
    assert!(!e.contains("best.json"), "{e}");
    assert!(!camp.exists(), "the campaign folder was made");
}

#[test]
fn score_refuses_zero_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let trial = dir.path().join("t.mcap");
    std::fs::write(&trial, "not read").unwrap();
    let out = dir.path().join("s.csv");
    assert_refused(
        "softspin",
        &[
            "score",
            trial.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--jobs",
            "0",
        ],
        "--jobs",
    );
    assert!(!out.exists(), "a table was written");
}

#[test]
fn segment_refuses_zero_frames() {
    let dir = tempfile::tempdir().unwrap();
    let trial = dir.path().join("t.mcap");
    std::fs::write(&trial, "not read").unwrap();
    let out = dir.path().join("masks");
    assert_refused(
        "softspin",
        &[
            "segment",
            trial.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--frames",
            "0",
        ],
        "--frames",
    );
    assert!(!out.exists(), "an output folder was made");
}
