"""Bad input in the optimiser's schema additions: schedule, min_gpus, priority.

Each case breaks one field of the packaged fleet and must give one message naming the file,
the field path (without pydantic's union tag) and the value, through the library and the CLI.
"""

from __future__ import annotations

import pytest
import yaml
from typer.testing import CliRunner

import advisor
from advisor.case import load_case
from advisor.cli import app

runner = CliRunner()


def fleet_data() -> dict:
    return yaml.safe_load(advisor.packaged_cases()["fleet"].read_text())


def put(path: list, value):
    def edit(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        if value is DELETE:
            del node[path[-1]]
        else:
            node[path[-1]] = value

    return edit


DELETE = object()

CASES = [
    # (id, edit, field path, value shown or None, words)
    ("kind-unknown", put(["jobs", 0, "schedule", "kind"], "warp"), "jobs[0].schedule", None, "tag"),
    (
        "steps-reversed",
        put(["jobs", 0, "schedule", "steps"], [14, 3]),
        "jobs[0].schedule.steps",
        "[14, 3]",
        "fewest",
    ),
    (
        "steps-one",
        put(["jobs", 0, "schedule", "steps"], [3]),
        "jobs[0].schedule.steps",
        "[3]",
        "at least 2",
    ),
    (
        "steps-fraction",
        put(["jobs", 0, "schedule", "steps"], [3.5, 14]),
        "jobs[0].schedule.steps[0]",
        "3.5",
        "integer",
    ),
    (
        "requested-outside",
        put(["jobs", 0, "schedule", "requested_steps"], 20),
        "jobs[0].schedule.requested_steps",
        "20",
        "within steps",
    ),
    (
        "accumulation-with-period",
        put(["jobs", 0, "iteration_period_s"], 3.0),
        "jobs[0].iteration_period_s",
        "3.0",
        "derived",
    ),
    (
        "micro-batch-zero",
        put(["jobs", 0, "schedule", "micro_batch_s"], 0),
        "jobs[0].schedule.micro_batch_s",
        "0",
        "greater than 0",
    ),
    (
        "option-duty",
        put(["jobs", 1, "schedule", "options", 0, "duty"], 1.2),
        "jobs[1].schedule.options[0].duty",
        "1.2",
        "less than 1",
    ),
    (
        "option-throughput",
        put(["jobs", 1, "schedule", "options", 0, "throughput"], -1),
        "jobs[1].schedule.options[0].throughput",
        "-1",
        "greater than 0",
    ),
    (
        "options-empty",
        put(["jobs", 1, "schedule", "options"], []),
        "jobs[1].schedule.options",
        "[]",
        "at least 1",
    ),
    ("min-above-gpus", put(["jobs", 2, "min_gpus"], 60000), "jobs[2].min_gpus", "60000", "exceeds"),
    ("min-negative", put(["jobs", 2, "min_gpus"], -5), "jobs[2].min_gpus", "-5", "greater"),
    ("priority-zero", put(["jobs", 2, "priority"], 0), "jobs[2].priority", "0", "greater than 0"),
    (
        "padding-below-request",
        put(["jobs", 3, "schedule", "max_iteration_period_s"], 2.0),
        "jobs[3].schedule.max_iteration_period_s",
        "2.0",
        "at least",
    ),
    (
        "padding-typo",
        put(["jobs", 3, "schedule", "max_period_s"], 5.0),
        "jobs[3].schedule.max_period_s",
        None,
        "unknown key",
    ),
    (
        "period-missing",
        put(["jobs", 2, "iteration_period_s"], DELETE),
        "jobs[2].iteration_period_s",
        None,
        "missing",
    ),
]


@pytest.mark.parametrize(
    ("edit", "field", "value", "words"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_schedule_fields(tmp_path, edit, field, value, words):
    data = fleet_data()
    edit(data)
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(advisor.CaseError) as info:
        load_case(path)
    message = str(info.value)
    assert f"{path}: {field}: " in message
    assert words in message
    if value is not None:
        assert f"(got {value})" in message
    assert ".accumulation." not in message
    assert ".options.options" not in message
    res = runner.invoke(app, ["optimize", str(path)])
    assert res.exit_code == 2
    assert res.stdout == ""
    assert "Traceback" not in res.output


def test_whole_float_steps_are_accepted(tmp_path):
    data = fleet_data()
    data["jobs"][0]["schedule"]["steps"] = [3.0, 14.0]
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(data))
    assert load_case(path).jobs[0].schedule.steps == [3, 14]
