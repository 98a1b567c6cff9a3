//! A run on the gripper as files: `report.json` (the summary `run --json` prints),
//! `trace.csv` (every telemetry row, the rows after a telemetry gap marked) and `run.mcap`
//! (the trace and the run's events), what `adaptigrip run --out DIR` writes and the Python
//! package's `run_emulated(out=DIR)` too. A run that failed part-way is written like a
//! finished one, with why it failed, so that a failed run never reads like one that worked.

use crate::hardware::qemu::NS_PER_INSTRUCTION;
use crate::hardware::runner::RunReport;
use crate::recording::{write_run_mcap, EventKind, Phase, RunEvent, RunMetadata};
use crate::report::{write_trace_csv_with_gaps, RUN_MCAP};
use serde_json::json;
use std::path::Path;

/// Under QEMU every instruction takes [`NS_PER_INSTRUCTION`] of device time: the counter's
/// `cycles` at `hz` say how many instructions a step executed.
pub fn instructions(cycles: u32, hz: u32) -> u64 {
    (cycles as f64 / (hz as f64 * NS_PER_INSTRUCTION * 1e-9)).round() as u64
}

/// The run's report as `run --json` prints it and `report.json` holds it: the metrics, the
/// link, the faults, the firmware (with the design it ran) and the device's step cost (in
/// instructions under QEMU, `emulated`); `failure` is why a run that left a record failed.
pub fn summary(
    report: &RunReport,
    failure: Option<&str>,
    device: &str,
    emulated: bool,
) -> serde_json::Value {
    let m = report.metrics.as_ref();
    let summary = json!({
        "device": device,
        "combo": report.combo,
        "mode": report.mode,
        "duration_s": report.planned_s,
        "succeeded": failure.is_none(),
        "failures": report.failures,
        "tracked_s": report.tracked_s,
        "asymptotic_error_n": m.map(|m| m.asymptotic_error_n),
        "probing_time_s": m.map(|m| m.probing_time_s),
        "settled": m.map(|m| m.settled),
        "max_force_n": m.map(|m| m.max_force_n),
        "rmse_n": m.map(|m| m.rmse_n),
        "trace_gaps": report.trace_gaps,
        "longest_gap_s": report.longest_gap_s,
        "telemetry_loss": report.telemetry_loss,
        "steps_recovered": report.steps_recovered,
        "device_record": report.device_record,
        "link": report.link,
        "injected_corruptions": report.injected,
        "faults": report.faults,
        "max_force_limit_n": report.max_force_limit_n,
        "watchdog_tripped": report.watchdog_tripped,
        "watchdog_latency_ms": report.watchdog_latency_ms,
        "stop_latency_ms": report.stop_latency_ms,
        "max_force_after_silence_n": report.max_force_after_silence_n,
        "firmware": report.device,
        "device_step": report.device_step.map(|c| {
            let mut v = json!(c);
            if emulated {
                // QEMU's counter measures emulated time; the instructions it counted,
                // at one cycle each on the 168 MHz Cortex-M4, are the device figure.
                let (median, max) = (
                    instructions(c.median_cycles, c.cycle_hz),
                    instructions(c.max_cycles, c.cycle_hz),
                );
                v["median_instructions"] = json!(median);
                v["max_instructions"] = json!(max);
                v["median_us_at_168_mhz"] = json!(median as f64 / 168.0);
                v["max_us_at_168_mhz"] = json!(max as f64 / 168.0);
                // The emulated-time figures are not a device's: left out, not beside it.
                if let Some(o) = v.as_object_mut() {
                    o.remove("median_us");
                    o.remove("max_us");
                }
                v["basis"] = json!("QEMU icount: instructions, at one cycle each on a 168 MHz Cortex-M4 (a lower bound)");
            } else {
                v["basis"] = json!("the board's cycle counter");
            }
            v
        }),
        "wall_s": report.wall_s,
        "error": failure,
    });
    // Keys of what did not happen (no silence injected, no device step in host mode, no
    // error, no metrics of a run that did not finish) are left out rather than printed as
    // null.
    crate::analysis::without_nulls(summary)
}

/// The events of a run on the gripper for its `run.mcap`: its start and contact, every fault
/// the device reported (on the device's clock, placed by the contact's time), every
/// telemetry gap before a row, the link's counters, each reason it failed and its end.
pub fn events(
    report: &RunReport,
    failure: Option<&str>,
) -> Result<Vec<RunEvent>, serde_json::Error> {
    let trace = &report.trace;
    let (approach_s, contact_s) = (trace.summary.approach_s, trace.summary.contact_time_s);
    let mut events = vec![RunEvent::run_start(trace), RunEvent::contact(trace)];
    for f in &report.faults {
        events.push(
            RunEvent::since_contact(
                EventKind::Fault,
                f.time_s - contact_s,
                approach_s,
                format!("{} at F = {:.3} N", f.kind, f.force_n),
            )
            .with("fault", serde_json::to_value(f.kind)?)
            .with("force_n", f.force_n)
            .with("device_time_s", f.time_s),
        );
    }
    for (record, &gap) in trace.records.iter().zip(&report.row_gaps) {
        if gap > 0 {
            events.push(
                RunEvent::new(
                    EventKind::TelemetryGap,
                    Phase::Tracking,
                    record.time_s,
                    format!("{gap} telemetry records lost before this row"),
                )
                .with("records_lost", gap),
            );
        }
    }
    let message = match failure {
        None => "succeeded".to_string(),
        Some(error) => format!("failed: {error}"),
    };
    let mut end = RunEvent::run_end(trace, message)
        .with("succeeded", failure.is_none())
        .with("failures", report.failures.clone())
        .with("watchdog_tripped", report.watchdog_tripped);
    if let Some(record) = &report.device_record {
        end = end.with("device_record", serde_json::to_value(record)?);
    }
    if let Some(metrics) = &report.metrics {
        end = end.with("metrics", serde_json::to_value(metrics)?);
    }
    let l = &report.link;
    events.push(
        RunEvent::new(
            EventKind::Link,
            Phase::Tracking,
            end.time_s,
            format!(
                "link: {} frames ok, {} dropped ({} CRC), {} telemetry gaps ({:.1} % lost)",
                l.frames_ok,
                l.frames_dropped,
                l.crc_errors,
                l.telemetry_gaps,
                100.0 * report.telemetry_loss
            ),
        )
        .with("link", serde_json::to_value(l)?)
        .with("telemetry_loss", report.telemetry_loss)
        .with("trace_gaps", report.trace_gaps)
        .with("longest_gap_s", report.longest_gap_s)
        .with("steps_recovered", report.steps_recovered)
        .with(
            "injected_corruptions",
            serde_json::to_value(report.injected)?,
        ),
    );
    for reason in &report.failures {
        events.push(RunEvent::new(
            EventKind::Failure,
            Phase::Tracking,
            end.time_s,
            reason.as_str(),
        ));
    }
    events.push(end);
    Ok(events)
}

/// Writes `dir/report.json` (`summary`), `dir/trace.csv` and `dir/run.mcap` of `report`
/// (`metadata` names the run; `failure` is why it failed, if it did); `dir` must exist. The
/// error names the file that could not be written.
pub fn write(
    dir: &Path,
    report: &RunReport,
    summary: &serde_json::Value,
    metadata: &RunMetadata,
    failure: Option<&str>,
) -> std::io::Result<()> {
    let named = |path: &Path, e: &dyn std::fmt::Display| {
        std::io::Error::other(format!("cannot write {}: {e}", path.display()))
    };
    let csv = dir.join("trace.csv");
    write_trace_csv_with_gaps(&csv, &report.trace, Some(&report.row_gaps))
        .map_err(|e| named(&csv, &e))?;
    let path = dir.join("report.json");
    let text = serde_json::to_string_pretty(summary).map_err(|e| named(&path, &e))?;
    std::fs::write(&path, text + "\n").map_err(|e| named(&path, &e))?;
    let mcap = dir.join(RUN_MCAP);
    let events = events(report, failure).map_err(|e| named(&mcap, &e))?;
    write_run_mcap(&mcap, &report.trace, metadata, &events).map_err(|e| named(&mcap, &e))?;
    Ok(())
}
