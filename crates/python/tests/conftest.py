"""Shared helpers: the command line built from the same checkout (to compare figures with),
and the parts the tests plug into the loop."""

import json
import os
import pathlib
import subprocess

import pytest

import adaptigrip

REPO = pathlib.Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def repo() -> pathlib.Path:
    return REPO


@pytest.fixture(scope="session")
def cli():
    """Runs the `adaptigrip` binary of this checkout (`make python-test` builds it) and
    returns its parsed `--json` output."""
    binary = pathlib.Path(os.environ.get("ADAPTIGRIP_CLI", REPO / "target" / "release" / "adaptigrip"))
    assert binary.is_file(), f"{binary} is missing: `cargo build --release` builds it"

    def run(*args: str):
        done = subprocess.run(
            [str(binary), *args], cwd=REPO, capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, f"adaptigrip {' '.join(args)} failed: {done.stderr}"
        return json.loads(done.stdout) if "--json" in args else done.stdout

    return run


@pytest.fixture(autouse=True)
def at_repo_root(monkeypatch):
    """The shipped model (models/lstm.onnx) and the firmware images are found from the
    checkout's root, as the command line finds them."""
    monkeypatch.chdir(REPO)


class Ema:
    """An estimator written in Python: an exponential moving average of the secant stiffness
    ΔF/Δx between successive samples, kept where the finger moved enough to measure it."""

    def __init__(self, alpha: float = 0.1, start_n_per_mm: float = 1.0):
        self.alpha = alpha
        self.start_n_per_mm = start_n_per_mm
        self.reset()

    def reset(self) -> None:
        self.k_n_per_mm = self.start_n_per_mm
        self.last = None

    def update(self, sample: adaptigrip.Sample) -> float:
        if self.last is not None:
            df = sample.force_n - self.last[0]
            dx = sample.position_mm - self.last[1]
            if abs(dx) > 1e-4 and df > 0.0:
                k = df / dx
                if 0.01 < k < 100.0:
                    self.k_n_per_mm += self.alpha * (k - self.k_n_per_mm)
        self.last = (sample.force_n, sample.position_mm)
        return self.k_n_per_mm


class PythonPi:
    """The paper's stiffness-scaled PI written in Python: v = (K_P e + K_I Σe) / k̂ with
    K_P = 1/T, K_I = 1/(2T), clamped to the velocity limit without integrating while it
    saturates."""

    def __init__(self, period_s: float = 0.01, max_velocity_mm_s: float = 100.0):
        self.kp = 1.0 / period_s
        self.ki = 0.5 / period_s
        self.max_velocity_mm_s = max_velocity_mm_s
        self.reset()

    def reset(self) -> None:
        self.sum_n = 0.0
        self.k = 1.0

    def update(self, sample, target_force_n: float, stiffness_n_per_mm: float) -> float:
        if stiffness_n_per_mm > 0.0:
            self.k = stiffness_n_per_mm
        error = target_force_n - sample.force_n
        v = (self.kp * error + self.ki * (self.sum_n + error)) / self.k
        if abs(v) <= self.max_velocity_mm_s:
            self.sum_n += error
            return v
        return max(-self.max_velocity_mm_s, min(self.max_velocity_mm_s, v))


class Boom(Ema):
    """An estimator that raises once the force passes 1 N."""

    def update(self, sample: adaptigrip.Sample) -> float:
        if sample.force_n > 1.0:
            raise ZeroDivisionError("boom at 1 N")
        return super().update(sample)


class BreaksAfter:
    """An estimator that answers 1 N/mm for the first second, then `value` (NaN, infinite,
    zero or negative: a broken estimate, returned rather than raised)."""

    def __init__(self, value: float) -> None:
        self.value = value

    def reset(self) -> None:
        pass

    def update(self, sample: adaptigrip.Sample) -> float:
        return self.value if sample.time_s > 1.0 else 1.0
