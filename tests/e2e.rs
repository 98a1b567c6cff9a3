//! End to end on the real firmware binary: `make firmware` builds it, QEMU's netduinoplus2
//! (an STM32F405) runs it, and the host driver talks to it over the emulated USART1 through a
//! local TCP socket. Run by `make e2e` (part of `make test`), one test at a time: each boots
//! its own QEMU and runs in real time.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{Sample, StiffnessEstimator};
use adaptigrip::estimators::{Lsm, LsmSettings};
use adaptigrip::hardware::qemu::{find_firmware, EmulatedGripper};
use adaptigrip::hardware::runner::{run_host, run_split, RunReport, RunSettings};

#[derive(Clone, Copy)]
enum Mode {
    Host,
    Split,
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
    let firmware = find_firmware(None).unwrap_or_else(|e| panic!("{e}"));
    let (_qemu, stream) = EmulatedGripper::boot(&firmware).unwrap_or_else(|e| panic!("{e}"));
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
    }
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        updates.get() >= report.trace.records.len(),
        "the user's estimator ran {} times for {} records",
        updates.get(),
        report.trace.records.len()
    );
    assert_eq!(report.combo, "counting-lsm+pi");
    report
}

/// Tracking runs allow the host 200 ms of silence instead of the default 50 ms: QEMU, its
/// I/O thread and the host share two cores in CI, and a stall of the host's turn longer than
/// 50 ms is a scheduling hiccup, not what these tests check. The watchdog test keeps 50 ms.
fn settings(duration_s: f64) -> RunSettings {
    let mut s = RunSettings {
        duration_s,
        ..RunSettings::default()
    };
    s.config.watchdog_ms = 200;
    s
}

#[test]
fn host_mode_tracks_the_trapezoid_on_the_firmware() {
    let r = run(Mode::Host, settings(16.0));
    assert!(r.metrics.asymptotic_error_n < 0.1, "{:?}", r.metrics);
    assert_eq!(r.link.frames_dropped, 0, "{:?}", r.link);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    assert!(r.link.frames_ok as f64 >= 16.0 * 100.0, "{:?}", r.link);
}

#[test]
fn split_mode_tracks_the_trapezoid_with_the_firmware_pi() {
    let r = run(Mode::Split, settings(16.0));
    assert!(r.metrics.asymptotic_error_n < 0.1, "{:?}", r.metrics);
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
    assert!(r.metrics.asymptotic_error_n < 0.2, "{:?}", r.metrics);
}

#[test]
fn the_watchdog_stops_the_motor_when_the_host_falls_silent() {
    let r = run(
        Mode::Host,
        RunSettings {
            fault_host_silence_at_s: Some(5.0),
            duration_s: 8.0,
            ..RunSettings::default()
        },
    );
    assert!(r.watchdog_tripped);
    assert_eq!(r.max_force_limit_n, 15.0);
    let latency = r.watchdog_latency_ms.expect("watchdog fault reported");
    assert!(latency <= 60.0, "watchdog after {latency} ms");
    let stop = r.stop_latency_ms.expect("fingers came to rest");
    assert!(stop <= 80.0, "at rest {stop} ms after the last command");
    let peak = r.max_force_after_silence_n.unwrap();
    assert!(peak <= r.max_force_limit_n, "{peak} N after silence");
    assert!(r.metrics.max_force_n <= r.max_force_limit_n);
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
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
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
