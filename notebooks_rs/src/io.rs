//! Reading the input tables (Parquet, JSON) with errors that name the file and column, and
//! writing outputs atomically (temporary file, fsync, rename).

use std::path::{Path, PathBuf};

use polars::prelude::*;
use serde::de::DeserializeOwned;

use crate::error::NotebookError;

/// A Parquet table and the file it came from.
pub struct Table {
    /// The file.
    pub path: PathBuf,
    /// Its rows.
    pub df: DataFrame,
}

impl Table {
    /// Reads `path`; `hint` says what writes it, for the error when it is missing.
    pub fn read(path: &Path, hint: &str) -> Result<Table, NotebookError> {
        let file = std::fs::File::open(path).map_err(|e| missing_or(path, hint, e))?;
        let df = ParquetReader::new(file)
            .finish()
            .map_err(|e| malformed(path, format!("not a Parquet table ({e})")))?;
        Ok(Table {
            path: path.into(),
            df,
        })
    }

    /// Number of rows.
    pub fn height(&self) -> usize {
        self.df.height()
    }

    fn column(&self, name: &str) -> Result<&Column, NotebookError> {
        self.df
            .column(name)
            .map_err(|_| malformed(&self.path, format!("no column {name:?}")))
    }

    /// A numeric column as `f64` (any integer or float type).
    pub fn f64s(&self, name: &str) -> Result<Vec<Option<f64>>, NotebookError> {
        let c = self
            .column(name)?
            .cast(&DataType::Float64)
            .map_err(|e| malformed(&self.path, format!("column {name:?} is not numeric ({e})")))?;
        let ca = c
            .f64()
            .map_err(|e| malformed(&self.path, format!("column {name:?}: {e}")))?;
        Ok(ca.iter().collect())
    }

    /// A text column.
    pub fn strs(&self, name: &str) -> Result<Vec<Option<String>>, NotebookError> {
        let ca = self
            .column(name)?
            .str()
            .map_err(|e| malformed(&self.path, format!("column {name:?} is not text ({e})")))?;
        Ok(ca.iter().map(|s| s.map(str::to_string)).collect())
    }

    /// A boolean column.
    pub fn bools(&self, name: &str) -> Result<Vec<Option<bool>>, NotebookError> {
        let ca = self
            .column(name)?
            .bool()
            .map_err(|e| malformed(&self.path, format!("column {name:?} is not boolean ({e})")))?;
        Ok(ca.iter().collect())
    }
}

/// Reads a JSON file into `T`.
pub fn read_json<T: DeserializeOwned>(path: &Path, hint: &str) -> Result<T, NotebookError> {
    let text = std::fs::read_to_string(path).map_err(|e| missing_or(path, hint, e))?;
    serde_json::from_str(&text).map_err(|e| malformed(path, e.to_string()))
}

/// The error for a file that could not be opened.
fn missing_or(path: &Path, hint: &str, e: std::io::Error) -> NotebookError {
    if e.kind() == std::io::ErrorKind::NotFound {
        NotebookError::Missing {
            path: path.into(),
            hint: hint.into(),
        }
    } else {
        malformed(path, format!("cannot read it ({e})"))
    }
}

/// A malformed-input error.
pub fn malformed(path: &Path, problem: String) -> NotebookError {
    NotebookError::Malformed {
        path: path.into(),
        problem,
    }
}

/// Writes `bytes` to `path` atomically (the shared `softspin_schemas::atomic_file`), so a
/// killed run leaves the old file or the new one, never half of one.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), NotebookError> {
    softspin_schemas::atomic_file::write_atomically(path, bytes).map_err(|source| {
        NotebookError::Write {
            path: path.into(),
            source,
        }
    })
}
