//! Why a report file could not be written.

use std::path::PathBuf;

/// Why a CSV, chart or JSON file could not be written. Every variant names the file (or
/// directory) it happened to.
///
/// The message already contains the underlying error, so [`source`](std::error::Error::source)
/// is `None`: in an `anyhow` chain (`{:#}`) the cause is printed once.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// A directory could not be created.
    #[error("cannot create {}: {error}", .path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// What the file system said.
        error: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {}: {error}", .path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What the file system said.
        error: std::io::Error,
    },
    /// A CSV file could not be created or written.
    #[error("cannot write {}: {error}", .path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// What the CSV writer said.
        error: csv::Error,
    },
    /// A value could not be serialized to JSON.
    #[error("cannot serialize {}: {error}", .path.display())]
    Json {
        /// The file it was meant for.
        path: PathBuf,
        /// What the serializer said.
        error: serde_json::Error,
    },
    /// A chart could not be drawn: its input is inconsistent (e.g. a row of a different
    /// length), or the plotting library failed or panicked. Nothing is written then.
    #[error("cannot draw {chart} {}: {message}", .path.display())]
    Draw {
        /// The SVG file.
        path: PathBuf,
        /// Which kind of chart: `chart`, `heat map`, `bar chart`.
        chart: &'static str,
        /// What went wrong.
        message: String,
    },
    /// An MCAP recording could not be written (its message names the file too).
    #[error("{message}")]
    Recording {
        /// The `.mcap` file.
        path: PathBuf,
        /// What the recording writer said.
        message: String,
    },
}

impl ReportError {
    /// The file or directory the error happened to.
    pub fn path(&self) -> &std::path::Path {
        match self {
            Self::CreateDir { path, .. }
            | Self::Write { path, .. }
            | Self::Csv { path, .. }
            | Self::Json { path, .. }
            | Self::Draw { path, .. }
            | Self::Recording { path, .. } => path,
        }
    }
}
