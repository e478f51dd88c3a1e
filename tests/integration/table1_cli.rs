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
        .args(["--keep-trials", "none", "--out"])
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
