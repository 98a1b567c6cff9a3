//! The host driver against the firmware core over an in-memory link, in simulated time: both
//! modes track the paper's trapezoid; corrupt bytes are dropped and counted; the watchdog,
//! the force limit and link-loss detection stop the motor.

use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_core::metrics::{evaluate, MetricsSettings};
use adaptigrip_core::{ClosedLoop, LoopSettings, Plant, PlantError, Trapezoid};
use adaptigrip_estimators::{Lsm, LsmSettings};
use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
use adaptigrip_hw_stm32::firmware::{Firmware, FirmwareSettings};
use adaptigrip_hw_stm32::frame::{encode, FrameDecoder, MAX_FRAME};
use adaptigrip_hw_stm32::host::{DriverSettings, GripperError, Stm32Gripper};
use adaptigrip_hw_stm32::link::{ByteLink, CorruptingLink, EmulatedLink};
use adaptigrip_hw_stm32::protocol::{status, Config, DeviceMessage, HostMessage, Mode};
use adaptigrip_hw_stm32::session::run_split;
use std::time::Duration;

fn link(object: EmulatedObject) -> EmulatedLink {
    EmulatedLink::new(Firmware::new(
        EmulatedBoard::new(object, 7),
        FirmwareSettings::default(),
    ))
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
        .find(|f| f.kind == "watchdog")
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
    assert!(gripper.faults().iter().any(|f| f.kind == "force_limit"));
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
    // The firmware refuses a host speaking version 2 ...
    let mut l = link(EmulatedObject::default());
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(&HostMessage::Hello { version: 2 }, &mut buf).unwrap();
    l.send(&buf[..n]).unwrap();
    let n = encode(&HostMessage::Configure(Config::default()), &mut buf).unwrap();
    l.send(&buf[..n]).unwrap();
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
    assert!(
        replies.contains(&DeviceMessage::Hello {
            version: 1,
            accepted: false
        }),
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

/// A link whose device side stops transmitting after `die_after` host frames.
struct DyingLink {
    inner: EmulatedLink,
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
    let settings = adaptigrip_hw_stm32::runner::RunSettings::default();
    let error =
        adaptigrip_hw_stm32::runner::run_host(dying, "lsm+pi", lsm, pi, &settings).unwrap_err();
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
