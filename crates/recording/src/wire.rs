//! The messages as they are in the file (JSON), and their JSON Schemas.

use crate::run::{EventKind, Phase};
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::{json, Value};

/// A number that may be written as `null` (JSON has no NaN or infinity: serde_json writes a
/// non-finite f64 as null), read back as NaN.
fn number_or_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// `/force`.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct ForceMessage {
    pub phase: Phase,
    #[serde(deserialize_with = "number_or_null")]
    pub time_s: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub sample_time_s: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub force_n: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub target_force_n: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub tangential_force_n: f64,
}

/// `/position`.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct PositionMessage {
    pub phase: Phase,
    #[serde(deserialize_with = "number_or_null")]
    pub time_s: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub sample_time_s: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub position_mm: f64,
}

/// `/stiffness`.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct StiffnessMessage {
    pub phase: Phase,
    #[serde(deserialize_with = "number_or_null")]
    pub time_s: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub sample_time_s: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub stiffness_estimate_n_per_mm: f64,
    /// Always written (null where the plant does not know it); a missing one reads as null.
    #[serde(default)]
    pub true_stiffness_n_per_mm: Option<f64>,
}

/// `/command`.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct CommandMessage {
    pub phase: Phase,
    #[serde(deserialize_with = "number_or_null")]
    pub time_s: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub sample_time_s: f64,
    #[serde(deserialize_with = "number_or_null")]
    pub velocity_command_mm_s: f64,
}

/// `/events`.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct EventMessage {
    pub phase: Phase,
    #[serde(deserialize_with = "number_or_null")]
    pub time_s: f64,
    pub kind: EventKind,
    pub message: String,
    #[serde(default)]
    pub data: serde_json::Map<String, Value>,
}

/// The fields every row message starts with.
fn row_properties() -> serde_json::Map<String, Value> {
    let mut p = serde_json::Map::new();
    p.insert("phase".into(), phase_property());
    p.insert(
        "time_s".into(),
        number(
            "s",
            "The row's time: since the approach began in the approach, since contact in tracking (the message's log_time is the run clock: the approach's start is 0, contact is at the approach's duration).",
        ),
    );
    p.insert(
        "sample_time_s".into(),
        number(
            "s",
            "The sample's own timestamp on the plant's (or device's) clock: what the estimator saw.",
        ),
    );
    p
}

fn phase_property() -> Value {
    json!({
        "type": "string",
        "enum": ["approach", "tracking"],
        "description": "approach: closing until contact; tracking: force tracking after contact."
    })
}

/// A number property; null where the value was not finite (JSON has no NaN or infinity).
fn number(unit: &str, description: &str) -> Value {
    json!({
        "type": ["number", "null"],
        "description": format!("{description} In {unit}; null where the value was not a finite number."),
    })
}

fn object_schema(
    title: &str,
    description: &str,
    properties: serde_json::Map<String, Value>,
    required: &[&str],
) -> Value {
    json!({
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
    })
}

/// One channel this crate writes: topic, schema name, JSON Schema.
pub(crate) struct ChannelSpec {
    pub topic: &'static str,
    pub schema_name: &'static str,
    pub schema: fn() -> Value,
}

const ROW_REQUIRED: [&str; 3] = ["phase", "time_s", "sample_time_s"];

/// A row channel's schema: the fields every row has, then its own numbers, each given as
/// (name, unit, description); all of them required.
fn row_schema(title: &str, description: &str, fields: &[(&str, &str, &str)]) -> Value {
    let mut properties = row_properties();
    for (name, unit, about) in fields {
        properties.insert((*name).into(), number(unit, about));
    }
    let required: Vec<&str> = ROW_REQUIRED
        .into_iter()
        .chain(fields.iter().map(|(name, _, _)| *name))
        .collect();
    object_schema(title, description, properties, &required)
}

fn force_schema() -> Value {
    row_schema(
        "adaptigrip.Force",
        "One control period's forces.",
        &[
            ("force_n", "N", "Measured normal force F."),
            (
                "target_force_n",
                "N",
                "Target force F_d (in the approach, the contact force it closes until).",
            ),
            ("tangential_force_n", "N", "Measured tangential force F_T."),
        ],
    )
}

fn position_schema() -> Value {
    row_schema(
        "adaptigrip.Position",
        "One control period's finger position.",
        &[(
            "position_mm",
            "mm",
            "Finger position (closing is positive).",
        )],
    )
}

fn stiffness_schema() -> Value {
    row_schema(
        "adaptigrip.Stiffness",
        "One control period's stiffness estimate and, in simulation, the truth.",
        &[
            (
                "stiffness_estimate_n_per_mm",
                "N/mm",
                "The estimator's generalized stiffness k̂ after this sample.",
            ),
            (
                "true_stiffness_n_per_mm",
                "N/mm",
                "The true generalized stiffness k; null also where the plant does not know it (hardware).",
            ),
        ],
    )
}

fn command_schema() -> Value {
    row_schema(
        "adaptigrip.Command",
        "One control period's velocity command.",
        &[(
            "velocity_command_mm_s",
            "mm/s",
            "The finger velocity commanded for the next period (where the device closes the loop, the one it reported).",
        )],
    )
}

fn event_schema() -> Value {
    let kinds: Vec<&str> = EventKind::ALL.iter().map(|k| k.as_str()).collect();
    let mut p = serde_json::Map::new();
    p.insert("phase".into(), phase_property());
    p.insert(
        "time_s".into(),
        number(
            "s",
            "When: since the approach began in the approach, since contact in tracking.",
        ),
    );
    p.insert(
        "kind".into(),
        json!({
            "type": "string",
            "enum": kinds,
            "description": "What happened: the run's start, contact, its end, a device fault, a reason it failed, telemetry lost before a row, the link's counters, or a note.",
        }),
    );
    p.insert(
        "message".into(),
        json!({ "type": "string", "description": "A line for people." }),
    );
    p.insert(
        "data".into(),
        json!({ "type": "object", "description": "Structured details: counters, the fault's force, the run's totals." }),
    );
    object_schema(
        "adaptigrip.Event",
        "Something that happened in the run.",
        p,
        &["phase", "time_s", "kind", "message", "data"],
    )
}

pub(crate) const FORCE: ChannelSpec = ChannelSpec {
    topic: crate::topics::FORCE,
    schema_name: "adaptigrip.Force",
    schema: force_schema,
};
pub(crate) const POSITION: ChannelSpec = ChannelSpec {
    topic: crate::topics::POSITION,
    schema_name: "adaptigrip.Position",
    schema: position_schema,
};
pub(crate) const STIFFNESS: ChannelSpec = ChannelSpec {
    topic: crate::topics::STIFFNESS,
    schema_name: "adaptigrip.Stiffness",
    schema: stiffness_schema,
};
pub(crate) const COMMAND: ChannelSpec = ChannelSpec {
    topic: crate::topics::COMMAND,
    schema_name: "adaptigrip.Command",
    schema: command_schema,
};
pub(crate) const EVENTS: ChannelSpec = ChannelSpec {
    topic: crate::topics::EVENTS,
    schema_name: "adaptigrip.Event",
    schema: event_schema,
};

/// Every channel, in the order they are written.
pub(crate) const CHANNELS: [ChannelSpec; 5] = [FORCE, POSITION, STIFFNESS, COMMAND, EVENTS];

/// The JSON Schema text of `topic`'s channel, as written in the file.
pub(crate) fn schema_text(spec: &ChannelSpec) -> String {
    serde_json::to_string_pretty(&(spec.schema)()).expect("a JSON value serializes")
}
