"""Every run.mcap that simulate, grasp and run write (from the command line, and from
Python's simulate) is read by the `mcap` library with the right channels, schemas, message
counts and time range, and holds trace.csv's rows."""

import csv
import json
import pathlib

import pytest
from mcap.reader import make_reader

import adaptigrip

ROW_TOPICS = {
    "/force": ("adaptigrip.Force", ["force_n", "target_force_n", "tangential_force_n"]),
    "/position": ("adaptigrip.Position", ["position_mm"]),
    "/stiffness": ("adaptigrip.Stiffness", ["stiffness_estimate_n_per_mm", "true_stiffness_n_per_mm"]),
    "/command": ("adaptigrip.Command", ["velocity_command_mm_s"]),
}


def check_recording(directory: pathlib.Path, source: str, combination: str):
    """Checks directory/run.mcap against directory/trace.csv; returns its metadata."""
    with open(directory / "trace.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    with open(directory / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        messages = [(schema, channel, message) for schema, channel, message in reader.iter_messages()]

    # Channels and schemas: one JSON-schema channel per signal group, and the events.
    topics = {c.topic: c for c in summary.channels.values()}
    assert set(topics) == set(ROW_TOPICS) | {"/events"}
    for topic, channel in topics.items():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "json"
        assert schema.encoding == "jsonschema"
        assert json.loads(schema.data)["type"] == "object"
        if topic in ROW_TOPICS:
            name, fields = ROW_TOPICS[topic]
            assert schema.name == name
            assert set(fields) <= set(json.loads(schema.data)["properties"])

    # Counts: one message per trace row on every row channel; start, contact and end at least.
    counts = summary.statistics.channel_message_counts
    by_topic = {topics_by_id: counts.get(cid, 0) for cid, topics_by_id in
                ((cid, c.topic) for cid, c in summary.channels.items())}
    for topic in ROW_TOPICS:
        assert by_topic[topic] == len(rows), topic
    assert by_topic["/events"] >= 3
    assert summary.statistics.message_count == len(messages)

    # Time range: the run clock, 0 at the approach's start; contact at approach_s.
    run = metadata["adaptigrip.run"]
    approach_s = float(run["approach_s"])
    times = [m.log_time for _, _, m in messages]
    assert summary.statistics.message_start_time == min(times) == 0
    assert summary.statistics.message_end_time == max(times)
    force = [(c, m) for _, c, m in messages if c.topic == "/force"]
    for row, (_, message) in zip(rows, force):
        body = json.loads(message.data)
        assert body["phase"] == row["phase"]
        assert body["force_n"] == float(row["force_n"])
        expected_ns = round((approach_s + float(row["time_s"])) * 1e9)
        assert abs(message.log_time - expected_ns) <= 1
    assert [m.log_time for _, m in force] == sorted(m.log_time for _, m in force)
    kinds = [json.loads(m.data)["kind"] for _, c, m in messages if c.topic == "/events"]
    assert kinds[0] == "run_start" and "contact" in kinds and kinds[-1] == "run_end"

    assert run["source"] == source
    assert run["combination"] == combination
    assert run["adaptigrip_version"] == adaptigrip.__version__
    assert int(run["steps"]) == sum(r["phase"] == "tracking" for r in rows)
    return run


def test_simulate_from_python_and_the_command_line_write_readable_recordings(cli, tmp_path, repo):
    adaptigrip.simulate("tofu", adaptigrip.Combination("lsm", "pi"), duration_s=4, out=tmp_path / "py")
    check_recording(tmp_path / "py", "simulate", "lsm+pi")
    cli("simulate", "--object", "cake", "--combo", "lstm+pi", "--duration", "4", "--out", str(tmp_path / "cli"))
    run = check_recording(tmp_path / "cli", "simulate", "lstm+pi")
    model = json.loads((repo / "models" / "lstm.json").read_text())
    assert run["model_sha256"] == model["model_sha256"]
    assert json.loads(run["conditions"])["duration_s"] == 4.0


def test_grasp_writes_a_recording_per_grasp(cli, tmp_path):
    cli("grasp", "--names", "goose_egg,cake", "--combos", "lsm+pi", "--duration", "4", "--out", str(tmp_path))
    directories = sorted(p.parent for p in tmp_path.glob("*/*/run.mcap"))
    assert [d.parent.name for d in directories] == ["cake", "goose_egg"]
    for d in directories:
        check_recording(d, "grasp", "lsm+pi")


@pytest.mark.parametrize("mode", ["host", "onboard"])
def test_a_run_on_the_emulated_gripper_writes_a_recording(cli, tmp_path, mode):
    cli("run", "--emulated", "--combo", "lsm+pi", "--mode", mode, "--duration", "3", "--out", str(tmp_path))
    run = check_recording(tmp_path, "run", "lsm+pi")
    assert run["mode"] == mode
    firmware = json.loads(run["firmware"])
    # The built-in image: host mode runs the parts here; onboard it ran lsm+pi's design.
    assert firmware["takes_design"]
    if mode == "onboard":
        assert firmware["design"]["estimator"] == "lsm"
        assert firmware["design"]["controller"]["pi"]["p"] == 1.0
