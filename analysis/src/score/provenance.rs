//! How a scores table was made, kept in its Parquet metadata: the settings, the segmenter's
//! identity, the trial list's fingerprint and, for a shard, which one. `softspin merge`
//! refuses to put together tables that disagree, and a finished shard is recognised by it.
//!
//! ```text
//! softspin.table          "trials" or "frames"
//! softspin.settings       JSON: lambda, n_points, success_min_turns, fingertip_box, allow_damaged,
//!                          prompt_window_frames
//! softspin.model          the segmenter's identity (as in the mask cache's key)
//! softspin.trial_list     hex SHA-256 of the trial list (see `shard`)
//! softspin.trial_count    trials in the whole list
//! softspin.shard          "I/N" (a shard's table only)
//! softspin.frame_counts   JSON array: frames of each of the table's trials (frames tables)
//! softspin.version        the softspin that wrote it
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::score::config::{FingertipBox, ScoreConfig};
use crate::score::shard::Shard;

const TABLE: &str = "softspin.table";
const SETTINGS: &str = "softspin.settings";
const MODEL: &str = "softspin.model";
const TRIAL_LIST: &str = "softspin.trial_list";
const TRIAL_COUNT: &str = "softspin.trial_count";
const SHARD: &str = "softspin.shard";
const FRAME_COUNTS: &str = "softspin.frame_counts";
const VERSION: &str = "softspin.version";

/// Which of `softspin score`'s tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableKind {
    /// One row per trial (`--out`).
    Trials,
    /// One row per frame (`--frames`).
    Frames,
}

impl TableKind {
    fn name(self) -> &'static str {
        match self {
            TableKind::Trials => "trials",
            TableKind::Frames => "frames",
        }
    }
}

/// What a table records about how it was made.
#[derive(Debug, Clone, PartialEq)]
pub struct Provenance {
    /// Which table.
    pub kind: TableKind,
    /// The settings that change the scores, as JSON ([`settings_json`]).
    pub settings: String,
    /// The segmenter's identity.
    pub model: String,
    /// The trial list's fingerprint.
    pub trial_list: String,
    /// Trials in the whole list.
    pub trial_count: usize,
    /// The shard, for a shard's table.
    pub shard: Option<Shard>,
    /// Frames per trial, in table order (frames tables).
    pub frame_counts: Option<Vec<usize>>,
}

/// A table's metadata that cannot be what `softspin score` writes.
#[derive(Debug, thiserror::Error)]
#[error("{path}: its softspin metadata {key} = {value:?} is not valid")]
pub struct ProvenanceError {
    /// The table.
    pub path: PathBuf,
    /// The key.
    pub key: &'static str,
    /// Its value.
    pub value: String,
}

#[derive(Serialize)]
struct Settings<'a> {
    lambda: f64,
    n_points: usize,
    success_min_turns: f64,
    fingertip_box: &'a FingertipBox,
    allow_damaged: bool,
    prompt_window_frames: u32,
}

/// The settings that change a table's content, as canonical JSON (keys in a fixed order).
pub fn settings_json(config: &ScoreConfig, allow_damaged: bool) -> String {
    let s = Settings {
        lambda: config.lambda,
        n_points: config.n_points,
        success_min_turns: config.success_min_turns,
        fingertip_box: &config.fingertip_box,
        allow_damaged,
        prompt_window_frames: config.markers.prompt_window_frames,
    };
    serde_json::to_string(&s).unwrap_or_default()
}

/// The settings that differ between two [`settings_json`] texts, as `key: a vs b`.
pub fn settings_differences(a: &str, b: &str) -> String {
    let parse = |t: &str| -> BTreeMap<String, serde_json::Value> {
        serde_json::from_str(t).unwrap_or_default()
    };
    let (a, b) = (parse(a), parse(b));
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let show = |v: Option<&serde_json::Value>| v.map_or("absent".to_string(), |v| v.to_string());
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k} {} vs {}", show(a.get(k)), show(b.get(k))))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Provenance {
    /// The Parquet key-value pairs.
    pub fn to_metadata(&self) -> Vec<(String, String)> {
        let mut kv = vec![
            (TABLE.into(), self.kind.name().into()),
            (SETTINGS.into(), self.settings.clone()),
            (MODEL.into(), self.model.clone()),
            (TRIAL_LIST.into(), self.trial_list.clone()),
            (TRIAL_COUNT.into(), self.trial_count.to_string()),
            (VERSION.into(), env!("CARGO_PKG_VERSION").into()),
        ];
        if let Some(s) = self.shard {
            kv.push((SHARD.into(), s.to_string()));
        }
        if let Some(c) = &self.frame_counts {
            kv.push((
                FRAME_COUNTS.into(),
                serde_json::to_string(c).unwrap_or_default(),
            ));
        }
        kv
    }

    /// Reads it back from a table's metadata; `Ok(None)` for a table without it (written by
    /// an older softspin, or by something else).
    pub fn from_metadata(
        path: &Path,
        kv: &BTreeMap<String, String>,
    ) -> Result<Option<Provenance>, ProvenanceError> {
        let Some(kind) = kv.get(TABLE) else {
            return Ok(None);
        };
        let bad = |key: &'static str, value: &str| ProvenanceError {
            path: path.into(),
            key,
            value: value.into(),
        };
        let get = |key: &'static str| kv.get(key).cloned().ok_or_else(|| bad(key, "absent"));
        let kind = match kind.as_str() {
            "trials" => TableKind::Trials,
            "frames" => TableKind::Frames,
            other => return Err(bad(TABLE, other)),
        };
        let count = get(TRIAL_COUNT)?;
        let trial_count = count.parse().map_err(|_| bad(TRIAL_COUNT, &count))?;
        let shard = kv
            .get(SHARD)
            .map(|s| Shard::parse(s).map_err(|_| bad(SHARD, s)))
            .transpose()?;
        let frame_counts = kv
            .get(FRAME_COUNTS)
            .map(|s| serde_json::from_str(s).map_err(|_| bad(FRAME_COUNTS, s)))
            .transpose()?;
        Ok(Some(Provenance {
            kind,
            settings: get(SETTINGS)?,
            model: get(MODEL)?,
            trial_list: get(TRIAL_LIST)?,
            trial_count,
            shard,
            frame_counts,
        }))
    }

    /// True when `other` was made from the same trial list with the same settings and model
    /// (whatever table or shard it is).
    pub fn same_making(&self, other: &Provenance) -> bool {
        self.settings == other.settings
            && self.model == other.model
            && self.trial_list == other.trial_list
            && self.trial_count == other.trial_count
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_reads_back_and_differences_name_the_setting() {
        let p = Provenance {
            kind: TableKind::Frames,
            settings: settings_json(&ScoreConfig::default(), false),
            model: "onnx:m:1:2".into(),
            trial_list: "ab".into(),
            trial_count: 12,
            shard: Some(Shard { index: 3, count: 4 }),
            frame_counts: Some(vec![3, 0, 5]),
        };
        let kv: BTreeMap<String, String> = p.to_metadata().into_iter().collect();
        let back = Provenance::from_metadata(Path::new("t.parquet"), &kv)
            .unwrap()
            .unwrap();
        assert_eq!(back, p);
        let other = settings_json(
            &ScoreConfig {
                lambda: 2.0,
                ..Default::default()
            },
            false,
        );
        assert_eq!(
            settings_differences(&p.settings, &other),
            "lambda 1.0 vs 2.0"
        );
        assert!(
            Provenance::from_metadata(Path::new("t"), &BTreeMap::new())
                .unwrap()
                .is_none()
        );
    }
}
