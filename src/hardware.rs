//! Running a combination on the STM32 gripper: over a serial port, or against the firmware
//! binary booted in QEMU (`netduinoplus2`, an STM32F405) with its serial port on a local TCP
//! socket. The paper's protocol: close slowly until 0.5 N, then track the trapezoid.

use crate::combo::{Combo, ControllerKind};
use crate::scenario::Conditions;
use adaptigrip_core::metrics::{evaluate, MetricsSettings, TrackingMetrics};
use adaptigrip_core::{ApproachSettings, ClosedLoop, LoopSettings, Trace, Trapezoid};
use adaptigrip_hw_stm32::host::{DriverSettings, LinkStats, ReportedFault, Stm32Gripper};
use adaptigrip_hw_stm32::link::{ByteLink, CorruptingLink, InjectedFaults};
use adaptigrip_hw_stm32::protocol::{Config, Mode};
use adaptigrip_hw_stm32::session::run_split;
use anyhow::{bail, Context};
use serde::Serialize;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The firmware ELF `make firmware` builds: `$ADAPTIGRIP_FIRMWARE` if set, else the release
/// build in this source tree.
pub fn default_firmware_path() -> PathBuf {
    std::env::var_os("ADAPTIGRIP_FIRMWARE")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join(
                "crates/hw-stm32/firmware/target/thumbv7em-none-eabihf/release/adaptigrip-firmware",
            )
        })
}

/// A QEMU process running the firmware; killed on drop.
pub struct EmulatedGripper {
    child: Child,
    /// The TCP port QEMU's USART1 listens on.
    pub port: u16,
}

impl EmulatedGripper {
    /// Boots `firmware` under `qemu-system-arm -M netduinoplus2` and connects to its serial
    /// port. QEMU waits for the connection before it starts the CPU, so no byte is lost;
    /// `nodelay` matters: QEMU writes the serial port a byte at a time, and Nagle's algorithm
    /// against the host's delayed ACKs would hold telemetry back by up to 40 ms.
    pub fn boot(firmware: &Path) -> anyhow::Result<(Self, TcpStream)> {
        if !firmware.exists() {
            bail!(
                "no firmware binary at {} (build it with `make firmware`, or set ADAPTIGRIP_FIRMWARE)",
                firmware.display()
            );
        }
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .context("cannot find a free local TCP port")?
            .port();
        let child = Command::new("qemu-system-arm")
            .args(["-M", "netduinoplus2", "-nographic", "-monitor", "none"])
            .arg("-serial")
            .arg(format!("tcp:127.0.0.1:{port},server=on,wait=on,nodelay=on"))
            .arg("-kernel")
            .arg(firmware)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .context("cannot start qemu-system-arm (install Debian's qemu-system-arm)")?;
        let mut guard = Self { child, port };
        let start = Instant::now();
        loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(stream) => {
                    stream.set_nodelay(true)?;
                    return Ok((guard, stream));
                }
                Err(_) if start.elapsed() < Duration::from_secs(10) => {
                    if let Some(status) = guard.child.try_wait()? {
                        bail!("qemu-system-arm exited at start ({status})");
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => bail!("cannot connect to QEMU's serial port {port}: {e}"),
            }
        }
    }
}

impl Drop for EmulatedGripper {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// How to run.
#[derive(Debug, Clone)]
pub struct RunSettings {
    /// Host or split mode.
    pub mode: Mode,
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
            mode: Mode::Host,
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

/// Runs `combo` on the gripper behind `link` with the paper's protocol.
pub fn run_on_gripper<L: ByteLink>(
    link: L,
    combo: &Combo,
    settings: &RunSettings,
) -> anyhow::Result<RunReport> {
    let started = Instant::now();
    let conditions = Conditions::default();
    if settings.mode == Mode::Split && combo.controller != ControllerKind::Pi {
        bail!("split mode runs the firmware's stiffness-scaled PI: combo {combo} must end in +pi");
    }
    let link = CorruptingLink::new(link, settings.fault_corrupt, settings.seed)?;
    let driver = DriverSettings {
        config: Config {
            mode: settings.mode,
            ..settings.config
        },
        period_s: conditions.period_s,
        silence_at_s: settings.fault_host_silence_at_s,
        ..DriverSettings::default()
    };
    let mut gripper = Stm32Gripper::connect(link, driver).context("connecting to the gripper")?;
    let mut estimator = combo.build_estimator(&conditions)?;
    let reference = Trapezoid::default();
    let loop_settings = LoopSettings {
        duration_s: settings.duration_s,
        approach: Some(ApproachSettings::default()),
    };
    let trace = match settings.mode {
        Mode::Host => {
            let controller = combo.build_controller(&conditions)?;
            let mut lp = ClosedLoop::new(
                &mut gripper,
                &mut estimator,
                controller,
                reference,
                loop_settings,
            );
            lp.run()
                .with_context(|| format!("{combo} on the gripper"))?
        }
        Mode::Split => run_split(
            &mut gripper,
            &mut estimator,
            &reference,
            &loop_settings,
            |_, _| {},
        )
        .with_context(|| format!("{combo} on the gripper (split mode)"))?,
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
        combo: combo.to_string(),
        mode: match settings.mode {
            Mode::Host => "host",
            Mode::Split => "split",
        },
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
