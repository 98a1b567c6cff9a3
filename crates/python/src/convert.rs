//! Between Python and the framework's types: scenarios, objects and conditions from the
//! library, TOML or dicts; reports to dicts (through their JSON, so that a dict has the keys
//! and values of the command line's `--json`); traces to numpy arrays.

use adaptigrip::core::Trace;
use adaptigrip::plants::library::library_scenario;
use adaptigrip::plants::{ranges, Conditions, ObjectSpec, Scenario};
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::path::Path;

pyo3::create_exception!(
    adaptigrip,
    ScenarioError,
    PyValueError,
    "A scenario, object or conditions that cannot be used: the message names the part and what is wrong with it."
);

/// A dict (or any JSON-able mapping) as TOML text, so that it goes through the one parser
/// and validator of scenario files ([`Scenario::from_toml`]) and its errors name the key.
fn dict_to_toml(value: &Bound<'_, PyAny>, wrap: Option<&str>) -> PyResult<String> {
    let py = value.py();
    if let Some((key, number)) = non_finite(value, "")? {
        return Err(ScenarioError::new_err(format!(
            "<dict>: key `{key}` is {number}: every number of a scenario must be finite"
        )));
    }
    let text: String = py
        .import("json")?
        .getattr("dumps")?
        .call1((value,))?
        .extract()?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ScenarioError::new_err(format!("<dict>: not JSON-able: {e}")))?;
    let json = match wrap {
        Some("object") => serde_json::json!({ "object": [json] }),
        Some(key) => serde_json::json!({ key: json }),
        None => json,
    };
    let table: toml::Value = serde_json::from_value(json)
        .map_err(|e| ScenarioError::new_err(format!("<dict>: {e} (TOML has no null)")))?;
    toml::to_string(&table).map_err(|e| ScenarioError::new_err(format!("<dict>: {e}")))
}

/// The first float in `value` (a dict's values, a list's items, nested) that is NaN or
/// infinite, with its key path (`object.0.stiffness_n_per_mm`), so that the error names it
/// instead of JSON's column.
fn non_finite(value: &Bound<'_, PyAny>, path: &str) -> PyResult<Option<(String, f64)>> {
    let join = |key: &str| {
        if path.is_empty() {
            key.to_string()
        } else {
            format!("{path}.{key}")
        }
    };
    if let Ok(dict) = value.cast::<PyDict>() {
        for (k, v) in dict.iter() {
            if let Some(found) = non_finite(&v, &join(&k.str()?.to_string_lossy()))? {
                return Ok(Some(found));
            }
        }
    } else if let Ok(list) = value.cast::<pyo3::types::PyList>() {
        for (i, v) in list.iter().enumerate() {
            if let Some(found) = non_finite(&v, &join(&i.to_string()))? {
                return Ok(Some(found));
            }
        }
    } else if let Ok(float) = value.cast::<pyo3::types::PyFloat>() {
        let x = float.value();
        if !x.is_finite() {
            return Ok(Some((path.to_string(), x)));
        }
    }
    Ok(None)
}

/// A whole-number argument `name` within `range`, or a `ValueError` that says the range
/// (a negative number is not a bare `OverflowError`).
pub fn whole_number(
    name: &str,
    value: i64,
    range: &adaptigrip::plants::ranges::Range,
) -> PyResult<u64> {
    if value >= 0 && range.contains(value as f64) {
        Ok(value as u64)
    } else {
        Err(PyValueError::new_err(format!(
            "{name} must be a whole number in {range}, got {value}"
        )))
    }
}

/// A noise seed: any whole number >= 0.
pub fn seed(value: Option<i64>) -> PyResult<Option<u64>> {
    match value {
        Some(v) if v < 0 => Err(PyValueError::new_err(format!(
            "seed must be a whole number >= 0, got {v}"
        ))),
        other => Ok(other.map(|v| v as u64)),
    }
}

fn parse_toml(text: &str, file: &str) -> PyResult<Scenario> {
    Scenario::from_toml(text, file).map_err(|e| ScenarioError::new_err(e.to_string()))
}

/// A scenario: None (the built-in library, as the command line uses when it is given no
/// file), a path to a TOML file, TOML text, or a dict of the file's tables.
pub fn scenario(arg: Option<&Bound<'_, PyAny>>) -> PyResult<Scenario> {
    let Some(arg) = arg else {
        return Ok(library_scenario());
    };
    if let Ok(text) = arg.cast::<PyString>() {
        let text = text.to_str()?;
        // A file's path, else TOML text (a table, a key = value); anything else is taken for
        // a path, and its error names it.
        let path = Path::new(text);
        if !path.is_file()
            && (text.contains('\n') || text.contains('=') || text.trim_start().starts_with('['))
        {
            return parse_toml(text, "<string>");
        }
        return Scenario::from_path(path).map_err(|e| ScenarioError::new_err(e.to_string()));
    }
    if arg.is_instance_of::<PyDict>() {
        return parse_toml(&dict_to_toml(arg, None)?, "<dict>");
    }
    // A pathlib.Path or anything os.fspath takes.
    let path: std::path::PathBuf = arg.extract().map_err(|_| {
        ScenarioError::new_err(
            "a scenario is a path to a TOML file, TOML text or a dict of its tables",
        )
    })?;
    Scenario::from_path(&path).map_err(|e| ScenarioError::new_err(e.to_string()))
}

/// An object: a name in `scenario`, or a dict of an `[[object]]` table.
pub fn object(arg: &Bound<'_, PyAny>, scenario: &Scenario) -> PyResult<ObjectSpec> {
    if let Ok(name) = arg.extract::<String>() {
        return scenario.object(&name).cloned().ok_or_else(|| {
            let names: Vec<&str> = scenario.objects.iter().map(|o| o.name.as_str()).collect();
            ScenarioError::new_err(format!(
                "no object \"{name}\" (known: {})",
                names.join(", ")
            ))
        });
    }
    if arg.is_instance_of::<PyDict>() {
        let parsed = parse_toml(&dict_to_toml(arg, Some("object"))?, "<dict>")?;
        return parsed
            .objects
            .into_iter()
            .next()
            .ok_or_else(|| ScenarioError::new_err("<dict>: the object dict made no object"));
    }
    Err(ScenarioError::new_err(
        "an object is a name (adaptigrip.objects() lists them) or a dict of an [[object]] table",
    ))
}

/// Conditions replacing the scenario's: a preset name (`default`, `rig`) or a dict of a
/// `[conditions]` table; then the duration and seed, checked as the command line checks them.
pub fn conditions(
    scenario: &mut Scenario,
    arg: Option<&Bound<'_, PyAny>>,
    duration_s: Option<f64>,
    seed: Option<u64>,
) -> PyResult<()> {
    if let Some(arg) = arg {
        scenario.conditions = if let Ok(name) = arg.extract::<String>() {
            Conditions::preset(&name)
                .map_err(|e| ScenarioError::new_err(format!("conditions: {e}")))?
        } else if arg.is_instance_of::<PyDict>() {
            parse_toml(&dict_to_toml(arg, Some("conditions"))?, "<dict>")?.conditions
        } else {
            return Err(ScenarioError::new_err(
                "conditions are a preset name (\"default\", \"rig\") or a dict of a [conditions] table",
            ));
        };
    }
    if let Some(d) = duration_s {
        check_duration(d, scenario.conditions.period_s)?;
        scenario.conditions.duration_s = d;
    }
    if let Some(s) = seed {
        scenario.conditions.seed = s;
    }
    Ok(())
}

/// `duration_s` as the command line's `--duration` takes it: in its range, and a whole
/// number of control periods of `period_s`.
pub fn check_duration(duration_s: f64, period_s: f64) -> PyResult<()> {
    if !ranges::DURATION_S.contains(duration_s) {
        return Err(ScenarioError::new_err(format!(
            "duration_s {}",
            ranges::DURATION_S.message(duration_s)
        )));
    }
    ranges::check_steps("duration_s", duration_s, period_s)
        .map_err(|e| ScenarioError::new_err(e.to_string()))
}

/// A JSON value as Python objects, nulls left out (the command line's `--json`).
pub fn to_python<'py>(py: Python<'py>, value: serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let text = adaptigrip::analysis::without_nulls(value).to_string();
    py.import("json")?.getattr("loads")?.call1((text,))
}

/// A serializable report as a dict.
pub fn report_dict<'py, T: serde::Serialize>(
    py: Python<'py>,
    report: &T,
) -> PyResult<Bound<'py, PyAny>> {
    let value = serde_json::to_value(report)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    to_python(py, value)
}

/// A trace as a dict of numpy arrays named as `trace.csv`'s columns (approach rows first,
/// their `time_s` negative: the time since contact), ready for `pandas.DataFrame(trace)`.
pub fn trace_dict<'py>(py: Python<'py>, trace: &Trace) -> PyResult<Bound<'py, PyDict>> {
    let approach_s = trace.summary.approach_s;
    let rows: Vec<(f64, &adaptigrip::core::StepRecord, &str)> = trace
        .approach
        .iter()
        .map(|r| (r.time_s - approach_s, r, "approach"))
        .chain(trace.records.iter().map(|r| (r.time_s, r, "tracking")))
        .collect();
    let dict = PyDict::new(py);
    let column = |f: &dyn Fn(&(f64, &adaptigrip::core::StepRecord, &str)) -> f64| {
        PyArray1::from_vec(py, rows.iter().map(f).collect())
    };
    dict.set_item("time_s", column(&|r| r.0))?;
    dict.set_item("force_n", column(&|r| r.1.force_n))?;
    dict.set_item("target_force_n", column(&|r| r.1.target_force_n))?;
    dict.set_item("position_mm", column(&|r| r.1.position_mm))?;
    dict.set_item("tangential_force_n", column(&|r| r.1.tangential_force_n))?;
    dict.set_item(
        "stiffness_estimate_n_per_mm",
        column(&|r| r.1.stiffness_estimate_n_per_mm),
    )?;
    dict.set_item(
        "true_stiffness_n_per_mm",
        column(&|r| r.1.true_stiffness_n_per_mm.unwrap_or(f64::NAN)),
    )?;
    dict.set_item(
        "velocity_command_mm_s",
        column(&|r| r.1.velocity_command_mm_s),
    )?;
    dict.set_item("sample_time_s", column(&|r| r.1.sample_time_s))?;
    let phase: Vec<&str> = rows.iter().map(|r| r.2).collect();
    dict.set_item("phase", phase)?;
    Ok(dict)
}

/// A rig's lag as `(delay_ms, bandwidth_hz[, velocity_lag_ms])`, checked as `stability --lag`
/// checks it, at the benchmark's period.
pub fn loop_lag(values: &[f64]) -> PyResult<adaptigrip::stability::LoopLag> {
    use adaptigrip::plants::ranges;
    use pyo3::exceptions::PyValueError;
    if !(2..=3).contains(&values.len()) {
        return Err(PyValueError::new_err(format!(
            "lag must be (delay_ms, bandwidth_hz[, velocity_lag_ms]), got {} numbers",
            values.len()
        )));
    }
    let check = |name: &str, v: f64, range: &adaptigrip::plants::Range| {
        range
            .check(name, v)
            .map_err(|e| PyValueError::new_err(format!("lag: {e}")))
    };
    let defaults = Conditions::default();
    let lag = adaptigrip::stability::LoopLag {
        period_s: defaults.period_s,
        force_delay_s: check("delay_ms", values[0], &ranges::LAG_DELAY_MS)? * 1e-3,
        force_bandwidth_hz: check("bandwidth_hz", values[1], &ranges::FORCE_BANDWIDTH_HZ)?,
        velocity_lag_s: match values.get(2) {
            Some(&v) => check("velocity_lag_ms", v, &ranges::LAG_DELAY_MS)? * 1e-3,
            None => defaults.velocity_lag_s,
        },
    };
    lag.validate()
        .map_err(|e| PyValueError::new_err(format!("lag: {e}")))?;
    Ok(lag)
}
