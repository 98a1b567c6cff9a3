//! Reading a run's recording back.

use crate::run::{Phase, RunEvent, RunMetadata};
use crate::wire::{
    ChannelSpec, CommandMessage, EventMessage, ForceMessage, PositionMessage, StiffnessMessage,
    COMMAND, EVENTS, FORCE, POSITION, STIFFNESS,
};
use crate::write::RESERVED_KEYS;
use crate::{RecordingError, MESSAGE_ENCODING, METADATA_NAME, SCHEMA_ENCODING};
use adaptigrip_core::{RunSummary, StepRecord, Trace};
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::de::DeserializeOwned;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// One channel of a recording, as the file describes it.
///
/// ```
/// let c = adaptigrip_recording::ChannelInfo::default();
/// assert_eq!(c.messages, 0);
/// ```
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ChannelInfo {
    /// The topic (`/force`, ...).
    pub topic: String,
    /// The schema's name (`adaptigrip.Force`, ...; empty for a channel without a schema).
    pub schema_name: String,
    /// The schema's encoding (`jsonschema`).
    pub schema_encoding: String,
    /// The messages' encoding (`json`).
    pub message_encoding: String,
    /// Messages on the channel.
    pub messages: u64,
}

/// A recording read back by [`read_run_mcap`]: the run's trace (the approach's rows and the
/// tracking rows apart, the period, the summary), its metadata, its events and the file's
/// channels.
///
/// ```
/// let run = adaptigrip_recording::RecordedRun::default();
/// assert!(run.trace.records.is_empty() && run.events.is_empty());
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordedRun {
    /// The rows: `approach` and `records` as written, `period_s` and `summary` from the
    /// metadata record.
    pub trace: Trace,
    /// The run's metadata.
    pub metadata: RunMetadata,
    /// The `/events` messages, in file order (empty when the file has no `/events`
    /// channel).
    pub events: Vec<RunEvent>,
    /// Every channel in the file, by channel id.
    pub channels: Vec<ChannelInfo>,
    /// Schema records in the file (each counted once).
    pub schemas: usize,
}

impl RecordedRun {
    /// Every row in run order: the approach's, then the tracking rows.
    ///
    /// ```
    /// use adaptigrip_core::{StepRecord, Trace};
    /// let mut run = adaptigrip_recording::RecordedRun::default();
    /// run.trace = Trace { approach: vec![StepRecord::default()], records: vec![StepRecord::default(); 2], ..Default::default() };
    /// assert_eq!(run.rows().count(), 3);
    /// ```
    pub fn rows(&self) -> impl Iterator<Item = &StepRecord> {
        self.trace.approach.iter().chain(&self.trace.records)
    }

    /// The channel on `topic`, if the file has one.
    ///
    /// ```
    /// let run = adaptigrip_recording::RecordedRun::default();
    /// assert!(run.channel("/force").is_none());
    /// ```
    pub fn channel(&self, topic: &str) -> Option<&ChannelInfo> {
        self.channels.iter().find(|c| c.topic == topic)
    }
}

/// Whether `bytes` start with the MCAP magic bytes (`\x89MCAP0\r\n`).
///
/// ```
/// assert!(adaptigrip_recording::has_mcap_magic(b"\x89MCAP0\r\n..."));
/// assert!(!adaptigrip_recording::has_mcap_magic(b"time_s,force_n\n"));
/// ```
pub fn has_mcap_magic(bytes: &[u8]) -> bool {
    bytes.starts_with(mcap::MAGIC)
}

/// Whether the file at `path` starts with the MCAP magic bytes (false for a file that
/// cannot be read).
///
/// ```
/// assert!(!adaptigrip_recording::is_mcap_file("no/such/file".as_ref()));
/// ```
pub fn is_mcap_file(path: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok()
        && has_mcap_magic(&head)
}

#[derive(PartialEq)]
struct RawChannel {
    topic: String,
    schema_id: u16,
    message_encoding: String,
}

#[derive(PartialEq)]
struct RawSchema {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

/// Everything of the file this crate reads: the records, checked by the MCAP reader.
#[derive(Default)]
struct Records {
    schemas: BTreeMap<u16, RawSchema>,
    channels: BTreeMap<u16, RawChannel>,
    /// (channel id, data), in file order.
    messages: Vec<(u16, Vec<u8>)>,
    metadata: Option<BTreeMap<String, String>>,
}

fn scan(path: &Path, bytes: &[u8]) -> Result<Records, RecordingError> {
    let damaged = |error: String| RecordingError::Mcap {
        path: path.to_path_buf(),
        message: format!("damaged or truncated MCAP file: {error}"),
    };
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_record_length_limit(bytes.len())
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_check_finishes_after_end_magic(true),
    );
    let mut rest = bytes;
    let mut out = Records::default();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| damaged(e.to_string()))? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { opcode, data } => {
                let record =
                    mcap::parse_record(opcode, data).map_err(|e| damaged(e.to_string()))?;
                take(path, record, &mut out)?;
            }
        }
    }
    Ok(out)
}

/// Keeps `value` as the definition of `id` in `map`: a record may be repeated (the summary
/// section repeats them) but not redefined.
fn define_once<T: PartialEq>(
    map: &mut BTreeMap<u16, T>,
    id: u16,
    value: T,
    what: &str,
) -> Result<(), String> {
    match map.get(&id) {
        Some(known) if *known != value => Err(format!("{what} {id} is defined twice, differently")),
        Some(_) => Ok(()),
        None => {
            map.insert(id, value);
            Ok(())
        }
    }
}

/// Keeps what `record` holds for the recording; a schema or channel redefined with other
/// content, or a second run-metadata record, is an error.
fn take(path: &Path, record: Record<'_>, out: &mut Records) -> Result<(), RecordingError> {
    let invalid = |message: String| RecordingError::Mcap {
        path: path.to_path_buf(),
        message,
    };
    match record {
        Record::Schema { header, data } => {
            if header.id == 0 {
                return Err(invalid("a schema has the id 0, which means none".into()));
            }
            let schema = RawSchema {
                name: header.name,
                encoding: header.encoding,
                data: data.into_owned(),
            };
            define_once(&mut out.schemas, header.id, schema, "schema").map_err(invalid)?;
        }
        Record::Channel(c) => {
            let channel = RawChannel {
                topic: c.topic,
                schema_id: c.schema_id,
                message_encoding: c.message_encoding,
            };
            define_once(&mut out.channels, c.id, channel, "channel").map_err(invalid)?;
        }
        Record::Message { header, data } => {
            if !out.channels.contains_key(&header.channel_id) {
                return Err(invalid(format!(
                    "message {} is on channel {}, which is not defined before it",
                    header.sequence, header.channel_id
                )));
            }
            out.messages.push((header.channel_id, data.into_owned()));
        }
        Record::Metadata(m) if m.name == METADATA_NAME => {
            if out.metadata.is_some() {
                return Err(RecordingError::BadMetadata {
                    path: path.to_path_buf(),
                    name: METADATA_NAME.into(),
                    message: "the file has two such records".into(),
                });
            }
            out.metadata = Some(m.metadata);
        }
        _ => {}
    }
    Ok(())
}

/// The messages of `spec`'s channel, decoded, with the channel checked (its encodings and
/// schema name); `None` for a missing channel.
fn decode<T: DeserializeOwned>(
    path: &Path,
    records: &Records,
    spec: &ChannelSpec,
) -> Result<Option<Vec<T>>, RecordingError> {
    let bad_channel = |message: String| RecordingError::BadChannel {
        path: path.to_path_buf(),
        topic: spec.topic.to_string(),
        message,
    };
    let ids: Vec<u16> = records
        .channels
        .iter()
        .filter(|(_, c)| c.topic == spec.topic)
        .map(|(&id, _)| id)
        .collect();
    let id = match ids.as_slice() {
        [] => return Ok(None),
        [id] => *id,
        _ => return Err(bad_channel(format!("{} channels on the topic", ids.len()))),
    };
    let channel = &records.channels[&id];
    if channel.message_encoding != MESSAGE_ENCODING {
        return Err(bad_channel(format!(
            "message encoding {:?}, expected {MESSAGE_ENCODING:?}",
            channel.message_encoding
        )));
    }
    let schema = records
        .schemas
        .get(&channel.schema_id)
        .ok_or_else(|| bad_channel(format!("its schema {} is missing", channel.schema_id)))?;
    if schema.encoding != SCHEMA_ENCODING || schema.name != spec.schema_name {
        return Err(bad_channel(format!(
            "schema {:?} in encoding {:?}, expected {:?} in {SCHEMA_ENCODING:?}",
            schema.name, schema.encoding, spec.schema_name
        )));
    }
    records
        .messages
        .iter()
        .filter(|(c, _)| *c == id)
        .enumerate()
        .map(|(index, (_, data))| {
            serde_json::from_slice(data).map_err(|e| RecordingError::BadMessage {
                path: path.to_path_buf(),
                topic: spec.topic.to_string(),
                index,
                message: format!("does not match the {} schema: {e}", spec.schema_name),
            })
        })
        .collect::<Result<Vec<T>, _>>()
        .map(Some)
}

fn required<T: DeserializeOwned>(
    path: &Path,
    records: &Records,
    spec: &ChannelSpec,
) -> Result<Vec<T>, RecordingError> {
    decode(path, records, spec)?.ok_or_else(|| {
        let mut found: Vec<&str> = records
            .channels
            .values()
            .map(|c| c.topic.as_str())
            .collect();
        found.dedup();
        RecordingError::MissingChannel {
            path: path.to_path_buf(),
            topic: spec.topic.to_string(),
            found: if found.is_empty() {
                "no channel".into()
            } else {
                found.join(", ")
            },
        }
    })
}

/// The run metadata and the trace's period and summary from the metadata record's entries.
fn parse_metadata(
    path: &Path,
    entries: Option<BTreeMap<String, String>>,
) -> Result<(RunMetadata, f64, RunSummary), RecordingError> {
    let bad = |message: String| RecordingError::BadMetadata {
        path: path.to_path_buf(),
        name: METADATA_NAME.into(),
        message,
    };
    let mut m = entries.ok_or_else(|| bad("no such metadata record in the file".into()))?;
    let mut text = |key: &str| -> Result<String, RecordingError> {
        m.remove(key)
            .ok_or_else(|| bad(format!("no {key:?} entry")))
    };
    let number = |key: &str, value: String| -> Result<f64, RecordingError> {
        value
            .parse::<f64>()
            .map_err(|_| bad(format!("{key} is {value:?}, not a number")))
    };
    let _format = text("recording_format")?;
    let source = text("source")?;
    let combination = text("combination")?;
    let adaptigrip_version = text("adaptigrip_version")?;
    let period_s = number("period_s", text("period_s")?)?;
    let approach_s = number("approach_s", text("approach_s")?)?;
    let contact_time_s = number("contact_time_s", text("contact_time_s")?)?;
    let steps_text = text("steps")?;
    let steps = steps_text
        .parse::<usize>()
        .map_err(|_| bad(format!("steps is {steps_text:?}, not a whole number")))?;
    let mut json = |key: &str| -> Result<Option<serde_json::Value>, RecordingError> {
        m.remove(key)
            .map(|v| serde_json::from_str(&v).map_err(|e| bad(format!("{key} is not JSON: {e}"))))
            .transpose()
    };
    let conditions = json("conditions")?;
    let reference = json("reference")?;
    let firmware = json("firmware")?;
    let object = m.remove("object");
    let model_sha256 = m.remove("model_sha256");
    debug_assert!(RESERVED_KEYS.iter().all(|k| !m.contains_key(*k)));
    let metadata = RunMetadata {
        source,
        combination,
        object,
        conditions,
        reference,
        model_sha256,
        firmware,
        adaptigrip_version,
        extra: m,
    };
    let summary = RunSummary {
        steps,
        approach_s,
        contact_time_s,
    };
    Ok((metadata, period_s, summary))
}

/// Reads a recording [`write_run_mcap`](crate::write_run_mcap) wrote (or any MCAP file with
/// the same channels and metadata record): the rows, the approach's and the tracking ones
/// apart, every number as written, bit for bit; the metadata; the events.
///
/// Errors name the file and what is wrong: not an MCAP file, a damaged or truncated one (a
/// record cut short, a CRC that does not match), a missing `/force`, `/position`,
/// `/stiffness` or `/command` channel (`/events` may be absent), a channel of another
/// encoding or schema, a message that does not match its schema or does not line up with
/// the same row on the other channels (its phase and `time_s`), a missing or unusable
/// metadata entry. No input makes it panic.
///
/// ```
/// use adaptigrip_core::{StepRecord, Trace};
/// use adaptigrip_recording::{read_run_mcap, write_run_mcap, RunMetadata};
///
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("run.mcap");
/// let trace = Trace { period_s: 0.01, records: vec![StepRecord::default(); 5], ..Default::default() };
/// write_run_mcap(&path, &trace, &RunMetadata::new("test", "lsm+pi"), &[]).unwrap();
/// let run = read_run_mcap(&path).unwrap();
/// assert_eq!(run.trace.records.len(), 5);
/// assert_eq!(run.channel("/force").unwrap().messages, 5);
///
/// std::fs::write(&path, b"time_s,force_n\n").unwrap();
/// let e = read_run_mcap(&path).unwrap_err().to_string();
/// assert!(e.contains("is not an MCAP file"), "{e}");
/// ```
pub fn read_run_mcap(path: &Path) -> Result<RecordedRun, RecordingError> {
    let bytes = std::fs::read(path).map_err(|error| RecordingError::Io {
        path: path.to_path_buf(),
        action: "read",
        error,
    })?;
    if !has_mcap_magic(&bytes) {
        return Err(RecordingError::NotMcap {
            path: path.to_path_buf(),
        });
    }
    let records = scan(path, &bytes)?;
    let force: Vec<ForceMessage> = required(path, &records, &FORCE)?;
    let position: Vec<PositionMessage> = required(path, &records, &POSITION)?;
    let stiffness: Vec<StiffnessMessage> = required(path, &records, &STIFFNESS)?;
    let command: Vec<CommandMessage> = required(path, &records, &COMMAND)?;
    let events: Vec<EventMessage> = decode(path, &records, &EVENTS)?.unwrap_or_default();

    // The rows: the nth message of each row channel, which must be the same row (phase,
    // time and sample time, bit for bit).
    let misaligned = |topic: &str, index: usize, message: String| RecordingError::BadMessage {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        index,
        message,
    };
    for (topic, n) in [
        (POSITION.topic, position.len()),
        (STIFFNESS.topic, stiffness.len()),
        (COMMAND.topic, command.len()),
    ] {
        if n != force.len() {
            return Err(misaligned(
                topic,
                n.min(force.len()),
                format!(
                    "the channel has {n} messages and {} has {}: one per row on each",
                    FORCE.topic,
                    force.len()
                ),
            ));
        }
    }
    let same = |a: (Phase, f64, f64), b: (Phase, f64, f64)| {
        a.0 == b.0 && a.1.to_bits() == b.1.to_bits() && a.2.to_bits() == b.2.to_bits()
    };
    let mut trace = Trace::default();
    for (i, f) in force.iter().enumerate() {
        let key = (f.phase, f.time_s, f.sample_time_s);
        let (p, s, c) = (&position[i], &stiffness[i], &command[i]);
        for (topic, other) in [
            (POSITION.topic, (p.phase, p.time_s, p.sample_time_s)),
            (STIFFNESS.topic, (s.phase, s.time_s, s.sample_time_s)),
            (COMMAND.topic, (c.phase, c.time_s, c.sample_time_s)),
        ] {
            if !same(key, other) {
                return Err(misaligned(
                    topic,
                    i,
                    format!(
                        "is at {} {} s (sample {} s), but {}'s message {i} is at {} {} s (sample {} s): the channels' rows do not line up",
                        other.0.as_str(),
                        other.1,
                        other.2,
                        FORCE.topic,
                        key.0.as_str(),
                        key.1,
                        key.2
                    ),
                ));
            }
        }
        let record = StepRecord {
            time_s: f.time_s,
            force_n: f.force_n,
            target_force_n: f.target_force_n,
            position_mm: p.position_mm,
            tangential_force_n: f.tangential_force_n,
            stiffness_estimate_n_per_mm: s.stiffness_estimate_n_per_mm,
            true_stiffness_n_per_mm: s.true_stiffness_n_per_mm,
            velocity_command_mm_s: c.velocity_command_mm_s,
            sample_time_s: f.sample_time_s,
        };
        match f.phase {
            Phase::Approach => trace.approach.push(record),
            Phase::Tracking => trace.records.push(record),
        }
    }
    let (metadata, period_s, summary) = parse_metadata(path, records.metadata.clone())?;
    trace.period_s = period_s;
    trace.summary = summary;

    let mut counts: HashMap<u16, u64> = HashMap::new();
    for (id, _) in &records.messages {
        *counts.entry(*id).or_default() += 1;
    }
    let channels = records
        .channels
        .iter()
        .map(|(id, c)| {
            let schema = records.schemas.get(&c.schema_id);
            ChannelInfo {
                topic: c.topic.clone(),
                schema_name: schema.map(|s| s.name.clone()).unwrap_or_default(),
                schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
                message_encoding: c.message_encoding.clone(),
                messages: counts.get(id).copied().unwrap_or(0),
            }
        })
        .collect();
    let events = events
        .into_iter()
        .map(|e| RunEvent {
            kind: e.kind,
            phase: e.phase,
            time_s: e.time_s,
            message: e.message,
            data: e.data,
        })
        .collect();
    Ok(RecordedRun {
        trace,
        metadata,
        events,
        channels,
        schemas: records.schemas.len(),
    })
}
