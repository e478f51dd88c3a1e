//! `softspin campaign`: killed between and during generations and run again, it ends with the
//! same state as an uninterrupted run; a folder of another object or space is refused.

use std::path::Path;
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
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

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
        if child.try_wait().unwrap().is_some() {
            return; // finished before the kill point: nothing to kill
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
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
