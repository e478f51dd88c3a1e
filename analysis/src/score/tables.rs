//! The scoring tables (polars): one row per trial and one per frame, written to Parquet (or
//! CSV) atomically, with units in the column names.

use softspin_schemas::scores;
use std::path::{Path, PathBuf};

use polars::prelude::*;

use crate::score::pipeline::FrameRow;

/// One trial's row: identity, action, reward terms, label, and the error if it failed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrialRow {
    /// `campaign/candidate` (or the file stem when the metadata is missing).
    pub trial_id: String,
    /// The trial file.
    pub path: String,
    /// Object name.
    pub object: String,
    /// Campaign name.
    pub campaign: String,
    /// Generation.
    pub generation: Option<u32>,
    /// Candidate id.
    pub candidate: String,
    /// Servo deltas, degrees.
    pub servo_deltas_deg: Option<[f64; 6]>,
    /// Catch delay, seconds.
    pub catch_delay_secs: Option<f64>,
    /// Grasp offset, millimetres.
    pub grasp_offset_mm: Option<f64>,
    /// `r_rot`, turns.
    pub r_rot_turns: Option<f64>,
    /// `p_fall`.
    pub p_fall: Option<f64>,
    /// `r = r_rot - lambda p_fall`.
    pub reward: Option<f64>,
    /// Success label.
    pub success: Option<bool>,
    /// Frames scored.
    pub frame_count: u32,
    /// The frame the segmenter was prompted on (scoring starts there); `None` for a failed
    /// trial.
    pub prompt_frame: Option<u32>,
    /// Where the file is damaged, when it was scored anyway (`--allow-damaged`).
    pub damaged: Option<String>,
    /// Why scoring failed.
    pub error: Option<String>,
}

/// Why a table could not be written.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// polars refused the data or the write.
    #[error("cannot write table {path}: {source}")]
    Write {
        /// Output file.
        path: PathBuf,
        /// What failed: polars' encoder or the file system.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// The file cannot be opened.
    #[error("cannot open scores table {path}: {source}; run `softspin score` first")]
    Open {
        /// The table.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Not a scores table, or a column is missing or of another type.
    #[error("{path}: not a scores table (as `softspin score` writes them): {source}")]
    Read {
        /// The table.
        path: PathBuf,
        /// What polars said.
        #[source]
        source: PolarsError,
    },
}

/// Reads a per-trial table (`scores.parquet`, as [`trials_frame`] writes it) back into rows.
pub fn read_trial_rows(path: &Path) -> Result<Vec<TrialRow>, TableError> {
    let file = std::fs::File::open(path).map_err(|source| TableError::Open {
        path: path.into(),
        source,
    })?;
    let read = |source| TableError::Read {
        path: path.into(),
        source,
    };
    let df = ParquetReader::new(file).finish().map_err(read)?;
    let text =
        |name: &str| -> Result<StringChunked, PolarsError> { Ok(df.column(name)?.str()?.clone()) };
    let float =
        |name: &str| -> Result<Float64Chunked, PolarsError> { Ok(df.column(name)?.f64()?.clone()) };
    let columns = || -> Result<Vec<TrialRow>, PolarsError> {
        let (ids, paths, objects, campaigns, candidates) = (
            text(scores::TRIAL_ID)?,
            text(scores::PATH)?,
            text(scores::OBJECT)?,
            text(scores::CAMPAIGN)?,
            text(scores::CANDIDATE)?,
        );
        let generation = df.column(scores::GENERATION)?.u32()?.clone();
        let servos: Vec<Float64Chunked> = (0..6)
            .map(|k| float(&scores::servo_delta_deg(k)))
            .collect::<Result<_, _>>()?;
        let (d, g) = (
            float(scores::CATCH_DELAY_SECS)?,
            float(scores::GRASP_OFFSET_MM)?,
        );
        let (r_rot, p_fall, reward) = (
            float(scores::R_ROT_TURNS)?,
            float(scores::P_FALL)?,
            float(scores::REWARD)?,
        );
        let success = df.column(scores::SUCCESS)?.bool()?.clone();
        let frames = df.column(scores::FRAME_COUNT)?.u32()?.clone();
        let error = text(scores::ERROR)?;
        // Tables from before the column existed: no trial was scored damaged.
        let damaged = match df.column(scores::DAMAGED) {
            Ok(c) => Some(c.str()?.clone()),
            Err(_) => None,
        };
        // Tables from before the column existed: every scored trial was prompted on frame 0.
        let prompt_frame = match df.column(scores::PROMPT_FRAME) {
            Ok(c) => Some(c.u32()?.clone()),
            Err(_) => None,
        };
        let owned = |c: &StringChunked, i: usize| c.get(i).unwrap_or("").to_string();
        Ok((0..df.height())
            .map(|i| {
                let s: Vec<Option<f64>> = servos.iter().map(|c| c.get(i)).collect();
                TrialRow {
                    trial_id: owned(&ids, i),
                    path: owned(&paths, i),
                    object: owned(&objects, i),
                    campaign: owned(&campaigns, i),
                    generation: generation.get(i),
                    candidate: owned(&candidates, i),
                    servo_deltas_deg: s
                        .iter()
                        .all(Option::is_some)
                        .then(|| std::array::from_fn(|k| s[k].unwrap_or(0.0))),
                    catch_delay_secs: d.get(i),
                    grasp_offset_mm: g.get(i),
                    r_rot_turns: r_rot.get(i),
                    p_fall: p_fall.get(i),
                    reward: reward.get(i),
                    success: success.get(i),
                    frame_count: frames.get(i).unwrap_or(0),
                    prompt_frame: match &prompt_frame {
                        Some(c) => c.get(i),
                        None => error.get(i).is_none().then_some(0),
                    },
                    damaged: damaged.as_ref().and_then(|c| c.get(i)).map(str::to_string),
                    error: error.get(i).map(str::to_string),
                }
            })
            .collect())
    };
    columns().map_err(read)
}

/// The per-trial table.
pub fn trials_frame(rows: &[TrialRow]) -> PolarsResult<DataFrame> {
    let servo = |k: usize| -> Vec<Option<f64>> {
        rows.iter()
            .map(|r| r.servo_deltas_deg.map(|s| s[k]))
            .collect()
    };
    let mut cols = vec![
        Column::new(
            scores::TRIAL_ID.into(),
            rows.iter().map(|r| r.trial_id.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::PATH.into(),
            rows.iter().map(|r| r.path.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::OBJECT.into(),
            rows.iter().map(|r| r.object.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::CAMPAIGN.into(),
            rows.iter().map(|r| r.campaign.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::GENERATION.into(),
            rows.iter().map(|r| r.generation).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::CANDIDATE.into(),
            rows.iter().map(|r| r.candidate.clone()).collect::<Vec<_>>(),
        ),
    ];
    for k in 0..6 {
        cols.push(Column::new(scores::servo_delta_deg(k).into(), servo(k)));
    }
    cols.extend([
        Column::new(
            scores::CATCH_DELAY_SECS.into(),
            rows.iter().map(|r| r.catch_delay_secs).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::GRASP_OFFSET_MM.into(),
            rows.iter().map(|r| r.grasp_offset_mm).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::R_ROT_TURNS.into(),
            rows.iter().map(|r| r.r_rot_turns).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::P_FALL.into(),
            rows.iter().map(|r| r.p_fall).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::REWARD.into(),
            rows.iter().map(|r| r.reward).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::SUCCESS.into(),
            rows.iter().map(|r| r.success).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::FRAME_COUNT.into(),
            rows.iter().map(|r| r.frame_count).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::PROMPT_FRAME.into(),
            rows.iter().map(|r| r.prompt_frame).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::DAMAGED.into(),
            rows.iter().map(|r| r.damaged.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::ERROR.into(),
            rows.iter().map(|r| r.error.clone()).collect::<Vec<_>>(),
        ),
    ]);
    DataFrame::new(rows.len(), cols)
}

/// The per-frame table of several trials.
pub fn frames_frame(trials: &[(String, Vec<FrameRow>)]) -> PolarsResult<DataFrame> {
    let rows: Vec<(&str, &FrameRow)> = trials
        .iter()
        .flat_map(|(id, rs)| rs.iter().map(move |r| (id.as_str(), r)))
        .collect();
    let th = |k: usize| -> Vec<Option<f64>> {
        rows.iter()
            .map(|(_, r)| {
                r.theta_rad.map(|t| match k {
                    0 => t.0,
                    1 => t.1,
                    _ => t.2,
                })
            })
            .collect()
    };
    let cols = vec![
        Column::new(
            scores::TRIAL_ID.into(),
            rows.iter()
                .map(|(id, _)| id.to_string())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            scores::FRAME.into(),
            rows.iter().map(|(_, r)| r.frame).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::TIME_SECS.into(),
            rows.iter().map(|(_, r)| r.time_secs).collect::<Vec<_>>(),
        ),
        Column::new(
            scores::POINTS.into(),
            rows.iter()
                .map(|(_, r)| r.points as u32)
                .collect::<Vec<_>>(),
        ),
        Column::new(
            scores::HELD.into(),
            rows.iter().map(|(_, r)| r.held).collect::<Vec<_>>(),
        ),
        Column::new(scores::THETA_X_RAD.into(), th(0)),
        Column::new(scores::THETA_Y_RAD.into(), th(1)),
        Column::new(scores::THETA_Z_RAD.into(), th(2)),
        Column::new(
            scores::THETA_Z_UNWRAPPED_RAD.into(),
            rows.iter()
                .map(|(_, r)| r.theta_z_unwrapped_rad)
                .collect::<Vec<_>>(),
        ),
    ];
    DataFrame::new(rows.len(), cols)
}

/// Writes a table to `path` (Parquet, or CSV when the name ends in `.csv`) through a
/// temporary file and a rename, so a killed run leaves the old file or the new one.
pub fn write_table(df: &mut DataFrame, path: &Path) -> Result<(), TableError> {
    write_table_with_metadata(df, path, &[])
}

/// [`write_table`] with key-value pairs in the Parquet file's metadata (how it was made; a
/// CSV table has nowhere to keep them and gets none).
pub fn write_table_with_metadata(
    df: &mut DataFrame,
    path: &Path,
    metadata: &[(String, String)],
) -> Result<(), TableError> {
    let err = |source: Box<dyn std::error::Error + Send + Sync + 'static>| TableError::Write {
        path: path.into(),
        source,
    };
    let mut bytes = Vec::new();
    if is_csv(path) {
        CsvWriter::new(&mut bytes)
            .finish(df)
            .map_err(|e| err(e.into()))?;
    } else {
        let kv = (!metadata.is_empty()).then(|| KeyValueMetadata::from_static(metadata.to_vec()));
        ParquetWriter::new(&mut bytes)
            .with_key_value_metadata(kv)
            .finish(df)
            .map_err(|e| err(e.into()))?;
    }
    softspin_schemas::atomic_file::write_atomically(path, &bytes).map_err(|e| err(e.into()))
}

/// True when `path` names a CSV table (else it is Parquet).
pub fn is_csv(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "csv")
}

/// A Parquet table's key-value metadata and its rows.
pub fn read_table_with_metadata(
    path: &Path,
) -> Result<(DataFrame, std::collections::BTreeMap<String, String>), TableError> {
    let file = std::fs::File::open(path).map_err(|source| TableError::Open {
        path: path.into(),
        source,
    })?;
    let read = |source| TableError::Read {
        path: path.into(),
        source,
    };
    let mut reader = ParquetReader::new(file);
    let metadata = reader
        .get_metadata()
        .map_err(read)?
        .key_value_metadata()
        .iter()
        .flatten()
        .filter_map(|kv| kv.value.clone().map(|v| (kv.key.clone(), v)))
        .collect();
    let df = reader.finish().map_err(read)?;
    Ok((df, metadata))
}
