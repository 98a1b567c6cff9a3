//! # adaptigrip from Python
//!
//! The extension module `adaptigrip._native` of the Python package `adaptigrip` (built with
//! maturin: `make python`). It exposes the runners of the framework to Python (`simulate`,
//! `bench`, `grasp`, `stability`, `check_convergence`, `run_emulated`), each returning plain
//! dicts with the keys of the command line's `--json` and traces as numpy arrays, and it lets
//! a Python object be the loop's estimator or controller (the module `parts`): the Rust loop
//! calls it every period through an adapter that implements the trait.
//!
//! The core crates do not depend on this one; it depends on the `adaptigrip` facade with the
//! features it needs and nothing of the command line.

use adaptigrip::deploy::run_emulated as deploy_emulated;
use adaptigrip::hardware::protocol::Mode;
use adaptigrip::hardware::runner::RunSettings;
use adaptigrip::recording::RunMetadata;
use adaptigrip::run_record;
use adaptigrip::sim::{
    grasp_all, metrics_settings, simulate as sim_simulate, Bench, Combination, CombinationSpec,
    GraspSettings,
};
use adaptigrip::stability::PiGains;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyString;
use std::path::PathBuf;

mod convert;
mod errors;
mod parts;
mod property;

use convert::ScenarioError;
use errors::{AdaptigripError, DeviceError, LoopError, PartError};
use parts::{builtin, combine, LstmRuntime, PyCombination, PyPart, PySample, Side};

use adaptigrip::sim::combination_spec::{DEFAULT_BENCH_COMBOS, DEFAULT_GRASP_COMBOS};

/// An estimator and a controller, each a built-in name (`"lsm"`, `"pi"`) or a Python object
/// (a class, instantiated for every run, or an instance: used as it is by `simulate`, copied
/// for every run of `bench`), as one combination every runner takes.
#[pyclass(name = "Combination", module = "adaptigrip", frozen)]
struct PyCombinationArg {
    estimator: Py<PyAny>,
    controller: Py<PyAny>,
    name: Option<String>,
}

#[pymethods]
impl PyCombinationArg {
    #[new]
    #[pyo3(signature = (estimator, controller=None, name=None))]
    fn new(
        py: Python<'_>,
        estimator: &Bound<'_, PyAny>,
        controller: Option<&Bound<'_, PyAny>>,
        name: Option<String>,
    ) -> PyResult<Self> {
        let pi = PyString::new(py, "pi");
        let controller = controller.unwrap_or(pi.as_any());
        // Checked now, so that a wrong part is named where it was given.
        side(estimator, "estimator", LstmRuntime::Onnx)?;
        side(controller, "controller", LstmRuntime::Onnx)?;
        Ok(Self {
            estimator: estimator.clone().unbind(),
            controller: controller.clone().unbind(),
            name,
        })
    }

    /// The name reports and tables show.
    #[getter]
    fn name(&self, py: Python<'_>) -> PyResult<String> {
        Ok(self
            .build(py, true, LstmRuntime::Onnx)?
            .combination
            .name()
            .to_string())
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!("Combination({:?})", self.name(py)?))
    }
}

impl PyCombinationArg {
    fn build(&self, py: Python<'_>, shared: bool, runtime: LstmRuntime) -> PyResult<PyCombination> {
        combine(
            side(self.estimator.bind(py), "estimator", runtime)?,
            side(self.controller.bind(py), "controller", runtime)?,
            self.name.clone(),
            shared,
        )
    }
}

/// A built-in part by name (an `lstm` on `runtime`) or a Python part.
fn side(arg: &Bound<'_, PyAny>, role: &str, runtime: LstmRuntime) -> PyResult<Side> {
    if let Ok(name) = arg.cast::<PyString>() {
        let name = name.to_str()?;
        return if role == "estimator" {
            Side::estimator(name, runtime)
        } else {
            Side::controller(name)
        };
    }
    Ok(Side::Python(PyPart::new(arg, role)?))
}

/// A combination argument: an `"ESTIMATOR+CONTROLLER"` name or a `Combination`.
fn combination(arg: &Bound<'_, PyAny>, shared: bool, lstm: LstmRuntime) -> PyResult<PyCombination> {
    if let Ok(name) = arg.cast::<PyString>() {
        let spec: CombinationSpec = name
            .to_str()?
            .parse()
            .map_err(|e: adaptigrip::sim::CombinationError| PyValueError::new_err(e.to_string()))?;
        let combination = builtin(spec, lstm)?;
        return Ok(PyCombination {
            combination,
            fault: None,
        });
    }
    if let Ok(c) = arg.cast::<PyCombinationArg>() {
        return c.get().build(arg.py(), shared, lstm);
    }
    if let Ok((estimator, controller)) = arg.extract::<(Bound<'_, PyAny>, Bound<'_, PyAny>)>() {
        return combine(
            side(&estimator, "estimator", lstm)?,
            side(&controller, "controller", lstm)?,
            None,
            shared,
        );
    }
    Err(PyTypeError::new_err(
        "a combination is a name such as \"lsm+pi\", an adaptigrip.Combination, or an (estimator, controller) pair",
    ))
}

fn lstm_runtime(name: &str) -> PyResult<LstmRuntime> {
    match name {
        "native" => Ok(LstmRuntime::Native),
        "onnx" => Ok(LstmRuntime::Onnx),
        other => Err(PyValueError::new_err(format!(
            "lstm_runtime must be \"native\" or \"onnx\", got \"{other}\""
        ))),
    }
}

/// An output directory as the command line's `--out`: made if missing, refused if it holds
/// anything unless `force`.
fn out_dir(dir: &Option<PathBuf>, force: bool) -> PyResult<()> {
    if let Some(d) = dir {
        let occupied = std::fs::read_dir(d).is_ok_and(|mut entries| entries.next().is_some());
        if occupied && !force {
            return Err(PyValueError::new_err(format!(
                "out {} exists and is not empty: its files would be replaced; pass force=True to overwrite them, or choose another directory",
                d.display()
            )));
        }
        std::fs::create_dir_all(d).map_err(|e| {
            pyo3::exceptions::PyOSError::new_err(format!(
                "cannot create output directory {}: {e}",
                d.display()
            ))
        })?;
    }
    Ok(())
}

/// One combination on one object, as `adaptigrip simulate --json`, plus the trace.
#[pyfunction]
#[pyo3(signature = (object, combination, *, scenario=None, conditions=None, duration_s=None, seed=None, out=None, force=false))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    object: &Bound<'py, PyAny>,
    combination: &Bound<'py, PyAny>,
    scenario: Option<&Bound<'py, PyAny>>,
    conditions: Option<&Bound<'py, PyAny>>,
    duration_s: Option<f64>,
    seed: Option<i64>,
    out: Option<PathBuf>,
    force: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let seed = convert::seed(seed)?;
    let mut scenario = convert::scenario(scenario)?;
    convert::conditions(&mut scenario, conditions, duration_s, seed)?;
    let object = convert::object(object, &scenario)?;
    let combo = self::combination(combination, true, LstmRuntime::Onnx)?;
    out_dir(&out, force)?;
    let result = py
        .detach(|| {
            sim_simulate(
                &object,
                &combo.combination,
                &scenario.conditions,
                &scenario.reference,
            )
        })
        .map_err(|e| errors::sim_error(py, e, &combo))?;
    if let Some(dir) = &out {
        let written = adaptigrip::report::write_run(
            dir,
            &result,
            metrics_settings(&scenario.reference, &scenario.conditions).cycle_s,
        )
        .and_then(|()| {
            adaptigrip::report::write_simulation_mcap(
                dir,
                "simulate",
                &result,
                &scenario.conditions,
                &scenario.reference,
                &[("client", "python")],
            )
        });
        written.map_err(|e| pyo3::exceptions::PyOSError::new_err(e.to_string()))?;
    }
    let summary =
        adaptigrip::sim::SimulationSummary::of(&result, &scenario.conditions, &scenario.reference);
    let dict = convert::report_dict(py, &summary)?;
    dict.set_item("trace", convert::trace_dict(py, &result.trace)?)?;
    Ok(dict)
}

/// The benchmark, as `adaptigrip bench --json`.
#[pyfunction]
#[pyo3(signature = (combinations=None, *, scenario=None, objects=None, conditions=None, duration_s=None, seeds=1, seed=None, lstm_runtime="native", out=None, force=false))]
#[pyo3(name = "bench")]
#[allow(clippy::too_many_arguments)]
fn bench_py<'py>(
    py: Python<'py>,
    combinations: Option<Vec<Bound<'py, PyAny>>>,
    scenario: Option<&Bound<'py, PyAny>>,
    objects: Option<Vec<String>>,
    conditions: Option<&Bound<'py, PyAny>>,
    duration_s: Option<f64>,
    seeds: i64,
    seed: Option<i64>,
    lstm_runtime: &str,
    out: Option<PathBuf>,
    force: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let runtime = self::lstm_runtime(lstm_runtime)?;
    let seeds = convert::whole_number("seeds", seeds, &adaptigrip::plants::ranges::BENCH_SEEDS)?;
    let scenario = bench_scenario(scenario, objects, conditions, duration_s, seed)?;
    if !adaptigrip::plants::ranges::BENCH_SEEDS.contains(seeds as f64) {
        return Err(PyValueError::new_err(format!(
            "seeds {}",
            adaptigrip::plants::ranges::BENCH_SEEDS.message(seeds as f64)
        )));
    }
    let combos: Vec<PyCombination> = match combinations {
        Some(list) => list
            .iter()
            .map(|c| combination(c, false, runtime))
            .collect::<PyResult<_>>()?,
        None => DEFAULT_BENCH_COMBOS
            .split(',')
            .map(|name| combination(PyString::new(py, name).as_any(), false, runtime))
            .collect::<PyResult<_>>()?,
    };
    if combos.is_empty() {
        return Err(PyValueError::new_err("combinations names no combination"));
    }
    out_dir(&out, force)?;
    let keep = out.is_some();
    let outcome = py
        .detach(|| {
            let mut run =
                Bench::new(&scenario, combos.iter().map(|c| c.combination.clone())).seeds(seeds);
            if keep {
                run = run.keep_runs();
            }
            run.run()
        })
        .map_err(|e| errors::sim_errors(py, e, &combos))?;
    if let Some(dir) = &out {
        adaptigrip::report::write_bench(dir, &scenario, &outcome.report, &outcome.runs)
            .map_err(|e| pyo3::exceptions::PyOSError::new_err(e.to_string()))?;
    }
    convert::report_dict(py, &outcome.report)
}

/// The scenario of a bench: `scenario` (the built-in one when `None`) with its conditions
/// changed by `conditions`, `duration_s` and `seed`, and only the `objects` named, if any.
fn bench_scenario(
    scenario: Option<&Bound<'_, PyAny>>,
    objects: Option<Vec<String>>,
    conditions: Option<&Bound<'_, PyAny>>,
    duration_s: Option<f64>,
    seed: Option<i64>,
) -> PyResult<adaptigrip::plants::Scenario> {
    let seed = convert::seed(seed)?;
    let mut scenario = match scenario {
        Some(s) => convert::scenario(Some(s))?,
        None => adaptigrip::plants::library::builtin_scenario(),
    };
    convert::conditions(&mut scenario, conditions, duration_s, seed)?;
    select_objects(&mut scenario, objects)?;
    Ok(scenario)
}

/// A run's mode by its name: `"host"`, `"split"` or `"onboard"`.
fn wire_mode(mode: &str) -> PyResult<Mode> {
    match mode {
        "host" => Ok(Mode::Host),
        "split" => Ok(Mode::Split),
        "onboard" => Ok(Mode::Onboard),
        other => Err(PyValueError::new_err(format!(
            "mode must be \"host\", \"split\" or \"onboard\", got \"{other}\""
        ))),
    }
}

/// Keeps the objects of `scenario` named in `objects` (looked up in the scenario, then the
/// built-in library); an error names one that is in neither, or an empty scenario.
fn select_objects(
    scenario: &mut adaptigrip::plants::Scenario,
    objects: Option<Vec<String>>,
) -> PyResult<()> {
    if let Some(names) = objects {
        let library = adaptigrip::plants::library::library_scenario();
        let pool = if scenario.objects.is_empty() {
            &library
        } else {
            &*scenario
        };
        let mut picked = Vec::new();
        for name in &names {
            let found = pool.object(name).or_else(|| library.object(name));
            picked.push(found.cloned().ok_or_else(|| {
                ScenarioError::new_err(format!(
                    "no object \"{name}\" (adaptigrip.objects() lists them)"
                ))
            })?);
        }
        scenario.objects = picked;
    }
    if scenario.objects.is_empty() {
        return Err(ScenarioError::new_err("the scenario has no [[object]]"));
    }
    Ok(())
}

/// The benchmark with the firmware in the loop, as `adaptigrip bench --hil --json`: each
/// object's plant on the host in lockstep with the `hil` build of the firmware under QEMU
/// (`make firmware`), the combinations (names) run in `mode` (`"onboard"`: sent as their
/// design for the scenario's conditions; `"host"`, `"split"`), `jobs` QEMUs at once (the
/// cores by default). The report is `bench`'s, with `"hil"`: the mode, the images, the
/// firmware ticks and the wall time.
#[pyfunction]
#[pyo3(signature = (combinations=None, *, scenario=None, objects=None, conditions=None, duration_s=None, seeds=1, seed=None, mode="onboard", jobs=None))]
#[allow(clippy::too_many_arguments)]
fn bench_hil<'py>(
    py: Python<'py>,
    combinations: Option<Vec<String>>,
    scenario: Option<&Bound<'py, PyAny>>,
    objects: Option<Vec<String>>,
    conditions: Option<&Bound<'py, PyAny>>,
    duration_s: Option<f64>,
    seeds: i64,
    seed: Option<i64>,
    mode: &str,
    jobs: Option<i64>,
) -> PyResult<Bound<'py, PyAny>> {
    let mode = wire_mode(mode)?;
    let seeds = convert::whole_number("seeds", seeds, &adaptigrip::plants::ranges::BENCH_SEEDS)?;
    let scenario = bench_scenario(scenario, objects, conditions, duration_s, seed)?;
    let jobs = match jobs {
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
        Some(n) if (1..=256).contains(&n) => n as usize,
        Some(n) => {
            return Err(PyValueError::new_err(format!(
                "jobs must be in 1..=256, got {n}"
            )))
        }
    };
    let names: Vec<String> =
        combinations.unwrap_or_else(|| vec!["lsm+pi".to_string(), "lstm+pi".to_string()]);
    if names.is_empty() {
        return Err(PyValueError::new_err("combinations names no combination"));
    }
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let images = adaptigrip::deploy::hil::hil_images(&names)
        .map_err(|e| DeviceError::new_err(e.to_string()))?;
    let combination = |name: &str| -> Result<adaptigrip::sim::Combination, String> {
        name.parse::<adaptigrip::sim::Combination>()
            .map_err(|e| e.to_string())
    };
    let settings = adaptigrip::deploy::hil::HilBenchSettings {
        seeds: seeds as u64,
        jobs,
        mode,
        combination: &combination,
    };
    let ticks = std::sync::atomic::AtomicU64::new(0);
    let on_run =
        |_: &adaptigrip::plants::ObjectSpec, _: &str, run: &adaptigrip::deploy::hil::HilRun| {
            ticks.fetch_add(u64::from(run.ticks), std::sync::atomic::Ordering::Relaxed);
        };
    let started = std::time::Instant::now();
    let report = py
        .detach(|| adaptigrip::deploy::hil::bench_hil(&scenario, &images, &settings, &on_run))
        .map_err(|e| DeviceError::new_err(e.to_string()))?;
    let mut value = adaptigrip::analysis::without_nulls(
        serde_json::to_value(&report).map_err(|e| PyValueError::new_err(e.to_string()))?,
    );
    value["hil"] = serde_json::json!({
        "mode": mode,
        "images": images.iter().map(|(c, p)| serde_json::json!({"combo": c, "image": p.display().to_string()})).collect::<Vec<_>>(),
        "ticks": ticks.into_inner(),
        "jobs": jobs,
        "wall_s": started.elapsed().as_secs_f64(),
    });
    convert::report_dict(py, &value)
}

/// The grasp-and-lift test, as `adaptigrip grasp --json`.
#[pyfunction]
#[pyo3(signature = (combinations=None, *, names=None, scenario=None, duration_s=None, lift_acceleration_m_s2=None, seed=None))]
fn grasp<'py>(
    py: Python<'py>,
    combinations: Option<Vec<Bound<'py, PyAny>>>,
    names: Option<Vec<String>>,
    scenario: Option<&Bound<'py, PyAny>>,
    duration_s: Option<f64>,
    lift_acceleration_m_s2: Option<f64>,
    seed: Option<i64>,
) -> PyResult<Bound<'py, PyAny>> {
    let seed = convert::seed(seed)?;
    let (mut conditions, pool) = match scenario {
        Some(s) => {
            let s = convert::scenario(Some(s))?;
            (s.conditions, s.objects)
        }
        None => (
            adaptigrip::plants::Scenario::default().conditions,
            adaptigrip::plants::library::library_scenario().objects,
        ),
    };
    let objects = match (&names, scenario) {
        (Some(names), _) => names
            .iter()
            .map(|name| {
                pool.iter()
                    .find(|o| &o.name == name)
                    .cloned()
                    .ok_or_else(|| ScenarioError::new_err(format!("no object \"{name}\"")))
            })
            .collect::<PyResult<Vec<_>>>()?,
        (None, Some(_)) => pool,
        (None, None) => adaptigrip::plants::library::grasp_objects(),
    };
    if objects.is_empty() {
        return Err(ScenarioError::new_err("no object to grasp"));
    }
    if let Some(s) = seed {
        conditions.seed = s;
    }
    let mut settings = GraspSettings::default();
    if let Some(d) = duration_s {
        convert::check_duration(d, conditions.period_s)?;
        settings.duration_s = d;
    }
    if let Some(a) = lift_acceleration_m_s2 {
        settings.lift.acceleration_m_s2 = a;
    }
    settings
        .lift
        .validate()
        .map_err(|e| PyValueError::new_err(format!("lift_acceleration_m_s2: {e}")))?;
    let combos: Vec<PyCombination> = match combinations {
        Some(list) => list
            .iter()
            .map(|c| combination(c, false, LstmRuntime::Onnx))
            .collect::<PyResult<_>>()?,
        None => DEFAULT_GRASP_COMBOS
            .split(',')
            .map(|n| combination(PyString::new(py, n).as_any(), false, LstmRuntime::Onnx))
            .collect::<PyResult<_>>()?,
    };
    let list: Vec<Combination> = combos.iter().map(|c| c.combination.clone()).collect();
    let rows = py
        .detach(|| grasp_all(&objects, &list, &conditions, &settings, &|_| {}))
        .map_err(|e| errors::sim_errors(py, e, &combos))?;
    let value = serde_json::json!({ "rows": rows, "settings": settings, "conditions": conditions });
    convert::to_python(py, value)
}

/// The stability analysis of the stiffness-scaled PI, as `adaptigrip stability --json`:
/// with the force read `delay_steps` periods late (`--delay-steps D --gains P,I`), or, with
/// `lag=(delay_ms, bandwidth_hz[, velocity_lag_ms])`, on a rig's lag (`--lag`); `gains` is
/// `(P, I)`, `"h2"` (the noise-optimal `pi:h2`) or, with a lag, `"lag"` (the gains designed
/// for it, `pi:lag`).
#[pyfunction]
#[pyo3(signature = (delay_steps=0, gains=None, lag=None))]
fn stability<'py>(
    py: Python<'py>,
    delay_steps: i64,
    gains: Option<&Bound<'py, PyAny>>,
    lag: Option<Vec<f64>>,
) -> PyResult<Bound<'py, PyAny>> {
    use adaptigrip::plants::ranges;
    // None: the gains designed for the lag.
    let gains: Option<PiGains> = match gains {
        None => Some(PiGains::PAPER),
        Some(g) => match g.extract::<String>() {
            Ok(name) if name == "h2" => Some(PiGains::new(
                adaptigrip::controllers::H2_P,
                adaptigrip::controllers::H2_I,
            )),
            Ok(name) if name == "lag" => None,
            Ok(name) => {
                return Err(PyValueError::new_err(format!(
                    "gains must be (P, I), \"h2\" or \"lag\", got \"{name}\""
                )))
            }
            Err(_) => {
                let (p, i): (f64, f64) = g
                    .extract()
                    .map_err(|_| PyTypeError::new_err("gains must be (P, I), \"h2\" or \"lag\""))?;
                let check = |name: &str, v: f64, range: &adaptigrip::plants::Range| {
                    range
                        .check(name, v)
                        .map_err(|e| PyValueError::new_err(format!("gains: {e}")))
                };
                Some(PiGains::new(
                    check("P", p, &ranges::PI_GAIN_P)?,
                    check("I", i, &ranges::PI_GAIN_I)?,
                ))
            }
        },
    };
    if let Some(lag) = lag {
        if delay_steps != 0 {
            return Err(PyValueError::new_err(
                "lag and delay_steps both give the delay: use one",
            ));
        }
        let lag = convert::loop_lag(&lag)?;
        let (value, _lines) =
            adaptigrip::analysis::lagged_loop(gains, lag).map_err(PyValueError::new_err)?;
        return convert::to_python(py, value);
    }
    let Some(gains) = gains else {
        return Err(PyValueError::new_err(
            "gains=\"lag\" needs lag=(delay_ms, bandwidth_hz)",
        ));
    };
    let delay_steps =
        convert::whole_number("delay_steps", delay_steps, &ranges::DELAY_STEPS)? as usize;
    let (value, _lines) =
        adaptigrip::analysis::delayed_loop(gains, delay_steps).map_err(PyValueError::new_err)?;
    convert::to_python(py, value)
}

/// Identifies the rig that recorded a run, as `adaptigrip identify --json`: the force
/// sensor's delay, bandwidth and noise, the drive's backlash and velocity lag, the period
/// jitter, each with its one-σ uncertainty, plus `conditions_toml` (the scenario
/// `[conditions]` block the command prints). `recording` is a run's `trace` dict (as
/// `simulate` and `run_emulated` return it: `sample_time_s` or `time_s`, `force_n`,
/// `position_mm`, `velocity_command_mm_s`) or the path of a `run.mcap`; the time is the
/// sample's own clock (`sample_time_s`) where there is one, as `identify --log` reads it.
#[pyfunction]
fn identify<'py>(py: Python<'py>, recording: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    use adaptigrip::identify::Recording;
    let recording = if let Ok(path) = recording.extract::<PathBuf>() {
        let run = adaptigrip::recording::read_run_mcap(&path)
            .map_err(|e| PyValueError::new_err(format!("{}: {e}", path.display())))?;
        // Every row at the sample's own clock, as the command line reads a recording.
        let rows: Vec<adaptigrip::core::StepRecord> = run
            .rows()
            .map(|r| adaptigrip::core::StepRecord {
                time_s: r.sample_time_s,
                ..*r
            })
            .collect();
        Recording::from(rows.as_slice())
    } else {
        let column = |key: &str| -> PyResult<Vec<f64>> {
            recording
                .get_item(key)
                .map_err(|_| {
                    PyValueError::new_err(format!("the recording has no \"{key}\" column"))
                })?
                .extract::<Vec<f64>>()
                .map_err(|_| {
                    PyTypeError::new_err(format!("\"{key}\" must be a sequence of numbers"))
                })
        };
        // The sample's own clock where the trace has it, as the command line reads one.
        let time = if recording.get_item("sample_time_s").is_ok() {
            "sample_time_s"
        } else {
            "time_s"
        };
        Recording {
            time_s: column(time)?,
            force_n: column("force_n")?,
            position_mm: column("position_mm")?,
            velocity_command_mm_s: column("velocity_command_mm_s")?,
        }
    };
    let rig = py
        .detach(|| adaptigrip::identify::identify(&recording))
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let dict = convert::report_dict(py, &rig)?;
    dict.set_item("conditions_toml", rig.conditions_toml())?;
    Ok(dict)
}

/// The built-in objects (`adaptigrip objects`), as dicts of their `[[object]]` tables.
#[pyfunction]
fn objects(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    convert::report_dict(py, &adaptigrip::plants::library::library_scenario().objects)
}

/// A combination on the firmware under QEMU, as `adaptigrip run --emulated --json` (its
/// metrics also at the top, as `simulate` returns them): host mode runs the combination here
/// (a Python part included) and sends a velocity command every 10 ms; split and onboard mode
/// as the command line's. With `out`, the run's files go there as `run --out` writes them
/// (`report.json`, `trace.csv`, `run.mcap`), a failed run's too.
#[pyfunction]
#[pyo3(signature = (combination, *, mode="host", firmware=None, duration_s=10.0, scenario=None, out=None))]
#[allow(clippy::too_many_arguments)]
fn run_emulated<'py>(
    py: Python<'py>,
    combination: &Bound<'py, PyAny>,
    mode: &str,
    firmware: Option<PathBuf>,
    duration_s: f64,
    scenario: Option<&Bound<'py, PyAny>>,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let mode_name = mode.to_string();
    let mode = wire_mode(mode)?;
    // The scenario's reference, on a rig of its conditions (what lag-designed parts are
    // designed for).
    let (reference, conditions) = match scenario {
        Some(s) => {
            let scenario = convert::scenario(Some(s))?;
            (scenario.reference, scenario.conditions)
        }
        None => Default::default(),
    };
    let combo = self::combination(combination, true, LstmRuntime::Onnx)?;
    let settings = RunSettings {
        duration_s,
        ..RunSettings::default()
    };
    let outcome = py.detach(|| {
        deploy_emulated(
            firmware.as_deref(),
            &combo.combination,
            mode,
            &reference,
            &conditions,
            &settings,
        )
    });
    // The run's files, as `run --out` writes them; `failure` is why a run that left a
    // record failed.
    let write_out = |report: &adaptigrip::hardware::runner::RunReport,
                     failure: Option<&str>|
     -> Result<(), String> {
        let Some(dir) = &out else {
            return Ok(());
        };
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        let device = "qemu-system-arm -M netduinoplus2";
        let summary = run_record::summary(report, failure, device, true);
        let metadata = RunMetadata::new("run_emulated", report.combo.as_str())
            .reference(&reference)
            .firmware(&report.device)
            // The host knows the model only where it runs the estimator (host, split).
            .model_sha256(if mode == Mode::Onboard {
                None
            } else {
                adaptigrip::report::model_sha256(combo.combination.name())
            })
            .with("mode", mode_name.as_str())
            .with("device", device)
            .with(
                "settings",
                serde_json::json!({ "duration_s": duration_s }).to_string(),
            );
        run_record::write(dir, report, &summary, &metadata, failure).map_err(|e| e.to_string())
    };
    match outcome {
        Ok(report) => {
            write_out(&report, None).map_err(DeviceError::new_err)?;
            let dict = convert::report_dict(py, &report)?;
            // The metrics at the top too, where `simulate` has them (and under "metrics",
            // as `run --json` has them).
            if let Some(metrics) = &report.metrics {
                let top = convert::report_dict(py, metrics)?;
                for (key, value) in top.cast::<pyo3::types::PyDict>()?.iter() {
                    dict.set_item(key, value)?;
                }
            }
            dict.set_item("succeeded", report.failures.is_empty())?;
            dict.set_item("trace", convert::trace_dict(py, &report.trace)?)?;
            Ok(dict)
        }
        Err(error) => {
            // A run that failed part-way left a record: it is written, with why it failed.
            let written = match error.report() {
                Some(report) => write_out(report, Some(&error.to_string())),
                None => Ok(()),
            };
            match written {
                Ok(()) => Err(errors::deploy_error(py, error, &combo)),
                Err(write_error) => Err(DeviceError::new_err(format!(
                    "{error}; and its record could not be written: {write_error}"
                ))),
            }
        }
    }
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("AdaptigripError", py.get_type::<AdaptigripError>())?;
    m.add("LoopError", py.get_type::<LoopError>())?;
    m.add("PartError", py.get_type::<PartError>())?;
    m.add("DeviceError", py.get_type::<DeviceError>())?;
    m.add("ScenarioError", py.get_type::<ScenarioError>())?;
    m.add(
        "ConvergenceError",
        py.get_type::<property::ConvergenceError>(),
    )?;
    m.add_class::<PySample>()?;
    m.add_class::<PyCombinationArg>()?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(bench_py, m)?)?;
    m.add_function(wrap_pyfunction!(bench_hil, m)?)?;
    m.add_function(wrap_pyfunction!(grasp, m)?)?;
    m.add_function(wrap_pyfunction!(stability, m)?)?;
    m.add_function(wrap_pyfunction!(objects, m)?)?;
    m.add_function(wrap_pyfunction!(identify, m)?)?;
    m.add_function(wrap_pyfunction!(run_emulated, m)?)?;
    m.add_function(wrap_pyfunction!(property::check_convergence, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
