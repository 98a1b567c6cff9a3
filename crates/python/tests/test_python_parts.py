"""Python estimators and controllers inside the Rust loop: simulated, benched, property-
tested, and their exceptions."""

import math
import re
import threading

import pytest

import adaptigrip
from conftest import Boom, BreaksAfter, Ema, PythonPi


def test_an_ema_estimator_in_python_is_benched_beside_lsm_pi(cli):
    ema = adaptigrip.Combination(Ema, "pi", name="ema+pi")
    report = adaptigrip.bench(["lsm+pi", ema], duration_s=8, seeds=3)
    rows = {(r["object"], r["combo"]): r for r in report["rows"]}
    assert len(rows) == 14 * 2
    averages = {a["combo"]: a for a in report["averages"]}
    assert set(averages) == {"lsm+pi", "ema+pi"}
    # The Python part does not disturb its neighbour: lsm+pi's figures are the command line's.
    theirs = cli("bench", "--combos", "lsm+pi", "--duration", "8", "--seeds", "3", "--json")
    assert [r for r in report["rows"] if r["combo"] == "lsm+pi"] == theirs["rows"]
    # The EMA tracks every object: a finite error on each, of the order of the LSM's.
    for (name, combo), row in rows.items():
        assert math.isfinite(row["asymptotic_error_n"]), (name, combo)
    assert averages["ema+pi"]["asymptotic_error_n"] < 3 * averages["lsm+pi"]["asymptotic_error_n"]


def test_an_instance_is_copied_for_every_run_of_a_bench():
    ema = Ema(alpha=0.2)
    report = adaptigrip.bench([adaptigrip.Combination(ema, "pi")], objects=["tofu", "cake"], duration_s=5, seeds=2)
    assert len(report["rows"]) == 2
    # The instance itself was never run: every run had its own copy.
    assert ema.last is None
    # simulate runs the instance it is given, so its state can be looked at afterwards.
    adaptigrip.simulate("tofu", adaptigrip.Combination(ema, "pi"), duration_s=5)
    assert ema.last is not None


def test_a_python_controller_tracks_as_the_built_in_pi_does():
    mine = adaptigrip.simulate("linear_1", adaptigrip.Combination("lsm", PythonPi), duration_s=8)
    builtin = adaptigrip.simulate("linear_1", "lsm+pi", duration_s=8)
    assert mine["combo"] == "lsm+PythonPi"
    assert mine["settled"]
    assert mine["asymptotic_error_n"] < 0.1
    assert abs(mine["asymptotic_error_n"] - builtin["asymptotic_error_n"]) < 0.25 * builtin["asymptotic_error_n"]
    # Both parts in Python.
    both = adaptigrip.simulate("tofu", (Ema, PythonPi), duration_s=8)
    assert both["combo"] == "Ema+PythonPi" and both["settled"]


class NotAFloat(Ema):
    def update(self, sample):
        return "stiff"


class BadReset(Ema):
    def reset(self):
        super().reset()
        if hasattr(self, "started"):
            raise RuntimeError("cannot reset twice")
        self.started = True


class SlowBoom:
    def reset(self):
        pass

    def update(self, sample, target_force_n, stiffness_n_per_mm):
        if sample.time_s > 2.0:
            raise KeyError("controller gave up")
        return 2.0


def test_an_exception_stops_the_loop_and_is_raised_naming_the_call():
    with pytest.raises(adaptigrip.PartError) as info:
        adaptigrip.simulate("tofu", adaptigrip.Combination(Boom), duration_s=8)
    message = str(info.value)
    assert "Boom.update raised ZeroDivisionError: boom at 1 N" in message
    # The adapter's NaN answer is a broken estimate: the loop stopped in that period.
    assert "the estimator returned k̂ = NaN N/mm" in message
    assert isinstance(info.value.__cause__, ZeroDivisionError)
    assert isinstance(info.value, adaptigrip.LoopError)


def test_a_wrong_return_type_is_the_loops_error():
    with pytest.raises(adaptigrip.PartError, match="NotAFloat.update raised TypeError"):
        adaptigrip.simulate("tofu", adaptigrip.Combination(NotAFloat), duration_s=3)


def test_an_exception_in_reset_or_a_controller_is_the_loops_error():
    with pytest.raises(adaptigrip.PartError, match="SlowBoom.update raised KeyError"):
        adaptigrip.simulate("tofu", adaptigrip.Combination("lsm", SlowBoom), duration_s=5)
    part = BadReset()  # reset once already, by __init__
    with pytest.raises(adaptigrip.PartError, match="BadReset.reset raised RuntimeError"):
        adaptigrip.simulate("tofu", adaptigrip.Combination(part), duration_s=3)


def test_an_exception_in_a_bench_on_many_threads_neither_hangs_nor_panics():
    outcome = []

    def run():
        try:
            adaptigrip.bench(["lsm+pi", adaptigrip.Combination(Boom)], duration_s=5, seeds=2)
            outcome.append("no error")
        except BaseException as error:  # handed to the test's thread below
            outcome.append(error)

    # A daemon thread, so that a hang fails this test instead of blocking pytest's exit.
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout=300)
    assert outcome, "the bench hung"
    error = outcome[0]
    assert isinstance(error, adaptigrip.PartError), error
    assert "Boom.update raised ZeroDivisionError" in str(error)
    assert 'Boom+pi on "' in str(error)  # the error of one of its runs, not lsm+pi's


class RaisesAtOnce(Ema):
    def update(self, sample):
        raise ValueError("no estimate yet")


def test_an_exception_during_the_approach_stops_the_run_in_that_period():
    with pytest.raises(adaptigrip.PartError, match="RaisesAtOnce.update raised ValueError: no estimate yet") as info:
        adaptigrip.simulate("tofu", adaptigrip.Combination(RaisesAtOnce), duration_s=5)
    # The estimator's first call, at the approach's first sample: nothing waits for contact.
    assert "the estimator returned k̂ = NaN N/mm at t = 0 s" in str(info.value)


def test_an_exception_in_a_grasp_is_the_loops_error():
    with pytest.raises(adaptigrip.PartError, match="Boom.update raised ZeroDivisionError"):
        adaptigrip.grasp(["fixed:5+pi", adaptigrip.Combination(Boom)], names=["cake"], duration_s=4)


def test_a_built_in_lstm_beside_a_python_controller_runs_on_the_benchs_runtime():
    report = adaptigrip.bench(
        [adaptigrip.Combination("lstm", "pi", name="by-parts"), "lstm+pi", adaptigrip.Combination("lstm", PythonPi)],
        objects=["tofu", "cake"], duration_s=5)
    errors = {}
    for row in report["rows"]:
        errors.setdefault(row["combo"], []).append(row["asymptotic_error_n"])
    # Named by parts, the built-in lstm is the native network, as in "lstm+pi": the same figures.
    assert errors["by-parts"] == errors["lstm+pi"]
    assert len(errors["lstm+PythonPi"]) == 2
    assert all(e < 0.2 for e in errors["lstm+PythonPi"])


def test_a_keyboard_interrupt_in_a_part_is_not_wrapped():
    class Interrupted(Ema):
        def update(self, sample):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        adaptigrip.simulate("tofu", adaptigrip.Combination(Interrupted), duration_s=3)


def test_a_part_without_update_is_refused_where_it_is_given():
    class NoUpdate:
        def reset(self):
            pass

    with pytest.raises(TypeError, match="estimator NoUpdate has no update"):
        adaptigrip.Combination(NoUpdate)


def test_check_convergence_passes_a_good_estimator_and_shrinks_a_bad_one():
    report = adaptigrip.check_convergence(Ema, cases=16, seed=7)
    assert report["converged"] and report["cases"] == 16
    assert report["max_tail_error_n"] < 0.01
    generalized = adaptigrip.check_convergence(Ema, objects="generalized", cases=8, tolerance_n=0.05)
    assert generalized["cases"] == 8

    class Biased:
        """η = 0.5 of the truth: below the constant-η stable bound 0.625."""

        def reset(self):
            pass

        def update(self, sample):
            return 0.5 * (sample.true_stiffness_n_per_mm or 1.0)

    with pytest.raises(adaptigrip.ConvergenceError, match="minimal failing case: linear object"):
        adaptigrip.check_convergence(Biased, cases=16)
    with pytest.raises(adaptigrip.PartError, match="Boom.update"):
        adaptigrip.check_convergence(Boom, cases=4)


@pytest.mark.parametrize("value, printed", [(math.nan, "NaN"), (math.inf, "inf"), (0.0, "0"), (-1.0, "-1")])
def test_a_broken_estimate_fails_the_run_naming_the_value(value, printed):
    # Returned, not raised: nothing holds the previous estimate in its place, and no figure
    # of the run is reported.
    combo = adaptigrip.Combination(BreaksAfter(value), "pi", name="broken+pi")
    expected = re.escape(f"the estimator returned k̂ = {printed} N/mm at t = ")
    with pytest.raises(adaptigrip.LoopError, match=expected):
        adaptigrip.simulate("tofu", combo, duration_s=4)
    with pytest.raises(adaptigrip.LoopError, match=expected):
        adaptigrip.bench([combo], objects=["tofu", "cake"], duration_s=4, seeds=1)
