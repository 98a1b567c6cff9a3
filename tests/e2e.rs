//! End to end on the real firmware binary: `make firmware` builds it, QEMU's netduinoplus2
//! (an STM32F405) runs it, and the host driver talks to it over the emulated USART1 through a
//! local TCP socket. Run by `make e2e` (part of `make test`), one test at a time: each boots
//! its own QEMU and runs in real time.

use adaptigrip::combo::Combo;
use adaptigrip::hardware::{
    default_firmware_path, run_on_gripper, EmulatedGripper, RunReport, RunSettings,
};
use adaptigrip_hw_stm32::protocol::Mode;

fn run(combo: &str, settings: RunSettings) -> RunReport {
    let firmware = default_firmware_path();
    let (_qemu, stream) = EmulatedGripper::boot(&firmware)
        .unwrap_or_else(|e| panic!("{e:#} (build it with `make firmware`)"));
    let combo: Combo = combo.parse().unwrap();
    run_on_gripper(stream, &combo, &settings).unwrap_or_else(|e| panic!("{e:#}"))
}

/// Tracking runs allow the host 200 ms of silence instead of the default 50 ms: QEMU, its
/// I/O thread and the host share two cores in CI, and a stall of the host's turn longer than
/// 50 ms is a scheduling hiccup, not what these tests check. The watchdog test keeps 50 ms.
fn settings(mode: Mode, duration_s: f64) -> RunSettings {
    let mut s = RunSettings {
        mode,
        duration_s,
        ..RunSettings::default()
    };
    s.config.watchdog_ms = 200;
    s
}

#[test]
fn host_mode_tracks_the_trapezoid_on_the_firmware() {
    let r = run("lsm+pi", settings(Mode::Host, 16.0));
    assert!(r.metrics.asymptotic_error_n < 0.1, "{:?}", r.metrics);
    assert_eq!(r.link.frames_dropped, 0, "{:?}", r.link);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
    assert!(r.link.frames_ok as f64 >= 16.0 * 100.0, "{:?}", r.link);
}

#[test]
fn split_mode_tracks_the_trapezoid_with_the_firmware_pi() {
    let r = run("lsm+pi", settings(Mode::Split, 16.0));
    assert!(r.metrics.asymptotic_error_n < 0.1, "{:?}", r.metrics);
    assert!(r.faults.is_empty(), "{:?}", r.faults);
}

#[test]
fn corrupt_bytes_are_counted_and_dropped_and_the_run_completes() {
    let r = run(
        "lsm+pi",
        RunSettings {
            fault_corrupt: 0.001,
            ..settings(Mode::Host, 12.0)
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
        "lsm+pi",
        RunSettings {
            fault_host_silence_at_s: Some(5.0),
            mode: Mode::Host,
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
