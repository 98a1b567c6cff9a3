//! Running an estimator and a controller on the STM32 gripper with the paper's protocol
//! (close slowly until 0.5 N, then track the trapezoid), over any [`ByteLink`]: a serial
//! port, the firmware under QEMU ([`crate::qemu`]), or the in-memory emulated link. The
//! report carries the paper's metrics with the link counters, the faults the gripper
//! reported and the watchdog's latencies.

use crate::host::{DriverSettings, GripperError, LinkStats, ReportedFault, Stm32Gripper};
use crate::link::{ByteLink, CorruptingLink, InjectedFaults};
use crate::protocol::{Config, Mode};
use crate::session::run_split as split_session;
use adaptigrip_core::metrics::{evaluate, MetricsSettings, TrackingMetrics};
use adaptigrip_core::{
    ApproachSettings, ClosedLoop, Controller, LoopError, LoopSettings, RemoteController,
    StiffnessEstimator, Trace, Trapezoid,
};
use serde::Serialize;
use std::time::Instant;

/// Why a run on the gripper did not complete. Each message says what failed, once.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The fault injector's settings are unusable.
    #[error("fault injection: {0}")]
    FaultInjection(std::io::Error),
    /// Handshake or configuration failed.
    #[error("connecting to the gripper: {0}")]
    Connect(GripperError),
    /// The closed loop ended with an error (the gripper has been stopped).
    #[error("{name} on the gripper ({mode} mode): {error}")]
    Loop {
        /// The combination's name.
        name: String,
        /// "host" or "split".
        mode: &'static str,
        /// What the loop said.
        error: LoopError,
    },
}

/// How to run.
#[derive(Debug, Clone)]
pub struct RunSettings {
    /// The host's control period, in s (parts must be built for it).
    pub period_s: f64,
    /// Tracking duration after contact, in s.
    pub duration_s: f64,
    /// Probability of corrupting each byte in each direction.
    pub fault_corrupt: f64,
    /// Stop sending commands this many seconds into the run.
    pub fault_host_silence_at_s: Option<f64>,
    /// The gripper configuration (limits, watchdog).
    pub config: Config,
    /// Seed of the fault injector.
    pub seed: u64,
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            period_s: 0.01,
            duration_s: 20.0,
            fault_corrupt: 0.0,
            fault_host_silence_at_s: None,
            config: Config::default(),
            seed: 1,
        }
    }
}

/// What a run on the gripper gave.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// The combination.
    pub combo: String,
    /// "host" or "split".
    pub mode: &'static str,
    /// The paper's metrics of the tracked part.
    pub metrics: TrackingMetrics,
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
    pub watchdog_latency_ms: Option<f64>,
    /// From the last command the host sent to the first telemetry record with the fingers at
    /// rest (below 0.5 mm/s) after the watchdog fired, in ms.
    pub stop_latency_ms: Option<f64>,
    /// Largest force measured after the host went silent, in N.
    pub max_force_after_silence_n: Option<f64>,
    /// Wall time of the run, in s.
    pub wall_s: f64,
    /// The trace (not serialized; written as CSV with `--out`).
    #[serde(skip)]
    pub trace: Trace,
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
/// the host sends the target and k̂ every period, the firmware's stiffness-scaled PI closes
/// the force loop at 1 kHz.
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
    let mode = if controller.is_some() {
        Mode::Host
    } else {
        Mode::Split
    };
    let mode_name = match mode {
        Mode::Host => "host",
        Mode::Split => "split",
    };
    let link = CorruptingLink::new(link, settings.fault_corrupt, settings.seed)
        .map_err(RunError::FaultInjection)?;
    let driver = DriverSettings {
        config: Config {
            mode,
            ..settings.config
        },
        period_s: settings.period_s,
        silence_at_s: settings.fault_host_silence_at_s,
        ..DriverSettings::default()
    };
    let mut gripper = Stm32Gripper::connect(link, driver).map_err(RunError::Connect)?;
    let reference = Trapezoid::default();
    let loop_settings = LoopSettings {
        duration_s: settings.duration_s,
        approach: Some(ApproachSettings::default()),
    };
    let loop_error = |error| RunError::Loop {
        name: name.to_string(),
        mode: mode_name,
        error,
    };
    let trace = match controller {
        Some(controller) => ClosedLoop::new(
            &mut gripper,
            &mut estimator,
            controller,
            reference,
            loop_settings,
        )
        .run()
        .map_err(loop_error)?,
        None => split_session(&mut gripper, &mut estimator, reference, &loop_settings)
            .map_err(loop_error)?,
    };
    let metrics = evaluate(&trace.records, trace.period_s, &MetricsSettings::default());
    let silence = settings
        .fault_host_silence_at_s
        .and(gripper.last_command_s());
    let watchdog_latency_ms = silence.and_then(|last| {
        gripper
            .faults()
            .iter()
            .find(|f| f.kind == "watchdog" && f.time_s >= last)
            .map(|f| (f.time_s - last) * 1000.0)
    });
    let contact = trace.summary.contact_time_s;
    let stop_latency_ms = silence
        .zip(watchdog_latency_ms)
        .and_then(|(last, fault_ms)| {
            let tripped_s = last + fault_ms / 1000.0;
            trace
                .records
                .windows(2)
                .find(|w| {
                    w[1].time_s + contact >= tripped_s
                        && ((w[1].position_mm - w[0].position_mm) / trace.period_s).abs() < 0.5
                })
                .map(|w| (w[1].time_s + contact - last) * 1000.0)
        });
    let max_force_after_silence_n = silence.map(|last| {
        trace
            .records
            .iter()
            .filter(|r| r.time_s + contact >= last)
            .map(|r| r.force_n)
            .fold(f64::NEG_INFINITY, f64::max)
    });
    Ok(RunReport {
        combo: name.to_string(),
        mode: mode_name,
        metrics,
        link: gripper.link_stats(),
        injected: gripper.link().injected().into(),
        faults: gripper.faults().to_vec(),
        max_force_limit_n: settings.config.max_force_n as f64,
        watchdog_tripped: gripper.faults().iter().any(|f| f.kind == "watchdog"),
        watchdog_latency_ms,
        stop_latency_ms,
        max_force_after_silence_n,
        wall_s: started.elapsed().as_secs_f64(),
        trace,
    })
}
