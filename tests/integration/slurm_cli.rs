//! `scripts/slurm/score-array.sbatch` on a real Slurm: Debian's slurmctld, slurmd
//! and munged started on this machine by `scripts/slurm/local-cluster.sh` (one node, this
//! machine's CPUs). An array of 4 tasks over the 12 shared trials, merged, equals one
//! machine's tables; a task cancelled mid-shard and resubmitted alone gives the same table.
//! Where the daemons cannot run (no Slurm installed, not root), the tests say why and skip.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use crate::common::*;
use crate::shared_trials::{assert_same_table, shared};

/// One Slurm test at a time: they share the node's two CPUs.
static CLUSTER: Mutex<()> = Mutex::new(());

/// The local cluster's `slurm.conf`, started if need be; `None` (with the reason printed)
/// where Slurm cannot run here.
fn local_slurm() -> Option<PathBuf> {
    let script = workspace_root().join("scripts/slurm/local-cluster.sh");
    let o = Command::new(&script).arg("start").output().unwrap();
    match o.status.code() {
        Some(0) => {}
        Some(2) => {
            eprintln!("skipped: {}", stderr(&o).trim());
            return None;
        }
        _ => panic!("{} start failed:\n{}", script.display(), stderr(&o)),
    }
    let out = String::from_utf8_lossy(&o.stdout);
    let conf = out
        .lines()
        .find_map(|l| l.strip_prefix("export SLURM_CONF="))
        .unwrap_or_else(|| panic!("no SLURM_CONF in {out}"));
    Some(PathBuf::from(conf.trim()))
}

/// A Slurm command with the local cluster's configuration.
fn slurm(conf: &Path, program: &str) -> Command {
    let mut c = Command::new(program);
    c.env("SLURM_CONF", conf);
    c
}

/// `sbatch` of the score array over the shared trials into `dir` (logs `log-%a.out` unless
/// `log` says otherwise), with `options` before the script; returns the job id.
fn submit(conf: &Path, dir: &Path, options: &[&str], env: &[(&str, &str)], log: &str) -> String {
    let s = shared();
    let mut c = slurm(conf, "sbatch");
    c.arg("--parsable")
        .args(["--cpus-per-task", "1"])
        .arg(format!("--chdir={}", workspace_root().display()))
        .arg(format!("--output={}", dir.join(log).display()))
        .args(options)
        .arg(workspace_root().join("scripts/slurm/score-array.sbatch"))
        .env("SOFTSPIN_BIN", bin("softspin"))
        .env("SOFTSPIN_TRIALS", &s.trials)
        .env("SOFTSPIN_OUT", dir.join("out/scores.parquet"))
        .env("SOFTSPIN_FRAMES", dir.join("out/frames.parquet"))
        .env("SOFTSPIN_CACHE", dir.join("cache"))
        .envs(env.iter().copied());
    let o = c.output().unwrap();
    assert!(o.status.success(), "sbatch failed: {}", stderr(&o));
    let id = String::from_utf8_lossy(&o.stdout).trim().to_string();
    id.split(';').next().unwrap_or("").to_string()
}

/// Waits until no task of `job` is pending or running.
fn wait_for(conf: &Path, job: &str, limit: Duration) {
    let start = Instant::now();
    loop {
        let o = slurm(conf, "squeue")
            .args(["-h", "-j", job, "-o", "%i %T"])
            .output()
            .unwrap();
        let left = String::from_utf8_lossy(&o.stdout).trim().to_string();
        if left.is_empty() {
            return;
        }
        assert!(
            start.elapsed() < limit,
            "job {job} still has tasks after {limit:?}:\n{left}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

fn merge_into(dir: &Path) -> (PathBuf, PathBuf) {
    let merged = dir.join("merged.parquet");
    let frames = dir.join("merged-frames.parquet");
    TestCommand::new("softspin")
        .arg("merge")
        .arg(&merged)
        .arg(dir.join("out"))
        .arg("--frames")
        .arg(&frames)
        .assert_ok();
    (merged, frames)
}

/// "masks: N segmented, M from cache" of a task's log.
fn masks(log: &str) -> (usize, usize) {
    let line = log
        .lines()
        .find(|l| l.contains("masks: "))
        .unwrap_or_else(|| panic!("no summary in the log:\n{log}"));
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
fn an_array_of_four_tasks_over_twelve_trials_merges_into_the_single_machine_table() {
    let _one = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    let Some(conf) = local_slurm() else { return };
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let job = submit(
        &conf,
        dir.path(),
        &["--array=0-3", "--wait"],
        &[],
        "log-%a.out",
    );
    for i in 0..4 {
        let log = read(&dir.path().join(format!("log-{i}.out")));
        assert!(
            log.contains(&format!(
                "shard {i}/4 from SLURM_ARRAY_TASK_ID={i} and SLURM_ARRAY_TASK_COUNT=4"
            )),
            "task {i} of job {job}:\n{log}"
        );
        assert!(log.contains("ended with exit code 0"), "task {i}:\n{log}");
        assert_eq!(
            masks(&log),
            (3, 0),
            "task {i} ran the model on its 3 trials:\n{log}"
        );
    }
    let (merged, frames) = merge_into(dir.path());
    assert_same_table(&merged, &s.scores);
    assert_same_table(&frames, &s.frames);
}

#[test]
fn a_task_cancelled_mid_shard_and_resubmitted_alone_completes_the_same_table() {
    let _one = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    let Some(conf) = local_slurm() else { return };
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let job = submit(&conf, dir.path(), &["--array=0-3"], &[], "log-%a.out");
    // Cancel task 1 once it has scored one of its three trials.
    let log1 = dir.path().join("log-1.out");
    let start = Instant::now();
    while !read(&log1).contains("shard 1/4: 1/3 ") {
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "task 1 never scored a trial:\n{}",
            read(&log1)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = slurm(&conf, "scancel")
        .arg(format!("{job}_1"))
        .output()
        .unwrap();
    assert!(o.status.success(), "scancel: {}", stderr(&o));
    wait_for(&conf, &job, Duration::from_secs(900));
    let out = dir.path().join("out");
    let shard = |i: usize| out.join(format!("scores.shard-{i:04}-of-0004.parquet"));
    assert!(
        !shard(1).exists(),
        "task 1 was cancelled before it finished its shard:\n{}",
        read(&log1)
    );
    assert!(!read(&log1).contains("ended with exit code 0"));
    let times: Vec<_> = [0, 2, 3]
        .iter()
        .map(|&i| std::fs::metadata(shard(i)).unwrap().modified().unwrap())
        .collect();
    // Merging now names the missing shard.
    let o = TestCommand::new("softspin")
        .arg("merge")
        .arg(dir.path().join("early.parquet"))
        .arg(&out)
        .output();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("scores.shard-0001-of-0004.parquet"),
        "{}",
        stderr(&o)
    );

    // Resubmit only index 1, with the whole array's shard count.
    submit(
        &conf,
        dir.path(),
        &["--array=1", "--wait"],
        &[("SOFTSPIN_SHARD_COUNT", "4")],
        "again-%a.out",
    );
    let again = read(&dir.path().join("again-1.out"));
    assert!(
        again.contains("shard 1/4 from SLURM_ARRAY_TASK_ID=1 and SOFTSPIN_SHARD_COUNT=4"),
        "{again}"
    );
    assert!(again.contains("ended with exit code 0"), "{again}");
    let (segmented, cached) = masks(&again);
    assert_eq!(segmented + cached, 3, "{again}");
    assert!(
        cached >= 1,
        "the trial scored before the cancel came from the shared cache:\n{again}"
    );
    for (k, &i) in [0, 2, 3].iter().enumerate() {
        assert_eq!(
            std::fs::metadata(shard(i)).unwrap().modified().unwrap(),
            times[k],
            "shard {i} untouched"
        );
    }
    let (merged, frames) = merge_into(dir.path());
    assert_same_table(&merged, &s.scores);
    assert_same_table(&frames, &s.frames);
}
