//! What a recording holds beside the rows: the phase of a row or event, the run's events,
//! its metadata, and the run clock the timestamps are on.

use adaptigrip_core::Trace;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Which part of a run a row or an event belongs to.
///
/// ```
/// use adaptigrip_recording::Phase;
/// assert_eq!(Phase::Approach.as_str(), "approach");
/// assert_eq!(serde_json::to_string(&Phase::Tracking).unwrap(), "\"tracking\"");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Closing until contact: `time_s` counts from the approach's start.
    Approach,
    /// Force tracking after contact: `time_s` counts from contact.
    Tracking,
}

impl Phase {
    /// The name written in each message's `phase` field.
    ///
    /// ```
    /// assert_eq!(adaptigrip_recording::Phase::Tracking.as_str(), "tracking");
    /// ```
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Approach => "approach",
            Self::Tracking => "tracking",
        }
    }
}

/// The run clock of a recording, in nanoseconds: the `log_time` and `publish_time` of a
/// message at `time_s` in `phase`, for a run whose approach took `approach_s`.
///
/// The clock starts (0) at the approach's start: an approach row or event at `time_s`
/// (seconds since the approach began) is at `time_s`, a tracking one (seconds since
/// contact) at `approach_s + time_s`, so the whole run is one increasing clock with contact
/// at `approach_s`. Seconds are rounded to the nearest nanosecond; a negative or non-finite
/// time gives 0.
///
/// ```
/// use adaptigrip_recording::{run_clock_ns, Phase};
/// assert_eq!(run_clock_ns(Phase::Approach, 0.25, 1.5), 250_000_000);
/// assert_eq!(run_clock_ns(Phase::Tracking, 0.01, 1.5), 1_510_000_000);
/// assert_eq!(run_clock_ns(Phase::Tracking, f64::NAN, 1.5), 0);
/// ```
pub fn run_clock_ns(phase: Phase, time_s: f64, approach_s: f64) -> u64 {
    let run_s = match phase {
        Phase::Approach => time_s,
        Phase::Tracking => approach_s + time_s,
    };
    if run_s.is_finite() && run_s > 0.0 {
        // `as` saturates: a time past u64::MAX ns (584 years) gives u64::MAX.
        (run_s * 1e9).round() as u64
    } else {
        0
    }
}

/// What an event on the `/events` channel says happened.
///
/// ```
/// use adaptigrip_recording::EventKind;
/// assert_eq!(EventKind::TelemetryGap.as_str(), "telemetry_gap");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// The run began (the approach's start, or contact for a run without an approach).
    RunStart,
    /// Contact: the approach ended and force tracking began.
    Contact,
    /// The run ended; the message says how (finished, failed and why), the data holds the
    /// run's totals.
    RunEnd,
    /// A fault the device reported (force limit, watchdog, ...).
    Fault,
    /// A reason the run failed.
    Failure,
    /// Telemetry records lost on the link just before a row.
    TelemetryGap,
    /// The link's counters over the run.
    Link,
    /// Anything else worth a line.
    Note,
}

impl EventKind {
    /// Every kind, in the order of the `/events` schema's `enum`.
    ///
    /// ```
    /// assert_eq!(adaptigrip_recording::EventKind::ALL.len(), 8);
    /// ```
    pub const ALL: [EventKind; 8] = [
        Self::RunStart,
        Self::Contact,
        Self::RunEnd,
        Self::Fault,
        Self::Failure,
        Self::TelemetryGap,
        Self::Link,
        Self::Note,
    ];

    /// The name written in an event's `kind` field.
    ///
    /// ```
    /// assert_eq!(adaptigrip_recording::EventKind::RunEnd.as_str(), "run_end");
    /// ```
    pub fn as_str(self) -> &'static str {
        match self {
            Self::RunStart => "run_start",
            Self::Contact => "contact",
            Self::RunEnd => "run_end",
            Self::Fault => "fault",
            Self::Failure => "failure",
            Self::TelemetryGap => "telemetry_gap",
            Self::Link => "link",
            Self::Note => "note",
        }
    }
}

/// One message on the `/events` channel: what happened, when (in the rows' convention:
/// `time_s` since the approach's start in the approach, since contact in tracking), a line
/// for people and structured data (counters, the fault's force, ...).
///
/// ```
/// use adaptigrip_recording::{EventKind, Phase, RunEvent};
/// let e = RunEvent::new(EventKind::Fault, Phase::Tracking, 2.5, "force_limit")
///     .with("force_n", 15.2);
/// assert_eq!(e.data["force_n"], 15.2);
/// assert_eq!(e.log_time_ns(1.0), 3_500_000_000);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct RunEvent {
    /// What happened.
    pub kind: EventKind,
    /// The phase it happened in.
    pub phase: Phase,
    /// When, in seconds: since the approach's start in the approach, since contact in
    /// tracking (as the rows' `time_s`).
    pub time_s: f64,
    /// A line for people.
    pub message: String,
    /// Structured details (a JSON object; empty when there are none).
    pub data: serde_json::Map<String, serde_json::Value>,
}

impl RunEvent {
    /// An event without data.
    ///
    /// ```
    /// use adaptigrip_recording::{EventKind, Phase, RunEvent};
    /// let e = RunEvent::new(EventKind::Note, Phase::Approach, 0.0, "closing");
    /// assert!(e.data.is_empty());
    /// ```
    pub fn new(kind: EventKind, phase: Phase, time_s: f64, message: impl Into<String>) -> Self {
        Self {
            kind,
            phase,
            time_s,
            message: message.into(),
            data: serde_json::Map::new(),
        }
    }

    /// An event `since_contact_s` after contact (negative: before it, in the approach) of a
    /// run whose approach took `approach_s`: a tracking event at `since_contact_s`, or an
    /// approach one at `approach_s + since_contact_s` (0 at the earliest). For a device's
    /// report, whose times are on the device's clock: `since_contact_s` is its time less
    /// the trace's `summary.contact_time_s`.
    ///
    /// ```
    /// use adaptigrip_recording::{EventKind, Phase, RunEvent};
    /// let e = RunEvent::since_contact(EventKind::Fault, -0.5, 2.0, "watchdog");
    /// assert_eq!((e.phase, e.time_s), (Phase::Approach, 1.5));
    /// let e = RunEvent::since_contact(EventKind::Fault, 0.5, 2.0, "watchdog");
    /// assert_eq!((e.phase, e.time_s), (Phase::Tracking, 0.5));
    /// ```
    pub fn since_contact(
        kind: EventKind,
        since_contact_s: f64,
        approach_s: f64,
        message: impl Into<String>,
    ) -> Self {
        if since_contact_s >= 0.0 || !since_contact_s.is_finite() {
            Self::new(kind, Phase::Tracking, since_contact_s, message)
        } else {
            let time_s = (approach_s + since_contact_s).max(0.0);
            Self::new(kind, Phase::Approach, time_s, message)
        }
    }

    /// The same event with `key` set to `value` in its data.
    ///
    /// ```
    /// use adaptigrip_recording::{EventKind, Phase, RunEvent};
    /// let e = RunEvent::new(EventKind::TelemetryGap, Phase::Tracking, 1.0, "lost")
    ///     .with("records_lost", 3);
    /// assert_eq!(e.data["records_lost"], 3);
    /// ```
    pub fn with(mut self, key: impl Into<String>, value: impl Into<serde_json::Value>) -> Self {
        self.data.insert(key.into(), value.into());
        self
    }

    /// The event's `log_time`, in ns on the run clock ([`run_clock_ns`]).
    ///
    /// ```
    /// use adaptigrip_recording::{EventKind, Phase, RunEvent};
    /// let e = RunEvent::new(EventKind::Contact, Phase::Tracking, 0.0, "contact");
    /// assert_eq!(e.log_time_ns(1.25), 1_250_000_000);
    /// ```
    pub fn log_time_ns(&self, approach_s: f64) -> u64 {
        run_clock_ns(self.phase, self.time_s, approach_s)
    }

    /// The run's start: at the approach's start (time 0 of the approach) when the trace
    /// has an approach, else at contact. Its data holds the control period.
    ///
    /// ```
    /// use adaptigrip_core::Trace;
    /// use adaptigrip_recording::{EventKind, Phase, RunEvent};
    /// let e = RunEvent::run_start(&Trace { period_s: 0.01, ..Default::default() });
    /// assert_eq!((e.kind, e.phase), (EventKind::RunStart, Phase::Tracking));
    /// ```
    pub fn run_start(trace: &Trace) -> Self {
        let approach = !trace.approach.is_empty() || trace.summary.approach_s > 0.0;
        let (phase, message) = if approach {
            (Phase::Approach, "run started: closing until contact")
        } else {
            (Phase::Tracking, "run started at contact")
        };
        Self::new(EventKind::RunStart, phase, 0.0, message).with("period_s", trace.period_s)
    }

    /// Contact (tracking's time 0): its data holds how long the approach took, the
    /// plant's time at contact and the first tracked force.
    ///
    /// ```
    /// use adaptigrip_core::Trace;
    /// use adaptigrip_recording::{EventKind, RunEvent};
    /// let e = RunEvent::contact(&Trace::default());
    /// assert_eq!(e.kind, EventKind::Contact);
    /// assert_eq!(e.data["approach_s"], 0.0);
    /// ```
    pub fn contact(trace: &Trace) -> Self {
        let mut e = Self::new(
            EventKind::Contact,
            Phase::Tracking,
            0.0,
            format!(
                "contact after {:.3} s of approach: tracking started",
                trace.summary.approach_s
            ),
        )
        .with("approach_s", trace.summary.approach_s)
        .with("contact_time_s", trace.summary.contact_time_s);
        if let Some(first) = trace.records.first() {
            e = e.with("force_n", first.force_n);
        }
        e
    }

    /// The run's end, one period after the last tracking row (at contact for a trace
    /// without one), saying `message` (how it ended); its data holds the tracking rows and
    /// the tracked seconds. Add more with [`with`](Self::with).
    ///
    /// ```
    /// use adaptigrip_core::{StepRecord, Trace};
    /// use adaptigrip_recording::{EventKind, RunEvent};
    /// let t = Trace { period_s: 0.01, records: vec![StepRecord::default(); 3], ..Default::default() };
    /// let e = RunEvent::run_end(&t, "finished");
    /// assert_eq!((e.kind, e.time_s), (EventKind::RunEnd, 0.01));
    /// assert_eq!(e.data["steps"], 3);
    /// ```
    pub fn run_end(trace: &Trace, message: impl Into<String>) -> Self {
        let end_s = trace
            .records
            .last()
            .map_or(0.0, |r| r.time_s + trace.period_s);
        Self::new(EventKind::RunEnd, Phase::Tracking, end_s, message)
            .with("steps", trace.records.len())
            .with("tracked_s", end_s)
    }

    /// The run's start, contact and end ([`run_start`](Self::run_start),
    /// [`contact`](Self::contact), [`run_end`](Self::run_end) with `end_message`): the
    /// events of a simulated run.
    ///
    /// ```
    /// use adaptigrip_core::Trace;
    /// let events = adaptigrip_recording::RunEvent::lifecycle(&Trace::default(), "finished");
    /// assert_eq!(events.len(), 3);
    /// ```
    pub fn lifecycle(trace: &Trace, end_message: impl Into<String>) -> Vec<Self> {
        vec![
            Self::run_start(trace),
            Self::contact(trace),
            Self::run_end(trace, end_message),
        ]
    }
}

/// What a recording says about its run, in its [`METADATA_NAME`](crate::METADATA_NAME)
/// metadata record: what produced it, the combination, the object, the conditions, the
/// model and the firmware. Fields the caller does not know stay `None` (and out of the
/// file).
///
/// The record is a string map: `source`, `combination`, `adaptigrip_version`,
/// `recording_format`, the trace's `period_s`, `approach_s`, `contact_time_s` and `steps`,
/// and where known `object`, `conditions`, `reference` and `firmware` (JSON text),
/// `model_sha256`, then every [`extra`](Self::extra) entry under its own key.
///
/// ```
/// use adaptigrip_recording::RunMetadata;
/// let m = RunMetadata::new("simulate", "lsm+pi").object("tofu");
/// assert_eq!(m.object.as_deref(), Some("tofu"));
/// assert_eq!(m.adaptigrip_version, env!("CARGO_PKG_VERSION"));
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunMetadata {
    /// What recorded the run: `simulate`, `grasp`, `run`, or a program of your own.
    pub source: String,
    /// The combination (`ESTIMATOR+CONTROLLER`, e.g. `lstm+pi`).
    pub combination: String,
    /// The object (simulations: its name in the scenario or library).
    pub object: Option<String>,
    /// The conditions the run was under (a scenario's `[conditions]`, as JSON).
    pub conditions: Option<serde_json::Value>,
    /// The reference the run tracked (as JSON).
    pub reference: Option<serde_json::Value>,
    /// The SHA-256 of the LSTM model the estimator ran, 64 hexadecimal digits, where one
    /// ran and it is known.
    pub model_sha256: Option<String>,
    /// What the gripper's firmware said about itself (as JSON), for a run on hardware.
    pub firmware: Option<serde_json::Value>,
    /// The adaptigrip version that wrote the file ([`RunMetadata::new`] fills in this
    /// crate's).
    pub adaptigrip_version: String,
    /// Anything else, by key (a key the record reserves is refused when writing).
    pub extra: BTreeMap<String, String>,
}

impl RunMetadata {
    /// The metadata of a run that `source` recorded with `combination`, by this version of
    /// adaptigrip; set the rest with the builder methods or the fields.
    ///
    /// ```
    /// let m = adaptigrip_recording::RunMetadata::new("grasp", "lstm+pi");
    /// assert_eq!((m.source.as_str(), m.combination.as_str()), ("grasp", "lstm+pi"));
    /// ```
    pub fn new(source: impl Into<String>, combination: impl Into<String>) -> Self {
        Self {
            source: source.into(),
            combination: combination.into(),
            adaptigrip_version: env!("CARGO_PKG_VERSION").to_string(),
            ..Self::default()
        }
    }

    /// With the object's name.
    ///
    /// ```
    /// let m = adaptigrip_recording::RunMetadata::new("simulate", "lsm+pi").object("cake");
    /// assert_eq!(m.object.as_deref(), Some("cake"));
    /// ```
    pub fn object(mut self, name: impl Into<String>) -> Self {
        self.object = Some(name.into());
        self
    }

    /// With the conditions (anything that serializes to JSON; one that does not is left
    /// out).
    ///
    /// ```
    /// let m = adaptigrip_recording::RunMetadata::new("simulate", "lsm+pi")
    ///     .conditions(&serde_json::json!({ "period_s": 0.01 }));
    /// assert_eq!(m.conditions.unwrap()["period_s"], 0.01);
    /// ```
    pub fn conditions(mut self, conditions: &impl Serialize) -> Self {
        self.conditions = serde_json::to_value(conditions).ok();
        self
    }

    /// With the reference (anything that serializes to JSON; one that does not is left
    /// out).
    ///
    /// ```
    /// let m = adaptigrip_recording::RunMetadata::new("simulate", "lsm+pi")
    ///     .reference(&serde_json::json!({ "kind": "step" }));
    /// assert!(m.reference.is_some());
    /// ```
    pub fn reference(mut self, reference: &impl Serialize) -> Self {
        self.reference = serde_json::to_value(reference).ok();
        self
    }

    /// With the LSTM model's SHA-256 (`None`: unknown, or no LSTM ran).
    ///
    /// ```
    /// let m = adaptigrip_recording::RunMetadata::new("simulate", "lsm+pi").model_sha256(None);
    /// assert_eq!(m.model_sha256, None);
    /// ```
    pub fn model_sha256(mut self, sha256: Option<String>) -> Self {
        self.model_sha256 = sha256;
        self
    }

    /// With the firmware's identity (anything that serializes to JSON; one that does not
    /// is left out).
    ///
    /// ```
    /// let m = adaptigrip_recording::RunMetadata::new("run", "lsm+pi")
    ///     .firmware(&serde_json::json!({ "combo": "lsm+pi" }));
    /// assert_eq!(m.firmware.unwrap()["combo"], "lsm+pi");
    /// ```
    pub fn firmware(mut self, firmware: &impl Serialize) -> Self {
        self.firmware = serde_json::to_value(firmware).ok();
        self
    }

    /// With an extra entry.
    ///
    /// ```
    /// let m = adaptigrip_recording::RunMetadata::new("run", "lsm+pi").with("mode", "host");
    /// assert_eq!(m.extra["mode"], "host");
    /// ```
    pub fn with(mut self, key: impl Into<String>, value: impl Into<String>) -> Self {
        self.extra.insert(key.into(), value.into());
        self
    }
}
