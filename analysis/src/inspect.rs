//! What a trial file holds: topics, message counts, duration and metadata, read from the MCAP
//! summary, or by streaming the readable part of a file whose recording did not finish.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use prost::Message;
use softspin_schemas::softspin::TrialMetadata;
use softspin_schemas::topics;

/// Why a file could not be inspected.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// Not an MCAP file at all.
    #[error(
        "{path} is not an MCAP file ({message}); softspin trials are .mcap files written by softspin-record"
    )]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        message: String,
    },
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
    let bytes = std::fs::read(path).map_err(|source| InspectError::Read {
        path: path.into(),
        source,
    })?;
    let not_mcap = |message: String| InspectError::NotMcap {
        path: path.into(),
        message,
    };
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(not_mcap("no MCAP magic at the start".into()));
    }
    let summary = mcap::Summary::read(&bytes).ok().flatten();
    let mut info = TrialInfo {
        topics: BTreeMap::new(),
        time_range_ns: None,
        metadata: None,
        complete: summary.is_some(),
        truncated: None,
    };
    if let Some(s) = &summary {
        if let Some(stats) = &s.stats {
            info.time_range_ns = Some((stats.message_start_time, stats.message_end_time));
            for (id, count) in &stats.channel_message_counts {
                if let Some(c) = s.channels.get(id) {
                    let schema = c
                        .schema
                        .as_ref()
                        .map(|x| x.name.clone())
                        .unwrap_or_default();
                    info.topics.insert(
                        c.topic.clone(),
                        TopicInfo {
                            schema,
                            messages: *count,
                        },
                    );
                }
            }
        }
        // Only the metadata messages are decoded: the index finds them.
        let stream = mcap::MessageStream::new(&bytes).map_err(|e| not_mcap(e.to_string()))?;
        for m in stream.flatten() {
            if m.channel.topic == topics::METADATA.name
                && let Ok(meta) = TrialMetadata::decode(&*m.data)
            {
                info.metadata = Some(meta);
            }
        }
        return Ok(info);
    }
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| not_mcap(e.to_string()))?;
    for m in stream {
        match m {
            Ok(m) => {
                let t = m.log_time;
                info.time_range_ns = Some(match info.time_range_ns {
                    None => (t, t),
                    Some((a, b)) => (a.min(t), b.max(t)),
                });
                let schema = m
                    .channel
                    .schema
                    .as_ref()
                    .map(|x| x.name.clone())
                    .unwrap_or_default();
                info.topics
                    .entry(m.channel.topic.clone())
                    .or_insert(TopicInfo {
                        schema,
                        messages: 0,
                    })
                    .messages += 1;
                if m.channel.topic == topics::METADATA.name
                    && let Ok(meta) = TrialMetadata::decode(&*m.data)
                {
                    info.metadata = Some(meta);
                }
            }
            Err(e) => {
                info.truncated = Some(e.to_string());
                break;
            }
        }
    }
    Ok(info)
}
