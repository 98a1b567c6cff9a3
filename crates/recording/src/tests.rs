//! Round trips, counts, timestamps, and damaged or foreign files.

use super::*;
use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_core::{ClosedLoop, LoopSettings, StepRecord, Trace, Trapezoid};
use adaptigrip_estimators::{Lsm, LsmSettings};
use adaptigrip_plants::{LinearObject, SimulatedPlant, SimulationSettings};
use proptest::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

/// A closed-loop simulation with an approach: the LSM and the PI on a linear object.
fn simulated_trace(duration_s: f64) -> Trace {
    let settings = SimulationSettings {
        seed: 7,
        ..Default::default()
    };
    let plant = SimulatedPlant::new(Box::new(LinearObject::new(0.8).unwrap()), settings).unwrap();
    let estimator = Lsm::new(LsmSettings::default()).unwrap();
    let controller = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
    let loop_settings = LoopSettings {
        duration_s,
        ..Default::default()
    };
    ClosedLoop::new(
        plant,
        estimator,
        controller,
        Trapezoid::default(),
        loop_settings,
    )
    .run()
    .unwrap()
}

fn metadata() -> RunMetadata {
    RunMetadata::new("test", "lsm+pi")
        .object("linear_0.8")
        .conditions(&serde_json::json!({ "period_s": 0.01, "force_noise_n": 0.01 }))
        .reference(&serde_json::json!({ "kind": "trapezoid" }))
        .model_sha256(Some("ab".repeat(32)))
        .with("note", "a test")
}

fn assert_same_bits(a: &[StepRecord], b: &[StepRecord]) {
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let bits = |r: &StepRecord| {
            [
                r.time_s,
                r.force_n,
                r.target_force_n,
                r.position_mm,
                r.tangential_force_n,
                r.stiffness_estimate_n_per_mm,
                r.true_stiffness_n_per_mm.unwrap_or(-1.0),
                r.velocity_command_mm_s,
                r.sample_time_s,
            ]
            .map(f64::to_bits)
        };
        assert_eq!(bits(x), bits(y), "row {i}: {x:?} != {y:?}");
        assert_eq!(
            x.true_stiffness_n_per_mm.is_some(),
            y.true_stiffness_n_per_mm.is_some()
        );
    }
}

fn write(trace: &Trace, events: &[RunEvent]) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write_run_mcap(&path, trace, &metadata(), events).unwrap();
    (dir, path)
}

#[test]
fn a_simulated_trace_round_trips_bit_for_bit() {
    let trace = simulated_trace(6.0);
    assert!(!trace.approach.is_empty() && trace.summary.approach_s > 0.0);
    let events = RunEvent::lifecycle(&trace, "finished");
    let (_dir, path) = write(&trace, &events);
    let run = read_run_mcap(&path).unwrap();
    assert_same_bits(&run.trace.approach, &trace.approach);
    assert_same_bits(&run.trace.records, &trace.records);
    assert_eq!(run.trace.period_s.to_bits(), trace.period_s.to_bits());
    assert_eq!(
        run.trace.summary.approach_s.to_bits(),
        trace.summary.approach_s.to_bits()
    );
    assert_eq!(
        run.trace.summary.contact_time_s.to_bits(),
        trace.summary.contact_time_s.to_bits()
    );
    assert_eq!(run.trace, trace);
    assert_eq!(run.metadata, metadata());
    assert_eq!(run.events, events);
}

#[test]
fn counts_of_channels_schemas_and_messages() {
    let trace = simulated_trace(2.0);
    let events = RunEvent::lifecycle(&trace, "finished");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let written = write_run_mcap(&path, &trace, &metadata(), &events).unwrap();
    let rows = (trace.approach.len() + trace.records.len()) as u64;
    assert_eq!(trace.records.len(), 200);
    assert_eq!((written.schemas, written.channels), (5, 5));
    assert_eq!(written.messages, 4 * rows + 3);
    for topic in &topics::ALL[..4] {
        assert_eq!(written.messages_per_topic[*topic], rows, "{topic}");
    }
    assert_eq!(written.messages_per_topic[topics::EVENTS], 3);
    assert_eq!(written.bytes, std::fs::metadata(&path).unwrap().len());

    let run = read_run_mcap(&path).unwrap();
    assert_eq!(run.schemas, 5);
    assert_eq!(run.channels.len(), 5);
    for (c, topic) in run.channels.iter().zip(topics::ALL) {
        assert_eq!(c.topic, topic);
        assert_eq!(c.schema_encoding, "jsonschema");
        assert_eq!(c.message_encoding, "json");
        assert!(c.schema_name.starts_with("adaptigrip."), "{c:?}");
    }
    assert_eq!(run.channel("/stiffness").unwrap().messages, rows);

    // The file's own summary (what other readers see) says the same.
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, 4 * rows + 3);
    assert_eq!((stats.channel_count, stats.schema_count), (5, 5));
    assert_eq!(stats.metadata_count, 1);
    assert_eq!(summary.metadata_indexes[0].name, METADATA_NAME);
    assert_eq!(stats.message_start_time, 0);
    let end = run_clock_ns(
        Phase::Tracking,
        trace.records.last().unwrap().time_s + trace.period_s,
        trace.summary.approach_s,
    );
    assert_eq!(stats.message_end_time, end);
}

/// Approach rows from 0, tracking rows offset by the approach's duration: one increasing
/// clock; log_time = publish_time; the events among the rows in log-time order.
#[test]
fn timestamps_are_the_run_clock() {
    let trace = simulated_trace(1.0);
    let (_dir, path) = write(&trace, &RunEvent::lifecycle(&trace, "finished"));
    let bytes = std::fs::read(&path).unwrap();
    let mut last = 0;
    let mut per_topic: BTreeMap<String, Vec<(u64, serde_json::Value)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.log_time, m.publish_time);
        assert!(m.log_time >= last, "{} after {last}", m.log_time);
        last = m.log_time;
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        per_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, v));
    }
    let force = &per_topic["/force"];
    let approach = trace.approach.len();
    assert_eq!(force[0].1["phase"], "approach");
    assert_eq!(force[0].0, (trace.approach[0].time_s * 1e9).round() as u64);
    assert_eq!(force[approach].1["phase"], "tracking");
    assert_eq!(
        force[approach].0,
        ((trace.summary.approach_s + trace.records[0].time_s) * 1e9).round() as u64
    );
    let events = &per_topic["/events"];
    let kinds: Vec<&str> = events
        .iter()
        .map(|(_, v)| v["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["run_start", "contact", "run_end"]);
    assert_eq!(events[0].0, 0);
    assert_eq!(events[1].0, (trace.summary.approach_s * 1e9).round() as u64);
    // Every message validates against its schema's required fields and types.
    for (topic, messages) in &per_topic {
        let schema: serde_json::Value = serde_json::from_str(&schema_json(topic).unwrap()).unwrap();
        for (_, m) in messages {
            for key in schema["required"].as_array().unwrap() {
                let key = key.as_str().unwrap();
                assert!(m.get(key).is_some(), "{topic}: {m} lacks {key}");
            }
            for key in m.as_object().unwrap().keys() {
                assert!(
                    schema["properties"].get(key).is_some(),
                    "{topic}: {key} is not in the schema"
                );
            }
        }
    }
}

#[test]
fn run_events_round_trip_with_their_data() {
    let trace = simulated_trace(1.0);
    let mut events = RunEvent::lifecycle(&trace, "failed: the link was lost");
    events.push(
        RunEvent::since_contact(EventKind::Fault, 0.42, trace.summary.approach_s, "watchdog")
            .with("force_n", 1.25),
    );
    events.push(
        RunEvent::new(EventKind::TelemetryGap, Phase::Tracking, 0.5, "2 lost")
            .with("records_lost", 2),
    );
    events.push(
        RunEvent::new(EventKind::Link, Phase::Tracking, 1.0, "link").with(
            "counters",
            serde_json::json!({ "frames_ok": 10, "crc_errors": 0 }),
        ),
    );
    let (_dir, path) = write(&trace, &events);
    let run = read_run_mcap(&path).unwrap();
    // In file order: sorted by log time, equal times in the order given.
    let mut expected = events.clone();
    expected.sort_by_key(|e| e.log_time_ns(trace.summary.approach_s));
    assert_eq!(run.events, expected);
    assert_eq!(run.events.last().unwrap().kind, EventKind::Link);
}

#[test]
fn a_trace_without_an_approach_or_rows_round_trips() {
    for trace in [
        Trace::default(),
        Trace {
            period_s: 0.01,
            records: vec![StepRecord::default(); 3],
            ..Default::default()
        },
    ] {
        let (_dir, path) = write(&trace, &[]);
        let run = read_run_mcap(&path).unwrap();
        assert_eq!(run.trace, trace);
        assert!(run.events.is_empty());
    }
}

#[test]
fn non_finite_numbers_are_written_as_null_and_read_as_nan() {
    let trace = Trace {
        period_s: 0.01,
        records: vec![StepRecord {
            force_n: f64::NAN,
            velocity_command_mm_s: f64::INFINITY,
            true_stiffness_n_per_mm: None,
            ..Default::default()
        }],
        ..Default::default()
    };
    let (_dir, path) = write(&trace, &[]);
    let r = read_run_mcap(&path).unwrap().trace.records[0];
    assert!(r.force_n.is_nan() && r.velocity_command_mm_s.is_nan());
    assert_eq!(r.true_stiffness_n_per_mm, None);
}

#[test]
fn a_reserved_extra_key_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let m = RunMetadata::new("test", "lsm+pi").with("period_s", "1");
    let e = write_run_mcap(&dir.path().join("x.mcap"), &Trace::default(), &m, &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("\"period_s\"") && e.contains("reserves"), "{e}");
}

#[test]
fn foreign_and_missing_files_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trace.csv");
    std::fs::write(&path, "time_s,force_n\n0,1\n").unwrap();
    let e = read_run_mcap(&path).unwrap_err();
    assert!(matches!(e, RecordingError::NotMcap { .. }), "{e}");
    assert!(e.to_string().contains(&*path.to_string_lossy()), "{e}");
    std::fs::write(&path, "").unwrap();
    assert!(matches!(
        read_run_mcap(&path).unwrap_err(),
        RecordingError::NotMcap { .. }
    ));
    let e = read_run_mcap(&dir.path().join("none.mcap")).unwrap_err();
    assert!(
        matches!(e, RecordingError::Io { action: "read", .. }),
        "{e}"
    );
}

/// An MCAP file of `channels` (topic, schema name, messages), with the run metadata or not.
fn hand_written(
    path: &Path,
    channels: &[(&str, &str, Vec<String>)],
    with_metadata: bool,
) -> Result<(), mcap::McapError> {
    let mut w = mcap::WriteOptions::new().create(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))?;
    for (topic, schema, messages) in channels {
        let s = w.add_schema(schema, "jsonschema", b"{}")?;
        let c = w.add_channel(s, topic, "json", &BTreeMap::new())?;
        for (i, m) in messages.iter().enumerate() {
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: c,
                    sequence: i as u32,
                    log_time: i as u64,
                    publish_time: i as u64,
                },
                m.as_bytes(),
            )?;
        }
    }
    if with_metadata {
        let entries = [
            ("recording_format", FORMAT),
            ("source", "hand"),
            ("combination", "lsm+pi"),
            ("adaptigrip_version", "0"),
            ("period_s", "0.01"),
            ("approach_s", "0"),
            ("contact_time_s", "0"),
            ("steps", "1"),
        ];
        w.write_metadata(&mcap::records::Metadata {
            name: METADATA_NAME.into(),
            metadata: entries
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
        })?;
    }
    w.finish()?;
    Ok(())
}

const ROW: &str = r#"{"phase":"tracking","time_s":0.0,"sample_time_s":1.0"#;

fn row(fields: &str) -> String {
    format!("{ROW},{fields}}}")
}

#[test]
fn missing_channels_bad_messages_and_missing_metadata_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hand.mcap");
    let force = row(r#""force_n":1,"target_force_n":1,"tangential_force_n":0"#);
    let position = row(r#""position_mm":2.5"#);
    let stiffness = row(r#""stiffness_estimate_n_per_mm":0.5,"true_stiffness_n_per_mm":null"#);
    let command = row(r#""velocity_command_mm_s":-1"#);
    let all = |position: &str| -> Vec<(&'static str, &'static str, Vec<String>)> {
        vec![
            ("/force", "adaptigrip.Force", vec![force.clone()]),
            (
                "/position",
                "adaptigrip.Position",
                vec![position.to_string()],
            ),
            (
                "/stiffness",
                "adaptigrip.Stiffness",
                vec![stiffness.clone()],
            ),
            ("/command", "adaptigrip.Command", vec![command.clone()]),
        ]
    };
    // A complete hand-written file reads (without /events).
    hand_written(&path, &all(&position), true).unwrap();
    let run = read_run_mcap(&path).unwrap();
    assert_eq!(run.trace.records[0].position_mm, 2.5);
    assert_eq!(run.trace.records[0].velocity_command_mm_s, -1.0);
    assert!(run.events.is_empty());

    let mut missing = all(&position);
    missing.remove(1);
    hand_written(&path, &missing, true).unwrap();
    let e = read_run_mcap(&path).unwrap_err().to_string();
    assert!(
        e.contains("no /position channel") && e.contains("/force"),
        "{e}"
    );

    let bad = row(r#""position_mm":"far""#);
    hand_written(&path, &all(&bad), true).unwrap();
    let e = read_run_mcap(&path).unwrap_err().to_string();
    assert!(
        e.contains("message 0 on /position") && e.contains("adaptigrip.Position"),
        "{e}"
    );

    let absent = ROW.to_string() + "}";
    hand_written(&path, &all(&absent), true).unwrap();
    let e = read_run_mcap(&path).unwrap_err().to_string();
    assert!(e.contains("missing field `position_mm`"), "{e}");

    let late = r#"{"phase":"tracking","time_s":0.5,"sample_time_s":1.0,"position_mm":1}"#;
    hand_written(&path, &all(late), true).unwrap();
    let e = read_run_mcap(&path).unwrap_err().to_string();
    assert!(e.contains("do not line up"), "{e}");

    let mut renamed = all(&position);
    renamed[0].1 = "other.Force";
    hand_written(&path, &renamed, true).unwrap();
    let e = read_run_mcap(&path).unwrap_err().to_string();
    assert!(
        e.contains("channel /force") && e.contains("other.Force"),
        "{e}"
    );

    hand_written(&path, &all(&position), false).unwrap();
    let e = read_run_mcap(&path).unwrap_err().to_string();
    assert!(
        e.contains("adaptigrip.run") && e.contains("no such metadata"),
        "{e}"
    );
}

#[test]
fn a_truncated_file_is_an_error() {
    let trace = simulated_trace(0.5);
    let (_dir, path) = write(&trace, &RunEvent::lifecycle(&trace, "finished"));
    let bytes = std::fs::read(&path).unwrap();
    let cut = path.with_extension("cut.mcap");
    let step = (bytes.len() / 97).max(1);
    for len in (0..bytes.len()).step_by(step).chain([bytes.len() - 1]) {
        std::fs::write(&cut, &bytes[..len]).unwrap();
        assert!(
            read_run_mcap(&cut).is_err(),
            "{len} of {} bytes read",
            bytes.len()
        );
    }
    let mut longer = bytes.clone();
    longer.extend_from_slice(b"junk");
    std::fs::write(&cut, &longer).unwrap();
    assert!(read_run_mcap(&cut).is_err());
}

/// A small recording to corrupt.
fn small_file() -> Vec<u8> {
    let trace = Trace {
        period_s: 0.01,
        records: (0..4)
            .map(|i| StepRecord {
                time_s: i as f64 * 0.01,
                force_n: 0.1 * i as f64,
                true_stiffness_n_per_mm: Some(0.5),
                ..Default::default()
            })
            .collect(),
        approach: vec![StepRecord::default()],
        ..Default::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.mcap");
    write_run_mcap(
        &path,
        &trace,
        &metadata(),
        &RunEvent::lifecycle(&trace, "finished"),
    )
    .unwrap();
    std::fs::read(&path).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Random corruption (bytes overwritten, a cut, bytes inserted) never panics: the
    /// reader gives a run or an error naming the file.
    #[test]
    fn corrupt_bytes_never_panic(
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in proptest::option::of(any::<prop::sample::Index>()),
        insert in proptest::option::of((any::<prop::sample::Index>(), proptest::collection::vec(any::<u8>(), 1..16))),
    ) {
        let mut bytes = small_file();
        for (at, value) in &edits {
            let i = at.index(bytes.len());
            bytes[i] = *value;
        }
        if let Some((at, extra)) = &insert {
            let i = at.index(bytes.len());
            bytes.splice(i..i, extra.iter().copied());
        }
        if let Some(at) = cut {
            let len = at.index(bytes.len());
            bytes.truncate(len);
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corrupt.mcap");
        std::fs::write(&path, &bytes).unwrap();
        if let Err(e) = read_run_mcap(&path) {
            prop_assert!(e.to_string().contains("corrupt.mcap"), "{e}");
        }
    }

    /// Any finite f64 in any field reads back bit for bit.
    #[test]
    fn any_finite_number_round_trips_bit_for_bit(
        values in proptest::collection::vec(proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO, 9),
        truth in proptest::option::of(proptest::num::f64::ANY.prop_filter("finite", |v| v.is_finite())),
        approach_s in 0.0f64..100.0,
    ) {
        let r = StepRecord {
            time_s: values[0],
            force_n: values[1],
            target_force_n: values[2],
            position_mm: values[3],
            tangential_force_n: values[4],
            stiffness_estimate_n_per_mm: values[5],
            true_stiffness_n_per_mm: truth,
            velocity_command_mm_s: values[7],
            sample_time_s: values[8],
        };
        let trace = Trace {
            period_s: values[6],
            records: vec![r, r],
            approach: vec![r],
            summary: adaptigrip_core::RunSummary { steps: 2, approach_s, contact_time_s: values[6] },
        };
        let (_dir, path) = write(&trace, &[]);
        let run = read_run_mcap(&path).unwrap();
        assert_same_bits(&run.trace.records, &trace.records);
        assert_same_bits(&run.trace.approach, &trace.approach);
        prop_assert_eq!(run.trace.period_s.to_bits(), trace.period_s.to_bits());
        prop_assert_eq!(run.trace.summary.approach_s.to_bits(), approach_s.to_bits());
    }
}
