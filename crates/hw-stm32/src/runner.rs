//! Running an estimator and a controller on the STM32 gripper (close slowly until the contact
//! force, then track the settings' reference: by default the paper's 0.5 N and trapezoid),
//! over any [`ByteLink`]: a serial
//! port, the firmware under QEMU ([`crate::qemu`]), or the in-memory emulated link, in the
//! three modes: [`run_host`] (the host runs both parts), [`run_split`] (the host runs the
//! estimator, the device its controller) and [`run_onboard`] (the device runs both; the host
//! supervises and logs). The report carries the paper's metrics with the link counters, the
//! faults the gripper reported, the watchdog's latencies and the device's control-step cost.

use crate::firmware::DeviceReference;
use crate::host::{
    DeviceInfo, DriverSettings, GripperError, LinkStats, ReportedFault, Stm32Gripper,
};
use crate::link::{ByteLink, CorruptingLink, InjectedFaults};
use crate::protocol::{
    Config, FaultKind, Mode, OnboardPlan, PartsDesign, Phase, RecordSummary, RunEnd, StepEntry,
};
use crate::session::{run_split_with as split_session, DeviceClock};
use adaptigrip_core::metrics::{evaluate, MetricsSettings, TrackingMetrics};
use adaptigrip_core::{
    ApproachSettings, ClosedLoop, Controller, LoopError, LoopSettings, PlantError,
    RemoteController, RunSummary, StepRecord, StiffnessEstimator, Trace,
};
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Why a run on the gripper did not complete. Each message says what failed, once.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The fault injector's settings are unusable.
    #[error("fault injection: {0}")]
    FaultInjection(std::io::Error),
    /// Handshake or configuration failed.
    #[error("connecting to the gripper: {0}")]
    Connect(GripperError),
    /// The firmware image runs another combination than the one asked for.
    #[error("the gripper's firmware runs {device}, not {asked}: boot or flash the image built for {asked} (`make firmware` builds adaptigrip-firmware-<estimator>-<controller> for the built-in combinations)")]
    WrongImage {
        /// The combination asked for.
        asked: String,
        /// The one the firmware reported.
        device: String,
    },
    /// The closed loop ended with an error (the gripper has been stopped). What the run
    /// recorded up to then is in `report`: the trace, the link counters, the faults.
    #[error("{name} on the gripper ({mode} mode): {error}")]
    Loop {
        /// The combination's name.
        name: String,
        /// Host, split or onboard.
        mode: Mode,
        /// What the loop said.
        error: LoopError,
        /// The report of the run up to the error.
        report: Box<RunReport>,
    },
    /// The device did not take the onboard run (the message says what it answered).
    #[error("the gripper did not start the onboard run: {0}")]
    NotStarted(String),
    /// The loop ran to its end, but the run did not do what it was asked: it ended before
    /// its plan, the watchdog or a refusal stopped the motor, or more telemetry was lost
    /// than the bound allows. `report` has what it recorded, and says why
    /// ([`RunReport::failures`]).
    #[error("{name} on the gripper ({mode} mode) failed: {}", report.failures.join("; "))]
    Failed {
        /// The combination's name.
        name: String,
        /// Host, split or onboard.
        mode: Mode,
        /// The report of the run.
        report: Box<RunReport>,
    },
}

impl RunError {
    /// What the run recorded before it failed, where it got that far.
    pub fn report(&self) -> Option<&RunReport> {
        match self {
            Self::Loop { report, .. } | Self::Failed { report, .. } => Some(report),
            _ => None,
        }
    }
}

/// How to run.
#[derive(Debug, Clone)]
pub struct RunSettings {
    /// The host's control period, in s (parts must be built for it).
    pub period_s: f64,
    /// Tracking duration after contact, in s.
    pub duration_s: f64,
    /// The target force after contact (a reference the device can compute too, so that
    /// every mode tracks the same one; default the paper's trapezoid).
    pub reference: DeviceReference,
    /// The approach before contact: closing velocity, contact force and timeout (default
    /// the paper's).
    pub approach: ApproachSettings,
    /// Probability of corrupting each byte in each direction.
    pub fault_corrupt: f64,
    /// Stop sending commands this many seconds into the run.
    pub fault_host_silence_at_s: Option<f64>,
    /// The gripper configuration (limits, watchdog).
    pub config: Config,
    /// Seed of the fault injector.
    pub seed: u64,
    /// Gripper silence after which the host declares the link lost (and sends `Stop`), in s.
    pub link_timeout_s: f64,
    /// The largest share of the telemetry records that may be lost for the run to count as
    /// done, in [0, 1].
    pub max_telemetry_loss: f64,
    /// Split and onboard mode: the parts for a designable image to build (the
    /// combination's, as the host designed them); `None`: the image's own, checked by name.
    pub design: Option<PartsDesign>,
}

impl RunSettings {
    /// The default bound on lost telemetry: a tenth of the records (a link that corrupts
    /// one byte in a thousand loses about 7 %; one in a hundred, about 45 %).
    pub const MAX_TELEMETRY_LOSS: f64 = 0.1;
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            period_s: 0.01,
            duration_s: 20.0,
            reference: DeviceReference::default(),
            approach: ApproachSettings::default(),
            fault_corrupt: 0.0,
            fault_host_silence_at_s: None,
            config: Config::default(),
            seed: 1,
            link_timeout_s: DriverSettings::default().link_timeout_s,
            max_telemetry_loss: Self::MAX_TELEMETRY_LOSS,
            design: None,
        }
    }
}

/// What a run on the gripper gave.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// The combination.
    pub combo: String,
    /// Host, split or onboard (serialized by name).
    pub mode: Mode,
    /// What the gripper said about itself at the handshake.
    pub device: DeviceInfo,
    /// The cost of the device's control step (split: its controller; onboard: estimator
    /// and controller), from the cycle counts in the telemetry; `None` in host mode or
    /// without a cycle counter.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device_step: Option<StepCost>,
    /// The paper's metrics of the tracked part; `None` for a run that failed (an empty or
    /// truncated trace, a watchdog trip, a refusal, telemetry lost beyond the bound): no
    /// figure of a run that did not do what it was asked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics: Option<TrackingMetrics>,
    /// The tracking duration asked for, in s.
    pub planned_s: f64,
    /// The tracking time the trace covers, on the device's clock, in s.
    pub tracked_s: f64,
    /// Why the run failed (empty when it did what it was asked): every such run is an
    /// error ([`RunError::Failed`], [`RunError::Loop`]).
    pub failures: Vec<String>,
    /// Telemetry records missing between consecutive trace rows, summed.
    pub trace_gaps: u64,
    /// The longest stretch of device time between consecutive trace rows, in s.
    pub longest_gap_s: f64,
    /// The share of the telemetry records lost on the way, in [0, 1].
    pub telemetry_loss: f64,
    /// Onboard: the tracking steps whose telemetry the host missed and downloaded from the
    /// device's record instead; every step missing after that is in `trace_gaps`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steps_recovered: Option<u64>,
    /// Onboard: the device's summary of its run (how it ended, its steps, the record's
    /// decimation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device_record: Option<RecordSummary>,
    /// Link counters.
    pub link: LinkStats,
    /// Bytes the fault injector corrupted.
    pub injected: InjectedFaultsReport,
    /// Faults the gripper reported.
    pub faults: Vec<ReportedFault>,
    /// The force limit configured on the gripper, in N.
    pub max_force_limit_n: f64,
    /// Whether the gripper's watchdog fired.
    pub watchdog_tripped: bool,
    /// From the last command the device applied to its watchdog's fault, in ms, on the
    /// device's clock (with `--fault-host-silence-at`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub watchdog_latency_ms: Option<f64>,
    /// From the last command the device applied to the first telemetry record with the
    /// fingers at rest (below 0.5 mm/s) after its watchdog fired, in ms, on the device's
    /// clock.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop_latency_ms: Option<f64>,
    /// Largest force measured after the host went silent, in N.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_force_after_silence_n: Option<f64>,
    /// Wall time of the run, in s.
    pub wall_s: f64,
    /// The trace (not serialized; written as CSV with `--out`). Its times are the device's,
    /// from contact: a lost telemetry record leaves a gap, not a shifted row.
    #[serde(skip)]
    pub trace: Trace,
    /// For each trace row, the telemetry records missing just before it (not serialized).
    #[serde(skip)]
    pub row_gaps: Vec<u32>,
}

/// The device's control-step cost over a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepCost {
    /// Control steps measured.
    pub steps: usize,
    /// The frequency of the device's cycle counter, in Hz.
    pub cycle_hz: u32,
    /// Median cycles per step.
    pub median_cycles: u32,
    /// Most cycles of any step.
    pub max_cycles: u32,
    /// The median in µs at `cycle_hz`.
    pub median_us: f64,
    /// The maximum in µs at `cycle_hz`.
    pub max_us: f64,
}

impl StepCost {
    /// The cost of `cycles` (one entry per step) on a counter of `cycle_hz`; `None` without
    /// steps or counter.
    pub fn of(cycles: &[u32], cycle_hz: u32) -> Option<Self> {
        if cycles.is_empty() || cycle_hz == 0 {
            return None;
        }
        let mut sorted = cycles.to_vec();
        sorted.sort_unstable();
        let median_cycles = sorted[sorted.len() / 2];
        let max_cycles = sorted[sorted.len() - 1];
        let us = |c: u32| c as f64 / cycle_hz as f64 * 1e6;
        Some(Self {
            steps: sorted.len(),
            cycle_hz,
            median_cycles,
            max_cycles,
            median_us: us(median_cycles),
            max_us: us(max_cycles),
        })
    }
}

/// [`InjectedFaults`] for JSON.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct InjectedFaultsReport {
    /// Bytes corrupted host to device.
    pub to_device: u64,
    /// Bytes corrupted device to host.
    pub to_host: u64,
}

impl From<InjectedFaults> for InjectedFaultsReport {
    fn from(f: InjectedFaults) -> Self {
        Self {
            to_device: f.corrupted_to_device,
            to_host: f.corrupted_to_host,
        }
    }
}

/// Runs `estimator` and `controller` (named `name` in the report) on the gripper behind
/// `link` in host mode: the host closes the force loop and sends a velocity command every
/// period.
pub fn run_host<L, E, C>(
    link: L,
    name: &str,
    estimator: E,
    controller: C,
    settings: &RunSettings,
) -> Result<RunReport, RunError>
where
    L: ByteLink,
    E: StiffnessEstimator,
    C: Controller,
{
    run(link, name, estimator, Some(controller), settings)
}

/// Runs `estimator` (named `name` in the report) on the gripper behind `link` in split mode:
/// the host sends the target and k̂ every period, the firmware's controller closes the force
/// loop on the newest sample every control period. The firmware's combination must have the
/// controller of `name` (`lsm+pi` runs on any `…+pi` image; [`RunError::WrongImage`]
/// otherwise).
pub fn run_split<L, E>(
    link: L,
    name: &str,
    estimator: E,
    settings: &RunSettings,
) -> Result<RunReport, RunError>
where
    L: ByteLink,
    E: StiffnessEstimator,
{
    run::<L, E, RemoteController>(link, name, estimator, None, settings)
}

/// Runs the combination compiled into the gripper's firmware (onboard mode): the host sends
/// the settings' reference and approach as an [`OnboardPlan`] and records the device's
/// telemetry (its k̂, v_d and F_d in every record) as the trace, one row per tracking step;
/// a step whose telemetry the link lost is downloaded from the device's own record after the
/// run, and one the record lacks too is counted in the report's `trace_gaps` and marked
/// where it is missing (`row_gaps`). `combo`, when given, must be the combination the
/// firmware reports at the handshake ([`RunError::WrongImage`] otherwise). The gripper is
/// stopped at the end and on every error.
pub fn run_onboard<L: ByteLink>(
    link: L,
    combo: Option<&str>,
    settings: &RunSettings,
) -> Result<RunReport, RunError> {
    let started = Instant::now();
    let mut gripper = connect(link, Mode::Onboard, settings)?;
    let name = checked_image(&gripper, combo, settings)?;
    let mut records = Vec::new();
    let mut outcome = OnboardOutcome::default();
    let result = onboard_session(&mut gripper, settings, &mut records, &mut outcome);
    // A link lost during the run detached from it: the device goes on alone, and the error
    // says so and how to get the record.
    let result = result.map_err(|e| match e {
        LoopError::Plant {
            time_s,
            error: PlantError::LinkLost { silent_ms },
        } if gripper.is_detached() => LoopError::Plant {
            time_s,
            error: PlantError::Device(format!(
                "the link was silent for {silent_ms} ms during onboard run {run}: the host detached from it without a Stop, and the device runs it to its end alone; reconnect and download its record (`adaptigrip run --port PATH --mode onboard --download`, or runner::download_onboard)",
                run = outcome.started_run.unwrap_or(0)
            )),
        },
        other => other,
    });
    let stopped = adaptigrip_core::Plant::stop(&mut gripper);
    let duration_s = records.len() as f64 * settings.period_s;
    let result = result.and_then(|summary| {
        stopped.map(|()| summary).map_err(|error| LoopError::Plant {
            time_s: duration_s,
            error,
        })
    });
    // The device's estimator saw its approach samples on the device; telemetry carries
    // tracking periods only.
    let recorded = Recorded {
        records,
        approach: Vec::new(),
        period_s: settings.period_s,
        outcome: Some(outcome),
    };
    finish(
        &gripper,
        &name,
        Mode::Onboard,
        recorded,
        result,
        settings,
        started,
    )
}

/// The name of what runs on the device: with a design, the combination asked for (the device
/// took its design, or the connection failed), else the image's, checked against the one
/// asked for.
fn checked_image<L: ByteLink>(
    gripper: &Stm32Gripper<L>,
    combo: Option<&str>,
    settings: &RunSettings,
) -> Result<String, RunError> {
    if let Some(design) = settings.design {
        return Ok(combo.map_or_else(|| design.to_string(), str::to_string));
    }
    let name = gripper.device().combo.clone();
    match combo {
        Some(asked) if asked != name => Err(RunError::WrongImage {
            asked: asked.to_string(),
            device: name,
        }),
        _ => Ok(name),
    }
}

/// The name of a downloaded run whose record holds the design `ran`: the combination asked
/// for when its design is that one (`settings.design`), or a bare name that is the design's
/// own; with nothing asked, the design's name. Any other is [`RunError::WrongImage`].
fn recorded_name(
    ran: PartsDesign,
    combo: Option<&str>,
    settings: &RunSettings,
) -> Result<String, RunError> {
    let matches = match (settings.design, combo) {
        (Some(asked), _) => asked == ran,
        (None, Some(asked)) => asked == ran.to_string(),
        (None, None) => true,
    };
    if !matches {
        let asked = settings.design.map(|d| d.to_string());
        return Err(RunError::WrongImage {
            asked: combo.map(str::to_string).or(asked).unwrap_or_default(),
            device: ran.to_string(),
        });
    }
    Ok(match (settings.design, combo) {
        (Some(_), Some(asked)) => asked.to_string(),
        _ => ran.to_string(),
    })
}

/// An onboard run the device took, to finish with no host.
#[derive(Debug, Clone)]
pub struct DetachedRun {
    /// What the gripper said about itself at the handshake.
    pub device: DeviceInfo,
    /// The run's summary when the host left (its number identifies it in the download).
    pub summary: RecordSummary,
}

/// Starts the settings' plan onboard and leaves: the host configures, sends the plan, sees
/// the device take it, and disconnects without stopping anything. The device runs it to
/// completion on its own supervision (force limit, sensor sanity, the plan's duration)
/// and keeps its record; [`download_onboard`] reads it back later, over a new connection.
pub fn start_onboard_detached<L: ByteLink>(
    link: L,
    combo: Option<&str>,
    settings: &RunSettings,
) -> Result<DetachedRun, RunError> {
    let mut gripper = connect(link, Mode::Onboard, settings)?;
    checked_image(&gripper, combo, settings)?;
    let plan = onboard_plan(settings);
    let summary = gripper
        .start_onboard(plan)
        .map_err(|e| RunError::NotStarted(e.to_string()))?;
    let device = gripper.device().clone();
    gripper.detach();
    Ok(DetachedRun { device, summary })
}

/// Reconnects to a gripper whose onboard run was started with [`start_onboard_detached`]
/// (or by any host), waits for the run to end (at most the settings' approach timeout and
/// duration, and a few seconds), and downloads the device's record of it as the run's
/// trace: the report of a run as [`run_onboard`]'s, from what the device recorded. A
/// record the device had to decimate (a run longer than its capacity) gives a trace at its
/// stride. `combo`, when given, must be the image's.
pub fn download_onboard<L: ByteLink>(
    link: L,
    combo: Option<&str>,
    settings: &RunSettings,
) -> Result<RunReport, RunError> {
    let started = Instant::now();
    let driver = driver_settings(Mode::Onboard, settings);
    let link = CorruptingLink::new(link, settings.fault_corrupt, settings.seed)
        .map_err(RunError::FaultInjection)?;
    let mut gripper = Stm32Gripper::attach(link, driver).map_err(RunError::Connect)?;
    // A designed run names its parts in its record: its design is what ran, whatever the
    // image booted with, and it must be the one asked for, where one is.
    let recorded_design = gripper.record_summary().ok().and_then(|s| s.design);
    let name = match recorded_design {
        Some(ran) => recorded_name(ran, combo, settings)?,
        None => checked_image(&gripper, combo, settings)?,
    };
    let device_error = |e: crate::host::GripperError| LoopError::Plant {
        time_s: 0.0,
        error: PlantError::Device(e.to_string()),
    };
    // The device's plan, not the settings', bounds the wait: its duration, and the longest
    // approach a plan may have.
    let bound = gripper.record_summary().map(|s| {
        let plan_s = s.planned_steps as f64 * s.control_period_us as f64 * 1e-6;
        Duration::from_secs_f64(plan_s + OnboardPlan::MAX_APPROACH_S as f64 + 5.0)
    });
    let mut outcome = OnboardOutcome::default();
    let mut records = Vec::new();
    let mut period_s = settings.period_s;
    // The plan is the device's: its duration, not the settings', is what the run is held to.
    let mut settings = settings.clone();
    let result = bound
        .and_then(|bound| gripper.await_run_end(bound))
        .map_err(device_error)
        .and_then(|summary| {
            outcome.device_record = Some(summary);
            // The device's control period: its steps are that far apart.
            settings.period_s = summary.control_period_us as f64 * 1e-6;
            settings.duration_s = summary.planned_steps as f64 * settings.period_s;
            let stride = summary.stride.max(1);
            period_s = settings.period_s * stride as f64;
            records =
                download_trace(&mut gripper, &summary, settings.period_s).map_err(device_error)?;
            let contact_s = summary.contact_us as f64 * 1e-6;
            outcome.recovered = records.len() as u64;
            if summary.end == RunEnd::Running {
                return Err(LoopError::Plant {
                    time_s: records.len() as f64 * period_s,
                    error: PlantError::Device(
                        "the onboard run was still going when the wait for it ended".into(),
                    ),
                });
            }
            if summary.end == RunEnd::Fault(FaultKind::ContactNotReached) {
                return Err(LoopError::ContactNotReached {
                    timeout_s: settings.approach.timeout_s,
                    force_n: f64::NAN,
                });
            }
            Ok(RunSummary {
                steps: records.len(),
                approach_s: summary.contact_us.saturating_sub(summary.started_us) as f64 * 1e-6,
                contact_time_s: contact_s,
            })
        });
    let recorded = Recorded {
        records,
        approach: Vec::new(),
        period_s,
        outcome: Some(outcome),
    };
    let report = finish(
        &gripper,
        &name,
        Mode::Onboard,
        recorded,
        result,
        &settings,
        started,
    );
    // The session leaves the device as it found it: an ended run needs no stop, and a stop
    // would be a command of a session that did not configure.
    gripper.detach();
    report
}

/// Downloads every step of the device's record of the run `summary` describes, as trace
/// rows at the control period `period_s` (a decimated record's rows are `stride` periods
/// apart); a step that did not arrive is left out.
pub fn download_trace<L: ByteLink>(
    gripper: &mut Stm32Gripper<L>,
    summary: &RecordSummary,
    period_s: f64,
) -> Result<Vec<StepRecord>, GripperError> {
    let stride = summary.stride.max(1);
    let wanted: Vec<u32> = (0..summary.entries).map(|i| i * stride).collect();
    let got = gripper.download_record(summary.run, &wanted)?;
    let contact_s = summary.contact_us as f64 * 1e-6;
    Ok(got
        .values()
        .map(|s| {
            let sample_time_s = contact_s + s.step as f64 * period_s;
            step_record(s.step, &s.entry, period_s, sample_time_s)
        })
        .collect())
}

/// A tracking step (of the device's record, or its telemetry) as a trace row; its sample
/// was taken at device time `sample_time_s`.
fn step_record(step: u32, entry: &StepEntry, period_s: f64, sample_time_s: f64) -> StepRecord {
    let time_s = step as f64 * period_s;
    StepRecord {
        time_s,
        force_n: entry.force_n as f64,
        target_force_n: entry.target_force_n as f64,
        position_mm: entry.position_mm as f64,
        tangential_force_n: entry.tangential_force_n as f64,
        stiffness_estimate_n_per_mm: entry.stiffness_n_per_mm as f64,
        true_stiffness_n_per_mm: None,
        velocity_command_mm_s: entry.velocity_command_mm_s as f64,
        sample_time_s,
    }
}

/// What an onboard run's host learnt from the device's record.
#[derive(Debug, Clone, Copy, Default)]
struct OnboardOutcome {
    /// Steps downloaded from the record (those the live telemetry missed, or all of them).
    recovered: u64,
    /// The device's summary of the run.
    device_record: Option<RecordSummary>,
    /// The run's number in the device's record, once the device took the start.
    started_run: Option<u32>,
}

/// What a run recorded: its tracking periods and, where the host ran the estimator, the
/// approach periods it saw before contact.
struct Recorded {
    records: Vec<StepRecord>,
    approach: Vec<StepRecord>,
    /// The trace's period: the control period, or an onboard record's stride of it.
    period_s: f64,
    /// Onboard: what the device's record added.
    outcome: Option<OnboardOutcome>,
}

/// The report of a run whose loop ended with `result`: the report itself, or the loop's
/// error carrying the report of what was recorded up to it.
fn finish<L: ByteLink>(
    gripper: &Stm32Gripper<CorruptingLink<L>>,
    name: &str,
    mode: Mode,
    Recorded {
        records,
        approach,
        period_s,
        outcome,
    }: Recorded,
    result: Result<RunSummary, LoopError>,
    settings: &RunSettings,
    started: Instant,
) -> Result<RunReport, RunError> {
    let summary = result.as_ref().copied().unwrap_or_default();
    let trace = Trace {
        period_s,
        records,
        summary,
        approach,
    };
    let report = report(gripper, name, mode, trace, outcome, settings, started);
    match result {
        Ok(_) if report.failures.is_empty() => Ok(report),
        Ok(_) => Err(RunError::Failed {
            name: name.to_string(),
            mode,
            report: Box::new(report),
        }),
        Err(error) => Err(RunError::Loop {
            name: name.to_string(),
            mode,
            error,
            report: Box::new(report),
        }),
    }
}

/// The settings' reference, approach and duration as the plan an onboard run sends.
pub fn onboard_plan(settings: &RunSettings) -> OnboardPlan {
    let a = settings.approach;
    OnboardPlan {
        reference: settings.reference.into(),
        approach_velocity_mm_s: a.velocity_mm_s as f32,
        contact_force_n: a.contact_force_n as f32,
        approach_timeout_s: a.timeout_s as f32,
        duration_s: settings.duration_s as f32,
    }
}

/// Device time the host keeps reading after the device ends its run, to see the fingers
/// come to rest, in s.
const AFTER_RUN_S: f64 = 0.2;

/// Starts the onboard run and follows it to its end, pushing one record per tracking step
/// (from the telemetry) to `records`; then downloads from the device's record every step
/// whose telemetry did not arrive (`outcome` counts them).
fn onboard_session<L: ByteLink>(
    gripper: &mut Stm32Gripper<L>,
    settings: &RunSettings,
    records: &mut Vec<StepRecord>,
    outcome: &mut OnboardOutcome,
) -> Result<RunSummary, LoopError> {
    let plan = onboard_plan(settings);
    let period_s = settings.period_s;
    let plant_error = |time_s: f64| move |error| LoopError::Plant { time_s, error };
    // The device confirmed the start (a new run in its record): telemetry before the
    // start's device time is of the state before it.
    let start = gripper.start_onboard(plan).map_err(plant_error(0.0))?;
    outcome.started_run = Some(start.run);
    let first_s = start.started_us as f64 * 1e-6;
    let mut contact_s: Option<f64> = None;
    let mut done_at_s: Option<f64> = None;
    let mut max_force_n = f64::NEG_INFINITY;
    // The steps seen live, by number.
    let mut live: BTreeMap<u32, StepRecord> = BTreeMap::new();
    // The device ends the run itself; this bounds a device that never does.
    let bound_s = (plan.approach_timeout_s + plan.duration_s) as f64 + 2.0;
    loop {
        let t = match gripper.next_telemetry() {
            Ok(t) => t,
            Err(error) => {
                // The steps seen live are the run's record so far (a failed run keeps what
                // it recorded).
                let time_s = live.len() as f64 * period_s;
                records.extend(std::mem::take(&mut live).into_values());
                return Err(LoopError::Plant { time_s, error });
            }
        };
        if t.time_us < start.started_us {
            continue;
        }
        let now_s = t.time_us as f64 * 1e-6;
        max_force_n = max_force_n.max(t.force_n as f64);
        if let Some(done) = done_at_s {
            if now_s - done >= AFTER_RUN_S {
                break;
            }
            continue;
        }
        match t.phase {
            Phase::Idle | Phase::Approach => {}
            Phase::Tracking => {
                let time_s = t.control_step as f64 * period_s;
                contact_s.get_or_insert(now_s - time_s);
                let entry = StepEntry::from(&t);
                live.entry(t.control_step)
                    .or_insert_with(|| step_record(t.control_step, &entry, period_s, now_s));
            }
            Phase::Done => {
                done_at_s = Some(now_s);
                gripper.onboard_run_ended();
            }
        }
        // A run seen done has ended, however late the host saw it (a link that lost the
        // start's confirmation a while).
        if done_at_s.is_none() && now_s - first_s > bound_s {
            records.extend(live.into_values());
            return Err(LoopError::Plant {
                time_s: records.len() as f64 * period_s,
                error: PlantError::Device(format!(
                    "the onboard run did not end within {bound_s:.1} s of device time"
                )),
            });
        }
    }
    // What the live telemetry missed, from the device's record.
    let device_error = |e: crate::host::GripperError| LoopError::Plant {
        time_s: live.len() as f64 * period_s,
        error: PlantError::Device(format!("reading the device's record: {e}")),
    };
    let summary = gripper.record_summary().map_err(device_error)?;
    outcome.device_record = Some(summary);
    let stride = summary.stride.max(1);
    let missing: Vec<u32> = (0..summary.steps)
        .filter(|step| !live.contains_key(step) && step.is_multiple_of(stride))
        .filter(|step| step / stride < summary.entries)
        .collect();
    if !missing.is_empty() {
        let got = gripper
            .download_record(summary.run, &missing)
            .map_err(device_error)?;
        let contact = summary.contact_us as f64 * 1e-6;
        for (step, recorded) in got {
            let sample_time_s = contact + step as f64 * period_s;
            live.insert(
                step,
                step_record(step, &recorded.entry, period_s, sample_time_s),
            );
            outcome.recovered += 1;
        }
    }
    records.extend(live.into_values());
    if gripper
        .faults()
        .iter()
        .any(|f| f.kind == FaultKind::ContactNotReached)
    {
        return Err(LoopError::ContactNotReached {
            timeout_s: plan.approach_timeout_s as f64,
            force_n: max_force_n,
        });
    }
    let contact_time_s = match summary.contact_us {
        0 => contact_s.unwrap_or(first_s),
        us => us as f64 * 1e-6,
    };
    Ok(RunSummary {
        steps: records.len(),
        approach_s: contact_time_s - first_s,
        contact_time_s,
    })
}

/// The driver's settings for a run in `mode`.
fn driver_settings(mode: Mode, settings: &RunSettings) -> DriverSettings {
    DriverSettings {
        config: Config {
            mode,
            ..settings.config
        },
        period_s: settings.period_s,
        silence_at_s: settings.fault_host_silence_at_s,
        link_timeout_s: settings.link_timeout_s,
        design: settings.design,
        ..DriverSettings::default()
    }
}

fn connect<L: ByteLink>(
    link: L,
    mode: Mode,
    settings: &RunSettings,
) -> Result<Stm32Gripper<CorruptingLink<L>>, RunError> {
    let link = CorruptingLink::new(link, settings.fault_corrupt, settings.seed)
        .map_err(RunError::FaultInjection)?;
    Stm32Gripper::connect(link, driver_settings(mode, settings)).map_err(RunError::Connect)
}

fn run<L, E, C>(
    link: L,
    name: &str,
    mut estimator: E,
    controller: Option<C>,
    settings: &RunSettings,
) -> Result<RunReport, RunError>
where
    L: ByteLink,
    E: StiffnessEstimator,
    C: Controller,
{
    let started = Instant::now();
    let mode = match controller {
        Some(_) => Mode::Host,
        None => Mode::Split,
    };
    let mut gripper = connect(link, mode, settings)?;
    if mode == Mode::Split {
        // The device runs its image's controller (which it names at the handshake) on the
        // host's estimate: it must be the combination's.
        let device = gripper.device();
        if settings.design.is_none() && device.controller != controller_of(name) {
            return Err(RunError::WrongImage {
                asked: name.to_string(),
                device: device.combo.clone(),
            });
        }
    }
    let reference = settings.reference;
    let loop_settings = LoopSettings {
        duration_s: settings.duration_s,
        approach: Some(settings.approach),
    };
    let mut records = Vec::new();
    let mut approach = Vec::new();
    let sink = |record: &StepRecord| records.push(*record);
    let approach_sink = |record: &StepRecord| approach.push(*record);
    let result = match controller {
        Some(controller) => {
            let mut clock = DeviceClock::default();
            ClosedLoop::new(
                &mut gripper,
                &mut estimator,
                controller,
                reference,
                loop_settings,
            )
            .run_periods_with_approach(
                |lp, time_s, period_s, sample| {
                    let time_s = clock.since_contact(time_s, sample);
                    lp.tracking_step(time_s, period_s, sample)
                },
                |lp, record| lp.actuate(record.time_s, record.velocity_command_mm_s),
                sink,
                approach_sink,
            )
        }
        None => split_session(
            &mut gripper,
            &mut estimator,
            reference,
            &loop_settings,
            sink,
            approach_sink,
        ),
    };
    let recorded = Recorded {
        records,
        approach,
        period_s: settings.period_s,
        outcome: None,
    };
    finish(&gripper, name, mode, recorded, result, settings, started)
}

/// The controller half of a combination's name (`lsm+pi` -> `pi`).
fn controller_of(combo: &str) -> &str {
    combo.rsplit_once('+').map_or(combo, |(_, c)| c)
}

/// The report of a finished run: the metrics of `trace`, and the watchdog's latencies from
/// every telemetry record the host received (the device sends one at the watchdog's trip
/// and one when the finger is at rest, so both are seen to the millisecond).
fn report<L: ByteLink>(
    gripper: &Stm32Gripper<CorruptingLink<L>>,
    name: &str,
    mode: Mode,
    trace: Trace,
    outcome: Option<OnboardOutcome>,
    settings: &RunSettings,
    started: Instant,
) -> RunReport {
    let period_s = trace.period_s;
    let row_gaps = row_gaps(&trace.records, period_s);
    let trace_gaps = row_gaps.iter().map(|&g| g as u64).sum();
    let longest_gap_s = trace
        .records
        .windows(2)
        .map(|w| w[1].time_s - w[0].time_s)
        .fold(0.0, f64::max);
    let tracked_s = trace.records.last().map_or(0.0, |r| r.time_s + period_s);
    let link = gripper.link_stats();
    let received = gripper.telemetry_log().len() as f64;
    let lost = link.telemetry_gaps as f64;
    let telemetry_loss = if received + lost > 0.0 {
        lost / (received + lost)
    } else {
        0.0
    };
    // Onboard, a record the telemetry lost may still be in the device's: what counts is
    // the share of the trace's steps missing after the download.
    let loss = match outcome {
        Some(_) => {
            let rows = trace.records.len() as f64;
            let missing = trace_gaps as f64;
            if rows + missing > 0.0 {
                missing / (rows + missing)
            } else {
                0.0
            }
        }
        None => telemetry_loss,
    };
    let device_record = outcome.and_then(|o| o.device_record);
    // Whether the plan was tracked to its end: by the device's own record where the host
    // has it (a last step whose telemetry and download were both lost does not make a run
    // that completed on the device read as one that ended early), else by the trace.
    let covers_plan = match device_record {
        Some(record) => record.end.completed() && record.steps >= record.planned_steps,
        None => tracked_s + 0.5 * period_s >= settings.duration_s,
    };
    let mut failures = failures_of(
        !trace.records.is_empty(),
        covers_plan,
        tracked_s,
        gripper.faults(),
        loss,
        if outcome.is_some() {
            "tracking steps (after the download from the device's record)"
        } else {
            "telemetry"
        },
        settings,
    );
    if let Some(record) = device_record {
        if !record.end.completed() {
            failures.push(format!("on the device, {}", record.end));
        }
    }
    // No figure of a run that failed: its metrics would read like a run's that worked.
    let metrics = failures.is_empty().then(|| {
        // The sliding window is one cycle of the reference tracked (a step has none: the
        // default's 8 s).
        let d = MetricsSettings::default();
        let cycle_s = adaptigrip_core::Reference::cycle_s(&settings.reference).unwrap_or(d.cycle_s);
        evaluate(
            &trace.records,
            trace.period_s,
            &MetricsSettings { cycle_s, ..d },
        )
    });
    // Latencies on the device's clock: from the newest command the device had applied when
    // its watchdog fired (the fault carries its time) to the fault, and to the first record
    // with the fingers at rest (the device's own 1 kHz velocity measurement below 0.5 mm/s,
    // reported the tick it is). The host's view of when its last command went out lags the
    // device by however late it read the telemetry, which a loaded machine makes long.
    let watchdog = settings.fault_host_silence_at_s.and_then(|_| {
        gripper
            .faults()
            .iter()
            .find(|f| f.kind == FaultKind::Watchdog && f.last_command_s > 0.0)
            .copied()
    });
    let watchdog_latency_ms = watchdog.map(|f| (f.time_s - f.last_command_s) * 1000.0);
    let log = gripper.telemetry_log();
    let stop_latency_ms = watchdog.and_then(|f| {
        log.iter()
            .find(|r| r.time_s >= f.time_s && r.velocity_mm_s.abs() < 0.5)
            .map(|r| (r.time_s - f.last_command_s) * 1000.0)
    });
    let silence = settings.fault_host_silence_at_s.and(
        watchdog
            .map(|f| f.last_command_s)
            .or(gripper.last_command_s()),
    );
    let max_force_after_silence_n = silence.map(|last| {
        log.iter()
            .filter(|r| r.time_s >= last)
            .map(|r| r.force_n)
            .fold(f64::NEG_INFINITY, f64::max)
    });
    let device = gripper.device().clone();
    let device_step = StepCost::of(gripper.step_cycles(), device.cycle_hz);
    RunReport {
        combo: name.to_string(),
        mode,
        device,
        device_step,
        metrics,
        planned_s: settings.duration_s,
        tracked_s,
        failures,
        trace_gaps,
        longest_gap_s,
        telemetry_loss,
        steps_recovered: outcome.map(|o| o.recovered),
        device_record,
        link,
        injected: gripper.link().injected().into(),
        faults: gripper.faults().to_vec(),
        max_force_limit_n: settings.config.max_force_n as f64,
        watchdog_tripped: gripper
            .faults()
            .iter()
            .any(|f| f.kind == FaultKind::Watchdog),
        watchdog_latency_ms,
        stop_latency_ms,
        max_force_after_silence_n,
        wall_s: started.elapsed().as_secs_f64(),
        trace,
        row_gaps,
    }
}

/// Why a run whose loop ended failed (empty when it did what it was asked): no tracking
/// period recorded, a trace short of the plan, watchdog trips, refused commands, telemetry
/// lost beyond the bound.
fn failures_of(
    recorded: bool,
    covers_plan: bool,
    tracked_s: f64,
    faults: &[ReportedFault],
    telemetry_loss: f64,
    lost_what: &str,
    settings: &RunSettings,
) -> Vec<String> {
    let mut failures = Vec::new();
    if !recorded {
        failures.push(format!(
            "no tracking period was recorded of the {:.2} s plan",
            settings.duration_s
        ));
    } else if !covers_plan {
        failures.push(format!(
            "the run ended after {tracked_s:.2} s of its {:.2} s plan",
            settings.duration_s
        ));
    }
    let trips = faults
        .iter()
        .filter(|f| f.kind == FaultKind::Watchdog)
        .count();
    if trips > 0 {
        failures.push(format!("the watchdog stopped the motor {trips} time(s)"));
    }
    if let Some(f) = faults.iter().find(|f| f.kind == FaultKind::EstimateInvalid) {
        failures.push(format!(
            "the device's estimator returned k̂ = {} N/mm at device time {:.3} s: an estimate must be finite and > 0, and the device stopped the run there",
            f.value.unwrap_or(f64::NAN),
            f.time_s
        ));
    }
    let refusals = faults.iter().filter(|f| f.kind.is_refusal()).count();
    if refusals > 0 {
        failures.push(format!(
            "the gripper refused {refusals} command(s) and stopped the motor"
        ));
    }
    if telemetry_loss > settings.max_telemetry_loss {
        failures.push(format!(
            "{:.1} % of the {lost_what} was lost (the bound is {:.1} %)",
            100.0 * telemetry_loss,
            100.0 * settings.max_telemetry_loss
        ));
    }
    failures
}

/// For each record, the periods missing since the one before it (device time over the
/// period, less one; for the first, since contact at time 0): the telemetry lost before each
/// row of the trace.
fn row_gaps(records: &[StepRecord], period_s: f64) -> Vec<u32> {
    let mut previous: Option<f64> = None;
    records
        .iter()
        .map(|r| {
            let gap = match previous {
                Some(p) => ((r.time_s - p) / period_s).round() - 1.0,
                None => (r.time_s / period_s).round(),
            };
            previous = Some(r.time_s);
            gap.clamp(0.0, u32::MAX as f64) as u32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(time_s: f64) -> StepRecord {
        StepRecord {
            time_s,
            ..step_record(0, &StepEntry::default(), 0.01, 0.0)
        }
    }

    /// Steps missing before the first row count as missing too: a trace that starts at step
    /// 3 lost steps 0 to 2.
    #[test]
    fn the_steps_missing_before_the_first_row_are_counted() {
        let rows = [at(0.03), at(0.04), at(0.07)];
        assert_eq!(row_gaps(&rows, 0.01), vec![3, 0, 2]);
        assert_eq!(row_gaps(&[at(0.0), at(0.01)], 0.01), vec![0, 0]);
    }
}
