//! `softspin score --shard` and `softspin merge`: shards from the command line and
//! from scheduler variables, a finished shard skipped, the merged table equal to one
//! machine's, every refusal of `merge` naming its files, and the mask cache shared by
//! processes scoring the same trials at once.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common::*;
use crate::shared_trials::{TRIALS, assert_same_table, shared, trial_files};

/// `softspin score` of the shared trials as shard `shard` into `out` (shard tables beside
/// it), with the shared warm cache unless `extra` names another.
fn score_shard(shard: &str, out: &Path, extra: &[&str]) -> Output {
    let s = shared();
    let mut args = vec!["--shard", shard];
    if !extra.contains(&"--cache") {
        args.extend(["--cache", s.cache.to_str().unwrap()]);
    }
    args.extend(extra);
    score(&[&s.trials], out, &args)
}

/// The four shards of the shared trials in `dir` (scores.shard-000I-of-0004.parquet).
fn four_shards(dir: &Path) -> PathBuf {
    let out = dir.join("scores.parquet");
    for i in 0..4 {
        let o = score_shard(&format!("{i}/4"), &out, &[]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    out
}

fn shard_file(dir: &Path, i: usize, n: usize) -> PathBuf {
    dir.join(format!("scores.shard-{i:04}-of-{n:04}.parquet"))
}

fn merge(out: &Path, inputs: &[&Path]) -> Output {
    TestCommand::new("softspin")
        .arg("merge")
        .arg(out)
        .args(inputs)
        .output()
}

/// Asserts `merge` was refused (exit 1), wrote nothing, and its message names every one of
/// `names` and says `what`; returns the message.
fn assert_refused(o: &Output, out: &Path, what: &str, names: &[&Path]) -> String {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(!out.exists(), "a refused merge writes nothing");
    assert!(e.contains(what), "says {what:?}: {e}");
    for n in names {
        assert!(
            e.contains(&n.display().to_string()),
            "names {}: {e}",
            n.display()
        );
    }
    e
}

#[test]
fn shards_merge_into_the_single_machine_tables_and_a_finished_shard_is_skipped() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scores.parquet");
    let frames = dir.path().join("frames.parquet");
    let fr = frames.to_str().unwrap();
    for i in 0..3 {
        let o = score_shard(&format!("{i}/3"), &out, &["--frames", fr]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(
            stderr(&o).contains(&format!("shard {i}/3: scored 4 trial(s)")),
            "{}",
            stderr(&o)
        );
    }
    assert!(!out.exists(), "shards write only their own tables");
    // Run again: nothing to do, nothing rewritten.
    let first = shard_file(dir.path(), 1, 3);
    let before = std::fs::metadata(&first).unwrap().modified().unwrap();
    let o = score_shard("1/3", &out, &["--frames", fr]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("finished earlier"), "{}", stderr(&o));
    assert_eq!(
        std::fs::metadata(&first).unwrap().modified().unwrap(),
        before
    );
    // Another lambda is another shard's work: not skipped.
    let config = dir.path().join("lambda.toml");
    std::fs::write(&config, "lambda = 3.0\n").unwrap();
    let other = dir.path().join("other/scores.parquet");
    std::fs::create_dir_all(other.parent().unwrap()).unwrap();
    let other_frames = dir.path().join("other/frames.parquet");
    let o = score_shard(
        "1/3",
        &other,
        &[
            "--config",
            config.to_str().unwrap(),
            "--frames",
            other_frames.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("finished earlier"), "{}", stderr(&o));
    // Nor is a shard whose trials table is there but not its frames table.
    std::fs::remove_file(dir.path().join("frames.shard-0002-of-0003.parquet")).unwrap();
    let o = score_shard("2/3", &out, &["--frames", fr]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("finished earlier"), "{}", stderr(&o));

    let merged = dir.path().join("merged.parquet");
    let merged_frames = dir.path().join("merged-frames.parquet");
    TestCommand::new("softspin")
        .arg("merge")
        .arg(&merged)
        .arg(dir.path())
        .arg("--frames")
        .arg(&merged_frames)
        .assert_ok();
    assert_same_table(&merged, &s.scores);
    assert_same_table(&merged_frames, &s.frames);
    assert_eq!(
        crate::shared_trials::read_parquet(&merged).height(),
        TRIALS,
        "every trial once"
    );
}

#[test]
fn the_shard_comes_from_slurm_or_kubernetes_variables_and_is_printed_at_start() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scores.parquet");
    let run = |vars: &[(&str, &str)]| -> Output {
        let mut c = Command::new(bin("softspin"));
        c.arg("score")
            .arg(&s.trials)
            .arg("--out")
            .arg(&out)
            .arg("--cache")
            .arg(&s.cache);
        for k in [
            "SLURM_ARRAY_TASK_ID",
            "SLURM_ARRAY_TASK_COUNT",
            "SLURM_ARRAY_TASK_MIN",
            "SLURM_ARRAY_TASK_MAX",
            "SLURM_ARRAY_TASK_STEP",
            "JOB_COMPLETION_INDEX",
            "SOFTSPIN_SHARD_COUNT",
        ] {
            c.env_remove(k);
        }
        c.envs(vars.iter().copied()).output().unwrap()
    };
    let o = run(&[
        ("SLURM_ARRAY_TASK_ID", "2"),
        ("SLURM_ARRAY_TASK_COUNT", "4"),
        ("SLURM_ARRAY_TASK_MIN", "0"),
        ("SLURM_ARRAY_TASK_MAX", "3"),
    ]);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert!(
        e.lines()
            .next()
            .unwrap_or("")
            .contains("shard 2/4 from SLURM_ARRAY_TASK_ID=2 and SLURM_ARRAY_TASK_COUNT=4"),
        "printed first: {e}"
    );
    let rows =
        softspin_analysis::score::tables::read_trial_rows(&shard_file(dir.path(), 2, 4)).unwrap();
    let files = trial_files();
    let want: Vec<String> = [2, 6, 10]
        .iter()
        .map(|&k| files[k].display().to_string())
        .collect();
    let got: Vec<String> = rows.iter().map(|r| r.path.clone()).collect();
    assert_eq!(got, want, "positions 2, 6, 10 of the sorted list");

    // A resubmitted index alone: the count must be given, and is used.
    let o = run(&[
        ("SLURM_ARRAY_TASK_ID", "3"),
        ("SLURM_ARRAY_TASK_COUNT", "1"),
        ("SLURM_ARRAY_TASK_MIN", "3"),
        ("SLURM_ARRAY_TASK_MAX", "3"),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("SOFTSPIN_SHARD_COUNT"),
        "{}",
        stderr(&o)
    );
    assert!(!shard_file(dir.path(), 3, 4).exists());
    let o = run(&[
        ("SLURM_ARRAY_TASK_ID", "3"),
        ("SLURM_ARRAY_TASK_COUNT", "1"),
        ("SLURM_ARRAY_TASK_MIN", "3"),
        ("SLURM_ARRAY_TASK_MAX", "3"),
        ("SOFTSPIN_SHARD_COUNT", "4"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(shard_file(dir.path(), 3, 4).exists());

    // Kubernetes: the completion index, the count from SOFTSPIN_SHARD_COUNT.
    let o = run(&[("JOB_COMPLETION_INDEX", "1"), ("SOFTSPIN_SHARD_COUNT", "4")]);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert!(
        e.contains("shard 1/4 from JOB_COMPLETION_INDEX=1 and SOFTSPIN_SHARD_COUNT=4"),
        "{e}"
    );
    let o = run(&[("JOB_COMPLETION_INDEX", "1")]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("SOFTSPIN_SHARD_COUNT"),
        "{}",
        stderr(&o)
    );
    // No variable: the whole list into --out itself.
    let o = run(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        softspin_analysis::score::tables::read_trial_rows(&out)
            .unwrap()
            .len(),
        TRIALS
    );
}

#[test]
fn merge_refuses_a_missing_shard_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    four_shards(dir.path());
    let gone = shard_file(dir.path(), 2, 4);
    std::fs::remove_file(&gone).unwrap();
    let out = dir.path().join("merged.parquet");
    let o = merge(&out, &[dir.path()]);
    assert_refused(&o, &out, "missing 1 of 4 shards", &[&gone]);
}

#[test]
fn merge_refuses_a_duplicated_trial_naming_both_files() {
    let dir = tempfile::tempdir().unwrap();
    four_shards(dir.path());
    let again = dir.path().join("again");
    std::fs::create_dir_all(&again).unwrap();
    let first = shard_file(dir.path(), 1, 4);
    let copy = shard_file(&again, 1, 4);
    std::fs::copy(&first, &copy).unwrap();
    let out = dir.path().join("merged.parquet");
    let o = merge(&out, &[dir.path(), &copy]);
    let e = assert_refused(&o, &out, "duplicate trials", &[&first, &copy]);
    assert!(e.contains("t01.mcap"), "names a trial: {e}");
}

#[test]
fn merge_refuses_a_shard_scored_with_another_lambda_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    four_shards(dir.path());
    let config = dir.path().join("lambda.toml");
    std::fs::write(&config, "lambda = 2.5\n").unwrap();
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    let o = score_shard(
        "2/4",
        &other.join("scores.parquet"),
        &["--config", config.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let odd = shard_file(dir.path(), 2, 4);
    std::fs::rename(shard_file(&other, 2, 4), &odd).unwrap();
    let out = dir.path().join("merged.parquet");
    let o = merge(&out, &[dir.path()]);
    let e = assert_refused(
        &o,
        &out,
        "scored with other settings",
        &[&odd, &shard_file(dir.path(), 0, 4)],
    );
    assert!(e.contains("lambda 2.5 vs 1.0"), "{e}");
}

#[test]
fn merge_refuses_a_shard_of_another_trial_list_naming_it() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    four_shards(dir.path());
    // The same folder less one trial (hard links: the same files, no copy).
    let fewer = dir.path().join("fewer");
    std::fs::create_dir_all(&fewer).unwrap();
    for f in &trial_files()[..TRIALS - 1] {
        std::fs::hard_link(f, fewer.join(f.file_name().unwrap())).unwrap();
    }
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    let o = score(
        &[&fewer],
        &other.join("scores.parquet"),
        &["--shard", "1/4", "--cache", s.cache.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let odd = shard_file(dir.path(), 1, 4);
    std::fs::rename(shard_file(&other, 1, 4), &odd).unwrap();
    let out = dir.path().join("merged.parquet");
    let o = merge(&out, &[dir.path()]);
    let e = assert_refused(&o, &out, "another trial list", &[&odd]);
    assert!(e.contains("11 trials, against 12"), "{e}");
}

#[test]
fn merge_refuses_a_shard_segmented_by_another_model_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    four_shards(dir.path());
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    let o = score_shard(
        "3/4",
        &other.join("scores.parquet"),
        &["--segmenter", "region"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let odd = shard_file(dir.path(), 3, 4);
    std::fs::rename(shard_file(&other, 3, 4), &odd).unwrap();
    let out = dir.path().join("merged.parquet");
    let o = merge(&out, &[dir.path()]);
    let e = assert_refused(&o, &out, "another model", &[&odd]);
    assert!(e.contains("region-v1"), "{e}");
}

/// The summary line's "masks: N segmented, M from cache".
fn masks(o: &Output) -> (usize, usize) {
    let e = stderr(o);
    let line = e
        .lines()
        .find(|l| l.contains("masks: "))
        .unwrap_or_else(|| panic!("no summary: {e}"));
    let after = &line[line.find("masks: ").unwrap() + 7..];
    let n: Vec<usize> = after
        .split(|c: char| !c.is_ascii_digit())
        .filter(|t| !t.is_empty())
        .take(2)
        .map(|t| t.parse().unwrap())
        .collect();
    (n[0], n[1])
}

#[test]
fn four_processes_share_one_cache_at_once_and_a_fifth_run_needs_no_model() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let files: Vec<PathBuf> = trial_files()[..8].to_vec();
    let spawn = |i: usize, extra: &[&str]| {
        let mut c = Command::new(bin("softspin"));
        c.arg("score")
            .args(&files)
            .arg("--out")
            .arg(dir.path().join(format!("run{i}.parquet")))
            .arg("--cache")
            .arg(&cache)
            .args(["--jobs", "1", "--no-shard"])
            .args(extra)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped());
        c.spawn().unwrap()
    };
    let children: Vec<_> = (0..4).map(|i| spawn(i, &[])).collect();
    let outputs: Vec<Output> = children
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .collect();
    let mut segmented = 0;
    for o in &outputs {
        assert!(o.status.success(), "{}", stderr(o));
        segmented += masks(o).0;
    }
    assert!(
        segmented > files.len(),
        "the processes raced on the same entries ({segmented} segmentations of {} trials)",
        files.len()
    );
    // Every entry whole and valid; nothing half written left.
    let mut entries = 0;
    for e in std::fs::read_dir(&cache).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains(".tmp-"), "left over: {name}");
        if let Some(key) = name.strip_suffix(".seg") {
            let loaded = softspin_analysis::score::cache::load(&cache, key);
            assert!(matches!(loaded, Ok(Some(_))), "{name}: {loaded:?}");
            entries += 1;
        }
    }
    assert_eq!(entries, files.len(), "one entry per trial");
    // The fifth run: from the cache only. Its ONNX Runtime does not exist, so any model run
    // would fail the trial; the summary says none was segmented.
    let o = spawn(4, &["--ort-lib", "/nonexistent/libonnxruntime.so"])
        .wait_with_output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(masks(&o), (0, files.len()), "{}", stderr(&o));
    for i in 1..5 {
        assert_same_table(
            &dir.path().join("run0.parquet"),
            &dir.path().join(format!("run{i}.parquet")),
        );
    }
}
