//! Writing a run's recording.

use crate::run::{run_clock_ns, Phase, RunEvent, RunMetadata};
use crate::wire::{
    schema_text, CommandMessage, EventMessage, ForceMessage, PositionMessage, StiffnessMessage,
    CHANNELS,
};
use crate::{RecordingError, FORMAT, MESSAGE_ENCODING, METADATA_NAME, SCHEMA_ENCODING};
use adaptigrip_core::{StepRecord, Trace};
use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// What [`write_run_mcap`] wrote.
///
/// ```
/// use adaptigrip_core::{StepRecord, Trace};
/// use adaptigrip_recording::{write_run_mcap, RunMetadata};
/// let dir = tempfile::tempdir().unwrap();
/// let trace = Trace { period_s: 0.01, records: vec![StepRecord::default(); 2], ..Default::default() };
/// let s = write_run_mcap(&dir.path().join("run.mcap"), &trace, &RunMetadata::new("test", "lsm+pi"), &[]).unwrap();
/// assert_eq!((s.schemas, s.channels, s.messages), (5, 5, 8));
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingSummary {
    /// The file written.
    pub path: PathBuf,
    /// Schemas written (one per channel).
    pub schemas: usize,
    /// Channels written.
    pub channels: usize,
    /// Messages written, on every channel.
    pub messages: u64,
    /// Messages per topic.
    pub messages_per_topic: BTreeMap<String, u64>,
    /// The earliest message's log time, in ns on the run clock (0 without messages).
    pub start_time_ns: u64,
    /// The latest message's log time, in ns on the run clock (0 without messages).
    pub end_time_ns: u64,
    /// The file's size, in bytes.
    pub bytes: u64,
}

/// The keys of the metadata record that [`RunMetadata::extra`] may not take.
pub(crate) const RESERVED_KEYS: [&str; 13] = [
    "recording_format",
    "source",
    "combination",
    "object",
    "conditions",
    "reference",
    "model_sha256",
    "firmware",
    "adaptigrip_version",
    "period_s",
    "approach_s",
    "contact_time_s",
    "steps",
];

/// The metadata record's entries for `metadata` and `trace`.
fn metadata_entries(
    path: &Path,
    trace: &Trace,
    metadata: &RunMetadata,
) -> Result<BTreeMap<String, String>, RecordingError> {
    let mut m = BTreeMap::new();
    for key in metadata.extra.keys() {
        if RESERVED_KEYS.contains(&key.as_str()) {
            return Err(RecordingError::BadMetadata {
                path: path.to_path_buf(),
                name: METADATA_NAME.into(),
                message: format!(
                    "the extra entry {key:?} takes a name the recording reserves (reserved: {})",
                    RESERVED_KEYS.join(", ")
                ),
            });
        }
    }
    m.extend(metadata.extra.clone());
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    put("recording_format", FORMAT.into());
    put("source", metadata.source.clone());
    put("combination", metadata.combination.clone());
    put("adaptigrip_version", metadata.adaptigrip_version.clone());
    // Rust prints an f64 in the shortest form that parses back to it, bit for bit.
    put("period_s", trace.period_s.to_string());
    put("approach_s", trace.summary.approach_s.to_string());
    put("contact_time_s", trace.summary.contact_time_s.to_string());
    put("steps", trace.summary.steps.to_string());
    if let Some(o) = &metadata.object {
        put("object", o.clone());
    }
    for (key, value) in [
        ("conditions", &metadata.conditions),
        ("reference", &metadata.reference),
        ("firmware", &metadata.firmware),
    ] {
        if let Some(v) = value {
            put(key, v.to_string());
        }
    }
    if let Some(sha) = &metadata.model_sha256 {
        put("model_sha256", sha.clone());
    }
    Ok(m)
}

/// The four row messages of `record` in `phase`, as JSON, in channel order.
fn row_messages(record: &StepRecord, phase: Phase) -> [Vec<u8>; 4] {
    let (time_s, sample_time_s) = (record.time_s, record.sample_time_s);
    let bytes = |v: Result<Vec<u8>, serde_json::Error>| v.expect("a message serializes");
    [
        bytes(serde_json::to_vec(&ForceMessage {
            phase,
            time_s,
            sample_time_s,
            force_n: record.force_n,
            target_force_n: record.target_force_n,
            tangential_force_n: record.tangential_force_n,
        })),
        bytes(serde_json::to_vec(&PositionMessage {
            phase,
            time_s,
            sample_time_s,
            position_mm: record.position_mm,
        })),
        bytes(serde_json::to_vec(&StiffnessMessage {
            phase,
            time_s,
            sample_time_s,
            stiffness_estimate_n_per_mm: record.stiffness_estimate_n_per_mm,
            true_stiffness_n_per_mm: record.true_stiffness_n_per_mm,
        })),
        bytes(serde_json::to_vec(&CommandMessage {
            phase,
            time_s,
            sample_time_s,
            velocity_command_mm_s: record.velocity_command_mm_s,
        })),
    ]
}

fn event_message(event: &RunEvent) -> Vec<u8> {
    serde_json::to_vec(&EventMessage {
        phase: event.phase,
        time_s: event.time_s,
        kind: event.kind,
        message: event.message.clone(),
        data: event.data.clone(),
    })
    .expect("an event serializes")
}

/// Writes `trace` as an MCAP file at `path` (replacing one there): the rows on four
/// channels, `events` on a fifth, and `metadata` (with the trace's period and summary) in
/// one [`METADATA_NAME`] metadata record. [`read_run_mcap`](crate::read_run_mcap) reads it
/// back, every number bit for bit.
///
/// The channels ([`topics`](crate::topics)), each with a JSON Schema (schema encoding
/// `jsonschema`) and JSON messages (message encoding `json`), one message per row on each
/// row channel, the approach's rows first:
///
/// | topic | fields beside `phase`, `time_s`, `sample_time_s` |
/// | --- | --- |
/// | `/force` | `force_n`, `target_force_n`, `tangential_force_n` |
/// | `/position` | `position_mm` |
/// | `/stiffness` | `stiffness_estimate_n_per_mm`, `true_stiffness_n_per_mm` (null: unknown) |
/// | `/command` | `velocity_command_mm_s` |
/// | `/events` | `kind`, `message`, `data` (one message per event) |
///
/// Each row's `time_s` is its record's (since the approach began in the approach, since
/// contact in tracking); its `log_time` and `publish_time` are on the run clock
/// ([`run_clock_ns`]): the approach's start is 0, tracking rows are offset by
/// `trace.summary.approach_s`. Events are written among the rows in log-time order.
/// A number that is not finite is written as null (JSON has none) and reads back as NaN.
/// The file is chunked, each chunk compressed with zstd (on this thread: the same bytes
/// every time), with CRCs and the summary section (indexes, statistics).
///
/// ```
/// use adaptigrip_core::{StepRecord, Trace};
/// use adaptigrip_recording::{read_run_mcap, write_run_mcap, RunEvent, RunMetadata};
///
/// let trace = Trace {
///     period_s: 0.01,
///     records: vec![StepRecord { force_n: 1.5, ..Default::default() }; 100],
///     ..Default::default()
/// };
/// let metadata = RunMetadata::new("my-program", "lsm+pi").object("tofu");
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("run.mcap");
/// let written = write_run_mcap(&path, &trace, &metadata, &RunEvent::lifecycle(&trace, "finished")).unwrap();
/// assert_eq!(written.messages, 4 * 100 + 3);
/// let run = read_run_mcap(&path).unwrap();
/// assert_eq!(run.trace, trace);
/// assert_eq!(run.metadata, metadata);
/// ```
pub fn write_run_mcap(
    path: &Path,
    trace: &Trace,
    metadata: &RunMetadata,
    events: &[RunEvent],
) -> Result<RecordingSummary, RecordingError> {
    let entries = metadata_entries(path, trace, metadata)?;
    let io = |action: &'static str| {
        move |error: std::io::Error| RecordingError::Io {
            path: path.to_path_buf(),
            action,
            error,
        }
    };
    let mcap_error = |doing: &str| {
        let doing = doing.to_string();
        move |error: mcap::McapError| RecordingError::Mcap {
            path: path.to_path_buf(),
            message: format!("{doing}: {error}"),
        }
    };
    let file = std::fs::File::create(path).map_err(io("create"))?;
    let options = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .library(format!(
            "adaptigrip-recording/{} ({})",
            env!("CARGO_PKG_VERSION"),
            mcap::LIBRARY_IDENTIFIER
        ));
    let mut writer = options
        .create(BufWriter::new(file))
        .map_err(mcap_error("cannot start the file"))?;
    let mut channel_ids = Vec::with_capacity(CHANNELS.len());
    for spec in &CHANNELS {
        let schema_id = writer
            .add_schema(
                spec.schema_name,
                SCHEMA_ENCODING,
                schema_text(spec).as_bytes(),
            )
            .map_err(mcap_error("cannot write a schema"))?;
        let id = writer
            .add_channel(schema_id, spec.topic, MESSAGE_ENCODING, &BTreeMap::new())
            .map_err(mcap_error("cannot write a channel"))?;
        channel_ids.push(id);
    }
    writer
        .write_metadata(&mcap::records::Metadata {
            name: METADATA_NAME.to_string(),
            metadata: entries,
        })
        .map_err(mcap_error("cannot write the metadata"))?;

    let approach_s = trace.summary.approach_s;
    let rows = trace
        .approach
        .iter()
        .map(|r| (Phase::Approach, r))
        .chain(trace.records.iter().map(|r| (Phase::Tracking, r)));
    // Events in log-time order (stable: equal times keep the caller's order), each written
    // before the first row that comes after it; the rows keep the trace's order.
    let mut events: Vec<&RunEvent> = events.iter().collect();
    events.sort_by_key(|e| e.log_time_ns(approach_s));
    let mut events = events.into_iter().peekable();
    let mut sequences = [0u32; 5];
    let mut counts = [0u64; 5];
    let (mut start_ns, mut end_ns) = (u64::MAX, 0u64);
    let mut write = |writer: &mut mcap::Writer<BufWriter<std::fs::File>>,
                     channel: usize,
                     time_ns: u64,
                     data: &[u8]|
     -> Result<(), RecordingError> {
        writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel_ids[channel],
                    sequence: sequences[channel],
                    log_time: time_ns,
                    publish_time: time_ns,
                },
                data,
            )
            .map_err(mcap_error("cannot write a message"))?;
        sequences[channel] = sequences[channel].wrapping_add(1);
        counts[channel] += 1;
        start_ns = start_ns.min(time_ns);
        end_ns = end_ns.max(time_ns);
        Ok(())
    };
    for (phase, record) in rows {
        let time_ns = run_clock_ns(phase, record.time_s, approach_s);
        while let Some(e) = events.next_if(|e| e.log_time_ns(approach_s) <= time_ns) {
            write(&mut writer, 4, e.log_time_ns(approach_s), &event_message(e))?;
        }
        for (channel, data) in row_messages(record, phase).iter().enumerate() {
            write(&mut writer, channel, time_ns, data)?;
        }
    }
    for e in events {
        write(&mut writer, 4, e.log_time_ns(approach_s), &event_message(e))?;
    }
    writer
        .finish()
        .map_err(mcap_error("cannot finish the file"))?;
    let mut file = writer
        .into_inner()
        .into_inner()
        .map_err(|e| io("write")(e.into_error()))?;
    file.flush().map_err(io("write"))?;
    let bytes = file.metadata().map_err(io("write"))?.len();
    let messages_per_topic = CHANNELS
        .iter()
        .zip(counts)
        .map(|(spec, n)| (spec.topic.to_string(), n))
        .collect();
    Ok(RecordingSummary {
        path: path.to_path_buf(),
        schemas: CHANNELS.len(),
        channels: CHANNELS.len(),
        messages: counts.iter().sum(),
        messages_per_topic,
        start_time_ns: if start_ns == u64::MAX { 0 } else { start_ns },
        end_time_ns: end_ns,
        bytes,
    })
}
