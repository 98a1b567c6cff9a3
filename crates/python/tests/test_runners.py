"""The runners from Python give the command line's figures for the same inputs."""

import math

import numpy as np
import pytest

import adaptigrip

SIM_KEYS = ["object", "combo", "asymptotic_error_n", "probing_time_s", "settled", "max_force_n",
            "overshoot_n", "rmse_n", "approach_s", "conditions", "reference"]


@pytest.mark.parametrize("gains,flag", [((1.0, 0.5), "1,0.5"), ("h2", "h2"), ("lag", "lag")])
def test_stability_on_a_lag_gives_the_command_lines_analysis(cli, gains, flag):
    mine = adaptigrip.stability(gains=gains, lag=(15, 20))
    theirs = cli("stability", "--lag", "15:20", "--gains", flag, "--json")
    assert mine == theirs
    # The paper's gains are unstable on this lag; the designed ones are not.
    assert mine["stable"] == (gains != (1.0, 0.5))


def test_stability_refuses_a_bad_lag_naming_it():
    with pytest.raises(ValueError, match="delay_ms"):
        adaptigrip.stability(lag=(-1, 20))
    with pytest.raises(ValueError, match="needs lag"):
        adaptigrip.stability(gains="lag")


def test_identify_gives_the_command_lines_values_from_a_recording(cli, tmp_path):
    out = tmp_path / "run"
    cli("simulate", "--object", "linear_1", "--combo", "kalman@lag+pi:lag", "--conditions", "rig",
        "--duration", "20", "--identify", "--out", str(out))
    theirs = cli("identify", "--log", str(out / "trace.csv"), "--json")
    from_mcap = adaptigrip.identify(out / "run.mcap")
    assert from_mcap.pop("conditions_toml").startswith("[conditions]")
    assert from_mcap == theirs
    # The same rows as a dict of columns (what a `trace` dict holds) identify the same way.
    import csv
    with open(out / "trace.csv") as f:
        rows = list(csv.DictReader(f))
    columns = {k: [float(r[k]) for r in rows]
               for k in ["sample_time_s", "force_n", "position_mm", "velocity_command_mm_s"]}
    from_dict = adaptigrip.identify(columns)
    from_dict.pop("conditions_toml")
    assert from_dict == theirs
    with pytest.raises(ValueError, match="velocity_command_mm_s"):
        adaptigrip.identify({"time_s": [0.0], "force_n": [0.0], "position_mm": [0.0]})


@pytest.mark.parametrize("combo", ["lsm+pi", "kalman+pi", "lstm+pi"])
def test_simulate_gives_the_command_lines_figures(cli, combo):
    mine = adaptigrip.simulate("tofu", combo, duration_s=8, seed=3)
    theirs = cli("simulate", "--object", "tofu", "--combo", combo, "--duration", "8", "--seed", "3", "--json")
    assert {k: mine[k] for k in SIM_KEYS} == theirs


def test_the_trace_holds_every_sample_as_trace_csv_does(cli, tmp_path):
    mine = adaptigrip.simulate("cake", "lsm+pi", duration_s=5, seed=1, out=tmp_path / "py")
    cli("simulate", "--object", "cake", "--combo", "lsm+pi", "--duration", "5", "--seed", "1",
        "--out", str(tmp_path / "cli"))
    # Both wrote the same trace, byte for byte.
    assert (tmp_path / "py" / "trace.csv").read_bytes() == (tmp_path / "cli" / "trace.csv").read_bytes()
    trace = mine["trace"]
    lines = (tmp_path / "cli" / "trace.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert len(trace["force_n"]) == len(lines) - 1
    assert set(header) == set(trace)
    column = header.index("stiffness_estimate_n_per_mm")
    recorded = np.array([float(line.split(",")[column]) for line in lines[1:]])
    assert np.array_equal(recorded, trace["stiffness_estimate_n_per_mm"])
    phases = trace["phase"]
    approach = phases.count("approach")
    assert approach > 0 and phases[approach:] == ["tracking"] * (len(phases) - approach)
    assert np.all(trace["time_s"][:approach] < 0) and trace["time_s"][approach] == 0.0
    assert int(round(5 / 0.01)) == len(phases) - approach


def test_bench_gives_the_command_lines_report(cli):
    mine = adaptigrip.bench(["lsm+pi", "kalman+pi", "fixed:5+pi"], duration_s=8, seeds=2)
    theirs = cli("bench", "--combos", "lsm+pi,kalman+pi,fixed:5+pi", "--duration", "8", "--seeds", "2", "--json")
    assert mine == theirs
    assert len(mine["rows"]) == 14 * 3


def test_grasp_gives_the_command_lines_rows(cli):
    mine = adaptigrip.grasp(["lsm+pi", "fixed:0.8+pi"], names=["goose_egg", "cake"], duration_s=6)
    theirs = cli("grasp", "--combos", "lsm+pi,fixed:0.8+pi", "--names", "goose_egg,cake", "--duration", "6", "--json")
    assert mine == theirs


@pytest.mark.parametrize("delay, gains", [(0, (1.0, 0.5)), (1, (0.5, 0.1)), (2, (1.0, 0.5))])
def test_stability_gives_the_command_lines_analysis(cli, delay, gains):
    mine = adaptigrip.stability(delay, gains)
    theirs = cli("stability", "--delay-steps", str(delay), "--gains", f"{gains[0]},{gains[1]}", "--json")
    if delay == 0 and gains == (1.0, 0.5):
        # The paper's case prints its own figures and the delayed analysis under "delayed".
        theirs = theirs["delayed"]
    assert mine == theirs
    if delay == 0:
        lo, hi = mine["contraction_interval"]
        assert math.isclose(lo, (3 - math.sqrt(3)) / 2, abs_tol=1e-6)
        assert math.isclose(hi, (3 + math.sqrt(3)) / 2, abs_tol=1e-6)


def test_objects_come_from_the_library_toml_or_dicts(tmp_path):
    names = [o["name"] for o in adaptigrip.objects()]
    assert "tofu" in names and "linear_1" in names
    spring = {"name": "my_spring", "model": "linear", "stiffness_n_per_mm": 1.0}
    from_dict = adaptigrip.simulate(spring, "lsm+pi", duration_s=5)
    from_library = adaptigrip.simulate("linear_1", "lsm+pi", duration_s=5)
    assert from_dict["object"] == "my_spring"
    assert from_dict["asymptotic_error_n"] == from_library["asymptotic_error_n"]
    toml = '[conditions]\nduration_s = 5.0\n\n[[object]]\nname = "my_spring"\nmodel = "linear"\nstiffness_n_per_mm = 1.0\n'
    (tmp_path / "s.toml").write_text(toml)
    for scenario in (toml, tmp_path / "s.toml", str(tmp_path / "s.toml")):
        r = adaptigrip.simulate("my_spring", "lsm+pi", scenario=scenario)
        assert r["asymptotic_error_n"] == from_library["asymptotic_error_n"]
    rig = adaptigrip.simulate("linear_1", "lsm+pi", duration_s=5, conditions="rig")
    assert rig["conditions"]["force_delay_s"] > 0
    mine = adaptigrip.simulate("linear_1", "lsm+pi", conditions={"duration_s": 5.0, "force_noise_n": 0.0})
    assert mine["conditions"]["force_noise_n"] == 0.0


def test_bad_input_is_named():
    with pytest.raises(adaptigrip.ScenarioError, match='no object "nope"'):
        adaptigrip.simulate("nope", "lsm+pi")
    with pytest.raises(adaptigrip.ScenarioError, match="stiffness_n_per_mm"):
        adaptigrip.simulate({"name": "s", "model": "linear", "stiffness_n_per_mm": -1.0}, "lsm+pi")
    with pytest.raises(adaptigrip.ScenarioError, match="duration_s"):
        adaptigrip.simulate("tofu", "lsm+pi", duration_s=-1)
    with pytest.raises(adaptigrip.ScenarioError, match="syntax"):
        adaptigrip.simulate("tofu", "lsm+pi", scenario="[[object]\nname = ")
    with pytest.raises(ValueError, match="unknown controller"):
        adaptigrip.simulate("tofu", "lsm+pid")
    with pytest.raises(TypeError, match="combination"):
        adaptigrip.simulate("tofu", 42)
    with pytest.raises(ValueError, match="seeds"):
        adaptigrip.bench(["lsm+pi"], seeds=0)


def test_bad_numbers_are_named_with_their_range():
    # A NaN in a dict names its key (not JSON's column), and a negative count is a
    # ValueError with the range, not a bare OverflowError.
    with pytest.raises(adaptigrip.ScenarioError, match="key `stiffness_n_per_mm` is NaN"):
        adaptigrip.simulate({"name": "s", "model": "linear", "stiffness_n_per_mm": float("nan")}, "lsm+pi")
    with pytest.raises(adaptigrip.ScenarioError, match="key `conditions.force_noise_n` is inf"):
        adaptigrip.bench(["lsm+pi"], scenario={"conditions": {"force_noise_n": float("inf")}})
    with pytest.raises(ValueError, match=r"seeds must be a whole number in \[1, 1000\], got -3"):
        adaptigrip.bench(["lsm+pi"], seeds=-3)
    with pytest.raises(ValueError, match="seed must be a whole number >= 0, got -1"):
        adaptigrip.simulate("tofu", "lsm+pi", seed=-1)
    with pytest.raises(ValueError, match="seed must be a whole number >= 0, got -1"):
        adaptigrip.grasp(["lsm+pi"], names=["cake"], seed=-1)
    with pytest.raises(ValueError, match=r"delay_steps must be a whole number in \[0, 20\] control periods, got -1"):
        adaptigrip.stability(delay_steps=-1)
