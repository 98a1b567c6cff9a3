//! `adaptigrip run`: the paper's protocol on the STM32 gripper (a serial port, or the firmware
//! under QEMU with `--emulated`).

use super::out_dir;
use adaptigrip::deploy::{check_run, device_design, device_reference, run_on_gripper, DeployError};
use adaptigrip::hardware::link::ByteLink;
use adaptigrip::hardware::link::SerialLink;
use adaptigrip::hardware::protocol::Mode;
use adaptigrip::hardware::qemu::{
    find_firmware_for_mode, image_name, EmulatedGripper, DESIGNED_IMAGE,
};
use adaptigrip::hardware::runner::{
    download_onboard, run_onboard, start_onboard_detached, RunError, RunReport, RunSettings,
};
use adaptigrip::plants::{Conditions, ReferenceSpec, Scenario};
use adaptigrip::recording::RunMetadata;
use adaptigrip::run_record;
use adaptigrip::sim::{Combination, CombinationSpec};
use serde_json::json;

/// The longest run on the gripper, in s (the onboard plan's bound, for every mode: the
/// record of a run is bounded).
const MAX_DURATION_S: f64 = adaptigrip::hardware::protocol::OnboardPlan::MAX_DURATION_S as f64;
use std::path::PathBuf;

#[derive(Clone, Copy, clap::ValueEnum)]
enum ModeArg {
    /// The host runs estimator and controller and sends velocity commands every period.
    Host,
    /// The host runs the estimator and sends F_d and k̂; the firmware runs the controller.
    Split,
    /// The firmware runs estimator and controller to the plan's end; the host sends the
    /// plan and logs (or leaves, with --detach).
    Onboard,
}

#[derive(clap::Args)]
pub struct Args {
    /// Serial port of the gripper (e.g. /dev/ttyACM0).
    #[arg(
        long,
        value_name = "PATH",
        required_unless_present = "emulated",
        conflicts_with = "emulated"
    )]
    port: Option<String>,
    /// Boot the firmware binary under qemu-system-arm instead of using a port.
    #[arg(long)]
    emulated: bool,
    /// The firmware ELF for --emulated (default: the `make firmware` image of the combo).
    #[arg(long, value_name = "ELF")]
    firmware: Option<PathBuf>,
    /// Serial baud rate.
    #[arg(value_parser = super::whole_number::<u32>, long, default_value_t = 115_200)]
    baud: u32,
    /// ESTIMATOR+CONTROLLER, e.g. lsm+pi, lstm@lag+pi:lag. In split and onboard mode a
    /// built-in combination is sent to the built-in image as its design (the PI's gains and
    /// feed-forward, the alignment's lag, the estimator's parameters), designed for the
    /// rig's conditions; any other name must be the one the image reports (an image of your
    /// own). Optional onboard with --firmware, and with --download, which reads whatever run
    /// the device holds and checks the name only when given.
    #[arg(long, required_unless_present_any = ["firmware", "download"])]
    combo: Option<String>,
    /// Who runs the force loop.
    #[arg(long, value_enum, default_value = "host")]
    mode: ModeArg,
    /// Tracking duration after contact, in s.
    #[arg(long, value_name = "S", default_value_t = 20.0)]
    duration: f64,
    /// Track the `[reference]` of this scenario file (a trapezoid or a step; default the
    /// paper's trapezoid), on a rig of its `[conditions]` (what lag-designed parts are
    /// designed for, and the Kalman filter's noise; `identify` prints such a block). Its
    /// objects describe simulations and are not used.
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// A condition preset for the rig, replacing the scenario's [conditions]: `default`
    /// or `rig` (as `bench --conditions`).
    #[arg(long, value_name = "PRESET")]
    conditions: Option<String>,
    /// Host mode only: start with a 4 s relay experiment after contact (the force driven up
    /// and down through a ±0.15 N band around the first target, at 4 to 16 N/s), so that
    /// the trace holds what `adaptigrip identify` needs; the device's force limit and
    /// watchdog guard it as they guard every command. The plan goes on meanwhile, so the
    /// metrics of a run shorter than three cycles count the experiment.
    #[arg(long)]
    identify: bool,
    /// Force limit configured on the gripper, in N.
    #[arg(long, value_name = "N", default_value_t = 15.0)]
    max_force: f64,
    /// Host silence after which the gripper's watchdog stops the motor, in ms (the device
    /// accepts 1 to 200).
    #[arg(
        long,
        value_name = "MS",
        default_value_t = 50,
        allow_negative_numbers = true
    )]
    watchdog_ms: i64,
    /// The largest share of telemetry records that may be lost for the run to count as
    /// done, in [0, 1].
    #[arg(long, value_name = "FRACTION", default_value_t = RunSettings::MAX_TELEMETRY_LOSS)]
    max_telemetry_loss: f64,
    /// Gripper silence after which the host declares the link lost and stops, in ms
    /// (default: 200 on a port; 2000 with --emulated, where a stall of the emulator on a
    /// loaded machine is not a failure of the link).
    #[arg(value_parser = super::whole_number::<u32>, long, value_name = "MS")]
    link_timeout_ms: Option<u32>,
    /// Fault injection: corrupt each byte, both directions, with this probability.
    #[arg(long, value_name = "RATE", default_value_t = 0.0)]
    fault_corrupt: f64,
    /// Fault injection: the host stops sending commands this many seconds into the run.
    #[arg(long, value_name = "S")]
    fault_host_silence_at: Option<f64>,
    /// Write the trace as CSV, its MCAP recording (run.mcap) and the report (report.json)
    /// here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Overwrite the files of a non-empty `--out` directory (refused without it).
    #[arg(long)]
    force: bool,
    /// Onboard, on a port: start the plan and leave; the device runs it to its end alone
    /// and keeps its record (read it with --download).
    #[arg(long, conflicts_with_all = ["download", "emulated", "out"])]
    detach: bool,
    /// Onboard, on a port: attach to the gripper, wait for its newest onboard run to end,
    /// and download the device's record of it as the run's trace and report.
    #[arg(long, conflicts_with = "emulated")]
    download: bool,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.duration > 0.0 && args.duration <= MAX_DURATION_S,
        "--duration must be in (0, {MAX_DURATION_S}] s, got {}",
        args.duration
    );
    anyhow::ensure!(
        args.max_force.is_finite() && args.max_force > 0.0,
        "--max-force must be a finite number of newtons > 0, got {}",
        args.max_force
    );
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.fault_corrupt),
        "--fault-corrupt must be a probability in [0, 1], got {}",
        args.fault_corrupt
    );
    if let Some(t) = args.fault_host_silence_at {
        anyhow::ensure!(
            t.is_finite() && t >= 0.0,
            "--fault-host-silence-at must be a finite number of seconds >= 0, got {t}"
        );
    }
    anyhow::ensure!(
        !args.identify || matches!(args.mode, ModeArg::Host),
        "--identify runs its experiment from the host: it needs --mode host (the device's own controller runs in split and onboard mode)"
    );
    anyhow::ensure!(
        !(args.detach || args.download) || matches!(args.mode, ModeArg::Onboard),
        "--detach and --download belong to onboard mode (--mode onboard): in host and split mode the host closes the loop"
    );
    let out = out_dir(&args.out, args.force)?;
    // Host and split mode run the combination's parts here, so it must be a built-in one.
    let combination: Option<Combination> = match (&args.mode, &args.combo) {
        (ModeArg::Onboard, _) => None,
        (_, None) => anyhow::bail!("--combo is required in host and split mode"),
        (_, Some(name)) => {
            let c = name.parse::<Combination>().map_err(anyhow::Error::msg)?;
            Some(if args.identify { c.excited() } else { c })
        }
    };
    let scenario = args
        .scenario
        .as_deref()
        .map(Scenario::from_path)
        .transpose()?;
    let reference = scenario
        .as_ref()
        .map_or_else(ReferenceSpec::default, |s| s.reference);
    // A built-in combination's name, parsed once: what the rig designs and the device builds.
    let spec = args
        .combo
        .as_deref()
        .and_then(|c| c.parse::<CombinationSpec>().ok());
    let conditions = rig_conditions(&args, scenario.as_ref(), spec.as_ref())?;
    // Refused here, before a gripper is touched.
    device_reference(&reference).map_err(|e| anyhow::anyhow!("--scenario: {e}"))?;
    let mut settings = RunSettings {
        duration_s: args.duration,
        fault_corrupt: args.fault_corrupt,
        fault_host_silence_at_s: args.fault_host_silence_at,
        ..RunSettings::default()
    };
    settings.config.max_force_n = args.max_force as f32;
    let max_watchdog_ms = adaptigrip::hardware::protocol::Config::MAX_WATCHDOG_MS;
    anyhow::ensure!(
        (1..=i64::from(max_watchdog_ms)).contains(&args.watchdog_ms),
        "--watchdog-ms must be in [1, {max_watchdog_ms}] ms (the gripper's own range), got {}",
        args.watchdog_ms
    );
    settings.config.watchdog_ms = args.watchdog_ms as u16;
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.max_telemetry_loss),
        "--max-telemetry-loss must be a fraction in [0, 1], got {}",
        args.max_telemetry_loss
    );
    settings.max_telemetry_loss = args.max_telemetry_loss;
    settings.link_timeout_s = match args.link_timeout_ms {
        Some(ms) => {
            anyhow::ensure!(
                (10..=60_000).contains(&ms),
                "--link-timeout-ms must be in [10, 60000], got {ms}"
            );
            f64::from(ms) * 1e-3
        }
        None if args.emulated => adaptigrip::hardware::qemu::EMULATED_LINK_TIMEOUT_S,
        None => settings.link_timeout_s,
    };
    if !args.download {
        refuse_what_cannot_be_honoured(&reference, &settings)?;
    }
    settings.design = onboard_design(args.mode, spec.as_ref(), &conditions, &settings)?;
    let plan = RunPlan {
        args: &args,
        combination: combination.as_ref(),
        reference: &reference,
        conditions: &conditions,
        settings: &settings,
    };
    let (outcome, device) = if args.emulated {
        let firmware = emulated_image(&args, spec.is_some())?;
        let (qemu, stream) = EmulatedGripper::boot(&firmware)?;
        let outcome = run_combo(stream, &plan)?;
        drop(qemu);
        (
            outcome,
            format!("qemu-system-arm -M netduinoplus2 ({})", firmware.display()),
        )
    } else {
        let port = args
            .port
            .as_deref()
            .ok_or_else(|| anyhow::anyhow!("--port PATH or --emulated is required"))?;
        let link = SerialLink::open(port, args.baud)?;
        let outcome = run_combo(link, &plan)?;
        (outcome, port.to_string())
    };
    let Some(outcome) = outcome else {
        return Ok(());
    };
    // A run that failed part-way still has a record: it is written and printed like a
    // finished one (with the error), and the exit code says it failed.
    let (report, failure) = match outcome {
        Ok(report) => (report, None),
        Err(RunError::Loop {
            report,
            error,
            name,
            mode,
        }) => {
            let failure =
                anyhow::Error::new(error).context(format!("{name} on the gripper ({mode} mode)"));
            (*report, Some(failure))
        }
        Err(RunError::Failed { report, name, mode }) => {
            let failure = anyhow::anyhow!(
                "{name} on the gripper ({mode} mode) failed: {}",
                report.failures.join("; ")
            );
            (*report, Some(failure))
        }
        Err(other) => return Err(other.into()),
    };
    let why = failure.as_ref().map(|e| format!("{e:#}"));
    let summary = run_record::summary(&report, why.as_deref(), &device, args.emulated);
    if let Some(dir) = out {
        let metadata = RunMetadata::new("run", report.combo.as_str())
            .reference(&reference)
            .firmware(&report.device)
            // The host knows the model only where it runs the estimator (host, split).
            .model_sha256(
                combination
                    .as_ref()
                    .and_then(|c| super::record::model_sha256(c.name())),
            )
            .with("mode", summary["mode"].as_str().unwrap_or_default())
            .with("device", device.as_str())
            .with(
                "settings",
                json!({
                    "duration_s": args.duration,
                    "max_force_n": args.max_force,
                    "watchdog_ms": args.watchdog_ms,
                    "link_timeout_s": settings.link_timeout_s,
                    "max_telemetry_loss": settings.max_telemetry_loss,
                    "fault_corrupt": args.fault_corrupt,
                    "fault_host_silence_at_s": args.fault_host_silence_at,
                    "identify": args.identify,
                })
                .to_string(),
            );
        run_record::write(dir, &report, &summary, &metadata, why.as_deref())?;
    }
    if args.json {
        outln!("{summary}");
    } else {
        print_report(&report, &device, &args)?;
    }
    match failure {
        Some(error) => Err(error),
        None => Ok(()),
    }
}

/// The run's report as text.
fn print_report(report: &RunReport, device: &str, args: &Args) -> anyhow::Result<()> {
    outln!("device            {device}");
    outln!("combo             {} ({} mode)", report.combo, report.mode);
    match report.metrics.as_ref() {
        Some(m) => {
            outln!("asymptotic error  {:.4} N", m.asymptotic_error_n);
            outln!("probing time      {:.2} s", m.probing_time_s);
            outln!(
                "max force         {:.3} N (limit {:.1} N)",
                m.max_force_n,
                report.max_force_limit_n
            );
        }
        None => outln!(
            "metrics           none: the run failed (the trace covers {:.2} s of the {:.2} s plan on the device's clock)",
            report.tracked_s,
            report.planned_s
        ),
    }
    for f in &report.failures {
        outln!("FAILED            {f}");
    }
    let l = &report.link;
    outln!(
        "link              {} frames ok, {} dropped ({} CRC), {} telemetry gaps ({:.1} % lost), {} empty waits",
        l.frames_ok, l.frames_dropped, l.crc_errors, l.telemetry_gaps, 100.0 * report.telemetry_loss, l.timeouts
    );
    for f in &report.faults {
        outln!(
            "fault             {} at {:.3} s, F = {:.3} N",
            f.kind,
            f.time_s,
            f.force_n
        );
    }
    if let Some(ms) = report.watchdog_latency_ms {
        outln!("watchdog          tripped {ms:.1} ms after the last command (device clock)");
    }
    if let Some(ms) = report.stop_latency_ms {
        outln!(
            "stop              fingers at rest {ms:.1} ms after the last command (device clock)"
        );
    }
    let runs = match report.device.design {
        Some(design) => format!("the built-in image, running {design}"),
        None => report.device.combo.clone(),
    };
    outln!(
        "firmware          {runs} (control period {} µs, state {} bytes)",
        report.device.control_period_us,
        report.device.state_bytes
    );
    if let Some(c) = report.device_step {
        if args.emulated {
            // One figure, with its basis: QEMU's counter measures emulated time, so the
            // device figure is the instruction count at one cycle each at 168 MHz.
            let (median, max) = (
                run_record::instructions(c.median_cycles, c.cycle_hz),
                run_record::instructions(c.max_cycles, c.cycle_hz),
            );
            outln!(
                "device step       median {median} instructions ({:.0} µs), max {max} ({:.0} µs), {} steps; µs at 168 MHz and one cycle per instruction (QEMU icount), a lower bound of a board's time",
                median as f64 / 168.0,
                max as f64 / 168.0,
                c.steps
            );
        } else {
            outln!(
                "device step       median {} cycles ({:.1} µs), max {} ({:.1} µs), {} steps; the board's cycle counter at {:.0} MHz",
                c.median_cycles,
                c.median_us,
                c.max_cycles,
                c.max_us,
                c.steps,
                c.cycle_hz as f64 / 1e6,
            );
        }
    }
    outln!("wall time         {:.1} s", report.wall_s);
    if let Some(dir) = &args.out {
        outln!(
            "wrote             {}/{{trace.csv,run.mcap,report.json}}",
            dir.display()
        );
    }
    Ok(())
}

/// The image to boot: `--firmware`, or the `make firmware` image: the built-in one for a
/// built-in combination (`builtin`; and in host mode, which does not use the image's parts,
/// or with no `--combo`), else the image of the combination's name.
fn emulated_image(args: &Args, builtin: bool) -> anyhow::Result<PathBuf> {
    let combo = args.combo.as_deref().unwrap_or("the built-in image");
    let image = match (&args.combo, builtin) {
        (Some(name), false) => image_name(name),
        _ => DESIGNED_IMAGE.to_string(),
    };
    Ok(find_firmware_for_mode(
        args.firmware.as_deref(),
        combo,
        &image,
        args.mode.into(),
    )?)
}

/// The rig's conditions: the scenario's `[conditions]`, or `--conditions PRESET`, else the
/// benchmark's default. A combination designed for the conditions' lag (`@lag`, `pi:lag`
/// without values) is refused without them: designed for no lag, it would read like a
/// lag design and be none.
fn rig_conditions(
    args: &Args,
    scenario: Option<&Scenario>,
    spec: Option<&CombinationSpec>,
) -> anyhow::Result<Conditions> {
    let mut conditions = scenario.map_or_else(Conditions::default, |s| s.conditions);
    super::override_conditions(&mut conditions, args.conditions.as_deref(), None)?;
    if let Some(spec) = spec.filter(|s| s.designed_for_conditions()) {
        anyhow::ensure!(
            scenario.is_some() || args.conditions.is_some(),
            "{spec} is designed for the rig's lag, and the rig is not given: pass --conditions PRESET or --scenario FILE (its [conditions], e.g. the block `adaptigrip identify` prints), or name the lag in the combination (@lag:DELAY_MS:BANDWIDTH_HZ, pi:lag:DELAY_MS:BANDWIDTH_HZ)"
        );
    }
    Ok(conditions)
}

/// Onboard mode with a built-in combination `spec`: its design for the rig's conditions at
/// the run's period, which the built-in image builds ([`device_design`]); `None` for an
/// image's own combination (a name that is not a built-in one) and in the other modes
/// (which [`run_on_gripper`] designs for). Onboard runs go through the runner directly, for
/// `--detach` and `--download`, so the design is made here.
fn onboard_design(
    mode: ModeArg,
    spec: Option<&CombinationSpec>,
    conditions: &Conditions,
    settings: &RunSettings,
) -> anyhow::Result<Option<adaptigrip::hardware::protocol::PartsDesign>> {
    match (mode, spec) {
        (ModeArg::Onboard, Some(spec)) => {
            let conditions = Conditions {
                period_s: settings.period_s,
                ..*conditions
            };
            Ok(Some(device_design(spec, &conditions, Mode::Onboard)?))
        }
        _ => Ok(None),
    }
}

/// What a run on the gripper runs: the command line, the combination whose parts the host
/// builds (host and split mode), the reference, the rig's conditions and the settings.
struct RunPlan<'a> {
    args: &'a Args,
    combination: Option<&'a Combination>,
    reference: &'a ReferenceSpec,
    conditions: &'a Conditions,
    settings: &'a RunSettings,
}

impl From<ModeArg> for Mode {
    fn from(mode: ModeArg) -> Self {
        match mode {
            ModeArg::Host => Mode::Host,
            ModeArg::Split => Mode::Split,
            ModeArg::Onboard => Mode::Onboard,
        }
    }
}

/// Runs the combination in the chosen mode, tracking `reference` (onboard without a
/// combination: the firmware's own, which must be `--combo` when given). The outer error is
/// a part that could not be built; the inner one the run's; `None` when `--detach` left the
/// run to the device, with nothing recorded here.
fn run_combo(
    link: impl ByteLink,
    plan: &RunPlan<'_>,
) -> anyhow::Result<Option<Result<RunReport, RunError>>> {
    let RunPlan {
        args,
        combination,
        reference,
        conditions,
        settings,
    } = *plan;
    let Some(combination) = combination else {
        let settings = RunSettings {
            reference: device_reference(reference)?,
            ..settings.clone()
        };
        let combo = args.combo.as_deref();
        if args.detach {
            let started = start_onboard_detached(link, combo, &settings)?;
            let s = started.summary;
            // A design's run is the combination asked for; an image's own, the image's.
            let runs = match started.device.design {
                Some(_) => combo.unwrap_or_default().to_string(),
                None => started.device.combo.clone(),
            };
            if args.json {
                outln!(
                    "{}",
                    json!({
                        "detached": true,
                        "combo": runs,
                        "run": s.run,
                        "planned_steps": s.planned_steps,
                        "record_capacity": s.capacity,
                        "control_period_us": s.control_period_us,
                    })
                );
            } else {
                outln!(
                    "{} took onboard run {} ({} steps of {} µs) and runs it alone; `adaptigrip run --port PATH --mode onboard --download` reads its record",
                    runs, s.run, s.planned_steps, s.control_period_us
                );
            }
            return Ok(None);
        }
        if args.download {
            return Ok(Some(download_onboard(link, combo, &settings)));
        }
        return Ok(Some(run_onboard(link, combo, &settings)));
    };
    match run_on_gripper(
        link,
        combination,
        args.mode.into(),
        reference,
        conditions,
        settings,
    ) {
        Ok(report) => Ok(Some(Ok(report))),
        Err(DeployError::Run(error)) => Ok(Some(Err(error))),
        Err(error) => Err(error.into()),
    }
}

/// What the device or the loop cannot honour, refused before a gripper is touched
/// ([`check_run`]; a download's plan is the device's own, so it is not checked).
fn refuse_what_cannot_be_honoured(
    reference: &ReferenceSpec,
    settings: &RunSettings,
) -> anyhow::Result<()> {
    let planned = RunSettings {
        reference: device_reference(reference)?,
        ..settings.clone()
    };
    check_run(&planned).map_err(|e| anyhow::anyhow!("{}", flag_names(&e.to_string())))
}

/// A deploy check's message as the command line's user reads it: its keys as the flags that
/// set them.
fn flag_names(message: &str) -> String {
    message
        .replace("`duration_s`", "--duration")
        .replace("`max_force_n`", "--max-force")
}
