//! `check_convergence` from Python: the framework's convergence check run by proptest over
//! random objects drawn by the same strategies as the Rust property tests
//! (`adaptigrip_testing`), shrunk to a minimal failing object when the check fails.

use crate::parts::PyCombination;
use adaptigrip::plants::{Conditions, GeneralizedObject, LinearObject};
use adaptigrip::testing::{
    check_convergence as check, generalized_object, stiffness_n_per_mm, ConvergenceCheck,
};
use proptest::strategy::Strategy;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestError, TestRng, TestRunner};
use pyo3::exceptions::{PyAssertionError, PyValueError};
use pyo3::prelude::*;
use std::fmt::Debug;
use std::sync::Mutex;

pyo3::create_exception!(
    adaptigrip,
    ConvergenceError,
    PyAssertionError,
    "check_convergence found an object on which the loop does not converge; the message gives the minimal one proptest shrank it to."
);

/// What the cases measured, the worst over all of them.
#[derive(Default)]
struct Worst {
    cases: u32,
    final_error_n: f64,
    tail_error_n: f64,
}

/// Runs the check over `strategy`'s objects.
fn run_over<S, O>(
    strategy: S,
    build_object: impl Fn(&S::Value) -> O + Sync,
    combo: &PyCombination,
    config: Config,
    seed: u64,
    settings: &ConvergenceCheck,
    tolerance_n: f64,
) -> (Result<(), TestError<S::Value>>, Worst)
where
    S: Strategy,
    S::Value: Debug,
    O: adaptigrip::plants::ObjectModel + 'static,
{
    let mut bytes = [0u8; 32];
    bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let mut runner =
        TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &bytes));
    let worst = Mutex::new(Worst::default());
    let conditions = Conditions {
        period_s: settings.simulation.period_s,
        ..Conditions::default()
    };
    let raised = || {
        combo
            .fault
            .as_ref()
            .is_some_and(|slot| slot.lock().unwrap_or_else(|p| p.into_inner()).is_some())
    };
    let result = runner.run(&strategy, |value| {
        // Once a Python part has raised, every case fails at once: the check is over.
        if raised() {
            return Err(TestCaseError::fail("a Python part raised"));
        }
        let (estimator, controller) = combo
            .combination
            .build(&conditions)
            .map_err(|e| TestCaseError::fail(format!("building the parts: {e}")))?;
        let report = check(build_object(&value), estimator, controller, settings)
            .map_err(|e| TestCaseError::fail(format!("the loop failed: {e}")))?;
        {
            let mut w = worst.lock().unwrap_or_else(|p| p.into_inner());
            w.cases += 1;
            w.final_error_n = w.final_error_n.max(report.final_error_n.abs());
            w.tail_error_n = w.tail_error_n.max(report.max_tail_error_n);
        }
        if report.converged(tolerance_n) {
            Ok(())
        } else {
            Err(TestCaseError::fail(format!(
                "did not converge within {tolerance_n} N: final error {} N, largest tail error {} N",
                report.final_error_n, report.max_tail_error_n
            )))
        }
    });
    (
        result,
        worst.into_inner().unwrap_or_else(|p| p.into_inner()),
    )
}

/// Checks that `estimator` with `controller` (default the stiffness-scaled PI) converges to
/// a constant target on `cases` random objects: approach at 2 mm/s to 0.5 N, then track
/// `target_n` for `duration_s` on an ideal plant at 10 ms; the final error and every error
/// of the last 2 s must be within `tolerance_n`. `objects` is `"linear"` (stiffness
/// log-uniform in 0.05 to 8 N/mm), `"generalized"` (the paper's generalized-stiffness
/// objects) or `"generalized-drift"` (with their stiffness and zero-force drift). A failure
/// raises `ConvergenceError` with the minimal object proptest shrank it to; an exception of
/// the Python part raises `PartError`.
#[pyfunction]
#[pyo3(signature = (estimator, controller=None, *, objects="linear", cases=32, seed=0, tolerance_n=0.01, target_n=3.0, duration_s=20.0))]
#[allow(clippy::too_many_arguments)]
pub fn check_convergence<'py>(
    py: Python<'py>,
    estimator: &Bound<'py, PyAny>,
    controller: Option<&Bound<'py, PyAny>>,
    objects: &str,
    cases: u32,
    seed: u64,
    tolerance_n: f64,
    target_n: f64,
    duration_s: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let pi = pyo3::types::PyString::new(py, "pi");
    let controller = controller.unwrap_or(pi.as_any());
    let combo = crate::parts::combine(
        crate::side(estimator, "estimator", crate::LstmRuntime::Native)?,
        crate::side(controller, "controller", crate::LstmRuntime::Native)?,
        None,
        false,
    )?;
    if !(1..=10_000).contains(&cases) {
        return Err(PyValueError::new_err(format!(
            "cases must be in [1, 10000], got {cases}"
        )));
    }
    if !(tolerance_n.is_finite() && tolerance_n > 0.0) {
        return Err(PyValueError::new_err(format!(
            "tolerance_n must be finite and > 0, got {tolerance_n}"
        )));
    }
    if !(target_n.is_finite() && (0.6..=20.0).contains(&target_n)) {
        return Err(PyValueError::new_err(format!(
            "target_n must be in [0.6, 20] N (above the 0.5 N contact), got {target_n}"
        )));
    }
    if !(duration_s.is_finite() && (2.0..=600.0).contains(&duration_s)) {
        return Err(PyValueError::new_err(format!(
            "duration_s must be in [2, 600] s, got {duration_s}"
        )));
    }
    let settings = ConvergenceCheck {
        target_n,
        duration_s,
        ..ConvergenceCheck::default()
    };
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    let (failure, worst) = py
        .detach(|| match objects {
            "linear" => {
                let (r, w) = run_over(
                    stiffness_n_per_mm(),
                    |k: &f64| LinearObject::new(*k).expect("the strategy draws k in range"),
                    &combo,
                    config,
                    seed,
                    &settings,
                    tolerance_n,
                );
                Ok((
                    r.err()
                        .map(|e| describe(e, "linear object of stiffness (N/mm)")),
                    w,
                ))
            }
            "generalized" | "generalized-drift" => {
                let (r, w) = run_over(
                    generalized_object(objects == "generalized-drift"),
                    |o: &GeneralizedObject| o.clone(),
                    &combo,
                    config,
                    seed,
                    &settings,
                    tolerance_n,
                );
                Ok((r.err().map(|e| describe(e, "generalized object")), w))
            }
            other => Err(format!(
            "objects must be \"linear\", \"generalized\" or \"generalized-drift\", got \"{other}\""
        )),
        })
        .map_err(PyValueError::new_err)?;
    if let Some(message) = failure {
        // A Python part's exception is the error, not a convergence failure.
        let stopped = adaptigrip::sim::SimError::Invalid(format!(
            "check_convergence stopped after {} case(s)",
            worst.cases
        ));
        if combo.fault.is_some() {
            let error = crate::errors::sim_error(py, stopped, &combo);
            if error.is_instance_of::<crate::errors::PartError>(py)
                || !error.is_instance_of::<pyo3::exceptions::PyException>(py)
            {
                return Err(error);
            }
        }
        return Err(ConvergenceError::new_err(message));
    }
    let value = serde_json::json!({
        "objects": objects,
        "cases": worst.cases,
        "seed": seed,
        "tolerance_n": tolerance_n,
        "max_final_error_n": worst.final_error_n,
        "max_tail_error_n": worst.tail_error_n,
        "converged": true,
    });
    crate::convert::to_python(py, value)
}

fn describe<V: Debug>(error: TestError<V>, what: &str) -> String {
    match error {
        TestError::Fail(reason, value) => {
            format!("{reason}; minimal failing case: {what} {value:?}")
        }
        TestError::Abort(reason) => format!("the check gave up: {reason}"),
    }
}
