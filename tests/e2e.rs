//! End to end on the real firmware image: `make firmware` builds the built-in one, which
//! runs every built-in combination from its design, QEMU's netduinoplus2 (an STM32F405) runs
//! it, and the host driver talks to it
//! over the emulated USART1 through a local TCP socket, in host, split and onboard mode. Run
//! by `make e2e` (part of `make test`), one test at a time: each boots its own QEMU and runs
//! in real time.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{Sample, StiffnessEstimator};
use adaptigrip::estimators::{Lsm, LsmSettings};
use adaptigrip::hardware::host::{DriverSettings, Stm32Gripper};
use adaptigrip::hardware::protocol::{Config, ControllerDesign, Mode as WireMode, Phase, RunEnd};
use adaptigrip::hardware::qemu::{
    find_firmware, EmulatedGripper, DESIGNED_IMAGE, EMULATED_LINK_TIMEOUT_S,
};
use adaptigrip::hardware::runner::{
    download_onboard, onboard_plan, run_host, run_onboard, run_split, RunError, RunReport,
    RunSettings,
};
use adaptigrip::plants::Conditions;
use adaptigrip::sim::combination_spec::CombinationSpec;

#[derive(Clone, Copy, Debug)]
enum Mode {
    Host,
    Split,
    Onboard,
}

/// Boots the `make firmware` built-in image under QEMU, to run `combo`.
fn boot(combo: &str) -> (EmulatedGripper, std::net::TcpStream) {
    let firmware = find_firmware(None, combo, DESIGNED_IMAGE).unwrap_or_else(|e| panic!("{e}"));
    EmulatedGripper::boot(&firmware).unwrap_or_else(|e| panic!("{e}"))
}

/// `settings` with the design of the built-in `combo` under the default conditions, for the
/// built-in image to build (split and onboard mode).
fn designed(combo: &str, mode: WireMode, settings: &RunSettings) -> RunSettings {
    let spec: CombinationSpec = combo.parse().unwrap();
    let design = adaptigrip::deploy::device_design(&spec, &Conditions::default(), mode)
        .unwrap_or_else(|e| panic!("{e}"));
    RunSettings {
        design: Some(design),
        ..settings.clone()
    }
}

/// A built-in combination on its own image, in `mode` (host mode builds its parts here).
fn run_combo(combo: &str, mode: Mode, settings: &RunSettings) -> RunReport {
    let (_qemu, stream) = boot(combo);
    let parsed: CombinationSpec = combo.parse().unwrap();
    let conditions = Conditions::default();
    let estimator = || parsed.build_estimator(&conditions).unwrap();
    match mode {
        Mode::Host => run_host(
            stream,
            combo,
            estimator(),
            parsed.build_controller(&conditions).unwrap(),
            settings,
        ),
        Mode::Split => run_split(
            stream,
            combo,
            estimator(),
            &designed(combo, WireMode::Split, settings),
        ),
        Mode::Onboard => run_onboard(
            stream,
            Some(combo),
            &designed(combo, WireMode::Onboard, settings),
        ),
    }
    .unwrap_or_else(|e| panic!("{combo} in {mode:?} mode: {e}"))
}

/// A user's own estimator, written here and not in the library: the LSM, with every
/// update counted, so the test sees that its parts (not a built-in name) ran on the gripper.
struct CountingLsm {
    lsm: Lsm,
    updates: std::rc::Rc<std::cell::Cell<usize>>,
}

impl StiffnessEstimator for CountingLsm {
    fn update(&mut self, sample: &Sample) -> f64 {
        self.updates.set(self.updates.get() + 1);
        self.lsm.update(sample)
    }
    fn reset(&mut self) {
        self.lsm.reset();
    }
}

fn run(mode: Mode, settings: RunSettings) -> RunReport {
    try_run(mode, settings).unwrap_or_else(|e| panic!("{e}"))
}

/// [`run`] of a run that must fail: its report, from the error.
fn run_failing(mode: Mode, settings: RunSettings) -> RunReport {
    match try_run(mode, settings) {
        Ok(r) => panic!("{mode:?}: a failed run read as a success: {:?}", r.metrics),
        Err(e) => e
            .report()
            .unwrap_or_else(|| panic!("{mode:?}: {e}"))
            .clone(),
    }
}

fn try_run(mode: Mode, settings: RunSettings) -> Result<RunReport, RunError> {
    if let Mode::Onboard = mode {
        let (_qemu, stream) = boot("lsm+pi");
        return run_onboard(
            stream,
            Some("lsm+pi"),
            &designed("lsm+pi", WireMode::Onboard, &settings),
        );
    }
    let (_qemu, stream) = boot("lsm+pi");
    let updates = std::rc::Rc::new(std::cell::Cell::new(0));
    let estimator = CountingLsm {
        lsm: Lsm::new(LsmSettings::default()).unwrap(),
        updates: updates.clone(),
    };
    let report = match mode {
        Mode::Host => {
            let pi = StiffnessScaledPi::new(PiSettings::for_period(settings.period_s)).unwrap();
            run_host(stream, "counting-lsm+pi", estimator, pi, &settings)
        }
        Mode::Split => run_split(stream, "counting-lsm+pi", estimator, &settings),
        Mode::Onboard => unreachable!("returned above"),
    };
    let records = match &report {
        Ok(r) => r.trace.records.len(),
        Err(e) => e.report().map_or(0, |r| r.trace.records.len()),
    };
    assert!(
        updates.get() >= records,
        "the user's estimator ran {} times for {} records",
        updates.get(),
        records
    );
    if let Ok(r) = &report {
        assert_eq!(r.combo, "counting-lsm+pi");
    }
    report
}

/// Tracking runs allow the host 200 ms of silence instead of the default 50 ms, and the
/// gripper the emulated link timeout (2 s) instead of a port's 200 ms: QEMU, its I/O thread
/// and the host share two cores in CI, and a stall of either side's turn is a scheduling
/// hiccup, not what these tests check. The watchdog test keeps 50 ms.
fn settings(duration_s: f64) -> RunSettings {
    let mut s = RunSettings {
        duration_s,
        link_timeout_s: EMULATED_LINK_TIMEOUT_S,
        ..RunSettings::default()
    };
    s.config.watchdog_ms = 200;
    s
}

#[test]
fn host_mode_tracks_the_trapezoid_on_the_firmware() {
    let r = run(Mode::Host, settings(16.0));
    assert!(
        r.metrics.as_ref().unwrap().asymptotic_error_n < 0.1,
        "{:?}",
        r.metrics
    );
    assert_eq!(r.link.frames_dropped, 0, "{:?}", r.link);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    assert!(r.link.frames_ok as f64 >= 16.0 * 100.0, "{:?}", r.link);
}

#[test]
fn split_mode_tracks_the_trapezoid_with_the_firmware_pi() {
    let r = run(Mode::Split, settings(16.0));
    assert!(
        r.metrics.as_ref().unwrap().asymptotic_error_n < 0.1,
        "{:?}",
        r.metrics
    );
    assert!(r.faults.is_empty(), "{:?}", r.faults);
}

#[test]
fn corrupt_bytes_are_counted_and_dropped_and_the_run_completes() {
    let r = run(
        Mode::Host,
        RunSettings {
            fault_corrupt: 0.001,
            ..settings(12.0)
        },
    );
    assert!(
        r.injected.to_host > 0 && r.injected.to_device > 0,
        "{:?}",
        r.injected
    );
    assert!(
        r.link.frames_dropped > 0 && r.link.crc_errors > 0,
        "{:?}",
        r.link
    );
    assert!(
        r.metrics.as_ref().unwrap().asymptotic_error_n < 0.2,
        "{:?}",
        r.metrics
    );
}

/// In host and split mode the host falls silent 5 s in: the device's watchdog stops the
/// motor within its 50 ms, and the fingers come to rest. (Onboard mode needs no host: see
/// `an_onboard_run_finishes_after_the_host_disconnects_and_downloads_on_reconnect`.)
#[test]
fn the_watchdog_stops_the_motor_when_the_host_falls_silent() {
    for mode in [Mode::Host, Mode::Split] {
        watchdog_in(mode);
    }
}

/// The host configures and starts an onboard run, records its telemetry live for 3 s of
/// tracking, and disconnects (no stop); the device finishes the 10 s plan alone; the host
/// reconnects and downloads the record. The record has every step and says the run
/// completed; the steps the host saw live are in it as their telemetry carried them, so the
/// record's tracking error over them is the live telemetry's.
#[test]
fn an_onboard_run_finishes_after_the_host_disconnects_and_downloads_on_reconnect() {
    let (qemu, mut stream) = boot("lsm+pi");
    let s = designed("lsm+pi", WireMode::Onboard, &settings(10.0));
    let driver = DriverSettings {
        config: Config {
            mode: WireMode::Onboard,
            ..s.config
        },
        period_s: s.period_s,
        link_timeout_s: s.link_timeout_s,
        design: s.design,
        ..DriverSettings::default()
    };
    let mut live = std::collections::BTreeMap::new();
    let started = {
        let mut gripper = Stm32Gripper::connect(&mut stream, driver).unwrap();
        let started = gripper.start_onboard(onboard_plan(&s)).unwrap();
        loop {
            let t = gripper.next_telemetry().unwrap();
            if t.phase == Phase::Tracking {
                live.insert(t.control_step, t);
                if t.control_step >= 300 {
                    break;
                }
            }
        }
        gripper.detach();
        started
    };
    drop(stream);
    let wall = std::time::Instant::now();
    let again = std::net::TcpStream::connect(("127.0.0.1", qemu.port)).unwrap();
    again.set_nodelay(true).unwrap();
    let r = download_onboard(again, Some("lsm+pi"), &s).unwrap_or_else(|e| panic!("{e}"));
    let record = r.device_record.unwrap();
    println!(
        "reconnected; run {} {:?} after {:.1} s, {} steps downloaded, {} seen live",
        record.run,
        record.end,
        wall.elapsed().as_secs_f64(),
        r.trace.records.len(),
        live.len()
    );
    assert_eq!((record.run, record.end), (started.run, RunEnd::Completed));
    assert_eq!(r.trace.records.len(), 1000, "every step of the plan");
    assert_eq!(r.trace_gaps, 0);
    assert!(r.failures.is_empty(), "{:?}", r.failures);
    assert!(r.metrics.is_some());
    // The steps seen live: in the record as their telemetry carried them.
    let mut live_error = 0.0;
    let mut record_error = 0.0;
    for (step, t) in &live {
        let row = &r.trace.records[*step as usize];
        assert_eq!(row.force_n, t.force_n as f64, "step {step}");
        assert_eq!(row.target_force_n, t.target_force_n as f64, "step {step}");
        assert_eq!(row.position_mm, t.position_mm as f64, "step {step}");
        assert_eq!(
            row.stiffness_estimate_n_per_mm, t.stiffness_n_per_mm as f64,
            "step {step}"
        );
        live_error += (t.target_force_n - t.force_n).abs() as f64;
        record_error += (row.target_force_n - row.force_n).abs();
    }
    assert_eq!(live_error, record_error);
    println!(
        "mean |F_d - F| over the {} live steps: {:.4} N, live and recorded",
        live.len(),
        live_error / live.len() as f64
    );
}

/// Onboard mode's link-loss rule on the firmware: the host stops hearing the device 2 to 3 s
/// into a 10 s onboard run, and after the link timeout it detaches instead of stopping the
/// run (its commands still reach the device, so a `Stop` would have ended it); the run fails
/// saying so. The device completes the plan alone, and a reconnecting host downloads every
/// step of it.
#[test]
fn a_lost_link_detaches_from_an_onboard_run_and_the_device_completes_it() {
    let (qemu, stream) = boot("lsm+pi");
    stream.set_nodelay(true).unwrap();
    let s = designed("lsm+pi", WireMode::Onboard, &settings(10.0));
    let error = run_onboard(
        adaptigrip::hardware::link::GoesDeaf::new(stream.try_clone().unwrap(), 20_000),
        Some("lsm+pi"),
        &s,
    )
    .unwrap_err();
    let text = format!(
        "{error}: {}",
        std::error::Error::source(&error).map_or(String::new(), |e| e.to_string())
    );
    println!("{text}");
    assert!(
        text.contains("the host detached from it without a Stop"),
        "{text}"
    );
    drop(stream);
    let again = std::net::TcpStream::connect(("127.0.0.1", qemu.port)).unwrap();
    again.set_nodelay(true).unwrap();
    let r = download_onboard(again, Some("lsm+pi"), &s).unwrap_or_else(|e| panic!("{e}"));
    let record = r.device_record.unwrap();
    assert_eq!(record.end, RunEnd::Completed, "{:?}", r.failures);
    assert_eq!(r.trace.records.len(), 1000, "every step of the plan");
    assert!(r.failures.is_empty(), "{:?}", r.failures);
}

fn watchdog_in(mode: Mode) {
    // The run fails (the watchdog ended it), and its report says so and why.
    let r = run_failing(
        mode,
        RunSettings {
            fault_host_silence_at_s: Some(5.0),
            duration_s: 8.0,
            link_timeout_s: EMULATED_LINK_TIMEOUT_S,
            ..RunSettings::default()
        },
    );
    assert!(r.watchdog_tripped, "{mode:?}: {:?}", r.faults);
    assert!(
        r.failures.iter().any(|f| f.contains("watchdog stopped")),
        "{mode:?}: {:?}",
        r.failures
    );
    assert!(r.metrics.is_none(), "{mode:?}: metrics of a truncated run");
    assert_eq!(r.max_force_limit_n, 15.0);
    let latency = r.watchdog_latency_ms.unwrap_or_else(|| {
        panic!(
            "{mode:?}: no watchdog fault after the last command at {:?} s: {:?}",
            r.trace.summary, r.faults
        )
    });
    // On the device's clock (the fault carries the time of the last command the device
    // applied), so the host's scheduling does not enter: the 50 ms timeout, then the first
    // tick past it.
    let watchdog_ms = RunSettings::default().config.watchdog_ms as f64;
    assert!(
        latency > watchdog_ms && latency <= watchdog_ms + 1.0 + 1e-6,
        "{mode:?}: watchdog after {latency} ms"
    );
    // Then the device stops the finger and reports it at rest the tick it is (below 0.5 mm/s
    // on its filtered velocity). A closing finger is braked to rest within a few ms; an
    // opening one (the plan's fall) is not braked, since a reversed duty could overshoot
    // into closing: it coasts on the motor's own braking, v0 e^(-t/5 ms), which from the
    // 100 mm/s velocity limit takes 5 ln(100 / 0.5) = 26.5 ms, and 2 ms more for the filter.
    // (Once seen: 68 ms, a finger opening at about 10 mm/s when the host fell silent.)
    let stop = r.stop_latency_ms.expect("fingers came to rest");
    println!("{mode:?}: watchdog {latency:.1} ms, at rest {stop:.1} ms after the last command");
    let coast_ms = 5.0 * (100.0f64 / 0.5).ln() + 2.0;
    assert!(
        stop >= latency && stop <= latency + coast_ms,
        "{mode:?}: at rest {stop} ms after the last command"
    );
    let peak = r.max_force_after_silence_n.unwrap();
    assert!(
        peak <= r.max_force_limit_n,
        "{mode:?}: {peak} N after silence"
    );
    let peak_n = r
        .trace
        .records
        .iter()
        .map(|r| r.force_n)
        .fold(0.0, f64::max);
    assert!(peak_n <= r.max_force_limit_n);
}

/// In every mode the trapezoid asks for 6 N under a 3 N limit: the device backs off at the
/// limit, reports it, and the force never goes far past it.
#[test]
fn the_force_limit_holds_in_every_mode() {
    for mode in [Mode::Host, Mode::Split, Mode::Onboard] {
        let mut s = settings(6.0);
        s.config.max_force_n = 3.0;
        let r = run(mode, s);
        assert!(
            r.faults.iter().any(|f| f.kind.name() == "force_limit"),
            "{mode:?}: {:?}",
            r.faults
        );
        // The measured peak stays under the limit: the device brakes before it, from the
        // force plus what a stop from its velocity could still add.
        assert!(
            r.metrics.as_ref().unwrap().max_force_n <= 3.0,
            "{mode:?}: peak {} N",
            r.metrics.as_ref().unwrap().max_force_n
        );
    }
}

/// Onboard, each built-in combination runs on its own image and tracks within 1.5x of the
/// same combination in host mode on the same emulated board; the device's step cost is
/// reported. (lstm+pi's comparison is in the `run --mode onboard` test below.)
#[test]
fn onboard_lsm_and_kalman_track_like_host_mode() {
    for combo in ["lsm+pi", "kalman+pi"] {
        onboard_against_host(combo);
    }
}

fn onboard_against_host(combo: &str) -> (RunReport, RunReport) {
    let s = settings(16.0);
    let host = run_combo(combo, Mode::Host, &s);
    let onboard = run_combo(combo, Mode::Onboard, &s);
    let (h, o) = (
        host.metrics.as_ref().unwrap().asymptotic_error_n,
        onboard.metrics.as_ref().unwrap().asymptotic_error_n,
    );
    println!("{combo}: asymptotic error host {h:.4} N, onboard {o:.4} N");
    assert!(o <= 1.5 * h, "{combo}: onboard {o} N, host {h} N");
    // The built-in image ran the combination's design, and says so.
    assert_eq!(onboard.combo, combo);
    let design = onboard.device.design.expect("the device names its design");
    assert_eq!(
        Some(design),
        designed(combo, WireMode::Onboard, &s).design,
        "{combo}"
    );
    assert_eq!(onboard.device_record.unwrap().design, Some(design));
    let step = onboard.device_step.expect("step cost reported");
    assert!(step.steps >= 1500 && step.median_cycles > 0, "{step:?}");
    println!("{combo}: device step {step:?}");
    assert!(onboard.faults.is_empty(), "{:?}", onboard.faults);
    (host, onboard)
}

#[test]
fn run_emulated_json_reports_link_and_faults() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
        .args([
            "run",
            "--emulated",
            "--combo",
            "lsm+pi",
            "--mode",
            "split",
            "--duration",
            "4",
        ])
        .args(["--fault-host-silence-at", "2", "--json", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // The watchdog ended the run: it failed, and says so.
    assert!(!out.status.success(), "a run the watchdog ended exited 0");
    assert!(stderr.contains("watchdog stopped the motor"), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["succeeded"], false, "{v}");
    assert!(v.get("asymptotic_error_n").is_none(), "{v}");
    for key in ["frames_ok", "frames_dropped", "crc_errors", "timeouts"] {
        assert!(v["link"][key].is_u64(), "link lacks {key}: {v}");
    }
    assert_eq!(v["mode"], "split");
    assert_eq!(v["watchdog_tripped"], true, "{v}");
    assert!(v["stop_latency_ms"].as_f64().is_some(), "{v}");
    assert!(v["faults"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f["kind"] == "watchdog"));
    assert!(dir.path().join("trace.csv").exists());
}

/// `run --emulated --identify` drives the relay experiment on the firmware from the host
/// and records what `identify` needs: the emulated board has no sensor delay, no filter and
/// no backlash, and identify finds none of them, and the force stays under the limit.
#[test]
fn run_identify_records_a_trace_that_identify_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_adaptigrip");
    let out = std::process::Command::new(bin)
        .args(["run", "--emulated", "--combo", "kalman+pi:h2", "--identify"])
        .args(["--duration", "10", "--json", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let run: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(run["succeeded"], true, "{run}");
    assert!(run["max_force_n"].as_f64().unwrap() < 15.0, "{run}");
    let out = std::process::Command::new(bin)
        .args(["identify", "--json", "--log"])
        .arg(dir.path().join("trace.csv"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rig: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let value = |key: &str| rig[key]["value"].as_f64().unwrap();
    assert!(value("force_delay_s") < 0.002, "{rig}");
    assert!(value("backlash_mm") < 0.005, "{rig}");
    assert!(
        value("force_noise_n") > 0.0 && value("force_noise_n") < 0.05,
        "{rig}"
    );
}

/// `adaptigrip run --emulated --mode onboard --conditions rig --combo COMBO --duration 4
/// --json --out DIR`, which must succeed: its JSON report.
fn run_onboard_on_the_rig(combo: &str, dir: &std::path::Path) -> serde_json::Value {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
        .args([
            "run",
            "--emulated",
            "--mode",
            "onboard",
            "--conditions",
            "rig",
        ])
        .args(["--combo", combo, "--duration", "4", "--json", "--out"])
        .arg(dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{v}");
    v
}

/// A designed combination goes onto the built-in image by parameter: `run --emulated --mode
/// onboard --conditions rig --combo lstm@lag+pi:lag` sends the LSTM aligned to the rig's lag
/// and the PI designed for it; the device runs it to the plan's end, and its handshake's
/// answer, its record and the written report.json name that design, gains and lag included.
/// A value outside the device's range is refused by the device, naming it.
#[test]
fn a_designed_combination_is_configured_onboard_by_parameter_and_named_in_its_record() {
    let rig = Conditions::rig();
    let spec: CombinationSpec = "lstm@lag+pi:lag".parse().unwrap();
    let expected = adaptigrip::deploy::device_design(&spec, &rig, WireMode::Onboard).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let v = run_onboard_on_the_rig("lstm@lag+pi:lag", dir.path());
    let expected_json = serde_json::to_value(expected).unwrap();
    assert_eq!(v["combo"], "lstm@lag+pi:lag");
    assert_eq!(v["firmware"]["design"], expected_json);
    assert_eq!(v["device_record"]["design"], expected_json);
    assert_eq!(v["device_record"]["end"], "completed");
    assert_eq!(
        expected_json["aligned"]["force_delay_s"].as_f64().unwrap() as f32,
        rig.force_delay_s as f32
    );
    assert!(v["asymptotic_error_n"].is_f64(), "{v}");
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
            .unwrap();
    assert_eq!(written["device_record"]["design"], expected_json);
    // 1e-5 N/mm is a fixed:K the host accepts and the device does not.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
        .args([
            "run",
            "--emulated",
            "--mode",
            "onboard",
            "--combo",
            "fixed:1e-5+pi",
        ])
        .args(["--duration", "2", "--json"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {stderr}");
    assert!(
        stderr.contains(
            "the gripper refused the design: fixed:K stiffness (N/mm) = 0.00001 is outside the device's range [0.001, 1000]"
        ),
        "{stderr}"
    );
}

/// The MPC goes onto the built-in image by parameter too: `run --emulated --mode onboard
/// --conditions rig --combo kalman@lag+mpc:lag` sends the QP's settings and the Smith
/// predictor's lag and lead; the device solves the QP every period with its active-set
/// solver and runs to the plan's end, and its record and report.json name the design. A
/// horizon longer than the device's solver holds is refused by the device, naming it.
#[test]
fn the_mpc_is_configured_onboard_by_parameter_and_a_horizon_too_long_is_refused_by_name() {
    let rig = Conditions::rig();
    let spec: CombinationSpec = "kalman@lag+mpc:lag".parse().unwrap();
    let expected = adaptigrip::deploy::device_design(&spec, &rig, WireMode::Onboard).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let v = run_onboard_on_the_rig("kalman@lag+mpc:lag", dir.path());
    let expected_json = serde_json::to_value(expected).unwrap();
    assert_eq!(v["combo"], "kalman@lag+mpc:lag");
    assert_eq!(v["device_record"]["design"], expected_json);
    assert_eq!(v["device_record"]["end"], "completed");
    let mpc = &expected_json["controller"]["mpc"];
    assert_eq!(mpc["horizon_steps"], 20);
    assert!(
        mpc["compensation"]["lead_s"].as_f64().unwrap() > 0.0,
        "{mpc}"
    );
    assert!(v["asymptotic_error_n"].as_f64().unwrap() < 0.3, "{v}");
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
            .unwrap();
    assert_eq!(written["device_record"]["design"], expected_json);

    // A horizon of 30 periods: the host's clarabel MPC takes it, the device's solver holds 20.
    let mut design = expected;
    let ControllerDesign::Mpc { horizon_steps, .. } = &mut design.controller else {
        panic!("not an MPC: {design:?}")
    };
    *horizon_steps = 30;
    let (_qemu, stream) = boot("kalman@lag+mpc:lag");
    let refused = run_onboard(
        stream,
        Some("kalman@lag+mpc:lag"),
        &RunSettings {
            design: Some(design),
            ..settings(2.0)
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        refused.contains("mpc horizon_steps (periods) = 30 is outside the device's range [1, 20]"),
        "{refused}"
    );
}

/// The command: `run --emulated --mode onboard --combo lstm+pi --duration 20 --json`
/// boots the lstm+pi image; it tracks within 1.5x of lstm+pi in host mode (ONNX Runtime on
/// the host, the native network on the device, one model) and reports the tracking metrics,
/// the link counters and the device's step cost, which fits in 20 % of the 10 ms period.
#[test]
fn run_emulated_onboard_lstm_reports_metrics_link_and_step_cost() {
    let host = run_combo("lstm+pi", Mode::Host, &settings(20.0));
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
        .args([
            "run",
            "--emulated",
            "--mode",
            "onboard",
            "--combo",
            "lstm+pi",
        ])
        .args([
            "--duration",
            "20",
            "--watchdog-ms",
            "200",
            "--json",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{v}");
    assert_eq!(v["mode"], "onboard");
    assert_eq!(v["firmware"]["combo"], "lstm+pi");
    let (h, o) = (
        host.metrics.as_ref().unwrap().asymptotic_error_n,
        v["asymptotic_error_n"].as_f64().unwrap(),
    );
    println!("lstm+pi: asymptotic error host {h:.4} N, onboard {o:.4} N");
    assert!(o <= 1.5 * h, "onboard {o} N, host {h} N");
    for key in ["frames_ok", "frames_dropped", "crc_errors", "timeouts"] {
        assert!(v["link"][key].is_u64(), "link lacks {key}: {v}");
    }
    // The device's cost of a step in instructions (QEMU counts them), and the time that
    // implies on the 168 MHz Cortex-M4 at one cycle per instruction: within 20 % of 10 ms.
    let step = &v["device_step"];
    let max_instructions = step["max_instructions"].as_u64().unwrap();
    assert!(max_instructions > 10_000, "{step}");
    let implied_us = step["max_us_at_168_mhz"].as_f64().unwrap();
    assert!(
        (implied_us - max_instructions as f64 / 168.0).abs() < 1.0,
        "{step}"
    );
    assert!(
        implied_us < 0.2 * 10_000.0,
        "the LSTM step implies {implied_us} µs"
    );
    // Every control step of the 20 s is in the record (a header and 2000 rows), however
    // busy the host was: steps the live telemetry missed come from the device's record.
    let trace = std::fs::read_to_string(dir.path().join("trace.csv")).unwrap();
    assert_eq!(
        trace.lines().count(),
        2001,
        "{} lines",
        trace.lines().count()
    );
    assert_eq!(v["trace_gaps"], 0, "{v}");
}

/// A user's own firmware: the template crate `examples/firmware-custom` (its own estimator
/// and controller, written there, on the same board glue; built by `make firmware`) runs
/// onboard with `run --emulated --firmware ELF --mode onboard`, and tracks.
#[test]
fn the_template_firmware_runs_its_own_combination_onboard() {
    let elf = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/firmware-custom/target/thumbv7em-none-eabihf/release/firmware-custom");
    assert!(
        elf.is_file(),
        "{} missing: run `make firmware`",
        elf.display()
    );
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
        .args(["run", "--emulated", "--mode", "onboard", "--firmware"])
        .arg(&elf)
        .args(["--duration", "16", "--watchdog-ms", "200", "--json"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{v}");
    assert_eq!(v["firmware"]["combo"], "ema+ffp");
    assert_eq!(v["combo"], "ema+ffp");
    let e = v["asymptotic_error_n"].as_f64().unwrap();
    assert!(
        e < 0.15,
        "the template's combination: asymptotic error {e} N"
    );
    assert!(v["faults"].as_array().unwrap().is_empty(), "{v}");
}

/// The board owns its force limit: `--max-force` above it is refused at the handshake, with
/// the valid range, before anything moves, and the exit code says so.
#[test]
fn run_emulated_refuses_a_force_limit_above_the_boards() {
    for max_force in ["1e30", "20.5"] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
            .args(["run", "--emulated", "--combo", "lsm+pi", "--duration", "1"])
            .args(["--max-force", max_force])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "--max-force {max_force} accepted");
        assert!(
            stderr.contains("--max-force must be in (0, 20] N"),
            "--max-force {max_force}: {stderr}"
        );
    }
}

/// A run that fails part-way (5 % of the bytes corrupted: the link is lost) still writes
/// what it recorded, the trace so far and `report.json` with the link counters, the faults
/// and the error, and exits non-zero. The link timeout is a port's 200 ms, so that the
/// corruption, not the emulator's pace, decides when the link is lost.
#[test]
fn a_failed_run_leaves_its_record_and_a_failing_exit_code() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
        .args(["run", "--emulated", "--combo", "lsm+pi", "--duration", "10"])
        .args(["--fault-corrupt", "0.05", "--link-timeout-ms", "200"])
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a lost link exited 0: {stderr}");
    assert!(stderr.contains("link lost"), "{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
            .unwrap();
    assert!(
        report["error"].as_str().unwrap().contains("link lost"),
        "{report}"
    );
    assert!(
        report["link"]["crc_errors"].as_u64().unwrap() > 0,
        "{report}"
    );
    assert!(report["injected_corruptions"]["to_host"].as_u64().unwrap() > 0);
    let trace = std::fs::read_to_string(dir.path().join("trace.csv")).unwrap();
    assert!(trace.starts_with("time_s,force_n"), "{trace}");
}

/// The force limit is a bound on the real image too: closing at the highest velocity the
/// device allows (the host asks for 100 mm/s every period) into the emulated object, the
/// force read back never passes a 2, 10 or 20 N limit.
#[test]
fn the_force_limit_is_a_bound_at_the_highest_velocity() {
    use adaptigrip::core::Plant;
    use adaptigrip::hardware::host::{DriverSettings, Stm32Gripper};
    use adaptigrip::hardware::protocol::Config;
    for max_force_n in [2.0f32, 10.0, 20.0] {
        let (_qemu, stream) = boot("lsm+pi");
        let settings = DriverSettings {
            config: Config {
                max_force_n,
                watchdog_ms: 200,
                ..Config::default()
            },
            link_timeout_s: EMULATED_LINK_TIMEOUT_S,
            ..DriverSettings::default()
        };
        let mut gripper = Stm32Gripper::connect(stream, settings).unwrap();
        let (mut peak_n, mut fastest_mm_s, mut limited) = (0.0f64, 0.0f64, false);
        // 0.6 s at 100 mm/s: 2 mm to contact, then up to 20 N on 0.47 N/mm in 0.45 s.
        for _ in 0..60 {
            gripper.read().unwrap();
            let t = gripper.latest().unwrap();
            peak_n = peak_n.max(t.force_n as f64);
            fastest_mm_s = fastest_mm_s.max(t.velocity_mm_s as f64);
            limited |= t.status & adaptigrip::hardware::protocol::status::FORCE_LIMIT != 0;
            gripper.actuate(100.0).unwrap();
        }
        gripper.stop().unwrap();
        println!("{max_force_n} N: peak {peak_n:.3} N, fastest {fastest_mm_s:.1} mm/s");
        assert!(limited, "{max_force_n} N: the limit was never reached");
        assert!(
            peak_n <= max_force_n as f64,
            "{max_force_n} N: read {peak_n} N"
        );
        assert!(fastest_mm_s > 50.0, "{max_force_n} N: {fastest_mm_s} mm/s");
    }
}

/// A user's own estimator, in host mode on the emulated gripper through the one library call
/// (`qemu::run_host_emulated`: it finds an image, boots it, raises the link timeout and
/// shuts QEMU down): a secant slope smoothed by an exponential moving average, which is no
/// built-in part, tracks the trapezoid with the built-in PI.
#[test]
fn a_users_own_estimator_runs_in_host_mode_through_one_library_call() {
    /// dF/dx between samples at least 0.05 mm apart, smoothed with weight 0.05.
    struct SecantEma {
        last: Option<(f64, f64)>,
        estimate_n_per_mm: f64,
    }
    impl StiffnessEstimator for SecantEma {
        fn update(&mut self, s: &Sample) -> f64 {
            match self.last {
                Some((f, x)) if (s.position_mm - x).abs() >= 0.05 => {
                    let slope = ((s.force_n - f) / (s.position_mm - x)).clamp(0.05, 20.0);
                    self.estimate_n_per_mm += 0.05 * (slope - self.estimate_n_per_mm);
                    self.last = Some((s.force_n, s.position_mm));
                }
                None => self.last = Some((s.force_n, s.position_mm)),
                _ => {}
            }
            self.estimate_n_per_mm
        }
        fn reset(&mut self) {
            self.last = None;
            self.estimate_n_per_mm = 0.5;
        }
    }
    let estimator = SecantEma {
        last: None,
        estimate_n_per_mm: 0.5,
    };
    let controller = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
    let mut settings = RunSettings {
        duration_s: 8.0,
        ..RunSettings::default()
    };
    settings.config.watchdog_ms = 200;
    let report = adaptigrip::hardware::qemu::run_host_emulated(
        None,
        "secant-ema+pi",
        estimator,
        controller,
        &settings,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let metrics = report
        .metrics
        .as_ref()
        .expect("a run that worked has metrics");
    println!(
        "secant-ema+pi in host mode: asymptotic error {:.4} N, link {:?}",
        metrics.asymptotic_error_n, report.link
    );
    assert_eq!(report.mode.name(), "host");
    assert!(report.failures.is_empty(), "{:?}", report.failures);
    assert!(metrics.asymptotic_error_n < 0.15, "{metrics:?}");
    assert!(
        report.link.frames_ok as f64 >= 8.0 * 100.0,
        "{:?}",
        report.link
    );
}

/// Host and split mode in the loop: the host's loop over a protocol link that steps the
/// plant, a period of ticks per sample it reads, each command confirmed (a `Ping` after it,
/// answered in order) before the next tick. Host mode runs a combination the device does not
/// carry (the MPC); split mode the host's LSM with the device's PI. Two runs with one seed
/// give the same trace bit for bit, ending at the same tick.
#[test]
fn host_and_split_mode_in_the_loop_repeat_themselves() {
    use adaptigrip::deploy::hil::{find_hil_firmware, run_hil_in_mode};
    use adaptigrip::plants::{library, ReferenceSpec};
    use adaptigrip::sim::Combination;
    let image = find_hil_firmware("lsm+pi").unwrap_or_else(|e| panic!("{e}"));
    let conditions = Conditions {
        duration_s: 2.0,
        ..Conditions::default()
    };
    let reference = ReferenceSpec::default();
    let objects = library::builtin_scenario().objects;
    let tofu = objects.iter().find(|o| o.name == "tofu").unwrap();
    for (combo, mode) in [("lsm+mpc", WireMode::Host), ("lsm+pi", WireMode::Split)] {
        let combination: Combination = combo.parse().unwrap();
        let run = || {
            run_hil_in_mode(&image, tofu, &conditions, &reference, &combination, mode)
                .unwrap_or_else(|e| panic!("{combo} in {mode} mode: {e}"))
        };
        let (first, again) = (run(), run());
        println!(
            "{combo} ({mode}): {} ticks in {:.1} s, asymptotic error {:.4} N",
            first.ticks, first.wall_s, first.metrics.asymptotic_error_n
        );
        assert_eq!(first.mode, mode);
        assert!(first.record.is_none(), "the host's loop keeps the trace");
        assert_eq!(first.records.len(), 200, "{combo}: every step of 2 s");
        let bits = |r: &adaptigrip::deploy::hil::HilRun| -> Vec<[u64; 3]> {
            r.records
                .iter()
                .map(|s| {
                    [
                        s.force_n.to_bits(),
                        s.position_mm.to_bits(),
                        s.velocity_command_mm_s.to_bits(),
                    ]
                })
                .collect()
        };
        assert_eq!(
            bits(&first),
            bits(&again),
            "{combo}: the same seed, another trace"
        );
        assert_eq!(first.ticks, again.ticks, "{combo}: ended at another tick");
        assert!(
            first.metrics.asymptotic_error_n < 0.15,
            "{combo}: {} N",
            first.metrics.asymptotic_error_n
        );
    }
}

/// Hardware in the loop: the `hil` build of the built-in image runs lsm+pi onboard on library objects
/// whose plant is computed here (`adaptigrip-plants`, the benchmark's conditions), one
/// sample in and one motor duty out per 1 kHz tick. Each run tracks its whole plan and the
/// device records every step; two runs with the same seed give the same record, bit for bit
/// (the firmware runs in lockstep with the plant, whatever QEMU's or the host's speed).
#[test]
fn the_firmware_in_the_loop_tracks_library_objects_and_repeats_itself() {
    use adaptigrip::deploy::hil::{find_hil_firmware, run_hil};
    use adaptigrip::plants::{library, ReferenceSpec};
    let image = find_hil_firmware("lsm+pi").unwrap_or_else(|e| panic!("{e}"));
    let design = designed("lsm+pi", WireMode::Onboard, &RunSettings::default()).design;
    let conditions = Conditions {
        duration_s: 4.0,
        ..Conditions::default()
    };
    let reference = ReferenceSpec::default();
    let objects = library::builtin_scenario().objects;
    for name in ["tofu", "cake"] {
        let object = objects.iter().find(|o| o.name == name).unwrap();
        let first = run_hil(&image, object, &conditions, &reference, design)
            .unwrap_or_else(|e| panic!("{e}"));
        let again = run_hil(&image, object, &conditions, &reference, design)
            .unwrap_or_else(|e| panic!("{e}"));
        println!(
            "{name}: {} ticks in {:.1} s, asymptotic error {:.4} N (again {:.4} N)",
            first.ticks,
            first.wall_s,
            first.metrics.asymptotic_error_n,
            again.metrics.asymptotic_error_n
        );
        assert_eq!(first.record.map(|r| r.end), Some(RunEnd::Completed));
        assert_eq!(first.records.len(), 400, "{name}: every step of the plan");
        let bits = |r: &adaptigrip::deploy::hil::HilRun| -> Vec<[u64; 4]> {
            r.records
                .iter()
                .map(|s| {
                    [
                        s.force_n.to_bits(),
                        s.position_mm.to_bits(),
                        s.stiffness_estimate_n_per_mm.to_bits(),
                        s.velocity_command_mm_s.to_bits(),
                    ]
                })
                .collect()
        };
        assert_eq!(
            bits(&first),
            bits(&again),
            "{name}: the same seed, another record"
        );
        assert_eq!(
            first.ticks, again.ticks,
            "{name}: the run ended at another tick"
        );
        assert!(
            first.metrics.asymptotic_error_n < 0.15,
            "{name}: {} N",
            first.metrics.asymptotic_error_n
        );
    }
}
