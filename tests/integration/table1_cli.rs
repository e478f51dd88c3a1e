//! `softspin table1` end to end at a smoke-test size: every row of the paper's Table I is
//! produced, in Markdown and in the `table1.json` the report reads.

use crate::common::*;

#[test]
fn table1_smoke_run_writes_every_row_of_the_paper() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t1");
    let o = TestCommand::new("softspin")
        .args([
            "table1",
            "--generations",
            "2",
            "--popsize",
            "3",
            "--trials",
            "1",
        ])
        // The table's bookkeeping, on the camera that renders fastest.
        .args(["--camera", "ideal", "--keep-trials", "none", "--out"])
        .arg(&out)
        .assert_ok();
    let md = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert_eq!(
        String::from_utf8_lossy(&o.stdout),
        md,
        "stdout is the table"
    );
    let rows: Vec<&str> = md
        .lines()
        .filter(|l| l.starts_with("| ") && l.contains(" / "))
        .collect();
    assert_eq!(rows.len(), 14, "3 + 3 + 3 + 5 rows:\n{md}");
    for obj in ["pen1", "pen2", "pen3", "brush", "screwdriver"] {
        assert!(rows.iter().any(|r| r.contains(obj)), "no row for {obj}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table1.json")).unwrap()).unwrap();
    assert_eq!(json["popsize"], 3);
    assert_eq!(json["rows"].as_array().unwrap().len(), 14);
    // --keep-trials none: the tables stay, the 85 MB trial files go.
    let leftover = walk(&out)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .count();
    assert_eq!(leftover, 0, "trial files kept with --keep-trials none");
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// `softspin table1 --seeds K` runs the table once per seed, each in its own
/// folder exactly as `--seed S` would, and reports each row's spread over the seeds and how
/// many seeds meet its bar; run again, it reuses everything and says the same.
#[test]
fn table1_over_seeds_runs_each_seed_in_its_folder_and_reports_the_spread() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("seeds");
    let small = [
        "table1",
        "--generations",
        "2",
        "--popsize",
        "3",
        "--trials",
        "1",
        // The table's bookkeeping, on the camera that renders fastest.
        "--camera",
        "ideal",
    ];
    let first = TestCommand::new("softspin")
        .args(small)
        .args(["--seed", "4", "--seeds", "2", "--out"])
        .arg(&out)
        .assert_ok();
    let md = std::fs::read_to_string(out.join("table1-seeds.md")).unwrap();
    assert_eq!(String::from_utf8_lossy(&first.stdout), md);
    // One folder per seed, as a single-seed run writes it.
    let single = dir.path().join("single");
    TestCommand::new("softspin")
        .args(small)
        .args(["--seed", "5", "--keep-trials", "none", "--out"])
        .arg(&single)
        .assert_ok();
    assert_eq!(
        std::fs::read_to_string(out.join("seed-5/table1.md")).unwrap(),
        std::fs::read_to_string(single.join("table1.md")).unwrap(),
        "seed-5 is what `softspin table1 --seed 5` makes"
    );
    assert!(out.join("seed-4/table1.json").is_file());

    // The CSV: a line per seed and row; the Markdown's per-row figures follow from it.
    let csv = std::fs::read_to_string(out.join("table1-seeds.csv")).unwrap();
    let lines: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(lines.len(), 28, "14 rows for each of 2 seeds:\n{csv}");
    let rows: Vec<&str> = md
        .lines()
        .filter(|l| l.starts_with("| ") && l.contains(" / 1 |"))
        .collect();
    assert_eq!(rows.len(), 14, "{md}");
    for (i, row) in rows.iter().enumerate() {
        let (a, b) = (&lines[i], &lines[14 + i]);
        assert_eq!((a[0], b[0]), ("4", "5"));
        assert_eq!(a[3], b[3], "same row order in both seeds");
        let (sa, sb): (usize, usize) = (a[5].parse().unwrap(), b[5].parse().unwrap());
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        assert_eq!(cells[3], a[3], "object");
        assert_eq!(cells[5], sa.min(sb).to_string(), "min of {row}");
        assert_eq!(cells[6], sa.max(sb).to_string(), "max of {row}");
        assert_eq!(cells[7], format!("{sa} {sb}"), "per seed of {row}");
        let meets = [a[9], b[9]].iter().filter(|m| **m == "true").count();
        if a[8].is_empty() {
            assert_eq!(cells[11], "-");
        } else {
            assert_eq!(
                cells[11],
                format!("{meets} / 2"),
                "seeds meeting the bar: {row}"
            );
        }
    }
    assert!(md.contains("Every bar met: "), "{md}");
    // --keep-trials defaults to none over seeds.
    assert!(
        !walk(&out)
            .iter()
            .any(|p| p.extension().is_some_and(|e| e == "mcap")),
        "trial files kept"
    );
    // Run again: everything is reused (the evaluations too, though their trials are gone)
    // and the report is the same.
    let eval_scores = out.join("seed-4/full-pen1-eval/scores.parquet");
    let written = std::fs::metadata(&eval_scores).unwrap().modified().unwrap();
    let again = TestCommand::new("softspin")
        .args(small)
        .args(["--seed", "4", "--seeds", "2", "--out"])
        .arg(&out)
        .assert_ok();
    assert_eq!(again.stdout, first.stdout);
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(
        !err.contains(" generation ") && !err.contains("confirmation round"),
        "a finished campaign ran again:\n{err}"
    );
    assert_eq!(
        std::fs::metadata(&eval_scores).unwrap().modified().unwrap(),
        written,
        "a finished evaluation was recorded and scored again"
    );
    // Another search on the same folder is refused, naming the campaign and both settings,
    // rather than mixed into the finished campaigns.
    let other = TestCommand::new("softspin")
        .args(small)
        .args(["--seed", "4", "--seeds", "2", "--servo-step", "2"])
        .args([
            "--narrow-at-first-success",
            "0.6",
            "--restart-after",
            "0",
            "--out",
        ])
        .arg(&out)
        .assert_fails();
    let err = stderr(&other);
    assert!(
        err.contains("seed-4")
            && err.contains("servo step 1 (by servo id")
            && err.contains("servo step 2 (by servo id"),
        "{err}"
    );
    assert!(err.contains("narrowed by 0.6"), "{err}");
    assert!(
        err.contains("no restart")
            && err.contains(&format!(
                "restarted after {} generations",
                softspin_analysis::optimize::campaign::RESTART_AFTER
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(" and ")
            )),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("table1-seeds.md")).unwrap(),
        md,
        "the refused run changed the report"
    );
}
