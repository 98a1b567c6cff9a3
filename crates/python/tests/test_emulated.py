"""A Python estimator in host mode on the firmware under QEMU: the host loop calls it every
10 ms and sends the velocity command over the link (`make firmware` builds the images,
`make qemu` installs qemu-system-arm; `make python-test` does both first)."""

import json
import math
import re

import pytest

import adaptigrip
from conftest import Boom, BreaksAfter, Ema


def test_a_python_estimator_runs_in_host_mode_on_the_emulated_gripper():
    report = adaptigrip.run_emulated(adaptigrip.Combination(Ema, "pi", name="ema+pi"), mode="host", duration_s=6)
    assert report["succeeded"], report["failures"]
    assert report["combo"] == "ema+pi" and report["mode"] == "host"
    trace = report["trace"]
    tracking = trace["phase"].count("tracking")
    assert tracking >= 0.9 * 600
    metrics = report["metrics"]
    assert metrics["asymptotic_error_n"] < 0.15
    # At the top too, where simulate has them.
    assert all(report[key] == value for key, value in metrics.items())
    assert math.isfinite(metrics["max_force_n"]) and metrics["max_force_n"] < report["max_force_limit_n"]
    # The estimate the loop used is the Python one's: an EMA moves in steps of alpha.
    k = trace["stiffness_estimate_n_per_mm"]
    assert k[0] == 1.0 and len(set(k.tolist())) > 10


def test_an_exception_on_the_gripper_stops_it_and_is_raised():
    with pytest.raises(adaptigrip.PartError) as info:
        adaptigrip.run_emulated(adaptigrip.Combination(Boom), mode="host", duration_s=6)
    assert "Boom.update raised ZeroDivisionError" in str(info.value)
    assert "the gripper was stopped" in str(info.value)
    assert isinstance(info.value.__cause__, ZeroDivisionError)


def test_a_broken_estimate_on_the_gripper_stops_it_and_fails_the_run(tmp_path):
    with pytest.raises(adaptigrip.DeviceError, match="the estimator returned k̂ = NaN N/mm"):
        adaptigrip.run_emulated(
            adaptigrip.Combination(BreaksAfter(math.nan), "pi"), mode="host", duration_s=4, out=tmp_path
        )
    # What it recorded is written, and reads as the failure it was.
    written = json.loads((tmp_path / "report.json").read_text())
    assert written["succeeded"] is False
    assert "NaN" in written["error"]
    assert (tmp_path / "trace.csv").stat().st_size > 0 and (tmp_path / "run.mcap").stat().st_size > 0


def test_an_onboard_run_writes_its_files_as_the_command_line_does(tmp_path):
    report = adaptigrip.run_emulated("lsm+pi", mode="onboard", duration_s=3, out=tmp_path / "run1")
    assert report["succeeded"], report["failures"]
    written = json.loads((tmp_path / "run1" / "report.json").read_text())
    assert written["succeeded"] is True and written["combo"] == "lsm+pi"
    assert written["device_record"]["design"] == report["device_record"]["design"]
    assert written["asymptotic_error_n"] == pytest.approx(report["asymptotic_error_n"])
    assert (tmp_path / "run1" / "run.mcap").stat().st_size > 0
    rows = (tmp_path / "run1" / "trace.csv").read_text().splitlines()
    assert len(rows) > 250


@pytest.mark.parametrize("mode", ["host", "split", "onboard"])
def test_what_the_gripper_cannot_honour_is_a_value_error_before_anything_boots(tmp_path, mode):
    # The image does not exist: a check after the image search would raise DeviceError.
    missing = tmp_path / "none.elf"
    for duration_s, needle in [(0.001, "at least 10"), (3601.0, "(0, 3600] s"), (50_000.0, "(0, 3600] s")]:
        with pytest.raises(ValueError, match=re.escape(needle)):
            adaptigrip.run_emulated("lsm+pi", mode=mode, firmware=missing, duration_s=duration_s)
    strong = {"reference": {"kind": "step", "before_n": 1.0, "after_n": 19.9, "at_s": 1.0}}
    with pytest.raises(ValueError, match="not below the force limit"):
        adaptigrip.run_emulated("lsm+pi", mode=mode, firmware=missing, duration_s=4, scenario=strong)


def test_a_missing_image_is_a_device_error(tmp_path):
    with pytest.raises(adaptigrip.DeviceError):
        adaptigrip.run_emulated("lsm+pi", mode="onboard", firmware=tmp_path / "none.elf", duration_s=2)


def test_a_designed_combination_runs_onboard_by_parameter_and_names_its_design():
    report = adaptigrip.run_emulated("lsm@lag:15:20+pi:lag:15:20", mode="onboard", duration_s=3)
    assert report["succeeded"], report["failures"]
    design = report["device"]["design"]
    assert design["estimator"] == "lsm"
    assert design["aligned"]["force_delay_s"] == pytest.approx(0.015)
    assert design["aligned"]["force_bandwidth_hz"] == 20.0
    assert design["controller"]["pi"]["feedforward_lead_s"] > 0
    assert report["device_record"]["design"] == design
    with pytest.raises(adaptigrip.DeviceError, match="fixed:K stiffness"):
        adaptigrip.run_emulated("fixed:1e-5+pi", mode="onboard", duration_s=2)
    with pytest.raises(ValueError, match="MiFREN runs in host mode"):
        adaptigrip.run_emulated("lsm+mifren", mode="onboard", duration_s=2)


def test_the_mpc_runs_onboard_by_parameter():
    report = adaptigrip.run_emulated("lsm@lag:15:20+mpc:lag:15:20", mode="onboard", duration_s=3)
    assert report["succeeded"], report["failures"]
    mpc = report["device_record"]["design"]["controller"]["mpc"]
    assert mpc["horizon_steps"] == 20
    assert mpc["compensation"]["force_delay_s"] == pytest.approx(0.015)
    assert report["asymptotic_error_n"] < 0.3


def test_the_bench_in_the_loop_runs_from_python_and_repeats_itself():
    kwargs = dict(objects=["weight", "tofu"], duration_s=4, seeds=1, jobs=2)
    first = adaptigrip.bench_hil(["lsm+pi"], **kwargs)
    assert first["hil"]["mode"] == "onboard" and first["hil"]["ticks"] > 2 * 4000
    rows = {row["object"]: row for row in first["rows"]}
    assert set(rows) == {"weight", "tofu"}
    assert all(row["combo"] == "lsm+pi" and row["asymptotic_error_n"] < 0.5 for row in rows.values())
    # In lockstep with its plant: the same seed gives the same table.
    again = adaptigrip.bench_hil(["lsm+pi"], **kwargs)
    assert [r["asymptotic_error_n"] for r in again["rows"]] == [r["asymptotic_error_n"] for r in first["rows"]]
    with pytest.raises(ValueError, match="mode must be"):
        adaptigrip.bench_hil(["lsm+pi"], mode="remote", **kwargs)
