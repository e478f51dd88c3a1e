//! The scoring tables (polars): one row per trial and one per frame, written to Parquet (or
//! CSV) atomically, with units in the column names.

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
    /// Why scoring failed.
    pub error: Option<String>,
}

/// Why a table could not be written.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// polars refused the data or the write.
    #[error("cannot write table {path}: {message}")]
    Write {
        /// Output file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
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
            "trial_id".into(),
            rows.iter().map(|r| r.trial_id.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            "path".into(),
            rows.iter().map(|r| r.path.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            "object".into(),
            rows.iter().map(|r| r.object.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            "campaign".into(),
            rows.iter().map(|r| r.campaign.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            "generation".into(),
            rows.iter().map(|r| r.generation).collect::<Vec<_>>(),
        ),
        Column::new(
            "candidate".into(),
            rows.iter().map(|r| r.candidate.clone()).collect::<Vec<_>>(),
        ),
    ];
    for k in 0..6 {
        cols.push(Column::new(format!("s{k}_deg").into(), servo(k)));
    }
    cols.extend([
        Column::new(
            "catch_delay_secs".into(),
            rows.iter().map(|r| r.catch_delay_secs).collect::<Vec<_>>(),
        ),
        Column::new(
            "grasp_offset_mm".into(),
            rows.iter().map(|r| r.grasp_offset_mm).collect::<Vec<_>>(),
        ),
        Column::new(
            "r_rot_turns".into(),
            rows.iter().map(|r| r.r_rot_turns).collect::<Vec<_>>(),
        ),
        Column::new(
            "p_fall".into(),
            rows.iter().map(|r| r.p_fall).collect::<Vec<_>>(),
        ),
        Column::new(
            "reward".into(),
            rows.iter().map(|r| r.reward).collect::<Vec<_>>(),
        ),
        Column::new(
            "success".into(),
            rows.iter().map(|r| r.success).collect::<Vec<_>>(),
        ),
        Column::new(
            "frame_count".into(),
            rows.iter().map(|r| r.frame_count).collect::<Vec<_>>(),
        ),
        Column::new(
            "error".into(),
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
            "trial_id".into(),
            rows.iter()
                .map(|(id, _)| id.to_string())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "frame".into(),
            rows.iter().map(|(_, r)| r.frame).collect::<Vec<_>>(),
        ),
        Column::new(
            "time_secs".into(),
            rows.iter().map(|(_, r)| r.time_secs).collect::<Vec<_>>(),
        ),
        Column::new(
            "points".into(),
            rows.iter()
                .map(|(_, r)| r.points as u32)
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "held".into(),
            rows.iter().map(|(_, r)| r.held).collect::<Vec<_>>(),
        ),
        Column::new("theta_x_rad".into(), th(0)),
        Column::new("theta_y_rad".into(), th(1)),
        Column::new("theta_z_rad".into(), th(2)),
        Column::new(
            "theta_z_unwrapped_rad".into(),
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
    let err = |message: String| TableError::Write {
        path: path.into(),
        message,
    };
    let mut bytes = Vec::new();
    if path.extension().is_some_and(|e| e == "csv") {
        CsvWriter::new(&mut bytes)
            .finish(df)
            .map_err(|e| err(e.to_string()))?;
    } else {
        ParquetWriter::new(&mut bytes)
            .finish(df)
            .map_err(|e| err(e.to_string()))?;
    }
    softspin_schemas::atomic_file::write_atomically(path, &bytes).map_err(|e| err(e.to_string()))
}
