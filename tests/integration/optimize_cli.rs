//! `softspin optimize`: a generation's scores in, the next plan out; bad scores, scores of
//! another campaign and hand-edited plans are refused and leave the campaign as it was.

use std::path::Path;

use crate::common::*;

fn init(dir: &Path, name: &str, object: &str) -> std::path::PathBuf {
    let c = dir.join(name);
    let o = run(
        "softspin",
        &[
            "optimize",
            "init",
            "--object",
            object,
            "--popsize",
            "4",
            "--out",
            c.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    c
}

fn record_and_score(c: &Path, object: &str) {
    let gen0 = c.join("gen000");
    let o = run(
        "softspin-record",
        &[
            "run",
            "--object",
            object,
            "--plan",
            gen0.join("plan.json").to_str().unwrap(),
            "--out",
            gen0.join("trials").to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(
        "softspin",
        &[
            "score",
            gen0.join("trials").to_str().unwrap(),
            "--out",
            gen0.join("scores.parquet").to_str().unwrap(),
            "--no-cache",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn step_tells_scores_and_writes_the_next_plan_and_refuses_what_does_not_belong() {
    let dir = tempfile::tempdir().unwrap();
    let c = init(dir.path(), "camp", "pen2");
    // init never overwrites a campaign.
    let state0 = std::fs::read(c.join("state.json")).unwrap();
    let o = run(
        "softspin",
        &[
            "optimize",
            "init",
            "--object",
            "pen2",
            "--out",
            c.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("already holds a campaign"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(c.join("state.json")).unwrap(), state0);

    // No scores yet.
    let o = run("softspin", &["optimize", "step", c.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("scores.parquet") && stderr(&o).contains("softspin score"),
        "{}",
        stderr(&o)
    );

    // Malformed scores.
    let junk = dir.path().join("junk.parquet");
    std::fs::write(&junk, "trial_id,reward\nx,1\n").unwrap();
    let o = run(
        "softspin",
        &[
            "optimize",
            "step",
            c.to_str().unwrap(),
            "--scores",
            junk.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("junk.parquet") && stderr(&o).contains("not a scores table"),
        "{}",
        stderr(&o)
    );

    // Scores of another object's campaign.
    let other = init(dir.path(), "other", "pen3");
    record_and_score(&other, "pen3");
    let o = run(
        "softspin",
        &[
            "optimize",
            "step",
            c.to_str().unwrap(),
            "--scores",
            other.join("gen000/scores.parquet").to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("\"pen3\"") && stderr(&o).contains("\"pen2\""),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read(c.join("state.json")).unwrap(),
        state0,
        "a refused step changed the state"
    );

    // A hand-edited plan.
    let plan_path = c.join("gen000/plan.json");
    let original = std::fs::read_to_string(&plan_path).unwrap();
    let mut plan: serde_json::Value = serde_json::from_str(&original).unwrap();
    plan["candidates"][1]["action"]["grasp_offset_mm"] = serde_json::json!(3.0);
    std::fs::write(&plan_path, serde_json::to_string_pretty(&plan).unwrap()).unwrap();
    let o = run("softspin", &["optimize", "step", c.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("g000-c01") && stderr(&o).contains("instead of editing it"),
        "{}",
        stderr(&o)
    );
    std::fs::write(&plan_path, &original).unwrap();

    // The real thing.
    record_and_score(&c, "pen2");
    let o = run("softspin", &["optimize", "step", c.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let next: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(c.join("gen001/plan.json")).unwrap())
            .unwrap();
    assert_eq!(next["generation"], 1);
    let cands = next["candidates"].as_array().unwrap();
    assert_eq!(cands.len(), 4);
    for cand in cands {
        let g = cand["action"]["grasp_offset_mm"].as_f64().unwrap();
        assert!((-40.0..=40.0).contains(&g));
    }
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(c.join("best.json")).unwrap()).unwrap();
    assert_eq!(best["generation"], 0);
    assert_ne!(std::fs::read(c.join("state.json")).unwrap(), state0);
}
