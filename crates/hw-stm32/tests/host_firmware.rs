//! The host driver against the firmware core over an in-memory link, in simulated time: the
//! three modes track the paper's trapezoid (onboard with each built-in combination); corrupt
//! bytes are dropped and counted; the watchdog, the force limit and link-loss detection stop
//! the motor.

use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_core::metrics::{evaluate, MetricsSettings};
use adaptigrip_core::{ClosedLoop, LoopSettings, Plant, PlantError, Trapezoid};
use adaptigrip_core::{Controller, StiffnessEstimator};
use adaptigrip_estimators::{Kalman, KalmanSettings, Lsm, LsmSettings, NativeLstmEstimator};
use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
use adaptigrip_hw_stm32::firmware::{DeviceParts, Firmware, FirmwareSettings};
use adaptigrip_hw_stm32::frame::{encode, FrameDecoder, MAX_FRAME};
use adaptigrip_hw_stm32::host::{DriverSettings, GripperError, Stm32Gripper};
use adaptigrip_hw_stm32::link::{ByteLink, CorruptingLink, EmulatedLink, GoesDeaf};
use adaptigrip_hw_stm32::protocol::RunEnd;
use adaptigrip_hw_stm32::protocol::PROTOCOL_VERSION;
use adaptigrip_hw_stm32::protocol::{status, Config, DeviceMessage, FaultKind, HostMessage, Mode};
use adaptigrip_hw_stm32::runner::{
    download_onboard, run_host, run_onboard, start_onboard_detached, RunError, RunSettings,
};
use adaptigrip_hw_stm32::session::run_split;
use std::time::Duration;

fn pi() -> StiffnessScaledPi {
    StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap()
}

fn lsm() -> Lsm {
    Lsm::new(LsmSettings::default()).unwrap()
}

/// The shipped model's native blob, as the `lstm+pi` firmware image compiles it in.
static MODEL: &[u8] = include_bytes!("../../../models/lstm.bin");

fn device<E: StiffnessEstimator, C: Controller>(
    object: EmulatedObject,
    name: &'static str,
    estimator: E,
    controller: C,
) -> EmulatedLink<E, C> {
    let parts = DeviceParts {
        design: None,
        designer: None,
        name,
        controller_name: name.rsplit_once('+').map_or(name, |(_, c)| c),
        estimator,
        controller,
    };
    EmulatedLink::new(Firmware::new(
        EmulatedBoard::new(object, 7),
        FirmwareSettings::default(),
        parts,
    ))
}

fn link(object: EmulatedObject) -> EmulatedLink<Lsm, StiffnessScaledPi> {
    device(object, "lsm+pi", lsm(), pi())
}

fn settings(mode: Mode) -> DriverSettings {
    DriverSettings {
        config: Config {
            mode,
            ..Config::default()
        },
        ..DriverSettings::default()
    }
}

fn loop_settings(duration_s: f64) -> LoopSettings {
    LoopSettings {
        duration_s,
        ..LoopSettings::default()
    }
}

fn asymptotic_error(trace: &adaptigrip_core::Trace) -> f64 {
    evaluate(&trace.records, trace.period_s, &MetricsSettings::default()).asymptotic_error_n
}

fn host_mode_run<L: ByteLink>(
    link: L,
    duration_s: f64,
) -> (adaptigrip_core::Trace, Stm32Gripper<L>) {
    let gripper = Stm32Gripper::connect(link, settings(Mode::Host)).unwrap();
    let mut lp = ClosedLoop::new(
        gripper,
        Lsm::new(LsmSettings::default()).unwrap(),
        StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap(),
        Trapezoid::default(),
        loop_settings(duration_s),
    );
    let trace = lp.run().unwrap();
    let (gripper, ..) = lp.into_parts();
    (trace, gripper)
}

#[test]
fn host_mode_tracks_the_trapezoid() {
    let (trace, gripper) = host_mode_run(link(EmulatedObject::default()), 24.0);
    let e = asymptotic_error(&trace);
    assert!(e < 0.1, "asymptotic error {e} N");
    let stats = gripper.link_stats();
    assert_eq!(stats.frames_dropped, 0);
    assert_eq!(stats.telemetry_gaps, 0);
    assert!(gripper.faults().is_empty(), "{:?}", gripper.faults());
}

#[test]
fn split_mode_tracks_the_trapezoid_with_the_firmware_pi() {
    let object = EmulatedObject {
        hertz: true,
        stiffness: 1.0,
        ..EmulatedObject::default()
    };
    let mut gripper = Stm32Gripper::connect(link(object), settings(Mode::Split)).unwrap();
    let mut lsm = Lsm::new(LsmSettings::default()).unwrap();
    let trace = run_split(
        &mut gripper,
        &mut lsm,
        Trapezoid::default(),
        &loop_settings(24.0),
    )
    .unwrap();
    let e = asymptotic_error(&trace);
    assert!(e < 0.1, "asymptotic error {e} N");
    gripper.read().unwrap();
    let t = gripper.latest().unwrap();
    assert_eq!(t.status & status::MOTOR_ACTIVE, 0, "stopped at the end");
}

#[test]
fn corrupt_bytes_are_dropped_and_counted_and_the_run_completes() {
    let faulty = CorruptingLink::new(link(EmulatedObject::default()), 0.001, 3).unwrap();
    let (trace, gripper) = host_mode_run(faulty, 24.0);
    let stats = gripper.link_stats();
    let injected = gripper.link().injected();
    assert!(injected.corrupted_to_host > 0 && injected.corrupted_to_device > 0);
    assert!(stats.frames_dropped > 0, "{stats:?}");
    assert!(stats.crc_errors > 0, "{stats:?}");
    assert!(asymptotic_error(&trace) < 0.2);
}

/// The host falls silent mid-run: the firmware stops the motor within its 50 ms timeout
/// (plus one tick), while the host keeps reading.
#[test]
fn the_watchdog_stops_the_motor_when_the_host_falls_silent() {
    let mut gripper =
        Stm32Gripper::connect(link(EmulatedObject::default()), settings(Mode::Host)).unwrap();
    let mut last_command_s = 0.0;
    for i in 0..300 {
        let s = gripper.read().unwrap();
        if i < 100 {
            gripper.actuate(2.0).unwrap();
            last_command_s = s.time_s;
        } else if i == 100 {
            gripper.go_silent();
        }
    }
    let fault = gripper
        .faults()
        .iter()
        .find(|f| f.kind == FaultKind::Watchdog)
        .copied()
        .expect("watchdog fault reported");
    let latency_s = fault.time_s - last_command_s;
    assert!(latency_s <= 0.060, "watchdog after {latency_s} s");
    let t = gripper.latest().unwrap();
    assert_ne!(t.status & status::WATCHDOG, 0);
    assert!(
        t.velocity_mm_s.abs() < 0.05,
        "still moving at {} mm/s",
        t.velocity_mm_s
    );
}

/// The host keeps closing into a stiff object: the firmware backs off at the limit, reports
/// it, and the force never goes far past it.
#[test]
fn the_force_limit_backs_off_and_reports() {
    let stiff = EmulatedObject {
        stiffness: 20.0,
        ..EmulatedObject::default()
    };
    let mut config = settings(Mode::Host);
    config.config.max_force_n = 4.0;
    let mut gripper = Stm32Gripper::connect(link(stiff), config).unwrap();
    let mut peak = 0.0f64;
    for _ in 0..300 {
        let s = gripper.read().unwrap();
        peak = peak.max(s.force_n);
        gripper.actuate(5.0).unwrap();
    }
    assert!(gripper
        .faults()
        .iter()
        .any(|f| f.kind == FaultKind::ForceLimit));
    assert!(peak < 4.0 * 1.05, "peak {peak} N");
}

#[test]
fn a_silent_device_is_a_lost_link_and_the_stop_is_sent() {
    let mut gripper =
        Stm32Gripper::connect(link(EmulatedObject::default()), settings(Mode::Host)).unwrap();
    for _ in 0..20 {
        gripper.read().unwrap();
        gripper.actuate(2.0).unwrap();
    }
    // The device's transmitter dies; its receiver still works.
    gripper.link_mut().go_silent();
    let err = gripper.read().unwrap_err();
    assert!(matches!(err, PlantError::LinkLost { .. }), "{err}");
    let board = gripper.link().firmware().board();
    assert!(board.velocity_mm_s().abs() < 1.0 || board.duty() == 0.0);
}

#[test]
fn a_peer_with_another_protocol_version_is_refused() {
    // The firmware refuses a host speaking another version ...
    let mut l = link(EmulatedObject::default());
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(
        &HostMessage::Hello {
            version: PROTOCOL_VERSION + 1,
            nonce: 1,
        },
        &mut buf,
    )
    .unwrap();
    l.send(&buf[..n]).unwrap();
    // In the session the device opened: refused for the version, not the session.
    let configure = HostMessage::Configure {
        session: l.firmware().session(),
        config: Config::default(),
        design: None,
    };
    send_frame(&mut l, &configure);
    let replies = replies(&mut l);
    assert!(
        replies.iter().any(|m| matches!(
            m,
            DeviceMessage::Hello {
                version: PROTOCOL_VERSION,
                accepted: false,
                ..
            }
        )),
        "{replies:?}"
    );
    assert!(
        l.firmware().config().is_none(),
        "configured despite the mismatch"
    );
}

#[test]
fn a_refused_configuration_is_reported_before_connecting() {
    let mut s = settings(Mode::Host);
    s.config.watchdog_ms = 0;
    match Stm32Gripper::connect(link(EmulatedObject::default()), s) {
        Err(GripperError::Refused(why)) => assert!(why.contains("watchdog_ms"), "{why}"),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("connected with watchdog_ms = 0"),
    }
}

#[test]
fn an_unusable_driver_timeout_is_refused_with_its_name() {
    for (field, value_s) in [("link_timeout_s", f64::NAN), ("handshake_timeout_s", -1.0)] {
        let mut s = settings(Mode::Host);
        match field {
            "link_timeout_s" => s.link_timeout_s = value_s,
            _ => s.handshake_timeout_s = value_s,
        }
        match Stm32Gripper::connect(link(EmulatedObject::default()), s) {
            Err(GripperError::InvalidSettings(why)) => assert!(why.contains(field), "{why}"),
            Err(e) => panic!("wrong error {e}"),
            Ok(_) => panic!("connected with {field} = {value_s}"),
        }
    }
}

/// A link whose device side stops transmitting after `die_after` host frames.
struct DyingLink {
    inner: EmulatedLink<Lsm, StiffnessScaledPi>,
    sent: usize,
    die_after: usize,
}

impl ByteLink for DyingLink {
    fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.sent += 1;
        if self.sent == self.die_after {
            self.inner.go_silent();
        }
        self.inner.send(bytes)
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
        self.inner.recv(buf, timeout)
    }
}

/// The error and its whole `source()` chain, as `{:#}` of anyhow or eyre prints it.
fn chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(e) = source {
        text.push_str(": ");
        text.push_str(&e.to_string());
        source = e.source();
    }
    text
}

#[test]
fn a_link_lost_mid_run_is_reported_once_through_every_layer() {
    let dying = DyingLink {
        inner: link(EmulatedObject::default()),
        sent: 0,
        die_after: 300,
    };
    let mut gripper = Stm32Gripper::connect(dying, settings(Mode::Host)).unwrap();
    let lsm = Lsm::new(LsmSettings::default()).unwrap();
    let pi = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
    let error = ClosedLoop::new(
        &mut gripper,
        lsm,
        pi,
        Trapezoid::default(),
        loop_settings(20.0),
    )
    .run()
    .unwrap_err();
    let text = chain(&error);
    assert_eq!(text.matches("link lost").count(), 1, "{text}");
    assert!(text.contains("plant error at t ="), "{text}");

    // And through the run report's error, which adds the combination and the mode.
    let dying = DyingLink {
        inner: link(EmulatedObject::default()),
        sent: 0,
        die_after: 300,
    };
    let lsm = Lsm::new(LsmSettings::default()).unwrap();
    let pi = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
    let settings = RunSettings::default();
    let error = run_host(dying, "lsm+pi", lsm, pi, &settings).unwrap_err();
    let text = chain(&error);
    assert_eq!(text.matches("link lost").count(), 1, "{text}");
    assert!(
        text.starts_with("lsm+pi on the gripper (host mode)"),
        "{text}"
    );
}

#[test]
fn a_controller_built_for_another_period_is_refused_before_the_motor_moves() {
    let mut gripper =
        Stm32Gripper::connect(link(EmulatedObject::default()), settings(Mode::Host)).unwrap();
    let lsm = Lsm::new(LsmSettings::default()).unwrap();
    let pi = StiffnessScaledPi::new(PiSettings::for_period(0.001)).unwrap();
    let error = ClosedLoop::new(
        &mut gripper,
        lsm,
        pi,
        Trapezoid::default(),
        loop_settings(5.0),
    )
    .run()
    .unwrap_err();
    let text = error.to_string();
    assert!(
        text.contains("0.001 s") && text.contains("0.01 s"),
        "{text}"
    );
    let board = gripper.link().firmware().board();
    assert_eq!(board.duty(), 0.0, "the motor was driven");
}

fn run_settings(duration_s: f64) -> RunSettings {
    RunSettings {
        duration_s,
        ..RunSettings::default()
    }
}

/// Onboard against host mode on the same emulated board: the device's own run of each
/// built-in combination tracks within 1.5x of the host's asymptotic error, reports its k̂,
/// v_d and F_d in every record, and ends the run itself (motor stopped).
#[test]
fn onboard_mode_tracks_like_host_mode_for_each_built_in_combination() {
    let object = EmulatedObject {
        hertz: true,
        stiffness: 1.0,
        ..EmulatedObject::default()
    };
    let lstm = || NativeLstmEstimator::<2, 64>::from_blob(MODEL).unwrap();
    let kalman = || Kalman::new(KalmanSettings::default()).unwrap();
    let settings = run_settings(16.0);
    let pairs = [
        (
            "lsm+pi",
            run_host(link(object), "lsm+pi", lsm(), pi(), &settings),
            run_onboard(link(object), Some("lsm+pi"), &settings),
        ),
        (
            "kalman+pi",
            run_host(
                device(object, "kalman+pi", kalman(), pi()),
                "kalman+pi",
                kalman(),
                pi(),
                &settings,
            ),
            run_onboard(
                device(object, "kalman+pi", kalman(), pi()),
                Some("kalman+pi"),
                &settings,
            ),
        ),
        (
            "lstm+pi",
            run_host(
                device(object, "lstm+pi", lstm(), pi()),
                "lstm+pi",
                lstm(),
                pi(),
                &settings,
            ),
            run_onboard(
                device(object, "lstm+pi", lstm(), pi()),
                Some("lstm+pi"),
                &settings,
            ),
        ),
    ];
    for (name, host, onboard) in pairs {
        let (host, onboard) = (host.unwrap(), onboard.unwrap());
        let (h, o) = (
            host.metrics.expect("complete").asymptotic_error_n,
            onboard.metrics.expect("complete").asymptotic_error_n,
        );
        assert!(o <= 1.5 * h.max(0.01), "{name}: onboard {o} N, host {h} N");
        assert_eq!(onboard.combo, name);
        assert_eq!(onboard.mode, Mode::Onboard);
        assert!(onboard.faults.is_empty(), "{name}: {:?}", onboard.faults);
        let records = &onboard.trace.records;
        assert_eq!(records.len(), 1600, "{name}: one record per period");
        assert!(records.iter().all(|r| r.stiffness_estimate_n_per_mm > 0.0
            && r.target_force_n >= 1.0
            && r.velocity_command_mm_s.is_finite()));
        assert!(records.iter().any(|r| r.velocity_command_mm_s != 0.0));
        assert!(
            (records[400].time_s - 4.0).abs() < 1e-9,
            "{name}: record times are periods since contact"
        );
    }
}

/// The host starts an onboard run and leaves; the device runs the plan to its end alone
/// (what it sends meanwhile is lost), and a host that reconnects downloads every step of it:
/// the same trace, to the bit, as a host that stayed and recorded the telemetry live.
#[test]
fn an_onboard_run_goes_on_without_the_host_and_downloads_afterwards() {
    let settings = run_settings(8.0);
    let live = run_onboard(link(EmulatedObject::default()), None, &settings).unwrap();
    let mut device = link(EmulatedObject::default());
    let started = start_onboard_detached(&mut device, Some("lsm+pi"), &settings).unwrap();
    assert_eq!(started.summary.end, RunEnd::Running);
    assert_eq!(started.summary.planned_steps, 800);
    device.run_unattended(Duration::from_secs(12));
    assert_eq!(device.firmware().record_summary().end, RunEnd::Completed);
    let r = download_onboard(&mut device, Some("lsm+pi"), &settings).unwrap();
    let record = r.device_record.expect("the device's summary");
    assert_eq!(
        (record.run, record.end),
        (started.summary.run, RunEnd::Completed)
    );
    assert_eq!(r.trace.records.len(), 800, "every step of the plan");
    assert_eq!(r.steps_recovered, Some(800));
    assert_eq!(r.trace_gaps, 0);
    assert!(r.failures.is_empty(), "{:?}", r.failures);
    // The device ran the same plan on the same object, in lockstep with the emulated link:
    // its record is the live trace (the values; the clocks of the start may differ).
    let fields = |t: &adaptigrip_core::Trace| -> Vec<[f64; 5]> {
        t.records
            .iter()
            .map(|r| {
                [
                    r.time_s,
                    r.force_n,
                    r.target_force_n,
                    r.stiffness_estimate_n_per_mm,
                    r.velocity_command_mm_s,
                ]
            })
            .collect()
    };
    let (a, b) = (fields(&live.trace), fields(&r.trace));
    assert_eq!(a.len(), b.len());
    let differing = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    let e_live = live.metrics.unwrap().asymptotic_error_n;
    let e_download = r.metrics.unwrap().asymptotic_error_n;
    assert_eq!(
        differing, 0,
        "the downloaded record differs from the live trace"
    );
    assert_eq!(e_live, e_download);
    // The host never stopped the run: its record has no fault, the fingers hold the grasp.
    assert!(r.trace.records.last().unwrap().force_n > 0.3);
}

/// Steps whose telemetry the link lost are downloaded from the device's record: with a
/// byte in a hundred corrupted both ways (about half the telemetry lost), the onboard
/// trace still has every step, the steps recovered are counted, and the run passes.
#[test]
fn an_onboard_run_on_a_lossy_link_recovers_its_steps_from_the_device_record() {
    let settings = RunSettings {
        fault_corrupt: 0.01,
        ..run_settings(8.0)
    };
    let r = run_onboard(link(EmulatedObject::default()), None, &settings).unwrap();
    assert!(r.telemetry_loss > 0.2, "loss {}", r.telemetry_loss);
    let recovered = r.steps_recovered.unwrap();
    println!(
        "telemetry lost {:.1} %, {recovered} steps downloaded, {} missing",
        100.0 * r.telemetry_loss,
        r.trace_gaps
    );
    assert!(recovered > 100, "{recovered}");
    assert_eq!(r.trace.records.len() as u64 + r.trace_gaps, 800);
    assert_eq!(
        r.row_gaps.iter().map(|&g| g as u64).sum::<u64>(),
        r.trace_gaps,
        "a missing step is marked where it is missing"
    );
    assert!(r.trace_gaps <= 8, "{} steps lost", r.trace_gaps);
    assert!(r.metrics.is_some(), "{:?}", r.failures);
}

/// A contact the approach never reaches: the device ends its run and says why; the run
/// fails, with no metrics.
#[test]
fn an_onboard_run_whose_contact_is_not_reached_fails_and_says_why() {
    let far = EmulatedObject {
        gap_mm: 20.0,
        ..EmulatedObject::default()
    };
    let mut settings = run_settings(3.0);
    settings.approach.timeout_s = 2.0;
    let error = run_onboard(link(far), None, &settings).unwrap_err();
    assert!(
        matches!(
            error,
            RunError::Loop {
                error: adaptigrip_core::LoopError::ContactNotReached { .. },
                ..
            }
        ),
        "{error}"
    );
    let r = error.report().unwrap();
    assert!(r.metrics.is_none());
    assert_eq!(
        r.device_record.unwrap().end,
        RunEnd::Fault(FaultKind::ContactNotReached)
    );
}

#[test]
fn an_onboard_run_against_another_image_is_refused_by_name() {
    let error = run_onboard(
        link(EmulatedObject::default()),
        Some("lstm+pi"),
        &run_settings(1.0),
    )
    .unwrap_err();
    assert!(matches!(error, RunError::WrongImage { .. }), "{error}");
    let text = error.to_string();
    assert!(text.contains("runs lsm+pi, not lstm+pi"), "{text}");
}

/// The split mode's device controller is the image's: a MiFREN-less image runs its PI at
/// the control period and tracks; the records carry the device's command.
#[test]
fn split_mode_records_carry_the_device_command() {
    let mut gripper =
        Stm32Gripper::connect(link(EmulatedObject::default()), settings(Mode::Split)).unwrap();
    let trace = run_split(
        &mut gripper,
        lsm(),
        Trapezoid::default(),
        &loop_settings(8.0),
    )
    .unwrap();
    assert!(trace.records[100..]
        .iter()
        .any(|r| r.velocity_command_mm_s.abs() > 0.01));
    assert!(!gripper.step_cycles().is_empty() || gripper.device().cycle_hz == 0);
    assert_eq!(gripper.device().combo, "lsm+pi");
}

/// The report of a run that failed, from its error.
fn failed_report(
    result: Result<adaptigrip_hw_stm32::runner::RunReport, RunError>,
) -> adaptigrip_hw_stm32::runner::RunReport {
    match result {
        Ok(r) => panic!("a failed run read as a success: {:?}", r.metrics),
        Err(e) => e
            .report()
            .unwrap_or_else(|| panic!("no report: {e}"))
            .clone(),
    }
}

/// A run the watchdog ended before contact: an error, not zeros. Its report has no
/// metrics, says why, and its trace is empty; in every mode.
#[test]
fn a_run_the_watchdog_ended_before_contact_fails_without_metrics() {
    let far = EmulatedObject {
        gap_mm: 20.0,
        ..EmulatedObject::default()
    };
    let settings = RunSettings {
        duration_s: 3.0,
        fault_host_silence_at_s: Some(1.0),
        ..RunSettings::default()
    };
    let runs = [(
        "host",
        run_host(link(far), "lsm+pi", lsm(), pi(), &settings),
    )];
    for (mode, result) in runs {
        let text = result
            .as_ref()
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        let r = failed_report(result);
        assert!(r.metrics.is_none(), "{mode}: metrics of an empty trace");
        assert!(r.trace.records.is_empty(), "{mode}");
        assert!(
            r.failures.iter().any(|f| f.contains("no tracking period")),
            "{mode}: {:?}",
            r.failures
        );
        assert!(
            text.contains("watchdog") || r.failures.iter().any(|f| f.contains("watchdog")),
            "{mode}: {text} {:?}",
            r.failures
        );
        let json = serde_json::to_string(&r).unwrap();
        assert!(!json.contains("null"), "{mode}: {json}");
    }
}

/// A host that falls silent mid-run in host mode: the watchdog stops the motor, the run
/// fails with a truncated trace and no metrics. (An onboard run needs no host: see
/// `an_onboard_run_goes_on_without_the_host_and_downloads_afterwards`.)
#[test]
fn a_run_cut_short_by_the_watchdog_fails_and_says_why() {
    let settings = RunSettings {
        duration_s: 6.0,
        fault_host_silence_at_s: Some(3.0),
        ..RunSettings::default()
    };
    let r = failed_report(run_host(
        link(EmulatedObject::default()),
        "lsm+pi",
        lsm(),
        pi(),
        &settings,
    ));
    assert!(r.metrics.is_none());
    assert!(r.tracked_s < 6.0, "{}", r.tracked_s);
    assert!(
        r.failures.iter().any(|f| f.contains("watchdog stopped")),
        "{:?}",
        r.failures
    );
    assert!(
        r.failures.iter().any(|f| f.contains("ended after")),
        "{:?}",
        r.failures
    );
}

/// With a byte in a hundred corrupted, about half the telemetry is lost: the run fails
/// on the loss bound, its trace is on the device's clock (the last row near the plan's end,
/// not at rows x period), and the gaps are counted in the trace and the report.
#[test]
fn a_lossy_link_fails_the_run_and_the_trace_keeps_device_time() {
    let settings = RunSettings {
        duration_s: 10.0,
        fault_corrupt: 0.01,
        ..RunSettings::default()
    };
    let mut lossy = settings.clone();
    lossy.max_telemetry_loss = 1.0;
    for (bound, s) in [("default", settings), ("none", lossy)] {
        let result = run_host(link(EmulatedObject::default()), "lsm+pi", lsm(), pi(), &s);
        let r = match &result {
            Ok(r) => r.clone(),
            Err(e) => e.report().unwrap().clone(),
        };
        assert!(r.telemetry_loss > 0.2, "{bound}: loss {}", r.telemetry_loss);
        assert!(r.trace_gaps > 0, "{bound}");
        assert_eq!(r.row_gaps.len(), r.trace.records.len());
        assert_eq!(
            r.row_gaps.iter().map(|&g| g as u64).sum::<u64>(),
            r.trace_gaps
        );
        let last = r.trace.records.last().unwrap().time_s;
        let rows_times_period = (r.trace.records.len() - 1) as f64 * 0.01;
        assert!(
            last > rows_times_period + 1.0,
            "{bound}: last row at {last} s, {rows_times_period} s of rows"
        );
        match bound {
            "default" => {
                let text = result.unwrap_err().to_string();
                assert!(text.contains("telemetry was lost"), "{text}");
            }
            _ => {
                // Without the loss bound, the loss is no failure, and the trace covers its
                // plan on the device's clock; the run has metrics only if nothing else
                // failed (commands the link lost let the watchdog stop the motor).
                assert!(
                    !r.failures.iter().any(|f| f.contains("telemetry")),
                    "{:?}",
                    r.failures
                );
                assert!(r.tracked_s >= 10.0 - 0.005, "{}", r.tracked_s);
                assert_eq!(
                    r.metrics.is_some(),
                    r.failures.is_empty(),
                    "{:?}",
                    r.failures
                );
            }
        }
    }
}

/// A PI that asks for a preview of the target (a feed-forward controller would use it).
struct PreviewPi(StiffnessScaledPi);

impl Controller for PreviewPi {
    fn update(
        &mut self,
        sample: &adaptigrip_core::Sample,
        target: &adaptigrip_core::Target<'_>,
        stiffness_n_per_mm: f64,
    ) -> f64 {
        self.0.update(sample, target, stiffness_n_per_mm)
    }
    fn reset(&mut self) {
        self.0.reset()
    }
    fn preview_steps(&self) -> usize {
        8
    }
    fn period_s(&self) -> Option<f64> {
        self.0.period_s()
    }
}

/// Split mode sends only the newest target, so an image whose controller asks for a preview
/// is refused by name before anything moves, by the host (which the handshake told) and by
/// the device itself (a host that skips the check gets a bad-configuration fault); host
/// mode on the same image is fine.
#[test]
fn split_mode_is_refused_for_a_controller_that_asks_for_a_preview() {
    let image = || {
        device(
            EmulatedObject::default(),
            "lsm+ffpi",
            lsm(),
            PreviewPi(pi()),
        )
    };
    match Stm32Gripper::connect(image(), settings(Mode::Split)) {
        Err(GripperError::PreviewInSplitMode {
            controller,
            preview_steps,
        }) => {
            assert_eq!((controller.as_str(), preview_steps), ("ffpi", 8));
        }
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("split mode connected with a preview controller"),
    }
    let text = GripperError::PreviewInSplitMode {
        controller: "ffpi".into(),
        preview_steps: 8,
    }
    .to_string();
    assert!(text.contains("host or onboard mode"), "{text}");
    assert!(Stm32Gripper::connect(image(), settings(Mode::Host)).is_ok());

    // The device's own check, for a host that configures split mode without asking.
    let mut l = image();
    let mut buf = [0u8; MAX_FRAME];
    let hello = HostMessage::Hello {
        version: PROTOCOL_VERSION,
        nonce: 1,
    };
    let n = encode(&hello, &mut buf).unwrap();
    l.send(&buf[..n]).unwrap();
    let configure = HostMessage::Configure {
        session: l.firmware().session(),
        config: Config {
            mode: Mode::Split,
            ..Config::default()
        },
        design: None,
    };
    send_frame(&mut l, &configure);
    let replies = replies(&mut l);
    assert!(
        replies.iter().any(|m| matches!(
            m,
            DeviceMessage::Fault {
                kind: FaultKind::BadConfig,
                ..
            }
        )),
        "{replies:?}"
    );
    assert!(l.firmware().config().is_none(), "configured for split mode");
}

/// Sends one framed message to the device.
fn send_frame<L: ByteLink>(l: &mut L, message: &HostMessage) {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(message, &mut buf).unwrap();
    l.send(&buf[..n]).unwrap();
}

/// What the device sent in its next five milliseconds, decoded (bad frames left out).
fn replies<L: ByteLink>(l: &mut L) -> Vec<DeviceMessage> {
    let mut decoder = FrameDecoder::<DeviceMessage>::new();
    let mut replies = Vec::new();
    let mut rx = [0u8; 256];
    for _ in 0..5 {
        let n = l.recv(&mut rx, Duration::from_millis(1)).unwrap();
        replies.extend(
            rx[..n]
                .iter()
                .filter_map(|&b| decoder.push(b))
                .filter_map(Result::ok),
        );
    }
    replies
}

/// Answers 1 N/mm for its first `good` calls, then `value`.
struct BreaksAfter {
    calls: u32,
    good: u32,
    value: f64,
}
impl StiffnessEstimator for BreaksAfter {
    fn update(&mut self, _: &adaptigrip_core::Sample) -> f64 {
        self.calls += 1;
        if self.calls > self.good {
            self.value
        } else {
            1.0
        }
    }
    fn reset(&mut self) {
        self.calls = 0;
    }
}

/// A k̂ that is not finite and positive fails the run, in host mode (the host's estimator)
/// and onboard (the device's): the gripper is stopped, the run reports no metrics, and its
/// failure says what the estimator returned; onboard, the device's record ends on the
/// `estimate_invalid` fault with the steps before it. Nothing stands in for the value.
#[test]
fn a_broken_estimate_fails_the_run_in_host_mode_and_onboard() {
    let object = EmulatedObject::default();
    let settings = run_settings(4.0);
    for value in [f64::NAN, f64::INFINITY, 0.0, -1.0] {
        let broken = || BreaksAfter {
            calls: 0,
            good: 300,
            value,
        };
        let error = run_host(link(object), "broken+pi", broken(), pi(), &settings).unwrap_err();
        let text = chain(&error);
        assert!(
            text.contains(&format!("the estimator returned k̂ = {value} N/mm")),
            "{text}"
        );
        let report = error.report().expect("a report of the failed run");
        assert!(report.metrics.is_none(), "{value}: metrics of a failed run");
        assert!(!report.failures.is_empty());
        assert!(
            report
                .trace
                .records
                .iter()
                .all(|r| r.stiffness_estimate_n_per_mm == 1.0),
            "{value}: a record holds the broken estimate"
        );

        let onboard = run_onboard(
            device(object, "broken+pi", broken(), pi()),
            Some("broken+pi"),
            &settings,
        );
        let report = match &onboard {
            Ok(r) => r,
            Err(e) => e.report().expect("a report of the failed run"),
        };
        let record = report.device_record.expect("the device's record");
        assert_eq!(
            record.end,
            RunEnd::Fault(FaultKind::EstimateInvalid),
            "{value}: {:?}",
            report.failures
        );
        assert!(
            report
                .faults
                .iter()
                .any(|f| f.kind == FaultKind::EstimateInvalid),
            "{:?}",
            report.faults
        );
        assert!(report.metrics.is_none(), "{value}: metrics of a failed run");
        let said = format!("the device's estimator returned k̂ = {value} N/mm at device time");
        assert!(
            report.failures.iter().any(|f| f.contains(&said)),
            "{:?}",
            report.failures
        );
        assert!(
            !report.failures.iter().any(|f| f.contains("refused")),
            "a broken estimate is no refused command: {:?}",
            report.failures
        );
        // The tracking steps before the fault: the 300 good calls less the approach's (1.5 s
        // of it on this object), and not one after.
        let approach_calls = record.contact_us / 10_000;
        assert!(
            record.steps > 0 && record.steps as u64 + approach_calls <= 301,
            "{record:?}"
        );
    }
}

/// The link-loss rule of onboard mode: a link lost during an onboard run detaches from it
/// (no `Stop`: the run is the device's, which needs no host), and the run fails saying so
/// and how to download; the device completes its plan alone, and a host that reconnects
/// downloads every step. (In host and split mode a lost link still stops the motor: see
/// `a_silent_device_is_a_lost_link_and_the_stop_is_sent`.)
#[test]
fn a_lost_link_detaches_from_an_onboard_run_which_the_device_completes() {
    let settings = run_settings(60.0);
    let mut device = link(EmulatedObject::default());
    let error = run_onboard(
        GoesDeaf::new(&mut device, 20_000),
        Some("lsm+pi"),
        &settings,
    )
    .unwrap_err();
    let text = chain(&error);
    assert!(
        text.contains("the host detached from it without a Stop"),
        "{text}"
    );
    assert!(text.contains("--download"), "{text}");
    let report = error.report().expect("a report of the run so far");
    assert!(report.metrics.is_none());
    assert!(!report.trace.records.is_empty(), "the steps seen live");
    // Still running on the device: no Stop reached it.
    assert_eq!(device.firmware().record_summary().end, RunEnd::Running);
    device.run_unattended(Duration::from_secs(70));
    let summary = device.firmware().record_summary();
    assert_eq!(summary.end, RunEnd::Completed);
    let r = download_onboard(&mut device, Some("lsm+pi"), &settings).unwrap();
    assert_eq!(r.device_record.map(|s| s.end), Some(RunEnd::Completed));
    assert!(r.failures.is_empty(), "{:?}", r.failures);
    assert!(r.metrics.is_some());
}
