//! What a trial file holds and whether it is intact: topics, message counts, duration and
//! metadata, and every chunk checked against its CRC and declared size (the whole file is
//! read), the data section against its CRC, the summary's counts and the metadata's against
//! what was read.

use std::collections::BTreeMap;
use std::path::Path;

use softspin_schemas::softspin::TrialMetadata;
use softspin_trial::{Damage, ReadError, TrialFile};

/// Why a file could not be inspected.
#[derive(Debug, thiserror::Error)]
#[error("{source}; softspin trials are .mcap files written by softspin-record")]
pub struct InspectError {
    /// What the reader said (it names the file).
    #[from]
    pub source: ReadError,
}

/// One topic of a trial.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Schema name.
    pub schema: String,
    /// Messages on the topic.
    pub messages: u64,
}

/// Whether a trial file is intact.
#[derive(Debug, Clone, PartialEq)]
pub enum Integrity {
    /// Everything checks out; `summary_problem` says why there is no summary to trust when
    /// the data section checks out without one (damage confined to the summary or footer).
    Complete {
        /// Why the summary is missing or unreadable (`None`: it is present and checks out).
        summary_problem: Option<Damage>,
    },
    /// Cut before the recording finished (no summary, no data end), intact up to the cut.
    Unfinished {
        /// Where it is cut.
        cut: Damage,
    },
    /// Damaged: every problem found, in file order.
    Damaged {
        /// The problems.
        problems: Vec<Damage>,
    },
}

/// The contents of a trial file.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialInfo {
    /// Topics by name, sorted (the summary's when it has one, else as read).
    pub topics: BTreeMap<String, TopicInfo>,
    /// First and last message log times, nanoseconds.
    pub time_range_ns: Option<(u64, u64)>,
    /// The last `/trial/metadata` message (the complete one in a finished trial).
    pub metadata: Option<TrialMetadata>,
    /// True when the file has a summary that passes its CRC.
    pub complete: bool,
    /// Chunks in the data section, and how many fail their CRC or declared size.
    pub chunks: (usize, usize),
    /// Whether it is intact.
    pub integrity: Integrity,
}

impl TrialInfo {
    /// Trial duration from first to last message, seconds.
    pub fn duration_secs(&self) -> f64 {
        self.time_range_ns
            .map_or(0.0, |(a, b)| (b.saturating_sub(a)) as f64 * 1e-9)
    }

    /// Damaged (not merely unfinished).
    pub fn is_damaged(&self) -> bool {
        matches!(self.integrity, Integrity::Damaged { .. })
    }
}

/// Inspects a trial file: reads all of it and checks it.
pub fn inspect(path: &Path) -> Result<TrialInfo, InspectError> {
    let mut file = TrialFile::open(path)?;
    let v = file.verify()?;
    let listed = file.topics();
    let mut info = TrialInfo {
        topics: BTreeMap::new(),
        time_range_ns: file.time_range_ns().or(v.time_range_ns),
        metadata: v.metadata.clone(),
        complete: file.has_summary(),
        chunks: (
            v.chunks.len(),
            v.chunks.iter().filter(|c| c.problem.is_some()).count(),
        ),
        integrity: Integrity::Complete {
            summary_problem: v.summary_problem.clone(),
        },
    };
    for t in listed
        .unwrap_or_else(|| v.topics.clone())
        .into_iter()
        .filter(|t| t.message_count > 0)
    {
        info.topics.insert(
            t.topic,
            TopicInfo {
                schema: t.schema,
                messages: t.message_count,
            },
        );
    }
    if !v.is_intact() {
        let cut_only = !v.data_section_complete
            && v.summary_problem.is_some()
            && v.problems.len() == 1
            && info.chunks.1 == 0;
        info.integrity = match (cut_only, v.problems.first()) {
            (true, Some(cut)) => Integrity::Unfinished { cut: cut.clone() },
            _ => Integrity::Damaged {
                problems: v.problems.clone(),
            },
        };
    }
    Ok(info)
}
