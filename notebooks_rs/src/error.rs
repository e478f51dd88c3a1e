//! What can go wrong in a notebook: every error names the file it is about.

use std::path::PathBuf;

/// Why a notebook could not run.
#[derive(Debug, thiserror::Error)]
pub enum NotebookError {
    /// An input table or file does not exist.
    #[error("missing {path}: {hint}")]
    Missing {
        /// The file looked for.
        path: PathBuf,
        /// What writes it.
        hint: String,
    },
    /// An input exists but cannot be read as the table it should be.
    #[error("malformed {path}: {problem}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// plotters could not draw or encode a figure.
    #[error("cannot draw {path}: {message}")]
    Plot {
        /// The figure being drawn.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// An output could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The output.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The bundled font is not a font (a broken checkout).
    #[error("the bundled font notebooks_rs/assets/DejaVuSans.ttf cannot be loaded")]
    Font,
}
