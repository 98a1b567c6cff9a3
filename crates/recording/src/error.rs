//! The error of writing or reading a recording: every one names the file.

use std::path::{Path, PathBuf};

/// What went wrong writing or reading a recording; every variant names the file.
///
/// ```
/// let e = adaptigrip_recording::read_run_mcap("no/such/run.mcap".as_ref()).unwrap_err();
/// assert!(e.to_string().starts_with("cannot read no/such/run.mcap"));
/// assert_eq!(e.path(), std::path::Path::new("no/such/run.mcap"));
/// ```
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    /// The file could not be created, written or read.
    #[error("cannot {action} {path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// `read`, `create` or `write`.
        action: &'static str,
        /// The operating system's error.
        #[source]
        error: std::io::Error,
    },
    /// The file does not start with the MCAP magic bytes.
    #[error("{path} is not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The MCAP library refused to write the file, or found the file damaged or truncated
    /// (a record cut short, a CRC that does not match, no footer).
    #[error("{path}: {message}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the MCAP library said, with what was being done.
        message: String,
    },
    /// A channel the recording must have is not in the file.
    #[error("{path}: no {topic} channel (the file has: {found})")]
    MissingChannel {
        /// The file.
        path: PathBuf,
        /// The topic looked for.
        topic: String,
        /// The topics the file has, comma-separated.
        found: String,
    },
    /// A channel's schema or encoding is not the one this crate writes.
    #[error("{path}: channel {topic}: {message}")]
    BadChannel {
        /// The file.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// What is wrong.
        message: String,
    },
    /// A message does not match its channel's schema, or does not line up with the
    /// messages of the other channels.
    #[error("{path}: message {index} on {topic}: {message}")]
    BadMessage {
        /// The file.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// The message's index on its channel, from 0.
        index: usize,
        /// What is wrong.
        message: String,
    },
    /// The run's metadata record is missing, or one of its entries is unusable (or, when
    /// writing, an extra entry takes a name the recording reserves).
    #[error("{path}: metadata {name:?}: {message}")]
    BadMetadata {
        /// The file.
        path: PathBuf,
        /// The metadata record's name ([`METADATA_NAME`](crate::METADATA_NAME)).
        name: String,
        /// What is wrong.
        message: String,
    },
}

impl RecordingError {
    /// The file the error is about.
    ///
    /// ```
    /// let e = adaptigrip_recording::read_run_mcap("missing.mcap".as_ref()).unwrap_err();
    /// assert_eq!(e.path().to_str(), Some("missing.mcap"));
    /// ```
    pub fn path(&self) -> &Path {
        match self {
            Self::Io { path, .. }
            | Self::NotMcap { path }
            | Self::Mcap { path, .. }
            | Self::MissingChannel { path, .. }
            | Self::BadChannel { path, .. }
            | Self::BadMessage { path, .. }
            | Self::BadMetadata { path, .. } => path,
        }
    }
}
