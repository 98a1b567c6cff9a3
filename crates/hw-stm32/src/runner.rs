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
use crate::protocol::{Config, FaultKind, Mode, OnboardPlan, Phase};
use crate::session::{run_split_with as split_session, DeviceClock};
use adaptigrip_core::metrics::{evaluate, MetricsSettings, TrackingMetrics};
use adaptigrip_core::{
    ApproachSettings, ClosedLoop, Controller, LoopError, LoopSettings, PlantError,
    RemoteController, RunSummary, StepRecord, StiffnessEstimator, Trace,
};
use serde::Serialize;
use std::time::Instant;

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
    /// From the last command the host sent to the watchdog's fault report, in ms (with
    /// `--fault-host-silence-at`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub watchdog_latency_ms: Option<f64>,
    /// From the last command the host sent to the first telemetry record with the fingers at
    /// rest (below 0.5 mm/s) after the watchdog fired, in ms.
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
/// the settings' reference and approach as an [`OnboardPlan`], then only heartbeats, and records the
/// device's telemetry (its k̂, v_d and F_d in every record) as the trace. `combo`, when given,
/// must be the combination the firmware reports at the handshake
/// ([`RunError::WrongImage`] otherwise). The gripper is stopped at the end and on every error.
pub fn run_onboard<L: ByteLink>(
    link: L,
    combo: Option<&str>,
    settings: &RunSettings,
) -> Result<RunReport, RunError> {
    let started = Instant::now();
    let mut gripper = connect(link, Mode::Onboard, settings)?;
    let name = gripper.device().combo.clone();
    if let Some(asked) = combo {
        if asked != name {
            return Err(RunError::WrongImage {
                asked: asked.to_string(),
                device: name,
            });
        }
    }
    let mut records = Vec::new();
    let result = onboard_session(&mut gripper, settings, &mut records);
    // The device's estimator saw its approach samples on the device; telemetry carries
    // tracking periods only.
    let approach = Vec::new();
    let stopped = adaptigrip_core::Plant::stop(&mut gripper);
    let duration_s = records.len() as f64 * settings.period_s;
    let result = result.and_then(|summary| {
        stopped.map(|()| summary).map_err(|error| LoopError::Plant {
            time_s: duration_s,
            error,
        })
    });
    finish(
        &gripper,
        &name,
        Mode::Onboard,
        Recorded { records, approach },
        result,
        settings,
        started,
    )
}

/// What a run recorded: its tracking periods and, where the host ran the estimator, the
/// approach periods it saw before contact.
struct Recorded {
    records: Vec<StepRecord>,
    approach: Vec<StepRecord>,
}

/// The report of a run whose loop ended with `result`: the report itself, or the loop's
/// error carrying the report of what was recorded up to it.
fn finish<L: ByteLink>(
    gripper: &Stm32Gripper<CorruptingLink<L>>,
    name: &str,
    mode: Mode,
    Recorded { records, approach }: Recorded,
    result: Result<RunSummary, LoopError>,
    settings: &RunSettings,
    started: Instant,
) -> Result<RunReport, RunError> {
    let summary = result.as_ref().copied().unwrap_or_default();
    let trace = Trace {
        period_s: settings.period_s,
        records,
        summary,
        approach,
    };
    let report = report(gripper, name, mode, trace, settings, started);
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

/// The settings' reference and approach, for the device.
fn onboard_plan(settings: &RunSettings) -> OnboardPlan {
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

/// Starts the onboard run and follows it to its end, pushing one record per tracking period
/// (from the telemetry) to `records`.
fn onboard_session<L: ByteLink>(
    gripper: &mut Stm32Gripper<L>,
    settings: &RunSettings,
    records: &mut Vec<StepRecord>,
) -> Result<RunSummary, LoopError> {
    let plan = onboard_plan(settings);
    let period_s = settings.period_s;
    let plant_error = |time_s: f64| move |error| LoopError::Plant { time_s, error };
    gripper.start_onboard(plan).map_err(plant_error(0.0))?;
    let mut first_s: Option<f64> = None;
    let mut contact_s: Option<f64> = None;
    let mut started = false;
    let mut done_at_s: Option<f64> = None;
    let mut max_force_n = f64::NEG_INFINITY;
    // The device ends the run itself; this bounds a device that never does.
    let bound_s = (plan.approach_timeout_s + plan.duration_s) as f64 + 2.0;
    loop {
        let t = gripper
            .next_telemetry()
            .map_err(plant_error(records.len() as f64 * period_s))?;
        let now_s = t.time_us as f64 * 1e-6;
        let first = *first_s.get_or_insert(now_s);
        max_force_n = max_force_n.max(t.force_n as f64);
        if let Some(done) = done_at_s {
            if now_s - done >= AFTER_RUN_S {
                break;
            }
            continue;
        }
        gripper
            .heartbeat()
            .map_err(plant_error(records.len() as f64 * period_s))?;
        match t.phase {
            Phase::Idle if !started && now_s - first > 1.0 => {
                return Err(LoopError::Plant {
                    time_s: 0.0,
                    error: PlantError::Device(
                        "the gripper did not start the onboard run within 1 s".into(),
                    ),
                });
            }
            Phase::Idle => {}
            Phase::Approach => started = true,
            Phase::Tracking => {
                started = true;
                let time_s = t.control_step as f64 * period_s;
                contact_s.get_or_insert(now_s - time_s);
                let fresh = records
                    .last()
                    .is_none_or(|r| time_s > r.time_s + 0.5 * period_s);
                if fresh {
                    records.push(StepRecord {
                        time_s,
                        force_n: t.force_n as f64,
                        target_force_n: t.target_force_n as f64,
                        position_mm: t.position_mm as f64,
                        tangential_force_n: t.tangential_force_n as f64,
                        stiffness_estimate_n_per_mm: t.stiffness_n_per_mm as f64,
                        true_stiffness_n_per_mm: None,
                        velocity_command_mm_s: t.velocity_command_mm_s as f64,
                        sample_time_s: now_s,
                    });
                }
            }
            Phase::Done if started => done_at_s = Some(now_s),
            Phase::Done => {}
        }
        if now_s - first > bound_s {
            return Err(LoopError::Plant {
                time_s: records.len() as f64 * period_s,
                error: PlantError::Device(format!(
                    "the onboard run did not end within {bound_s:.1} s of device time"
                )),
            });
        }
    }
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
    let first_s = first_s.unwrap_or(0.0);
    let contact_time_s = contact_s.unwrap_or(first_s);
    Ok(RunSummary {
        steps: records.len(),
        approach_s: contact_time_s - first_s,
        contact_time_s,
    })
}

fn connect<L: ByteLink>(
    link: L,
    mode: Mode,
    settings: &RunSettings,
) -> Result<Stm32Gripper<CorruptingLink<L>>, RunError> {
    let link = CorruptingLink::new(link, settings.fault_corrupt, settings.seed)
        .map_err(RunError::FaultInjection)?;
    let driver = DriverSettings {
        config: Config {
            mode,
            ..settings.config
        },
        period_s: settings.period_s,
        silence_at_s: settings.fault_host_silence_at_s,
        link_timeout_s: settings.link_timeout_s,
        ..DriverSettings::default()
    };
    Stm32Gripper::connect(link, driver).map_err(RunError::Connect)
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
        if device.controller != controller_of(name) {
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
    let recorded = Recorded { records, approach };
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
    let failures = failures_of(
        !trace.records.is_empty(),
        tracked_s + 0.5 * period_s >= settings.duration_s,
        tracked_s,
        gripper.faults(),
        telemetry_loss,
        settings,
    );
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
    let silence = settings
        .fault_host_silence_at_s
        .and(gripper.last_command_s());
    let watchdog_latency_ms = silence.and_then(|last| {
        gripper
            .faults()
            .iter()
            .find(|f| f.kind == FaultKind::Watchdog && f.time_s >= last)
            .map(|f| (f.time_s - last) * 1000.0)
    });
    let log = gripper.telemetry_log();
    // At rest: the device's own velocity measurement (1 kHz encoder differences, filtered)
    // below 0.5 mm/s.
    let stop_latency_ms = silence
        .zip(watchdog_latency_ms)
        .and_then(|(last, fault_ms)| {
            let tripped_s = last + fault_ms / 1000.0;
            log.iter()
                .find(|r| r.time_s >= tripped_s && r.velocity_mm_s.abs() < 0.5)
                .map(|r| (r.time_s - last) * 1000.0)
        });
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
    let refusals = faults.iter().filter(|f| f.kind.is_refusal()).count();
    if refusals > 0 {
        failures.push(format!(
            "the gripper refused {refusals} command(s) and stopped the motor"
        ));
    }
    if telemetry_loss > settings.max_telemetry_loss {
        failures.push(format!(
            "{:.1} % of the telemetry was lost (the bound is {:.1} %)",
            100.0 * telemetry_loss,
            100.0 * settings.max_telemetry_loss
        ));
    }
    failures
}

/// For each record, the periods missing since the one before it (device time over the
/// period, less one): the telemetry lost between two rows of the trace.
fn row_gaps(records: &[StepRecord], period_s: f64) -> Vec<u32> {
    let mut previous: Option<f64> = None;
    records
        .iter()
        .map(|r| {
            let gap = previous.map_or(0.0, |p| ((r.time_s - p) / period_s).round() - 1.0);
            previous = Some(r.time_s);
            gap.clamp(0.0, u32::MAX as f64) as u32
        })
        .collect()
}
