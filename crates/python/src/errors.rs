//! The framework's errors as Python exceptions. A run stopped by an exception of a Python
//! part raises [`PartError`], whose `__cause__` is that exception and whose message names
//! the call (`Ema.update`) and the sample time it was called at.

use crate::convert::ScenarioError;
use crate::parts::{FaultSlot, PyCombination};
use adaptigrip::deploy::DeployError;
use adaptigrip::sim::SimError;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    adaptigrip,
    AdaptigripError,
    PyException,
    "The base of the errors of a run: LoopError, PartError, DeviceError. Bad input raises ScenarioError (a ValueError), ValueError or TypeError instead."
);
pyo3::create_exception!(
    adaptigrip,
    LoopError,
    AdaptigripError,
    "The closed loop ended with an error; the plant was stopped."
);
pyo3::create_exception!(
    adaptigrip,
    PartError,
    LoopError,
    "A Python estimator or controller raised: the loop stopped (after contact in that period, during the approach at contact). The exception raised is the __cause__."
);
pyo3::create_exception!(
    adaptigrip,
    DeviceError,
    AdaptigripError,
    "A run on the gripper (under QEMU or on a board) failed: the link, the firmware or the device's supervision."
);

/// The exception a Python part raised, as the loop's [`PartError`], if one did; `stopped`
/// says what was stopped. An exception that is not an `Exception` (`KeyboardInterrupt`,
/// `SystemExit`) is raised again as it is.
fn part_error(py: Python<'_>, slot: &FaultSlot, stopped: &str) -> Option<PyErr> {
    let fault = slot.lock().unwrap_or_else(|p| p.into_inner()).take()?;
    if !fault.error.is_instance_of::<PyException>(py) {
        return Some(fault.error);
    }
    let kind = fault
        .error
        .get_type(py)
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "exception".into());
    let when = match fault.time_s {
        Some(t) => format!("on the sample of time {t} s"),
        None => "before the run".into(),
    };
    let error = PartError::new_err(format!(
        "{} raised {kind}: {} ({when}); {stopped}",
        fault.call,
        fault.error.value(py),
    ));
    error.set_cause(py, Some(fault.error));
    Some(error)
}

/// The combination a runner's error names.
fn failed_combination(error: &SimError) -> Option<&str> {
    match error {
        SimError::Loop { combination, .. }
        | SimError::Build { combination, .. }
        | SimError::NonFinite { combination, .. } => Some(combination),
        _ => None,
    }
}

/// One run's error (`simulate`): a Python part's exception where one raised, else the error
/// by kind.
pub fn sim_error(py: Python<'_>, error: SimError, combo: &PyCombination) -> PyErr {
    if let Some(slot) = &combo.fault {
        if let Some(e) = part_error(py, slot, &format!("the run was stopped: {error}")) {
            return e;
        }
    }
    by_kind(error)
}

/// The error of a runner over many runs (`bench`, `grasp`): the exception of a Python part
/// of the combination the error names, where one raised (the first of that combination's
/// runs to raise: they share one slot), else the error by kind.
pub fn sim_errors(py: Python<'_>, error: SimError, combos: &[PyCombination]) -> PyErr {
    let named = failed_combination(&error).and_then(|name| {
        combos
            .iter()
            .find(|c| c.combination.name() == name)
            .and_then(|c| c.fault.as_ref())
    });
    if let Some(slot) = named {
        let stopped = format!(
            "the first of its combination's runs to raise; the runs were stopped, the first error: {error}"
        );
        if let Some(e) = part_error(py, slot, &stopped) {
            return e;
        }
    }
    by_kind(error)
}

fn by_kind(error: SimError) -> PyErr {
    match error {
        SimError::Loop { .. } => LoopError::new_err(error.to_string()),
        SimError::Object { .. } | SimError::Spec { .. } => {
            ScenarioError::new_err(error.to_string())
        }
        SimError::Build { .. } | SimError::Invalid(_) => PyValueError::new_err(error.to_string()),
        other => AdaptigripError::new_err(other.to_string()),
    }
}

/// A gripper run's error.
pub fn deploy_error(py: Python<'_>, error: DeployError, combo: &PyCombination) -> PyErr {
    if let Some(slot) = &combo.fault {
        let stopped = format!("the gripper was stopped: {error}");
        if let Some(e) = part_error(py, slot, &stopped) {
            return e;
        }
    }
    match error {
        DeployError::Build { .. }
        | DeployError::UnsupportedReference { .. }
        | DeployError::Invalid(_)
        | DeployError::NotOnDevice { .. } => PyValueError::new_err(error.to_string()),
        other => DeviceError::new_err(other.to_string()),
    }
}
