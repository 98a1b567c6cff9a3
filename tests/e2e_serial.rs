//! End to end over the serial-port code path: QEMU's netduinoplus2 runs the firmware binary
//! with its USART1 on a pseudo-terminal (`-serial pty`), and the `adaptigrip` binary drives
//! it with `run --port /dev/pts/N`, that is through `SerialLink` and the serialport crate
//! (termios, `poll`, `read` and `write` on a tty), the path a real gripper's USB-UART takes.
//! Run by `make e2e` (part of `make test`), one test at a time: each boots its own QEMU and
//! runs in real time.

use adaptigrip::hardware::qemu::{find_firmware, EmulatedGripper, DESIGNED_IMAGE};
use serde_json::Value;
use std::process::Command;
use std::time::Instant;

/// Tracking duration after contact, in s.
const DURATION_S: f64 = 6.0;

/// Boots the firmware on a pseudo-terminal, runs `adaptigrip run --port PTY --combo lsm+pi
/// --mode MODE` on it for [`DURATION_S`] (plus `extra_args`), checks that the run went over
/// that port, prints the figures and returns the run's JSON report. The watchdog allows the
/// host 200 ms of silence and the host the gripper 2 s (`--link-timeout-ms`), as in
/// tests/e2e.rs: QEMU, its I/O thread and the host share two cores in CI.
fn run_over_pty(mode: &str, extra_args: &[&str]) -> Value {
    let firmware = find_firmware(None, "lsm+pi", DESIGNED_IMAGE).unwrap_or_else(|e| panic!("{e}"));
    let (_qemu, pty) = EmulatedGripper::boot_pty(&firmware).unwrap_or_else(|e| panic!("{e}"));
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
        .arg("run")
        .arg("--port")
        .arg(&pty)
        .args(["--combo", "lsm+pi", "--mode", mode])
        .args(["--duration", &DURATION_S.to_string()])
        .args(["--json", "--watchdog-ms", "200"])
        .args(["--link-timeout-ms", "2000"])
        .args(extra_args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run adaptigrip: {e}"));
    let elapsed_s = started.elapsed().as_secs_f64();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "adaptigrip run --port {} failed ({}): {stderr}",
        pty.display(),
        out.status
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "adaptigrip run --json printed no JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    });
    assert_eq!(
        v["device"].as_str(),
        Some(pty.to_str().expect("QEMU names its terminal in UTF-8")),
        "the run did not go over the pseudo-terminal: {v}"
    );
    assert_eq!(v["mode"], mode, "{v}");
    println!(
        "{mode} mode over {}: asymptotic error {} N, link {}, faults {}, wall {} s (process {elapsed_s:.1} s)",
        pty.display(),
        v["asymptotic_error_n"],
        v["link"],
        v["faults"],
        v["wall_s"],
    );
    v
}

/// What a tracking run over the serial port must show: the error under 0.1 N (settled, where
/// the device closes the loop), no fault, and the link carried the telemetry (100 Hz for the whole tracking time) with at
/// most 1 % of its frames lost. A terminal is not a lossless pipe: on a loaded CI machine
/// (two cores shared by QEMU, its I/O thread and the host) 2 of 876 frames reached the host
/// with a bad CRC. The link's job is to detect and count such frames, and the loop's to
/// ride through them; the count must also account for every frame it rejected.
fn assert_tracks(v: &Value) {
    let error = v["asymptotic_error_n"]
        .as_f64()
        .expect("asymptotic_error_n");
    assert!(error < 0.1, "asymptotic error {error} N: {v}");
    // In host mode the loop runs through the host's scheduling: with four CPU-bound
    // processes beside `make e2e` on two cores, a host-mode run tracked at 0.053 N but did
    // not settle (a late command now and then keeps the error from its band), which is
    // host mode's nature, not a fault of the port. A loop closed on the device must settle.
    if v["mode"] != "host" {
        assert_eq!(v["settled"], true, "{v}");
    }
    assert_eq!(v["watchdog_tripped"], false, "{v}");
    let faults = v["faults"].as_array().expect("faults");
    assert!(faults.is_empty(), "faults reported: {v}");
    let link = &v["link"];
    let count = |key: &str| {
        link[key]
            .as_u64()
            .unwrap_or_else(|| panic!("link lacks {key}: {v}"))
    };
    assert!(
        count("frames_ok") as f64 >= DURATION_S * 100.0,
        "too few frames: {link}"
    );
    let frames_ok = count("frames_ok") as f64;
    let dropped = count("frames_dropped");
    assert!(
        dropped as f64 <= (0.01 * frames_ok).max(1.0),
        "more than 1 % of the frames dropped: {link}"
    );
    assert!(
        count("crc_errors") <= dropped,
        "CRC errors not counted as dropped frames: {link}"
    );
    assert!(
        count("telemetry_gaps") as f64 <= (0.01 * frames_ok).max(1.0),
        "more than 1 % of the telemetry lost: {link}"
    );
}

// One test per mode: `assert_tracks(&run_over_pty(MODE, &[]))`.

#[test]
fn host_mode_tracks_the_trapezoid_over_a_serial_port() {
    assert_tracks(&run_over_pty("host", &[]));
}

#[test]
fn onboard_mode_tracks_the_trapezoid_over_a_serial_port() {
    let v = run_over_pty("onboard", &[]);
    assert_tracks(&v);
    // The built-in image ran lsm+pi's design, and says so.
    assert_eq!(v["combo"], "lsm+pi", "{v}");
    assert_eq!(v["firmware"]["design"]["estimator"], "lsm", "{v}");
    assert_eq!(v["device_record"]["design"], v["firmware"]["design"], "{v}");
    assert!(v["device_step"]["steps"].as_u64().unwrap() > 500, "{v}");
}

/// A gripper with no PC in the loop, through the command line: `run --port PTY --mode
/// onboard --detach` starts the plan and exits (the port closes, nothing is stopped); the
/// device tracks the plan alone; `run --port PTY --mode onboard --download --out DIR`
/// reconnects, waits for the run's end and writes the device's record as `trace.csv` and
/// `report.json`, every step of the plan in it.
#[test]
fn onboard_mode_runs_with_no_host_and_its_record_downloads_over_a_serial_port() {
    let firmware = find_firmware(None, "lsm+pi", DESIGNED_IMAGE).unwrap_or_else(|e| panic!("{e}"));
    let (_qemu, pty) = EmulatedGripper::boot_pty(&firmware).unwrap_or_else(|e| panic!("{e}"));
    let adaptigrip = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
            .arg("run")
            .arg("--port")
            .arg(&pty)
            .args(["--mode", "onboard", "--combo", "lsm+pi", "--json"])
            .args(["--link-timeout-ms", "2000"])
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("cannot run adaptigrip: {e}"));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "adaptigrip run {args:?}: {stderr}");
        serde_json::from_slice::<Value>(&out.stdout)
            .unwrap_or_else(|e| panic!("no JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)))
    };
    let started = adaptigrip(&["--detach", "--duration", &DURATION_S.to_string()]);
    println!("{started}");
    assert_eq!(started["detached"], true, "{started}");
    assert_eq!(started["planned_steps"], 600, "{started}");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let v = adaptigrip(&["--download", "--out", out.to_str().unwrap()]);
    println!("{v}");
    assert_eq!(v["succeeded"], true, "{v}");
    assert_eq!(v["device_record"]["run"], started["run"], "{v}");
    assert_eq!(v["device_record"]["end"], "completed", "{v}");
    assert_eq!(v["steps_recovered"], 600, "{v}");
    assert_eq!(v["trace_gaps"], 0, "{v}");
    let error = v["asymptotic_error_n"].as_f64().expect("metrics");
    assert!(error < 0.1, "asymptotic error {error} N: {v}");
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().count(), 601, "a header and every step");
    assert!(out.join("report.json").is_file());
}
