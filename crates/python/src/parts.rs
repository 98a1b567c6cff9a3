//! Python objects as the loop's parts: adapters that implement [`StiffnessEstimator`] and
//! [`Controller`] by calling a Python object's methods, and the combinations built of them.
//!
//! The Rust traits are infallible (a part answers every period), so an exception raised in
//! Python cannot travel back through them. The adapter keeps the first exception in a
//! [`FaultSlot`] shared by the combination's parts, and from then on the combination's
//! controller answers NaN: every plant refuses a non-finite command
//! (`PlantError::InvalidCommand`), so the loop stops in the same period (during the approach,
//! which runs without the controller, at contact), the plant stopped,
//! and the Python entry point raises the kept exception as the loop's error
//! ([`crate::errors`]). Without the gate, the PI would hold its last good k̂ and the run
//! would carry on as if nothing had failed.

use adaptigrip::core::{Controller, Sample, StiffnessEstimator, Target};
use adaptigrip::plants::Conditions;
use adaptigrip::sim::{BuildError, Combination, CombinationSpec};
use pyo3::exceptions::PyTypeError;
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::PyType;
use std::sync::{Arc, Mutex};

/// One period's sample as the Python part sees it.
#[pyclass(name = "Sample", module = "adaptigrip", frozen, get_all)]
#[derive(Clone, Copy)]
pub struct PySample {
    /// Seconds on the sample's own clock.
    pub time_s: f64,
    /// The measured normal force, in N.
    pub force_n: f64,
    /// The finger position, in mm.
    pub position_mm: f64,
    /// The measured tangential force, in N.
    pub tangential_force_n: f64,
    /// The true stiffness where the plant knows it (simulation), else None.
    pub true_stiffness_n_per_mm: Option<f64>,
}

#[pymethods]
impl PySample {
    #[new]
    #[pyo3(signature = (time_s, force_n, position_mm, tangential_force_n=0.0, true_stiffness_n_per_mm=None))]
    fn new(
        time_s: f64,
        force_n: f64,
        position_mm: f64,
        tangential_force_n: f64,
        true_stiffness_n_per_mm: Option<f64>,
    ) -> Self {
        Self {
            time_s,
            force_n,
            position_mm,
            tangential_force_n,
            true_stiffness_n_per_mm,
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Sample(time_s={}, force_n={}, position_mm={}, tangential_force_n={}, true_stiffness_n_per_mm={:?})",
            self.time_s,
            self.force_n,
            self.position_mm,
            self.tangential_force_n,
            self.true_stiffness_n_per_mm
        )
    }
}

impl From<&Sample> for PySample {
    fn from(s: &Sample) -> Self {
        Self {
            time_s: s.time_s,
            force_n: s.force_n,
            position_mm: s.position_mm,
            tangential_force_n: s.tangential_force_n,
            true_stiffness_n_per_mm: s.true_stiffness_n_per_mm,
        }
    }
}

/// The first exception a combination's Python part raised: which call, at what sample
/// time, and the exception itself.
pub struct Fault {
    /// The call, as `ClassName.update`.
    pub call: String,
    /// The time of the sample it was called with, in s on the run's clock (the approach's
    /// start is 0); None for a call before the run (building or resetting the part).
    pub time_s: Option<f64>,
    /// The exception.
    pub error: PyErr,
}

/// Where a combination's parts keep the first exception; shared by every run of it.
pub type FaultSlot = Arc<Mutex<Option<Fault>>>;

fn record(slot: &FaultSlot, call: String, time_s: Option<f64>, error: PyErr) {
    // A poisoned lock only means a thread panicked while holding it; the slot is still usable.
    let mut fault = slot.lock().unwrap_or_else(|p| p.into_inner());
    if fault.is_none() {
        *fault = Some(Fault {
            call,
            time_s,
            error,
        });
    }
}

fn failed(slot: &FaultSlot) -> bool {
    slot.lock().unwrap_or_else(|p| p.into_inner()).is_some()
}

/// A Python object given as a part: a class (a fresh instance for every run) or an instance
/// (a `copy.deepcopy` for every run of a bench; used as it is by a single run).
pub struct PyPart {
    object: Py<PyAny>,
    is_class: bool,
    /// The class's name, for errors and combination names.
    pub name: String,
}

impl PyPart {
    /// Checks that `object` (or its instances) has `update` and `reset`.
    pub fn new(object: &Bound<'_, PyAny>, role: &str) -> PyResult<Self> {
        let is_class = object.is_instance_of::<PyType>();
        let name = if is_class {
            object.cast::<PyType>()?.name()?.to_string()
        } else {
            object.get_type().name()?.to_string()
        };
        for method in ["update", "reset"] {
            let has = object.hasattr(method)?;
            if !has {
                return Err(PyTypeError::new_err(format!(
                    "{role} {name} has no {method}() method: an {role} needs update() and reset()"
                )));
            }
        }
        Ok(Self {
            object: object.clone().unbind(),
            is_class,
            name,
        })
    }

    /// The object a run calls, reset: a new instance of a class, a deep copy of an
    /// instance (`shared` false), or the instance itself (`shared` true). A failure names the
    /// call that raised (`Ema()`, `copy.deepcopy(Ema)`, `Ema.reset`) and is kept in `fault`.
    fn instance(&self, shared: bool, fault: &FaultSlot) -> Result<Py<PyAny>, BuildError> {
        Python::attach(|py| {
            let object = self.object.bind(py);
            let made = if self.is_class {
                object.call0().map_err(|e| (format!("{}()", self.name), e))
            } else if shared {
                Ok(object.clone())
            } else {
                py.import("copy")
                    .and_then(|copy| copy.getattr("deepcopy"))
                    .and_then(|deepcopy| deepcopy.call1((object,)))
                    .map_err(|e| (format!("copy.deepcopy({})", self.name), e))
            };
            let reset = made.and_then(|o| {
                o.call_method0(intern!(py, "reset"))
                    .map(|_| o)
                    .map_err(|e| (format!("{}.reset", self.name), e))
            });
            match reset {
                Ok(o) => Ok(o.unbind()),
                Err((call, error)) => {
                    let message = format!("{call} raised {error}");
                    record(fault, call, None, error);
                    Err(message.into())
                }
            }
        })
    }
}

/// A Python part of a run: its object, the names of its calls, and the slot its exceptions go
/// to. Both adapters are this with the trait's arguments.
pub struct PyCalls {
    object: Py<PyAny>,
    call: String,
    reset_call: String,
    fault: FaultSlot,
}

impl PyCalls {
    fn new(part: &PyPart, object: Py<PyAny>, fault: &FaultSlot) -> Self {
        Self {
            object,
            call: format!("{}.update", part.name),
            reset_call: format!("{}.reset", part.name),
            fault: fault.clone(),
        }
    }

    /// `update(*args)` as a float; NaN once this combination's parts have raised, or when
    /// this call raises (kept in the slot).
    fn update<'py, A>(&self, py: Python<'py>, sample_time_s: f64, args: A) -> f64
    where
        A: pyo3::call::PyCallArgs<'py>,
    {
        if failed(&self.fault) {
            return f64::NAN;
        }
        let result = self
            .object
            .bind(py)
            .call_method1(intern!(py, "update"), args)
            .and_then(|v| v.extract::<f64>());
        result.unwrap_or_else(|error| {
            record(&self.fault, self.call.clone(), Some(sample_time_s), error);
            f64::NAN
        })
    }

    fn reset(&self) {
        Python::attach(|py| {
            if let Err(error) = self.object.bind(py).call_method0(intern!(py, "reset")) {
                record(&self.fault, self.reset_call.clone(), None, error);
            }
        })
    }
}

/// A Python object as a [`StiffnessEstimator`]: `update(sample) -> float`, `reset()`.
pub struct PyEstimator(PyCalls);

impl StiffnessEstimator for PyEstimator {
    fn update(&mut self, sample: &Sample) -> f64 {
        Python::attach(|py| self.0.update(py, sample.time_s, (PySample::from(sample),)))
    }

    fn reset(&mut self) {
        self.0.reset()
    }
}

/// A Python object as a [`Controller`]: `update(sample, target_force_n, stiffness_n_per_mm)
/// -> velocity_mm_s`, `reset()`.
pub struct PyController(PyCalls);

impl Controller for PyController {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        Python::attach(|py| {
            let args = (PySample::from(sample), target.force_n, stiffness_n_per_mm);
            self.0.update(py, sample.time_s, args)
        })
    }

    fn reset(&mut self) {
        self.0.reset()
    }
}

/// A built-in controller whose commands turn NaN once a Python part of its combination has
/// raised: the plant refuses the command and the loop stops in that period.
struct Gated {
    inner: Box<dyn Controller + Send>,
    fault: FaultSlot,
}

impl Controller for Gated {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        if failed(&self.fault) {
            return f64::NAN;
        }
        self.inner.update(sample, target, stiffness_n_per_mm)
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
    fn preview_steps(&self) -> usize {
        self.inner.preview_steps()
    }
    fn period_s(&self) -> Option<f64> {
        self.inner.period_s()
    }
}

/// How the `lstm` of a built-in part is computed.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum LstmRuntime {
    /// `LstmEstimator` on ONNX Runtime (what the command line's `simulate` and `grasp` run).
    Onnx,
    /// The native network on the same weights (the command line's `bench` default).
    Native,
}

/// The built-in combination `spec`, its `lstm` on `runtime`.
pub fn builtin(spec: CombinationSpec, runtime: LstmRuntime) -> PyResult<Combination> {
    match runtime {
        LstmRuntime::Onnx => Ok(Combination::from(spec)),
        LstmRuntime::Native => Combination::with_native_lstm(spec)
            .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string())),
    }
}

/// One side of a combination: a built-in part by name, or a Python object.
pub enum Side {
    /// A built-in estimator or controller: its name (`lsm`, `pi`, ...) and a built-in
    /// combination that holds it, parsed by the one parser of names (the estimator with a PI
    /// that is never used, the controller after a fixed estimate that is never used).
    Builtin(String, Combination),
    /// A Python part.
    Python(PyPart),
}

impl Side {
    /// The built-in estimator `name`, its `lstm` on `runtime`.
    pub fn estimator(name: &str, runtime: LstmRuntime) -> PyResult<Self> {
        Ok(Side::Builtin(
            name.into(),
            builtin(parse_spec(&format!("{name}+pi"))?, runtime)?,
        ))
    }

    /// The built-in controller `name`.
    pub fn controller(name: &str) -> PyResult<Self> {
        Ok(Side::Builtin(
            name.into(),
            builtin(parse_spec(&format!("fixed:1+{name}"))?, LstmRuntime::Onnx)?,
        ))
    }

    fn label(&self) -> &str {
        match self {
            Side::Builtin(name, _) => name,
            Side::Python(part) => &part.name,
        }
    }
}

/// A combination built from Python arguments, with the slot its Python parts report to.
#[derive(Clone)]
pub struct PyCombination {
    /// The Rust combination every runner takes.
    pub combination: Combination,
    /// Where its Python parts keep the first exception (None for a built-in combination).
    pub fault: Option<FaultSlot>,
}

/// `estimator` and `controller` as one combination called `name` (default
/// `Estimator+Controller`). `shared` runs every build on the objects themselves (one run at a
/// time) instead of on fresh instances or copies.
pub fn combine(
    estimator: Side,
    controller: Side,
    name: Option<String>,
    shared: bool,
) -> PyResult<PyCombination> {
    let name = name.unwrap_or_else(|| format!("{}+{}", estimator.label(), controller.label()));
    let fault: FaultSlot = Arc::new(Mutex::new(None));
    let slot = fault.clone();
    let (estimator, controller) = (Arc::new(estimator), Arc::new(controller));
    let combination = Combination::new(name, move |conditions: &Conditions| {
        let estimator_part: Box<dyn StiffnessEstimator + Send> = match &*estimator {
            Side::Python(part) => Box::new(PyEstimator(PyCalls::new(
                part,
                part.instance(shared, &slot)?,
                &slot,
            ))),
            Side::Builtin(_, combination) => combination.build(conditions)?.0,
        };
        let controller_part: Box<dyn Controller + Send> = match &*controller {
            Side::Python(part) => Box::new(PyController(PyCalls::new(
                part,
                part.instance(shared, &slot)?,
                &slot,
            ))),
            Side::Builtin(_, combination) => Box::new(Gated {
                inner: combination.build(conditions)?.1,
                fault: slot.clone(),
            }),
        };
        Ok::<_, BuildError>((estimator_part, controller_part))
    });
    Ok(PyCombination {
        combination,
        fault: Some(fault),
    })
}

fn parse_spec(text: &str) -> PyResult<CombinationSpec> {
    text.parse::<CombinationSpec>()
        .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))
}
