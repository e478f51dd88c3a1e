//! `softspin score --actions FILE`: a sidecar table (CSV or Parquet) that gives trials
//! without softspin metadata (ROS 2 bags, other labs' recordings) their action, object and
//! candidate, keyed by the trial file's stem (`file_stem`: `run07` for `bags/run07/run07_0.mcap`
//! is `run07_0`). The other columns are optional and take the scores table's names:
//! `trial_id`, `object`, `campaign`, `generation`, `candidate`, `s0_deg`..`s5_deg`,
//! `catch_delay_secs`, `grasp_offset_mm`. A trial's own metadata wins over the sidecar: only
//! what it left empty is filled.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use polars::prelude::*;
use softspin_schemas::scores;

use crate::score::tables::TrialRow;

/// The key column.
pub const FILE_STEM: &str = "file_stem";

/// Why a sidecar table was refused.
#[derive(Debug, thiserror::Error)]
pub enum SidecarError {
    /// The file could not be read or parsed as a table.
    #[error("cannot read actions table {path}: {source}")]
    Read {
        /// The table.
        path: PathBuf,
        /// What polars said.
        #[source]
        source: PolarsError,
    },
    /// A column is missing or of a type that is not what it holds.
    #[error("actions table {path}: {problem}")]
    Invalid {
        /// The table.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

/// One trial's sidecar row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SidecarRow {
    /// `trial_id`.
    pub trial_id: Option<String>,
    /// `object`.
    pub object: Option<String>,
    /// `campaign`.
    pub campaign: Option<String>,
    /// `generation`.
    pub generation: Option<u32>,
    /// `candidate`.
    pub candidate: Option<String>,
    /// `s0_deg`..`s5_deg` (all six, or none).
    pub servo_deltas_deg: Option<[f64; 6]>,
    /// `catch_delay_secs`.
    pub catch_delay_secs: Option<f64>,
    /// `grasp_offset_mm`.
    pub grasp_offset_mm: Option<f64>,
}

/// A sidecar table by file stem.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Actions {
    by_stem: BTreeMap<String, SidecarRow>,
}

fn text(df: &DataFrame, name: &str) -> PolarsResult<Option<StringChunked>> {
    match df.column(name) {
        Ok(c) => Ok(Some(c.cast(&DataType::String)?.str()?.clone())),
        Err(_) => Ok(None),
    }
}

fn float(df: &DataFrame, name: &str) -> PolarsResult<Option<Float64Chunked>> {
    match df.column(name) {
        Ok(c) => Ok(Some(c.strict_cast(&DataType::Float64)?.f64()?.clone())),
        Err(_) => Ok(None),
    }
}

impl Actions {
    /// Reads a `.csv` (with a header row) or `.parquet` table.
    pub fn load(path: &Path) -> Result<Actions, SidecarError> {
        let read = |source| SidecarError::Read {
            path: path.into(),
            source,
        };
        let invalid = |problem: String| SidecarError::Invalid {
            path: path.into(),
            problem,
        };
        let df = if path.extension().is_some_and(|e| e == "csv") {
            CsvReadOptions::default()
                .with_has_header(true)
                // Every column read as text (a stem `007` stays `007`), numbers parsed below.
                .with_infer_schema_length(Some(0))
                .try_into_reader_with_file_path(Some(path.into()))
                .and_then(|r| r.finish())
                .map_err(read)?
        } else {
            let file = std::fs::File::open(path).map_err(|e| {
                read(PolarsError::IO {
                    error: Arc::new(e),
                    msg: None,
                })
            })?;
            ParquetReader::new(file).finish().map_err(read)?
        };
        let stems = text(&df, FILE_STEM)
            .map_err(read)?
            .ok_or_else(|| invalid(format!("no {FILE_STEM} column (the trial files' stems)")))?;
        let columns = || -> PolarsResult<_> {
            Ok((
                text(&df, scores::TRIAL_ID)?,
                text(&df, scores::OBJECT)?,
                text(&df, scores::CAMPAIGN)?,
                float(&df, scores::GENERATION)?,
                text(&df, scores::CANDIDATE)?,
                (0..6)
                    .map(|k| float(&df, &scores::servo_delta_deg(k)))
                    .collect::<PolarsResult<Vec<_>>>()?,
                float(&df, scores::CATCH_DELAY_SECS)?,
                float(&df, scores::GRASP_OFFSET_MM)?,
            ))
        };
        let (trial_id, object, campaign, generation, candidate, servos, d, g) =
            columns().map_err(|e| invalid(format!("a column has the wrong type: {e}")))?;
        let present = servos.iter().filter(|c| c.is_some()).count();
        if present != 0 && present != 6 {
            return Err(invalid(format!(
                "{present} of the six servo columns s0_deg..s5_deg: give all or none"
            )));
        }
        let at = |c: &Option<StringChunked>, i: usize| {
            c.as_ref()
                .and_then(|c| c.get(i))
                .filter(|s| !s.is_empty())
                .map(str::to_string)
        };
        let num = |c: &Option<Float64Chunked>, i: usize| c.as_ref().and_then(|c| c.get(i));
        let mut by_stem = BTreeMap::new();
        for i in 0..df.height() {
            let Some(stem) = stems.get(i).filter(|s| !s.is_empty()) else {
                return Err(invalid(format!("row {} has no {FILE_STEM}", i + 1)));
            };
            let generation = match num(&generation, i) {
                None => None,
                Some(v) if v >= 0.0 && v.fract() == 0.0 && v <= f64::from(u32::MAX) => {
                    Some(v as u32)
                }
                Some(v) => {
                    return Err(invalid(format!(
                        "{stem}: generation {v} is not a whole number >= 0"
                    )));
                }
            };
            let s: Vec<Option<f64>> = servos.iter().map(|c| num(c, i)).collect();
            let row = SidecarRow {
                trial_id: at(&trial_id, i),
                object: at(&object, i),
                campaign: at(&campaign, i),
                generation,
                candidate: at(&candidate, i),
                servo_deltas_deg: s
                    .iter()
                    .all(Option::is_some)
                    .then(|| std::array::from_fn(|k| s[k].unwrap_or(0.0)))
                    .filter(|_| present == 6),
                catch_delay_secs: num(&d, i),
                grasp_offset_mm: num(&g, i),
            };
            if by_stem.insert(stem.to_string(), row).is_some() {
                return Err(invalid(format!("{stem} has more than one row")));
            }
        }
        Ok(Actions { by_stem })
    }

    /// Trials the table lists.
    pub fn len(&self) -> usize {
        self.by_stem.len()
    }

    /// The table lists no trial.
    pub fn is_empty(&self) -> bool {
        self.by_stem.is_empty()
    }

    /// The row of the trial file `path` (by its stem).
    pub fn get(&self, path: &Path) -> Option<&SidecarRow> {
        let stem = path.file_stem()?.to_str()?;
        self.by_stem.get(stem)
    }

    /// Fills what `row` (a scored or failed trial) left empty from its sidecar row; false
    /// when the table has none for it.
    pub fn apply(&self, row: &mut TrialRow) -> bool {
        let Some(s) = self.get(Path::new(&row.path)) else {
            return false;
        };
        let fill = |have: &mut String, from: &Option<String>| {
            if have.is_empty()
                && let Some(v) = from
            {
                v.clone_into(have);
            }
        };
        fill(&mut row.object, &s.object);
        fill(&mut row.campaign, &s.campaign);
        fill(&mut row.candidate, &s.candidate);
        // The stem stands in for a trial id only when the file had no metadata.
        let stem = Path::new(&row.path)
            .file_stem()
            .map(|x| x.to_string_lossy().into_owned());
        if let Some(id) = &s.trial_id
            && (row.trial_id.is_empty() || Some(&row.trial_id) == stem.as_ref())
        {
            id.clone_into(&mut row.trial_id);
        }
        row.generation = row.generation.or(s.generation);
        row.servo_deltas_deg = row.servo_deltas_deg.or(s.servo_deltas_deg);
        row.catch_delay_secs = row.catch_delay_secs.or(s.catch_delay_secs);
        row.grasp_offset_mm = row.grasp_offset_mm.or(s.grasp_offset_mm);
        true
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    #[test]
    fn a_csv_sidecar_fills_what_a_bag_left_empty_and_never_what_metadata_gave() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("actions.csv");
        std::fs::write(
            &csv,
            "file_stem,object,candidate,s0_deg,s1_deg,s2_deg,s3_deg,s4_deg,s5_deg,catch_delay_secs,grasp_offset_mm,generation\n\
             run07_0,pen2,c07,-20,0,14,0,0,0,0.4,2.5,3\n\
             t000,pen9,c99,1,1,1,1,1,1,9,9,9\n",
        )
        .unwrap();
        let a = Actions::load(&csv).unwrap();
        assert_eq!(a.len(), 2);
        let mut bag = TrialRow {
            trial_id: "run07_0".into(),
            path: "bags/run07/run07_0.mcap".into(),
            ..Default::default()
        };
        assert!(a.apply(&mut bag));
        assert_eq!(bag.object, "pen2");
        assert_eq!(bag.candidate, "c07");
        assert_eq!(bag.generation, Some(3));
        assert_eq!(
            bag.servo_deltas_deg,
            Some([-20.0, 0.0, 14.0, 0.0, 0.0, 0.0])
        );
        assert_eq!(bag.catch_delay_secs, Some(0.4));
        let mut ours = TrialRow {
            trial_id: "test/t000".into(),
            path: "trials/t000.mcap".into(),
            object: "pen1".into(),
            candidate: "t000".into(),
            generation: Some(0),
            servo_deltas_deg: Some([2.0; 6]),
            catch_delay_secs: Some(0.3),
            grasp_offset_mm: Some(0.0),
            ..Default::default()
        };
        let before = ours.clone();
        assert!(a.apply(&mut ours));
        assert_eq!(ours, before);
        let mut other = TrialRow {
            path: "x/other.mcap".into(),
            ..Default::default()
        };
        assert!(!a.apply(&mut other));
    }

    #[test]
    fn a_sidecar_without_its_key_or_with_a_stem_twice_is_refused_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("a.csv");
        std::fs::write(&csv, "stem,object\nx,pen1\n").unwrap();
        let e = Actions::load(&csv).unwrap_err().to_string();
        assert!(e.contains("a.csv") && e.contains("file_stem"), "{e}");
        std::fs::write(&csv, "file_stem,object\nx,pen1\nx,pen2\n").unwrap();
        let e = Actions::load(&csv).unwrap_err().to_string();
        assert!(e.contains("x has more than one row"), "{e}");
    }
}
