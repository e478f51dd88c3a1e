//! Shards of a trial list for cluster array jobs: which trials the I-th of N tasks scores,
//! where its tables go, and where I and N come from (`--shard I/N`, Slurm's array variables,
//! or a Kubernetes Indexed Job's completion index).
//!
//! The rule: the trial list is what `softspin score` finds for the same paths (every `.mcap`
//! under them, sorted by path), and the trial at position `k` belongs to shard `k mod N`.
//! Sorting by path needs no file to be read (a content hash would make every task read every
//! trial of the whole list); striding spreads each folder's trials (a campaign's generations,
//! whose lengths differ) over all shards, shard sizes differ by at most one, and the merged
//! table is the single-machine table again by interleaving the shards. The list's fingerprint
//! (each trial's path relative to the argument it was found under, and its size) is stored
//! in every shard, so shards of another list are refused when merged, even when the folder is
//! mounted elsewhere on other nodes.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::score::batch::{FindError, find_trials};

/// The `index`-th (from 0) of `count` shards of a trial list.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Shard {
    /// Which shard, from 0.
    pub index: usize,
    /// How many shards the list is split into (at least 1).
    pub count: usize,
}

/// Why the shard could not be worked out.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    /// `--shard` is not `I/N` with `0 <= I < N`.
    #[error("shard {text:?} is not I/N with 0 <= I < N (e.g. 3/16: the fourth of 16 shards)")]
    Syntax {
        /// What was given.
        text: String,
    },
    /// A scheduler variable is not a number.
    #[error("{variable}={value:?} is not a whole number")]
    Variable {
        /// The environment variable.
        variable: &'static str,
        /// Its value.
        value: String,
    },
    /// The index from the scheduler is not below the shard count.
    #[error(
        "{variable}={index} is not below the shard count {count} ({count_from}); array task ids \
         must run from 0 to N-1 (sbatch --array=0-{last}), and a resubmitted task needs the \
         whole array's count: set SOFTSPIN_SHARD_COUNT or --shard-count"
    )]
    IndexTooLarge {
        /// The variable that gave the index.
        variable: &'static str,
        /// The index.
        index: usize,
        /// The count.
        count: usize,
        /// Where the count came from.
        count_from: String,
        /// `count - 1`, for the message.
        last: usize,
    },
    /// The count cannot be taken from the Slurm array: it does not run from 0 to N-1 in
    /// steps of 1 (a resubmission of some of its tasks, or another numbering).
    #[error(
        "the Slurm array runs {min}..={max} in steps of {step} ({tasks} task(s)), not 0..=N-1: \
         shards need the whole array's count; set SOFTSPIN_SHARD_COUNT or --shard-count to it"
    )]
    PartialArray {
        /// `SLURM_ARRAY_TASK_MIN`.
        min: usize,
        /// `SLURM_ARRAY_TASK_MAX`.
        max: usize,
        /// `SLURM_ARRAY_TASK_STEP`.
        step: usize,
        /// `SLURM_ARRAY_TASK_COUNT`.
        tasks: usize,
    },
    /// A Kubernetes completion index without a count.
    #[error(
        "JOB_COMPLETION_INDEX={index} is set but not the shard count: set SOFTSPIN_SHARD_COUNT \
         to the Job's completions (or pass --shard-count)"
    )]
    NoCount {
        /// The index.
        index: usize,
    },
}

/// Environment variables that can give the shard count (besides Slurm's own).
pub const SHARD_COUNT_VARIABLE: &str = "SOFTSPIN_SHARD_COUNT";

impl Shard {
    /// Parses `I/N` (`0 <= I < N`).
    pub fn parse(text: &str) -> Result<Shard, ShardError> {
        let syntax = || ShardError::Syntax { text: text.into() };
        let (i, n) = text.split_once('/').ok_or_else(syntax)?;
        let index: usize = i.trim().parse().map_err(|_| syntax())?;
        let count: usize = n.trim().parse().map_err(|_| syntax())?;
        if count == 0 || index >= count {
            return Err(syntax());
        }
        Ok(Shard { index, count })
    }

    /// The shard a scheduler gives this process, read through `var` (the environment):
    /// `SLURM_ARRAY_TASK_ID` (count: `count`, else `SOFTSPIN_SHARD_COUNT`, else
    /// `SLURM_ARRAY_TASK_COUNT` when the array runs 0..N-1), else `JOB_COMPLETION_INDEX`
    /// (count: `count`, else `SOFTSPIN_SHARD_COUNT`). `None` when neither index is set; with
    /// the shard, a sentence saying where it came from, for the console.
    pub fn from_scheduler(
        var: &dyn Fn(&str) -> Option<String>,
        count: Option<usize>,
    ) -> Result<Option<(Shard, String)>, ShardError> {
        let number = |variable: &'static str| -> Result<Option<usize>, ShardError> {
            match var(variable).filter(|v| !v.trim().is_empty()) {
                None => Ok(None),
                Some(value) => value
                    .trim()
                    .parse()
                    .map(Some)
                    .map_err(|_| ShardError::Variable { variable, value }),
            }
        };
        let given_count = || -> Result<Option<(usize, String)>, ShardError> {
            if let Some(n) = count {
                return Ok(Some((n, format!("--shard-count {n}"))));
            }
            Ok(number(SHARD_COUNT_VARIABLE)?.map(|n| (n, format!("{SHARD_COUNT_VARIABLE}={n}"))))
        };
        let (variable, index, (count, count_from)) =
            if let Some(index) = number("SLURM_ARRAY_TASK_ID")? {
                let counted = match given_count()? {
                    Some(c) => c,
                    None => {
                        let tasks = number("SLURM_ARRAY_TASK_COUNT")?.unwrap_or(0);
                        let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
                        let max = number("SLURM_ARRAY_TASK_MAX")?.unwrap_or(index);
                        let step = number("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1);
                        if tasks == 0 || min != 0 || step != 1 || max + 1 != tasks {
                            return Err(ShardError::PartialArray {
                                min,
                                max,
                                step,
                                tasks,
                            });
                        }
                        (tasks, format!("SLURM_ARRAY_TASK_COUNT={tasks}"))
                    }
                };
                ("SLURM_ARRAY_TASK_ID", index, counted)
            } else if let Some(index) = number("JOB_COMPLETION_INDEX")? {
                let counted = given_count()?.ok_or(ShardError::NoCount { index })?;
                ("JOB_COMPLETION_INDEX", index, counted)
            } else {
                return Ok(None);
            };
        if count == 0 || index >= count {
            return Err(ShardError::IndexTooLarge {
                variable,
                index,
                count,
                count_from,
                last: count.saturating_sub(1),
            });
        }
        let shard = Shard { index, count };
        Ok(Some((
            shard,
            format!("shard {shard} from {variable}={index} and {count_from}"),
        )))
    }

    /// Positions in a list of `total` trials that belong to this shard, in list order.
    pub fn positions(&self, total: usize) -> impl Iterator<Item = usize> + use<> {
        (self.index..total).step_by(self.count.max(1))
    }

    /// How many of `total` trials belong to this shard.
    pub fn len_of(&self, total: usize) -> usize {
        self.positions(total).count()
    }

    /// This shard's items of a list, in list order.
    pub fn select<T: Clone>(&self, list: &[T]) -> Vec<T> {
        self.positions(list.len())
            .map(|k| list[k].clone())
            .collect()
    }

    /// The shard's table beside `path`: `scores.parquet` becomes
    /// `scores.shard-0003-of-0016.parquet`.
    pub fn table_path(&self, path: &Path) -> PathBuf {
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let name = match path.extension() {
            Some(ext) => format!("{stem}.{}.{}", self.tag(), ext.to_string_lossy()),
            None => format!("{stem}.{}", self.tag()),
        };
        path.with_file_name(name)
    }

    /// `shard-0003-of-0016`.
    pub fn tag(&self) -> String {
        format!("shard-{:04}-of-{:04}", self.index, self.count)
    }

    /// The shard named in a table's file name (`NAME.shard-0003-of-0016.parquet`), if any.
    pub fn from_table_name(name: &str) -> Option<Shard> {
        let at = name.rfind(".shard-")?;
        let rest = &name[at + ".shard-".len()..];
        let (tag, _ext) = rest.split_once('.').unwrap_or((rest, ""));
        let (i, n) = tag.split_once("-of-")?;
        let (index, count) = (i.parse().ok()?, n.parse().ok()?);
        (index < count).then_some(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The trials `softspin score` finds under some paths, with the list's fingerprint.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialList {
    /// The trial files, sorted (as [`find_trials`] finds them).
    pub paths: Vec<PathBuf>,
    /// Hex SHA-256 over each trial's path relative to the argument it was found under and
    /// its size, in list order.
    pub fingerprint: String,
}

impl TrialList {
    /// Finds the trials under `roots` and fingerprints the list (no trial is read: only
    /// names and sizes).
    pub fn find(roots: &[PathBuf]) -> Result<TrialList, FindError> {
        let paths = find_trials(roots)?;
        let mut h = Sha256::new();
        for p in &paths {
            let relative = relative_name(roots, p);
            let size = std::fs::metadata(p).map_err(|e| FindError {
                path: p.clone(),
                message: e.to_string(),
            })?;
            h.update(relative.as_bytes());
            h.update(b"\0");
            h.update(size.len().to_string().as_bytes());
            h.update(b"\n");
        }
        let fingerprint = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
        Ok(TrialList { paths, fingerprint })
    }
}

/// `trial`'s path relative to the argument that found it: below a folder argument, the path
/// under it; a file argument, its file name.
fn relative_name(roots: &[PathBuf], trial: &Path) -> String {
    let below = roots
        .iter()
        .filter(|r| r.as_path() != trial)
        .filter_map(|r| trial.strip_prefix(r).ok())
        .min_by_key(|rel| rel.as_os_str().len());
    match below {
        Some(rel) => rel.to_string_lossy().into_owned(),
        None => trial
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| map.get(k).cloned()
    }

    #[test]
    fn every_trial_is_in_exactly_one_shard_and_sizes_differ_by_at_most_one() {
        for total in [0, 1, 5, 12, 16, 17] {
            for count in 1..=6 {
                let mut seen = vec![0; total];
                let mut sizes = Vec::new();
                for index in 0..count {
                    let s = Shard { index, count };
                    let p: Vec<_> = s.positions(total).collect();
                    assert_eq!(p.len(), s.len_of(total));
                    sizes.push(p.len());
                    for k in p {
                        seen[k] += 1;
                    }
                }
                assert!(seen.iter().all(|&n| n == 1), "{total} in {count}");
                let (lo, hi) = (sizes.iter().min(), sizes.iter().max());
                assert!(hi.unwrap_or(&0) - lo.unwrap_or(&0) <= 1);
            }
        }
    }

    #[test]
    fn shard_text_and_table_names() {
        assert_eq!(
            Shard::parse("3/16"),
            Ok(Shard {
                index: 3,
                count: 16
            })
        );
        for bad in ["16/16", "3", "-1/4", "a/b", "0/0", "1/2/3"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let s = Shard {
            index: 3,
            count: 16,
        };
        assert_eq!(
            s.table_path(Path::new("out/scores.parquet")),
            Path::new("out/scores.shard-0003-of-0016.parquet")
        );
        assert_eq!(
            Shard::from_table_name("scores.shard-0003-of-0016.parquet"),
            Some(s)
        );
        assert_eq!(Shard::from_table_name("scores.parquet"), None);
        assert_eq!(Shard::from_table_name("x.shard-0016-of-0016.parquet"), None);
    }

    #[test]
    fn the_shard_comes_from_slurm_or_kubernetes_variables() {
        let slurm = env(&[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "3"),
        ]);
        let (s, from) = Shard::from_scheduler(&slurm, None).unwrap().unwrap();
        assert_eq!(s, Shard { index: 2, count: 4 });
        assert!(from.contains("SLURM_ARRAY_TASK_ID=2"), "{from}");
        // A resubmitted index alone: the array's own count is 1, so it needs the whole count.
        let resubmitted = env(&[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "1"),
            ("SLURM_ARRAY_TASK_MIN", "2"),
            ("SLURM_ARRAY_TASK_MAX", "2"),
        ]);
        let e = Shard::from_scheduler(&resubmitted, None).unwrap_err();
        assert!(e.to_string().contains("SOFTSPIN_SHARD_COUNT"), "{e}");
        let (s, _) = Shard::from_scheduler(&resubmitted, Some(4))
            .unwrap()
            .unwrap();
        assert_eq!(s, Shard { index: 2, count: 4 });
        let k8s = env(&[("JOB_COMPLETION_INDEX", "5"), ("SOFTSPIN_SHARD_COUNT", "8")]);
        let (s, from) = Shard::from_scheduler(&k8s, None).unwrap().unwrap();
        assert_eq!(s, Shard { index: 5, count: 8 });
        assert!(from.contains("SOFTSPIN_SHARD_COUNT=8"), "{from}");
        let no_count = env(&[("JOB_COMPLETION_INDEX", "5")]);
        assert!(matches!(
            Shard::from_scheduler(&no_count, None),
            Err(ShardError::NoCount { index: 5 })
        ));
        let too_large = env(&[("JOB_COMPLETION_INDEX", "8"), ("SOFTSPIN_SHARD_COUNT", "8")]);
        assert!(matches!(
            Shard::from_scheduler(&too_large, None),
            Err(ShardError::IndexTooLarge { .. })
        ));
        assert_eq!(Shard::from_scheduler(&env(&[]), None), Ok(None));
        let junk = env(&[("SLURM_ARRAY_TASK_ID", "x")]);
        assert!(matches!(
            Shard::from_scheduler(&junk, None),
            Err(ShardError::Variable { .. })
        ));
    }

    #[test]
    fn the_fingerprint_is_the_same_where_the_folder_is_mounted_elsewhere() {
        let a = tempfile::tempdir().unwrap();
        let b = tempfile::tempdir().unwrap();
        for dir in [a.path(), b.path()] {
            std::fs::create_dir_all(dir.join("g0")).unwrap();
            std::fs::write(dir.join("g0/t1.mcap"), b"one").unwrap();
            std::fs::write(dir.join("t0.mcap"), b"zero").unwrap();
        }
        let la = TrialList::find(&[a.path().to_path_buf()]).unwrap();
        let lb = TrialList::find(&[b.path().to_path_buf()]).unwrap();
        assert_eq!(la.paths.len(), 2);
        assert_eq!(la.fingerprint, lb.fingerprint);
        std::fs::write(b.path().join("t0.mcap"), b"zero, re-recorded").unwrap();
        let changed = TrialList::find(&[b.path().to_path_buf()]).unwrap();
        assert_ne!(la.fingerprint, changed.fingerprint);
        std::fs::write(b.path().join("t2.mcap"), b"two").unwrap();
        let more = TrialList::find(&[b.path().to_path_buf()]).unwrap();
        assert_ne!(changed.fingerprint, more.fingerprint);
    }
}
