//! Twelve simulated trials recorded once and shared by the shard, merge, cache and Slurm
//! tests, with a single-machine `softspin score` of them (its tables and its warm mask cache).
//!
//! They live in the target folder (`softspin-test-fixtures/`), keyed by the binaries that
//! made them (size and modification time), so a run of the suite records them once and a
//! rebuilt recorder or scorer makes them afresh; stale sets are removed. Each is built in a
//! temporary folder and renamed into place, so a killed run leaves none half made.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::common::*;

/// Trials in the shared set.
pub const TRIALS: usize = 12;

/// The shared set.
pub struct Shared {
    /// The trial folder (`t00.mcap` .. `t11.mcap`).
    pub trials: PathBuf,
    /// The single-machine run's mask cache (warm: every trial in it).
    pub cache: PathBuf,
    /// The single-machine per-trial table of `trials` (scored with the shipped model and
    /// default settings, from a cold cache).
    pub scores: PathBuf,
    /// Its per-frame table.
    pub frames: PathBuf,
}

fn fixtures_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("softspin-test-fixtures")
}

/// A short key for a binary: its size and modification time.
fn binary_key(name: &str) -> String {
    let m = std::fs::metadata(bin(name)).unwrap();
    let t = m
        .modified()
        .unwrap()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    format!("{:x}-{:x}", m.len(), t)
}

/// `dir/PREFIX-KEY`, made by `make` in a temporary folder if it is not there yet; other
/// `PREFIX-*` folders are removed.
pub fn keyed(dir: &Path, prefix: &str, key: &str, make: impl FnOnce(&Path)) -> PathBuf {
    let done = dir.join(format!("{prefix}-{key}"));
    if !done.exists() {
        std::fs::create_dir_all(dir).unwrap();
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(&format!("{prefix}-")) || name.starts_with(&format!(".{prefix}-")) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
        let tmp = dir.join(format!(".{prefix}-{key}.{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        make(&tmp);
        std::fs::rename(&tmp, &done).unwrap();
    }
    done
}

/// The plan's actions: around a spin pen 1 completes, some further off (failures).
fn candidates() -> Vec<(String, [f64; 6], f64, f64)> {
    let (s, d, g) = GOOD_PEN1;
    (0..TRIALS)
        .map(|i| {
            let mut s = s;
            s[0] += [0.0, 3.0, 6.0, 12.0][i % 4];
            s[2] += [0.0, -6.0, 4.0][i % 3];
            (format!("t{i:02}"), s, d + 0.05 * (i % 2) as f64, g)
        })
        .collect()
}

/// The shared set, made on first use.
pub fn shared() -> &'static Shared {
    static SHARED: OnceLock<Shared> = OnceLock::new();
    SHARED.get_or_init(|| {
        let dir = fixtures_dir();
        let record_key = binary_key("softspin-record");
        let trials = keyed(&dir, "trials", &record_key, |tmp| {
            let plan = tmp.join("plan.json");
            let cands = candidates();
            let cands: Vec<(&str, [f64; 6], f64, f64)> = cands
                .iter()
                .map(|(id, s, d, g)| (id.as_str(), *s, *d, *g))
                .collect();
            write_plan(&plan, "pen1", &cands);
            record("pen1", &plan, &tmp.join("trials"), 19);
            std::fs::remove_file(&plan).unwrap();
        })
        .join("trials");
        let score_key = format!("{}-{record_key}", binary_key("softspin"));
        let scored = keyed(&dir, "scored", &score_key, |tmp| {
            let o = score(
                &[&trials],
                &tmp.join("scores.parquet"),
                &[
                    "--frames",
                    tmp.join("frames.parquet").to_str().unwrap(),
                    "--cache",
                    tmp.join("cache").to_str().unwrap(),
                    "--no-shard",
                ],
            );
            assert!(o.status.success(), "{}", stderr(&o));
        });
        Shared {
            trials,
            cache: scored.join("cache"),
            scores: scored.join("scores.parquet"),
            frames: scored.join("frames.parquet"),
        }
    })
}

/// The trial files of the shared set, sorted.
pub fn trial_files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(&shared().trials)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    v.sort();
    assert_eq!(v.len(), TRIALS);
    v
}

/// A Parquet table as a polars frame.
pub fn read_parquet(path: &Path) -> polars::prelude::DataFrame {
    use polars::prelude::*;
    let f = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    ParquetReader::new(f).finish().unwrap()
}

/// Asserts two tables hold the same rows in the same order (nulls equal).
pub fn assert_same_table(a: &Path, b: &Path) {
    let (x, y) = (read_parquet(a), read_parquet(b));
    assert_eq!(x.shape(), y.shape(), "{} vs {}", a.display(), b.display());
    assert!(
        x.equals_missing(&y),
        "{} and {} differ:\n{x}\n{y}",
        a.display(),
        b.display()
    );
}
