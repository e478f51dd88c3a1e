//! `softspin merge`: the shards of a sharded `softspin score` run put back together as the
//! one table a single machine writes (rows in the trial list's order), after checking that
//! they are all there, once each, and made from the same trial list with the same settings
//! and model.

use std::path::{Path, PathBuf};

use polars::prelude::*;

use crate::score::provenance::{Provenance, ProvenanceError, TableKind, settings_differences};
use crate::score::shard::Shard;
use crate::score::tables::{TableError, read_table_with_metadata};

/// Why shards cannot be merged. Every variant names the files.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// A table could not be read.
    #[error(transparent)]
    Table(#[from] TableError),
    /// A table's softspin metadata is not valid.
    #[error(transparent)]
    Provenance(#[from] ProvenanceError),
    /// A folder could not be listed.
    #[error("cannot list {path}: {source}")]
    List {
        /// The folder.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Nothing to merge.
    #[error("no shard tables (NAME.shard-IIII-of-NNNN.parquet) among {inputs}")]
    NoShards {
        /// The inputs, as given.
        inputs: String,
    },
    /// A table that is not a shard.
    #[error(
        "{path} is not a shard table (no softspin.shard in its metadata): only tables that \
         `softspin score --shard` wrote can be merged"
    )]
    NotAShard {
        /// The table.
        path: PathBuf,
    },
    /// Shards of the split are missing.
    #[error(
        "missing {} of {count} shards: {}; score them (e.g. `sbatch --array={} ...`, or \
         `softspin score ... --shard I/{count}`) and merge again",
        missing.len(), list_paths(expected), indexes(missing)
    )]
    MissingShards {
        /// The shards not found.
        missing: Vec<Shard>,
        /// The files they would be.
        expected: Vec<PathBuf>,
        /// Shards in the split.
        count: usize,
    },
    /// Two files hold the same shard, so the same trials.
    #[error(
        "duplicate trials: {trials} (shard {shard}) are in both {} and {}; keep one of them",
        first.display(), second.display()
    )]
    DuplicateTrials {
        /// The shard both files are.
        shard: Shard,
        /// The trials they both hold (the first few).
        trials: String,
        /// One file.
        first: PathBuf,
        /// The other.
        second: PathBuf,
    },
    /// A shard scored with other settings.
    #[error(
        "{} was scored with other settings than {}: {differences}",
        path.display(), reference.display()
    )]
    OtherSettings {
        /// The shard.
        path: PathBuf,
        /// The shard it was compared with.
        reference: PathBuf,
        /// Which settings differ (this file's value, then the reference's).
        differences: String,
    },
    /// A shard segmented by another model.
    #[error(
        "{} was segmented by another model ({model}) than {} ({reference_model})",
        path.display(), reference.display()
    )]
    OtherModel {
        /// The shard.
        path: PathBuf,
        /// Its model.
        model: String,
        /// The shard it was compared with.
        reference: PathBuf,
        /// That one's model.
        reference_model: String,
    },
    /// A shard of another trial list (other trials, or the same split otherwise).
    #[error("{} is a shard of another trial list than {}: {what}", path.display(), reference.display())]
    OtherTrialList {
        /// The shard.
        path: PathBuf,
        /// The shard it was compared with.
        reference: PathBuf,
        /// What differs.
        what: String,
    },
    /// A shard without the rows its metadata promises.
    #[error(
        "{path}: shard {shard} of {total} trials should hold {expected} rows, it holds {rows}",
        path = path.display()
    )]
    RowCount {
        /// The shard.
        path: PathBuf,
        /// Which.
        shard: Shard,
        /// Trials in the list.
        total: usize,
        /// Rows it should hold.
        expected: usize,
        /// Rows it holds.
        rows: usize,
    },
    /// polars could not put the tables together.
    #[error("cannot merge {path}: {source}", path = path.display())]
    Polars {
        /// The shard being added.
        path: PathBuf,
        /// What polars said.
        #[source]
        source: PolarsError,
    },
}

fn list_paths(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

fn indexes(shards: &[Shard]) -> String {
    shards
        .iter()
        .map(|s| s.index.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// One shard table read.
#[derive(Debug)]
pub struct ShardTable {
    /// The file.
    pub path: PathBuf,
    /// How it was made.
    pub provenance: Provenance,
    /// Which shard.
    pub shard: Shard,
    /// Its rows.
    pub df: DataFrame,
}

/// The shard tables among `inputs` (files, and folders: their `*.shard-*-of-*.parquet`
/// files), read, split by table: trials first, frames second.
pub fn read_shards(inputs: &[PathBuf]) -> Result<(Vec<ShardTable>, Vec<ShardTable>), MergeError> {
    let mut files: Vec<PathBuf> = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let entries = std::fs::read_dir(input).map_err(|source| MergeError::List {
                path: input.clone(),
                source,
            })?;
            let mut found: Vec<PathBuf> = entries
                .flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.extension().is_some_and(|e| e == "parquet")
                        && p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                            !n.starts_with('.') && Shard::from_table_name(n).is_some()
                        })
                })
                .collect();
            found.sort();
            files.extend(found);
        } else {
            files.push(input.clone());
        }
    }
    // The same file named twice (a folder and a file in it) is one file.
    let mut seen = std::collections::BTreeSet::new();
    files.retain(|f| seen.insert(std::fs::canonicalize(f).unwrap_or_else(|_| f.clone())));
    if files.is_empty() {
        return Err(MergeError::NoShards {
            inputs: list_paths(inputs),
        });
    }
    let (mut trials, mut frames) = (Vec::new(), Vec::new());
    for path in files {
        let (df, kv) = read_table_with_metadata(&path)?;
        let provenance = Provenance::from_metadata(&path, &kv)?;
        let Some((provenance, shard)) = provenance.and_then(|p| p.shard.map(|s| (p, s))) else {
            return Err(MergeError::NotAShard { path });
        };
        let table = ShardTable {
            path,
            provenance,
            shard,
            df,
        };
        match table.provenance.kind {
            TableKind::Trials => trials.push(table),
            TableKind::Frames => frames.push(table),
        }
    }
    Ok((trials, frames))
}

/// Checks that `other` was made as `reference` was.
fn check_same_making(reference: &ShardTable, other: &ShardTable) -> Result<(), MergeError> {
    let (a, b) = (&reference.provenance, &other.provenance);
    if a.model != b.model {
        return Err(MergeError::OtherModel {
            path: other.path.clone(),
            model: b.model.clone(),
            reference: reference.path.clone(),
            reference_model: a.model.clone(),
        });
    }
    if a.settings != b.settings {
        return Err(MergeError::OtherSettings {
            path: other.path.clone(),
            reference: reference.path.clone(),
            differences: settings_differences(&b.settings, &a.settings),
        });
    }
    let what = if a.trial_count != b.trial_count {
        Some(format!(
            "{} trials, against {} there",
            b.trial_count, a.trial_count
        ))
    } else if a.trial_list != b.trial_list {
        Some(format!(
            "as many trials ({}), but other names or sizes (list fingerprint {} against {})",
            b.trial_count,
            short(&b.trial_list),
            short(&a.trial_list)
        ))
    } else if reference.shard.count != other.shard.count {
        Some(format!(
            "the list split into {} shards, against {} there",
            other.shard.count, reference.shard.count
        ))
    } else {
        None
    };
    match what {
        Some(what) => Err(MergeError::OtherTrialList {
            path: other.path.clone(),
            reference: reference.path.clone(),
            what,
        }),
        None => Ok(()),
    }
}

fn short(hash: &str) -> &str {
    hash.get(..12).unwrap_or(hash)
}

/// Orders shards by index and checks they are one complete split: the same making, each
/// shard once, none missing, each with the rows it should hold (`rows` counts a shard's
/// trials: its height for a trials table).
fn check_split(
    tables: &mut [ShardTable],
    rows: &dyn Fn(&ShardTable) -> usize,
    trial_names: &dyn Fn(&ShardTable) -> String,
) -> Result<(), MergeError> {
    tables.sort_by(|a, b| (a.shard, &a.path).cmp(&(b.shard, &b.path)));
    let Some(reference) = tables.first() else {
        return Ok(());
    };
    for other in &tables[1..] {
        check_same_making(reference, other)?;
    }
    for pair in tables.windows(2) {
        if pair[0].shard == pair[1].shard {
            return Err(MergeError::DuplicateTrials {
                shard: pair[0].shard,
                trials: trial_names(&pair[1]),
                first: pair[0].path.clone(),
                second: pair[1].path.clone(),
            });
        }
    }
    let count = reference.shard.count;
    let present: std::collections::BTreeSet<usize> = tables.iter().map(|t| t.shard.index).collect();
    let missing: Vec<Shard> = (0..count)
        .filter(|i| !present.contains(i))
        .map(|index| Shard { index, count })
        .collect();
    if !missing.is_empty() {
        let expected = missing
            .iter()
            .map(|s| expected_path(&reference.path, reference.shard, *s))
            .collect();
        return Err(MergeError::MissingShards {
            missing,
            expected,
            count,
        });
    }
    let total = reference.provenance.trial_count;
    for t in tables.iter() {
        let expected = t.shard.len_of(total);
        if rows(t) != expected {
            return Err(MergeError::RowCount {
                path: t.path.clone(),
                shard: t.shard,
                total,
                expected,
                rows: rows(t),
            });
        }
    }
    Ok(())
}

/// Where shard `want` would be, beside `have` (shard `of`).
fn expected_path(have: &Path, of: Shard, want: Shard) -> PathBuf {
    let name = have
        .file_name()
        .map(|n| n.to_string_lossy().replace(&of.tag(), &want.tag()))
        .unwrap_or_else(|| format!("{}.parquet", want.tag()));
    have.with_file_name(name)
}

/// The first few trials of a trials shard, by their path column.
fn first_trials(t: &ShardTable) -> String {
    let names: Vec<String> =
        t.df.column(softspin_schemas::scores::PATH)
            .ok()
            .and_then(|c| c.str().ok())
            .map(|c| c.iter().flatten().take(3).map(str::to_string).collect())
            .unwrap_or_default();
    if names.is_empty() {
        format!("the trials of {}", t.path.display())
    } else {
        names.join(", ")
    }
}

/// One merged table and how it was made.
#[derive(Debug)]
pub struct Merged {
    /// The rows, in the trial list's order.
    pub df: DataFrame,
    /// The shards' provenance, without a shard.
    pub provenance: Provenance,
    /// The shards merged, in shard order.
    pub files: Vec<PathBuf>,
}

/// Stacks the shards' rows and gathers them in list order: `spans[s][j]` is the
/// (start, length) in shard `s`'s table of its `j`-th trial's rows.
fn gather(tables: &[ShardTable], spans: &[Vec<(usize, usize)>]) -> Result<DataFrame, MergeError> {
    let polars_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| MergeError::Polars { path, source }
    };
    let first = &tables[0];
    let mut stacked = first.df.clone();
    let mut offsets = vec![0usize];
    for t in &tables[1..] {
        offsets.push(stacked.height());
        stacked.vstack_mut(&t.df).map_err(polars_err(&t.path))?;
    }
    let count = first.shard.count;
    let total = first.provenance.trial_count;
    let mut idx: Vec<IdxSize> = Vec::with_capacity(stacked.height());
    for k in 0..total {
        let (s, j) = (k % count, k / count);
        let (start, len) = spans[s][j];
        idx.extend((offsets[s] + start..offsets[s] + start + len).map(|i| i as IdxSize));
    }
    stacked
        .take(&IdxCa::from_vec("".into(), idx))
        .map_err(polars_err(&first.path))
}

/// Merges trials shards (and, when `frames` is given, frames shards) into single-machine
/// tables.
pub fn merge(
    mut trials: Vec<ShardTable>,
    frames: Option<Vec<ShardTable>>,
) -> Result<(Merged, Option<Merged>), MergeError> {
    if trials.is_empty() {
        return Err(MergeError::NoShards {
            inputs: "the inputs (no trials table shards)".into(),
        });
    }
    check_split(&mut trials, &|t| t.df.height(), &first_trials)?;
    let spans: Vec<Vec<(usize, usize)>> = trials
        .iter()
        .map(|t| (0..t.df.height()).map(|j| (j, 1)).collect())
        .collect();
    let df = gather(&trials, &spans)?;
    let provenance = Provenance {
        shard: None,
        frame_counts: None,
        ..trials[0].provenance.clone()
    };
    let merged_trials = Merged {
        df,
        provenance,
        files: trials.iter().map(|t| t.path.clone()).collect(),
    };
    let Some(mut frames) = frames else {
        return Ok((merged_trials, None));
    };
    if frames.is_empty() {
        return Err(MergeError::NoShards {
            inputs: "the inputs (no frames table shards; drop --frames, or name them)".into(),
        });
    }
    let counts = |t: &ShardTable| t.provenance.frame_counts.clone().unwrap_or_default();
    check_split(&mut frames, &|t| counts(t).len(), &|t| {
        format!("the trials of {}", t.path.display())
    })?;
    // The frames shards must be the trials shards' own.
    check_same_making(&trials[0], &frames[0])?;
    let mut spans = Vec::new();
    for t in &frames {
        let c = counts(t);
        let mut start = 0;
        let mut s = Vec::with_capacity(c.len());
        for n in c {
            s.push((start, n));
            start += n;
        }
        if start != t.df.height() {
            return Err(MergeError::RowCount {
                path: t.path.clone(),
                shard: t.shard,
                total: t.provenance.trial_count,
                expected: start,
                rows: t.df.height(),
            });
        }
        spans.push(s);
    }
    let df = gather(&frames, &spans)?;
    let provenance = Provenance {
        shard: None,
        frame_counts: Some(
            (0..frames[0].provenance.trial_count)
                .map(|k| {
                    let (s, j) = (k % frames[0].shard.count, k / frames[0].shard.count);
                    spans[s][j].1
                })
                .collect(),
        ),
        ..frames[0].provenance.clone()
    };
    Ok((
        merged_trials,
        Some(Merged {
            df,
            provenance,
            files: frames.iter().map(|t| t.path.clone()).collect(),
        }),
    ))
}
