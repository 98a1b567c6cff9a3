"""Type stubs of the extension module adaptigrip._native (re-exported by adaptigrip)."""

import os
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

ScenarioArg = Union[str, "os.PathLike[str]", Mapping[str, Any]]
"""A path to a scenario TOML file, TOML text, or a dict of the file's tables."""
ObjectArg = Union[str, Mapping[str, Any]]
"""An object's name (``objects()`` lists the built-in ones) or a dict of an ``[[object]]`` table."""
ConditionsArg = Union[str, Mapping[str, Any]]
"""A preset name (``"default"``, ``"rig"``) or a dict of a ``[conditions]`` table."""
PartArg = Any
"""A built-in part by name (``"lsm"``, ``"pi"``), a class (instantiated per run) or an instance."""
CombinationArg = Union[str, "Combination", Tuple[PartArg, PartArg]]
"""``"ESTIMATOR+CONTROLLER"`` (``"lsm+pi"``), a :class:`Combination`, or an (estimator, controller) pair."""
Trace = Dict[str, Union[npt.NDArray[np.float64], List[str]]]
"""``trace.csv``'s columns: time_s, force_n, target_force_n, position_mm, tangential_force_n,
stiffness_estimate_n_per_mm, true_stiffness_n_per_mm (NaN where unknown),
velocity_command_mm_s, sample_time_s (numpy arrays) and phase (``"approach"``/``"tracking"``)."""

class AdaptigripError(Exception):
    """The base of the errors of a run (LoopError, PartError, DeviceError); bad input raises
    ScenarioError (a ValueError), ValueError or TypeError instead."""

class LoopError(AdaptigripError):
    """The closed loop ended with an error; the plant was stopped."""

class PartError(LoopError):
    """A Python estimator or controller raised; ``__cause__`` is its exception."""

class DeviceError(AdaptigripError):
    """A run on the gripper (under QEMU or on a board) failed."""

class ScenarioError(ValueError):
    """A scenario, object or conditions that cannot be used."""

class ConvergenceError(AssertionError):
    """check_convergence found an object on which the loop does not converge."""

class Sample:
    """One period's sample, as a Python part sees it."""

    @property
    def time_s(self) -> float:
        """Seconds on the sample's own clock."""
    @property
    def force_n(self) -> float:
        """The measured normal force, in N."""
    @property
    def position_mm(self) -> float:
        """The finger position, in mm."""
    @property
    def tangential_force_n(self) -> float:
        """The measured tangential force, in N."""
    @property
    def true_stiffness_n_per_mm(self) -> Optional[float]:
        """The true stiffness where the plant knows it (simulation), else None."""
    def __init__(
        self,
        time_s: float,
        force_n: float,
        position_mm: float,
        tangential_force_n: float = 0.0,
        true_stiffness_n_per_mm: Optional[float] = None,
    ) -> None: ...

class Combination:
    """An estimator and a controller, each a built-in name or a Python object."""

    def __init__(self, estimator: PartArg, controller: PartArg = "pi", name: Optional[str] = None) -> None: ...
    @property
    def name(self) -> str:
        """The name reports and tables show (default ``Estimator+Controller``)."""

def simulate(
    object: ObjectArg,
    combination: CombinationArg,
    *,
    scenario: Optional[ScenarioArg] = None,
    conditions: Optional[ConditionsArg] = None,
    duration_s: Optional[float] = None,
    seed: Optional[int] = None,
    out: Optional[Union[str, "os.PathLike[str]"]] = None,
    force: bool = False,
) -> Dict[str, Any]:
    """One combination on one object: ``adaptigrip simulate --json``'s keys, plus ``"trace"``."""

def bench(
    combinations: Optional[Sequence[CombinationArg]] = None,
    *,
    scenario: Optional[ScenarioArg] = None,
    objects: Optional[Sequence[str]] = None,
    conditions: Optional[ConditionsArg] = None,
    duration_s: Optional[float] = None,
    seeds: int = 1,
    seed: Optional[int] = None,
    lstm_runtime: str = "native",
    out: Optional[Union[str, "os.PathLike[str]"]] = None,
    force: bool = False,
) -> Dict[str, Any]:
    """Every object x combination x seed: ``adaptigrip bench --json``'s report."""

def bench_hil(
    combinations: Optional[Sequence[str]] = None,
    *,
    scenario: Optional[ScenarioArg] = None,
    objects: Optional[Sequence[str]] = None,
    conditions: Optional[ConditionsArg] = None,
    duration_s: Optional[float] = None,
    seeds: int = 1,
    seed: Optional[int] = None,
    mode: str = "onboard",
    jobs: Optional[int] = None,
) -> Dict[str, Any]:
    """The benchmark with the firmware in the loop under QEMU: ``adaptigrip bench --hil --json``'s report."""

def grasp(
    combinations: Optional[Sequence[CombinationArg]] = None,
    *,
    names: Optional[Sequence[str]] = None,
    scenario: Optional[ScenarioArg] = None,
    duration_s: Optional[float] = None,
    lift_acceleration_m_s2: Optional[float] = None,
    seed: Optional[int] = None,
) -> Dict[str, Any]:
    """The grasp-and-lift test: ``adaptigrip grasp --json``'s rows, settings and conditions."""

def stability(
    delay_steps: int = 0,
    gains: Optional[Union[Tuple[float, float], str]] = None,
    lag: Optional[Sequence[float]] = None,
) -> Dict[str, Any]:
    """The PI's stability analysis: ``adaptigrip stability --delay-steps D --gains P,I --json``,
    or with ``lag=(delay_ms, bandwidth_hz[, velocity_lag_ms])`` ``--lag`` (``gains="lag"``: the
    gains designed for it; ``"h2"``: ``pi:h2``'s)."""

def identify(recording: Union[Dict[str, Any], str, "os.PathLike[str]"]) -> Dict[str, Any]:
    """The rig that recorded a run (a ``trace`` dict or a ``run.mcap`` path): ``adaptigrip
    identify --json``, plus ``conditions_toml``."""

def objects() -> List[Dict[str, Any]]:
    """The built-in objects, as dicts of their ``[[object]]`` tables."""

def check_convergence(
    estimator: PartArg,
    controller: Optional[PartArg] = None,
    *,
    objects: str = "linear",
    cases: int = 32,
    seed: int = 0,
    tolerance_n: float = 0.01,
    target_n: float = 3.0,
    duration_s: float = 20.0,
) -> Dict[str, Any]:
    """The convergence property over random objects (proptest); raises ConvergenceError."""

def run_emulated(
    combination: CombinationArg,
    *,
    mode: str = "host",
    firmware: Optional[Union[str, "os.PathLike[str]"]] = None,
    duration_s: float = 10.0,
    scenario: Optional[ScenarioArg] = None,
    out: Optional[Union[str, "os.PathLike[str]"]] = None,
) -> Dict[str, Any]:
    """A combination on the firmware under QEMU: the run's report, ``"succeeded"`` and ``"trace"``;
    with ``out``, its ``report.json``, ``trace.csv`` and ``run.mcap`` written there (a failed run's too)."""
