//! `softspin eval`: successes of an action by label and by ground truth, with Wilson
//! intervals.

use crate::common::*;

#[test]
fn eval_reports_label_and_truth_successes_with_wilson_intervals() {
    let dir = tempfile::tempdir().unwrap();
    let action = dir.path().join("action.json");
    std::fs::write(
        &action,
        r#"{"servo_deltas_deg": [-20, 0, 14, 0, 0, 0], "catch_delay_secs": 0.4, "grasp_offset_mm": 0}"#,
    )
    .unwrap();
    let out = dir.path().join("eval");
    let o = run(
        "softspin",
        &[
            "eval",
            "--object",
            "pen1",
            "--action",
            action.to_str().unwrap(),
            "--trials",
            "3",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("pen1: 3 / 3 by the analysis label (95% Wilson 0.44..1.00)"),
        "{text}"
    );
    assert!(text.contains("pen1: 3 / 3 by ground truth"), "{text}");
    assert_eq!(std::fs::read_dir(out.join("trials")).unwrap().count(), 3);

    let o = run(
        "softspin",
        &["eval", "--object", "pen1", "--action", "best"],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("--action best needs --campaign"),
        "{}",
        stderr(&o)
    );
}
