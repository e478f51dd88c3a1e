//! What a trial file holds: topics, message counts, duration and metadata, read from the MCAP
//! summary, or by streaming the readable part of a file whose recording did not finish.

use std::collections::BTreeMap;
use std::path::Path;

use prost::Message;
use softspin_schemas::softspin::TrialMetadata;
use softspin_schemas::topics;
use softspin_trial::{ReadError, TrialFile};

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

/// The contents of a trial file.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialInfo {
    /// Topics by name, sorted.
    pub topics: BTreeMap<String, TopicInfo>,
    /// First and last message log times, nanoseconds.
    pub time_range_ns: Option<(u64, u64)>,
    /// The last `/trial/metadata` message (the complete one in a finished trial).
    pub metadata: Option<TrialMetadata>,
    /// True when the file has a summary (the recording finished).
    pub complete: bool,
    /// Why streaming stopped early in a file without a summary.
    pub truncated: Option<String>,
}

impl TrialInfo {
    /// Trial duration from first to last message, seconds.
    pub fn duration_secs(&self) -> f64 {
        self.time_range_ns
            .map_or(0.0, |(a, b)| (b.saturating_sub(a)) as f64 * 1e-9)
    }
}

/// Inspects a trial file. A finished trial is read through its summary and the metadata
/// topic only; an unfinished one (no summary) is streamed up to where it was cut.
pub fn inspect(path: &Path) -> Result<TrialInfo, InspectError> {
    let mut file = TrialFile::open(path)?;
    let mut info = TrialInfo {
        topics: BTreeMap::new(),
        time_range_ns: None,
        metadata: None,
        complete: file.has_summary(),
        truncated: None,
    };
    if let Some(listed) = file.topics() {
        info.time_range_ns = file.time_range_ns();
        for t in listed.into_iter().filter(|t| t.message_count > 0) {
            info.topics.insert(
                t.topic,
                TopicInfo {
                    schema: t.schema,
                    messages: t.message_count,
                },
            );
        }
        // Only the metadata messages are read: the index finds them.
        info.metadata = file
            .read_last::<TrialMetadata>(topics::METADATA)
            .ok()
            .flatten()
            .map(|(_, m)| m);
        return Ok(info);
    }
    file.for_each_message(None, &mut |m| {
        let t = m.log_time_ns;
        info.time_range_ns = Some(match info.time_range_ns {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
        info.topics
            .entry(m.topic.to_string())
            .or_insert(TopicInfo {
                schema: m.schema.to_string(),
                messages: 0,
            })
            .messages += 1;
        if m.topic == topics::METADATA.name
            && let Ok(meta) = TrialMetadata::decode(m.data)
        {
            info.metadata = Some(meta);
        }
        Ok::<(), ReadError>(())
    })?;
    info.truncated = file.truncation().map(str::to_string);
    Ok(info)
}
