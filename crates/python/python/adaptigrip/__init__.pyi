from typing import Protocol

from ._native import (
    AdaptigripError as AdaptigripError,
    Combination as Combination,
    ConvergenceError as ConvergenceError,
    DeviceError as DeviceError,
    LoopError as LoopError,
    PartError as PartError,
    Sample as Sample,
    ScenarioError as ScenarioError,
    __version__ as __version__,
    bench as bench,
    bench_hil as bench_hil,
    check_convergence as check_convergence,
    grasp as grasp,
    objects as objects,
    run_emulated as run_emulated,
    simulate as simulate,
    stability as stability,
)

class Estimator(Protocol):
    def update(self, sample: Sample) -> float:
        """k̂ in N/mm, finite and > 0: any other value fails the run (``LoopError``, or
        ``DeviceError`` on the gripper) naming it and its time."""
    def reset(self) -> None: ...

class Controller(Protocol):
    def update(self, sample: Sample, target_force_n: float, stiffness_n_per_mm: float) -> float: ...
    def reset(self) -> None: ...
