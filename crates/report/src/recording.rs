//! The MCAP recording (`run.mcap`) of a simulated run, as `simulate --out` writes it beside
//! `trace.csv`: the trace, the run's metadata and its start, contact and end.

use crate::ReportError;
use adaptigrip_plants::{Conditions, ReferenceSpec};
use adaptigrip_recording::{write_run_mcap, RecordingSummary, RunEvent, RunMetadata};
use adaptigrip_sim::combination_spec::{default_model_path, CombinationSpec, EstimatorKind};
use adaptigrip_sim::SimulationResult;
use std::path::Path;

/// The file name of a run's recording, beside its `trace.csv`.
pub const RUN_MCAP: &str = "run.mcap";

/// The SHA-256 of the LSTM model that the built-in combination `combo` loads: the
/// `model_sha256` of the model's metadata (`FILE.json` beside it), which the estimator
/// checks against the model at load. `None` for a combination without an LSTM, one that is
/// not a built-in name, or one whose metadata cannot be read.
///
/// ```
/// assert_eq!(adaptigrip_report::model_sha256("lsm+pi"), None);
/// assert_eq!(adaptigrip_report::model_sha256("my own+thing"), None);
/// ```
pub fn model_sha256(combo: &str) -> Option<String> {
    let spec: CombinationSpec = combo.parse().ok()?;
    let EstimatorKind::Lstm(path) = spec.estimator else {
        return None;
    };
    let model = path.unwrap_or_else(default_model_path);
    let text = std::fs::read_to_string(model.with_extension("json")).ok()?;
    let metadata: serde_json::Value = serde_json::from_str(&text).ok()?;
    metadata["model_sha256"].as_str().map(str::to_string)
}

/// The metadata and events of a simulated run's recording: `source` is who ran it
/// (`simulate`), the conditions and reference those it ran under, the model hash where the
/// combination loads the shipped (or a named) LSTM, and the end event's data the metrics.
pub fn simulation_recording(
    source: &str,
    result: &SimulationResult,
    conditions: &Conditions,
    reference: &ReferenceSpec,
) -> (RunMetadata, Vec<RunEvent>) {
    let metadata = RunMetadata::new(source, result.combo.as_str())
        .object(result.object.as_str())
        .conditions(conditions)
        .reference(reference)
        .model_sha256(model_sha256(&result.combo));
    let m = &result.metrics;
    let mut events = RunEvent::lifecycle(
        &result.trace,
        format!(
            "finished: {:.2} s tracked, asymptotic error {:.4} N",
            result.trace.duration_s(),
            m.asymptotic_error_n
        ),
    );
    if let (Some(end), Ok(metrics)) = (events.last_mut(), serde_json::to_value(m)) {
        end.data.insert("metrics".into(), metrics);
    }
    (metadata, events)
}

/// Writes `dir/run.mcap` of a simulated run ([`simulation_recording`]), with `extra`
/// metadata entries beside the standard ones.
pub fn write_simulation_mcap(
    dir: &Path,
    source: &str,
    result: &SimulationResult,
    conditions: &Conditions,
    reference: &ReferenceSpec,
    extra: &[(&str, &str)],
) -> Result<RecordingSummary, ReportError> {
    let (mut metadata, events) = simulation_recording(source, result, conditions, reference);
    for (key, value) in extra {
        metadata = metadata.with(*key, *value);
    }
    let path = dir.join(RUN_MCAP);
    write_run_mcap(&path, &result.trace, &metadata, &events).map_err(|error| {
        ReportError::Recording {
            path,
            message: error.to_string(),
        }
    })
}
