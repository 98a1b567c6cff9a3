//! # adaptigrip-recording
//!
//! MCAP recordings of adaptigrip runs, for Foxglove, the `mcap` tools and any MCAP reader:
//! [`write_run_mcap`] writes a run's [`Trace`](adaptigrip_core::Trace) as one channel per
//! signal group, each with a JSON Schema and JSON messages, timestamped on the run's own
//! clock, with the run's [`RunMetadata`] in a metadata record and its [`RunEvent`]s (start,
//! contact, end, faults, failures, telemetry gaps) on an `/events` channel;
//! [`read_run_mcap`] reads it back, every number bit for bit.
//!
//! | topic | schema | fields beside `phase`, `time_s`, `sample_time_s` |
//! | --- | --- | --- |
//! | [`/force`](topics::FORCE) | `adaptigrip.Force` | `force_n`, `target_force_n`, `tangential_force_n` |
//! | [`/position`](topics::POSITION) | `adaptigrip.Position` | `position_mm` |
//! | [`/stiffness`](topics::STIFFNESS) | `adaptigrip.Stiffness` | `stiffness_estimate_n_per_mm`, `true_stiffness_n_per_mm` (null: unknown) |
//! | [`/command`](topics::COMMAND) | `adaptigrip.Command` | `velocity_command_mm_s` |
//! | [`/events`](topics::EVENTS) | `adaptigrip.Event` | `kind`, `message`, `data` (no `sample_time_s`) |
//!
//! Schemas are in encoding `jsonschema` (the schema data is the JSON Schema's text) and
//! messages in `json`, as Foxglove expects. Each row channel has one message per control
//! period, the approach's rows first; `phase` is `approach` or `tracking`.
//!
//! **Timestamps.** A message's `log_time` and `publish_time` (nanoseconds) are on the *run
//! clock* ([`run_clock_ns`]): 0 at the approach's start; an approach row at its `time_s`
//! (seconds since the approach began), a tracking row at `summary.approach_s + time_s`
//! (its `time_s` counts from contact). The whole run is one increasing clock with contact
//! at the approach's duration. The messages' own `time_s` is the record's, unchanged, so
//! that the rows read back bit for bit.
//!
//! The files are chunked, each chunk compressed with zstd, with CRCs and the summary
//! section. Numbers are written in serde_json's shortest form that reads
//! back to the same f64; a non-finite one (JSON has none) is written as null and reads back
//! as NaN.
//!
//! ```
//! use adaptigrip_core::{StepRecord, Trace};
//! use adaptigrip_recording::{read_run_mcap, write_run_mcap, RunEvent, RunMetadata};
//!
//! let trace = Trace {
//!     period_s: 0.01,
//!     records: (0..100)
//!         .map(|i| StepRecord { time_s: i as f64 * 0.01, force_n: 1.0 + 0.1 * i as f64, ..Default::default() })
//!         .collect(),
//!     ..Default::default()
//! };
//! let metadata = RunMetadata::new("my-program", "lsm+pi").object("tofu");
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("run.mcap");
//! write_run_mcap(&path, &trace, &metadata, &RunEvent::lifecycle(&trace, "finished")).unwrap();
//!
//! let run = read_run_mcap(&path).unwrap();
//! assert_eq!(run.trace, trace);
//! assert_eq!(run.metadata.object.as_deref(), Some("tofu"));
//! assert_eq!(run.events.len(), 3);
//! ```
#![warn(missing_docs)]

mod error;
mod read;
mod run;
mod wire;
mod write;

pub use error::RecordingError;
pub use read::{has_mcap_magic, is_mcap_file, read_run_mcap, ChannelInfo, RecordedRun};
pub use run::{run_clock_ns, EventKind, Phase, RunEvent, RunMetadata};
pub use write::{write_run_mcap, RecordingSummary};

/// The topics of a recording's channels.
///
/// ```
/// assert_eq!(adaptigrip_recording::topics::ALL[0], "/force");
/// ```
pub mod topics {
    /// Forces: `force_n`, `target_force_n`, `tangential_force_n`.
    pub const FORCE: &str = "/force";
    /// The finger's position: `position_mm`.
    pub const POSITION: &str = "/position";
    /// Stiffness: `stiffness_estimate_n_per_mm`, `true_stiffness_n_per_mm`.
    pub const STIFFNESS: &str = "/stiffness";
    /// The velocity command: `velocity_command_mm_s`.
    pub const COMMAND: &str = "/command";
    /// The run's events: `kind`, `message`, `data`.
    pub const EVENTS: &str = "/events";
    /// Every topic, in the order the channels are written.
    pub const ALL: [&str; 5] = [FORCE, POSITION, STIFFNESS, COMMAND, EVENTS];
}

/// The name of the metadata record that holds the run's [`RunMetadata`] and the trace's
/// period and summary.
///
/// ```
/// assert_eq!(adaptigrip_recording::METADATA_NAME, "adaptigrip.run");
/// ```
pub const METADATA_NAME: &str = "adaptigrip.run";

/// The metadata record's `recording_format` entry: this layout's name and version.
///
/// ```
/// assert!(adaptigrip_recording::FORMAT.starts_with("adaptigrip.run/"));
/// ```
pub const FORMAT: &str = "adaptigrip.run/1";

/// Every channel's schema encoding: JSON Schema.
///
/// ```
/// assert_eq!(adaptigrip_recording::SCHEMA_ENCODING, "jsonschema");
/// ```
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// Every channel's message encoding: JSON.
///
/// ```
/// assert_eq!(adaptigrip_recording::MESSAGE_ENCODING, "json");
/// ```
pub const MESSAGE_ENCODING: &str = "json";

/// The JSON Schema text of a topic's channel, as written in the file (`None` for a topic
/// the recording does not have).
///
/// ```
/// let schema: serde_json::Value =
///     serde_json::from_str(&adaptigrip_recording::schema_json("/force").unwrap()).unwrap();
/// assert_eq!(schema["title"], "adaptigrip.Force");
/// ```
pub fn schema_json(topic: &str) -> Option<String> {
    wire::CHANNELS
        .iter()
        .find(|c| c.topic == topic)
        .map(wire::schema_text)
}

/// The README's examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

#[cfg(test)]
mod tests;
