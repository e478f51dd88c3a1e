//! The analysis binary, `softspin`.

use crate::common::*;

#[test]
fn inspect_reports_topics_duration_and_action_of_finished_and_cut_trials() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    write_plan(
        &plan,
        "brush",
        &[("c7", [-14.0, 1.0, 16.0, 0.0, 0.0, 0.0], 0.35, 18.0)],
    );
    let out = dir.path().join("t");
    record("brush", &plan, &out, 0);
    let trial = out.join("c7.mcap");
    let o = run("softspin", &["inspect", trial.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("complete (summary present), 4.000 s"),
        "{text}"
    );
    assert!(
        text.contains("/camera/depth/image_raw      foxglove.RawImage                  120"),
        "{text}"
    );
    assert!(text.contains("object brush"), "{text}");
    assert!(text.contains("d = 0.35 s, g = 18 mm"), "{text}");

    // A recording cut short (as by a crash) still shows what it holds.
    let bytes = std::fs::read(&trial).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let o = run("softspin", &["inspect", cut.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("UNFINISHED: no summary"), "{text}");
    assert!(text.contains("/camera/color/image_raw"), "{text}");
}

#[test]
fn inspect_refuses_a_file_that_is_not_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("notes.mcap");
    std::fs::write(&bad, "just some text").unwrap();
    let o = run("softspin", &["inspect", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("notes.mcap") && e.contains("not an MCAP file"),
        "{e}"
    );
}
