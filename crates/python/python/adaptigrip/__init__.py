"""adaptigrip from Python: adaptive grasp-force tracking by online generalized-stiffness
estimation, with the Rust closed loop underneath.

The runners (``simulate``, ``bench``, ``grasp``, ``stability``, ``identify``,
``check_convergence``, ``run_emulated``) return plain dicts with the keys and values of the command line's
``--json``, and traces as dicts of numpy arrays named as ``trace.csv``'s columns
(``pandas.DataFrame(result["trace"])``).

Any object with ``update(sample) -> float`` (k̂ in N/mm) and ``reset()`` is an estimator;
any object with ``update(sample, target_force_n, stiffness_n_per_mm) -> float`` (the
velocity command in mm/s) and ``reset()`` is a controller. Pair them, or pair one with a
built-in part by name, in a :class:`Combination`; the Rust loop calls them every period.
An exception they raise stops the loop in that period (an estimator's during the approach
too) and is raised again as :class:`PartError` (the original is its ``__cause__``). An
estimate that is not finite and > 0 fails the run too.
"""

from typing import Protocol

from ._native import (
    AdaptigripError,
    Combination,
    ConvergenceError,
    DeviceError,
    LoopError,
    PartError,
    Sample,
    ScenarioError,
    __version__,
    bench,
    bench_hil,
    check_convergence,
    grasp,
    identify,
    objects,
    run_emulated,
    simulate,
    stability,
)


class Estimator(Protocol):
    """What a Python stiffness estimator provides."""

    def update(self, sample: Sample) -> float:
        """The estimate k̂ in N/mm after ``sample``."""
        ...

    def reset(self) -> None:
        """Forget everything: the loop calls it before a run."""
        ...


class Controller(Protocol):
    """What a Python force controller provides."""

    def update(self, sample: Sample, target_force_n: float, stiffness_n_per_mm: float) -> float:
        """The velocity command in mm/s for the next period."""
        ...

    def reset(self) -> None:
        """Forget everything: the loop calls it before a run."""
        ...


__all__ = [
    "AdaptigripError",
    "Combination",
    "ConvergenceError",
    "Controller",
    "DeviceError",
    "Estimator",
    "LoopError",
    "PartError",
    "Sample",
    "ScenarioError",
    "__version__",
    "bench",
    "bench_hil",
    "check_convergence",
    "grasp",
    "objects",
    "identify",
    "run_emulated",
    "simulate",
    "stability",
]
