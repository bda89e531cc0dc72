"""Bad input to case loading: every kind gives one clear message, from the library and the command.

Each bad case is the packaged IEEE 39-bus case with one thing broken, written to a temporary file.
Through the library, :func:`advisor.load_case` must raise :class:`advisor.CaseError` naming the
file, the field path (``jobs[0].duty``) and the offending value. Through the command,
``advisor screen FILE`` must print that message on stderr, nothing on stdout, no traceback, and
exit with code 2.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

import advisor
from advisor.cli import app

CASE_FILE = Path(__file__).resolve().parents[1] / "cases" / "ieee39.yaml"
CASE_TEXT = CASE_FILE.read_text(encoding="utf-8")
NO_VALUE = object()  # the problem has no value to show (a missing field, an unknown key)
NAN = float("nan")
INF = float("inf")


# ---- building bad cases ---------------------------------------------------------------------
def _keys(path: str) -> list[str | int]:
    """``"jobs[0].duty"`` -> ``["jobs", 0, "duty"]``."""
    return [
        int(tok[1:-1]) if tok.startswith("[") else tok
        for tok in re.findall(r"\[\d+\]|[^.\[\]]+", path)
    ]


def _parent(data, path: str):
    *head, last = _keys(path)
    for key in head:
        data = data[key]
    return data, last


def put(path: str, value):
    """An edit setting the field at ``path`` (added if absent) to ``value``."""

    def edit(data):
        parent, last = _parent(data, path)
        parent[last] = value

    return edit


def drop(path: str):
    """An edit deleting the field at ``path``."""

    def edit(data):
        parent, last = _parent(data, path)
        assert last in parent or isinstance(parent, list), f"{path} is not in the case"
        del parent[last]

    return edit


def append(path: str, item):
    """An edit appending ``item`` to the list at ``path``."""

    def edit(data):
        parent, last = _parent(data, path)
        parent[last].append(item)

    return edit


def both(*edits):
    """An edit applying several edits in turn."""

    def edit(data):
        for e in edits:
            e(data)

    return edit


GPU_X = {"tdp_w": 700.0, "idle_w": 100.0}


def bad(id, edit, field, value=NO_VALUE, words=""):
    """A bad case: ``edit`` breaks it; the message must name ``field``, ``value`` and ``words``."""
    return pytest.param(edit, field, value, words, id=id)


WRONG_TYPE = [
    bad("gpus-is-text", put("jobs[0].gpus", "many"), "jobs[0].gpus", "many", "valid integer"),
    bad("gpus-is-fraction", put("jobs[0].gpus", 1.5), "jobs[0].gpus", 1.5, "integer"),
    bad("gpus-is-bool", put("jobs[0].gpus", True), "jobs[0].gpus", True, "valid integer"),
    bad("gpus-is-1e5-text", put("jobs[0].gpus", "1e5"), "jobs[0].gpus", "1e5", "integer"),
    bad("harmonics-is-bool", put("harmonics", True), "harmonics", True, "valid integer"),
    bad("duty-is-text", put("jobs[0].duty", "0.8"), "jobs[0].duty", "0.8", "valid number"),
    bad("duty-is-bool", put("jobs[0].duty", True), "jobs[0].duty", True, "valid number"),
    bad(
        "efficiency-is-bool",
        put("sites.bus12.efficiency", True),
        "sites.bus12.efficiency",
        True,
        "valid number",
    ),
    bad("job-name-is-number", put("jobs[0].name", 7), "jobs[0].name", 7, "valid string"),
    bad("site-area-is-number", put("sites.bus12.area", 12), "sites.bus12.area", 12, "string"),
    bad("area-is-number", put("areas.new_england", 28.27), "areas.new_england", 28.27, "dict"),
    bad("areas-is-list", put("areas", ["new_england"]), "areas", ["new_england"], "dict"),
    bad("modes-is-mapping", put("modes", {"a": 1}), "modes", {"a": 1}, "valid list"),
    bad("job-is-text", put("jobs[0]", "frontier"), "jobs[0]", "frontier", "dict"),
    bad("observe-is-text", put("observe", "new_england"), "observe", "new_england", "list"),
    bad("observe-item-is-number", put("observe[0]", 5), "observe[0]", 5, "valid string"),
    bad("between-is-text", put("modes[0].between", "ab"), "modes[0].between", "ab", "list"),
    bad("rule-not-allowed", put("rule", "lines"), "rule", "lines", "'line' or 'envelope'"),
]

OUT_OF_RANGE = [
    bad("gpus-zero", put("jobs[0].gpus", 0), "jobs[0].gpus", 0, "greater than or equal to 1"),
    bad("gpus-negative", put("jobs[0].gpus", -5), "jobs[0].gpus", -5, "greater than or equal"),
    bad("duty-zero", put("jobs[0].duty", 0.0), "jobs[0].duty", 0.0, "greater than 0"),
    bad("duty-one", put("jobs[0].duty", 1.0), "jobs[0].duty", 1.0, "less than 1"),
    bad("duty-above-one", put("jobs[0].duty", 1.5), "jobs[0].duty", 1.5, "less than 1"),
    bad("duty-negative", put("jobs[0].duty", -0.1), "jobs[0].duty", -0.1, "greater than 0"),
    bad(
        "damping-zero",
        put("modes[1].damping_ratio", 0.0),
        "modes[1].damping_ratio",
        0.0,
        "greater than 0",
    ),
    bad(
        "damping-one",
        put("modes[2].damping_ratio", 1.0),
        "modes[2].damping_ratio",
        1.0,
        "less than 1",
    ),
    bad(
        "mode-frequency-zero",
        put("modes[0].frequency_hz", 0),
        "modes[0].frequency_hz",
        0,
        "greater than 0",
    ),
    bad(
        "mode-frequency-negative",
        put("modes[0].frequency_hz", -0.6),
        "modes[0].frequency_hz",
        -0.6,
        "greater than 0",
    ),
    bad(
        "nominal-frequency-zero",
        put("nominal_frequency_hz", 0),
        "nominal_frequency_hz",
        0,
        "greater than 0",
    ),
    bad(
        "max-deviation-negative",
        put("max_deviation_mhz", -50.0),
        "max_deviation_mhz",
        -50.0,
        "greater than 0",
    ),
    bad(
        "iteration-period-zero",
        put("jobs[0].iteration_period_s", 0.0),
        "jobs[0].iteration_period_s",
        0.0,
        "greater than 0",
    ),
    bad(
        "iteration-period-negative",
        put("jobs[0].iteration_period_s", -1.6),
        "jobs[0].iteration_period_s",
        -1.6,
        "greater than 0",
    ),
    bad(
        "scan-period-zero",
        put("scan_periods_s[0]", 0.0),
        "scan_periods_s[0]",
        0.0,
        "greater than 0",
    ),
    bad(
        "kinetic-energy-zero",
        put("areas.new_york.kinetic_energy_gws", 0.0),
        "areas.new_york.kinetic_energy_gws",
        0.0,
        "greater than 0",
    ),
    bad(
        "efficiency-zero",
        put("sites.bus12.efficiency", 0),
        "sites.bus12.efficiency",
        0,
        "greater than 0",
    ),
    bad(
        "efficiency-above-one",
        put("sites.bus12.efficiency", 1.01),
        "sites.bus12.efficiency",
        1.01,
        "less than or equal to 1",
    ),
    bad(
        "tdp-zero",
        put("gpu_models", {"X": {"tdp_w": 0.0, "idle_w": 0.0}}),
        "gpu_models.X.tdp_w",
        0.0,
        "greater than 0",
    ),
    bad(
        "idle-negative",
        put("gpu_models", {"X": {"tdp_w": 700.0, "idle_w": -1.0}}),
        "gpu_models.X.idle_w",
        -1.0,
        "greater than or equal to 0",
    ),
    bad("harmonics-zero", put("harmonics", 0), "harmonics", 0, "greater than or equal to 1"),
    bad("harmonics-too-many", put("harmonics", 1001), "harmonics", 1001, "less than or equal"),
    bad("case-name-empty", put("name", ""), "name", "", "at least 1 character"),
    bad("job-site-empty", put("jobs[0].site", ""), "jobs[0].site", "", "at least 1 character"),
]

NOT_FINITE = [
    bad("duty-nan", put("jobs[0].duty", NAN), "jobs[0].duty", NAN, "finite"),
    bad(
        "damping-nan",
        put("modes[0].damping_ratio", NAN),
        "modes[0].damping_ratio",
        NAN,
        "finite",
    ),
    bad(
        "efficiency-nan",
        put("sites.bus12.efficiency", NAN),
        "sites.bus12.efficiency",
        NAN,
        "finite",
    ),
    bad(
        "kinetic-energy-nan",
        put("areas.new_england.kinetic_energy_gws", NAN),
        "areas.new_england.kinetic_energy_gws",
        NAN,
        "finite",
    ),
    bad("scan-period-nan", put("scan_periods_s[1]", NAN), "scan_periods_s[1]", NAN, "finite"),
    bad(
        "mode-frequency-inf",
        put("modes[0].frequency_hz", INF),
        "modes[0].frequency_hz",
        INF,
        "finite",
    ),
    bad(
        "iteration-period-inf",
        put("jobs[0].iteration_period_s", INF),
        "jobs[0].iteration_period_s",
        INF,
        "finite",
    ),
    bad(
        "max-deviation-minus-inf",
        put("max_deviation_mhz", -INF),
        "max_deviation_mhz",
        -INF,
        "finite",
    ),
    bad("gpus-nan", put("jobs[0].gpus", NAN), "jobs[0].gpus", NAN, "integer"),
]

UNKNOWN_KEY = [
    bad("top-level-typo", put("nmae", "x"), "nmae", words="unknown key"),
    bad("top-level-capitalised", put("Jobs", []), "Jobs", words="unknown key"),
    bad("job-key-typo", put("jobs[0].dutty", 0.5), "jobs[0].dutty", words="unknown key"),
    bad(
        "area-key-typo",
        put("areas.new_york.kinetic_energy", 50.0),
        "areas.new_york.kinetic_energy",
        words="unknown key",
    ),
    bad(
        "mode-key-typo",
        put("modes[1].dampingratio", 0.05),
        "modes[1].dampingratio",
        words="unknown key",
    ),
    bad(
        "site-key-typo",
        put("sites.bus12.effciency", 0.9),
        "sites.bus12.effciency",
        words="unknown key",
    ),
    bad(
        "gpu-model-key-typo",
        put("gpu_models", {"X": {**GPU_X, "tdp": 700.0}}),
        "gpu_models.X.tdp",
        words="unknown key",
    ),
]

MISSING = [
    bad("job-gpus", drop("jobs[0].gpus"), "jobs[0].gpus", words="required field is missing"),
    # given empty (YAML ``iteration_period_s:`` or null) is no period either: once a traceback
    bad(
        "job-period-empty",
        put("jobs[0].iteration_period_s", None),
        "jobs[0].iteration_period_s",
        words="needs a value",
    ),
    bad("job-duty-empty", put("jobs[0].duty", None), "jobs[0].duty", words="needs a value"),
    bad(
        "mode-frequency",
        drop("modes[0].frequency_hz"),
        "modes[0].frequency_hz",
        words="required field is missing",
    ),
    bad("areas", drop("areas"), "areas", words="required field is missing"),
    bad("site-area", drop("sites.bus12.area"), "sites.bus12.area", words="required"),
    bad(
        "gpu-idle",
        put("gpu_models", {"X": {"tdp_w": 700.0}}),
        "gpu_models.X.idle_w",
        words="required field is missing",
    ),
]

STRUCTURE = [
    bad(
        "scan-decreasing",
        put("scan_periods_s", [10.0, 1.0]),
        "scan_periods_s",
        [10.0, 1.0],
        "shortest < longest",
    ),
    bad(
        "scan-equal",
        put("scan_periods_s", [5.0, 5.0]),
        "scan_periods_s",
        [5.0, 5.0],
        "shortest < longest",
    ),
    bad(
        "scan-three-items",
        put("scan_periods_s", [1.0, 2.0, 3.0]),
        "scan_periods_s",
        [1.0, 2.0, 3.0],
        "at most 2 items",
    ),
    bad("scan-one-item", put("scan_periods_s", [1.0]), "scan_periods_s", [1.0], "at least 2"),
    bad(
        "mode-one-group",
        put("modes[0].between", [["new_york"]]),
        "modes[0].between",
        [["new_york"]],
        "at least 2 items",
    ),
    bad(
        "mode-empty-group",
        put("modes[0].between", [[], ["new_york"]]),
        "modes[0].between",
        [[], ["new_york"]],
        "at least one area",
    ),
    bad("no-areas", put("areas", {}), "areas", {}, "at least 1 item"),
    bad("no-modes", put("modes", []), "modes", [], "at least 1 item"),
    bad("no-sites", put("sites", {}), "sites", {}, "at least 1 item"),
    bad("no-jobs", put("jobs", []), "jobs", [], "at least 1 item"),
]

DANGLING = [
    bad("job-site", put("jobs[0].site", "bus13"), "jobs[0].site", "bus13", "no such site"),
    bad(
        "job-gpu-model",
        put("jobs[0].gpu_model", "H1000"),
        "jobs[0].gpu_model",
        "H1000",
        "no such GPU model",
    ),
    bad(
        "site-area",
        put("sites.bus12.area", "new_englund"),
        "sites.bus12.area",
        "new_englund",
        "no such area",
    ),
    bad(
        "mode-area",
        put("modes[2].between[1][0]", "new_yrok"),
        "modes[2].between[1][0]",
        "new_yrok",
        "no such area",
    ),
    bad(
        "observe-area",
        put("observe", ["new_england", "boston"]),
        "observe[1]",
        "boston",
        "no such area",
    ),
]

DUPLICATE_OR_INCONSISTENT = [
    bad(
        "area-in-both-groups",
        put("modes[0].between", [["new_england", "new_york"], ["new_york"]]),
        "modes[0].between",
        "new_york",
        "both groups",
    ),
    bad(
        "area-twice-in-a-group",
        put("modes[0].between", [["new_england", "new_england"], ["new_york"]]),
        "modes[0].between[0][1]",
        "new_england",
        "listed twice",
    ),
    bad(
        "observe-twice",
        put("observe", ["new_england", "new_england"]),
        "observe[1]",
        "new_england",
        "listed twice",
    ),
    bad(
        "mode-name-twice",
        put("modes[1].name", "inter-area-z0.03"),
        "modes[1].name",
        "inter-area-z0.03",
        "duplicate mode name",
    ),
    bad(
        "job-name-twice",
        append(
            "jobs",
            {
                "name": "frontier",
                "site": "bus12",
                "gpus": 10,
                "iteration_period_s": 2.0,
                "duty": 0.5,
            },
        ),
        "jobs[1].name",
        "frontier",
        "duplicate job name",
    ),
    bad(
        "idle-above-tdp",
        put("gpu_models", {"X": {"tdp_w": 100.0, "idle_w": 200.0}}),
        "gpu_models.X.idle_w",
        200.0,
        "exceeds tdp_w",
    ),
]

FIELD_CASES = (
    WRONG_TYPE
    + OUT_OF_RANGE
    + NOT_FINITE
    + UNKNOWN_KEY
    + MISSING
    + STRUCTURE
    + DANGLING
    + DUPLICATE_OR_INCONSISTENT
)


def _base():
    return yaml.safe_load(CASE_TEXT)


def _write_data(tmp_path: Path, data) -> Path:
    path = tmp_path / "case.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _bad_file(tmp_path: Path, edit) -> Path:
    data = _base()
    edit(data)
    return _write_data(tmp_path, data)


def _write_text(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "case.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def _check_message(message: str, path: Path, field: str, value, words: str) -> None:
    """One line, ``FILE: FIELD: words ... (got VALUE)``."""
    assert len(message.strip().splitlines()) == 1, message
    assert str(path) in message
    assert f"{path}: {field}: " in message, message
    assert words in message
    if value is not NO_VALUE:
        assert f"(got {value!r})" in message, message


# ---- running the command --------------------------------------------------------------------
runner = CliRunner()


def _invoke(*args: str):
    """``advisor screen ARGS`` in process."""
    return runner.invoke(app, ["screen", *args])


def _check_rejected(result) -> None:
    """Exit 2 through the bad-input path: nothing on stdout, no traceback anywhere."""
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.stdout == ""
    assert "Traceback" not in result.output
    assert result.stderr.startswith("error: ")


def _advisor_exe() -> str:
    search = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    exe = shutil.which("advisor", path=search)
    assert exe is not None, "the advisor console script is not installed"
    return exe


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``advisor screen ARGS`` as a real process."""
    return subprocess.run(
        [_advisor_exe(), "screen", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
        check=False,
    )


def _check_process_rejected(proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("error: ")
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


# ---- controls: good input still loads -------------------------------------------------------
def test_packaged_case_loads_by_path_and_by_name():
    by_path = advisor.load_case(CASE_FILE)
    by_name = advisor.load_case("ieee39")
    assert by_path.jobs[0].gpus == by_name.jobs[0].gpus == 100_000
    assert by_path.source == str(CASE_FILE)


def test_unedited_copy_loads(tmp_path):
    """The harness itself (YAML dump to a temporary file) introduces no error."""
    path = _bad_file(tmp_path, lambda data: None)
    case = advisor.load_case(path)
    assert case.source == str(path)
    assert case.jobs[0].duty == 0.8


@pytest.mark.parametrize(
    "edit",
    [
        pytest.param(put("sites.bus12.efficiency", 1.0), id="efficiency-exactly-one"),
        pytest.param(put("sites.bus12.efficiency", 1), id="efficiency-integer-one"),
        pytest.param(put("jobs[0].gpus", 1), id="one-gpu"),
        pytest.param(put("jobs[0].gpus", 100000.0), id="gpus-whole-float"),
        pytest.param(put("modes[0].between", ["new_england", "new_york"]), id="between-bare-names"),
        pytest.param(put("jobs[0].duty", 0.999), id="duty-just-below-one"),
        pytest.param(put("modes[0].damping_ratio", 0.001), id="damping-just-above-zero"),
        pytest.param(put("nominal_frequency_hz", 50), id="frequency-integer"),
        pytest.param(put("observe", None), id="observe-null"),
        pytest.param(drop("sites.bus12.efficiency"), id="efficiency-default"),
        pytest.param(
            both(put("gpu_models", {"X": GPU_X}), put("jobs[0].gpu_model", "X")),
            id="case-defined-gpu-model",
        ),
        pytest.param(
            put("gpu_models", {"X": {"tdp_w": 500.0, "idle_w": 500.0}}), id="idle-equals-tdp"
        ),
    ],
)
def test_boundary_values_are_accepted(tmp_path, edit):
    advisor.load_case(_bad_file(tmp_path, edit))


def test_command_screens_a_good_case(tmp_path):
    path = _bad_file(tmp_path, lambda data: None)
    result = _invoke(str(path), "--format", "json")
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    assert json.loads(result.stdout)["source"] == str(path)


def test_real_process_screens_a_good_case(tmp_path):
    path = _bad_file(tmp_path, lambda data: None)
    proc = _run(str(path), "--format", "json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert json.loads(proc.stdout)["jobs"][0]["job"] == "frontier"


# ---- one bad field: wrong type, out of range, not finite, unknown, missing, dangling --------
@pytest.mark.parametrize(("edit", "field", "value", "words"), FIELD_CASES)
def test_library_names_file_field_and_value(tmp_path, edit, field, value, words):
    path = _bad_file(tmp_path, edit)
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    assert info.value.source == str(path)
    assert len(info.value.problems) == 1, str(info.value)
    _check_message(str(info.value), path, field, value, words)


@pytest.mark.parametrize(("edit", "field", "value", "words"), FIELD_CASES)
def test_command_prints_the_message_and_exits_2(tmp_path, edit, field, value, words):
    path = _bad_file(tmp_path, edit)
    result = _invoke(str(path))
    _check_rejected(result)
    _check_message(result.stderr.removeprefix("error: "), path, field, value, words)


def test_a_renamed_key_reports_both_the_unknown_and_the_missing_field(tmp_path):
    def rename(data):
        data["jobs"][0]["dutty"] = data["jobs"][0].pop("duty")

    path = _bad_file(tmp_path, rename)
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    lines = str(info.value).splitlines()
    assert len(lines) == 2, lines
    assert f"{path}: jobs[0].duty: required field is missing" in lines
    assert f"{path}: jobs[0].dutty: unknown key (not in the case schema)" in lines


# ---- the file as a whole: missing, unreadable, not YAML, not a mapping ---------------------
def test_missing_file(tmp_path):
    path = tmp_path / "no-such-case.yaml"
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert "no such file" in message
    result = _invoke(str(path))
    _check_rejected(result)
    assert str(path) in result.stderr
    assert "no such file" in result.stderr


def test_directory_instead_of_a_file(tmp_path):
    with pytest.raises(advisor.CaseError, match="is not a file") as info:
        advisor.load_case(tmp_path)
    assert str(info.value).startswith(f"{tmp_path}: ")
    result = _invoke(str(tmp_path))
    _check_rejected(result)
    assert f"{tmp_path}: is not a file" in result.stderr


def test_file_that_is_not_utf8(tmp_path):
    path = tmp_path / "case.yaml"
    path.write_bytes(b"name: \xff\xfe\n")
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    assert str(info.value).startswith(f"{path}: cannot read the file")
    result = _invoke(str(path))
    _check_rejected(result)
    assert f"{path}: cannot read the file" in result.stderr


SYNTAX_ERRORS = [
    pytest.param(CASE_TEXT.replace("duty: 0.8}", "duty: 0.8"), 27, id="unclosed-flow-mapping"),
    pytest.param(CASE_TEXT.replace("  bus12:", "\tbus12:"), 24, id="tab-indent"),
    pytest.param(CASE_TEXT.replace("  new_york: {", " new_york: {"), 17, id="bad-indent"),
    pytest.param(CASE_TEXT.replace("harmonics: 10", "harmonics: 10: 11"), 13, id="stray-colon"),
]


@pytest.mark.parametrize(("text", "line"), SYNTAX_ERRORS)
def test_yaml_syntax_error_names_file_and_line(tmp_path, text, line):
    assert text != CASE_TEXT  # the edit took
    path = _write_text(tmp_path, text)
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    message = str(info.value)
    assert len(message.splitlines()) == 1, message
    assert message.startswith(f"{path}: line {line}, column ")
    assert "YAML syntax error" in message
    result = _invoke(str(path))
    _check_rejected(result)
    assert result.stderr.strip() == f"error: {message}"


DUPLICATE_KEYS = [
    pytest.param(CASE_TEXT + "harmonics: 5\n", "harmonics", 27, id="top-level"),
    pytest.param(
        CASE_TEXT.replace("gpus: 100000,", "gpus: 100000, gpus: 5,"), "gpus", 26, id="in-a-job"
    ),
    pytest.param(
        CASE_TEXT.replace(
            "  new_york: {kinetic_energy_gws: 50.0}",
            "  new_york: {kinetic_energy_gws: 50.0}\n  new_england: {kinetic_energy_gws: 1.0}",
        ),
        "new_england",
        18,
        id="area-defined-twice",
    ),
]


@pytest.mark.parametrize(("text", "key", "line"), DUPLICATE_KEYS)
def test_duplicate_key_is_an_error(tmp_path, text, key, line):
    """A key given twice would silently keep the last value; it must be refused."""
    assert text != CASE_TEXT
    assert yaml.safe_load(text) is not None  # plain YAML would accept it
    path = _write_text(tmp_path, text)
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    message = str(info.value)
    assert len(message.splitlines()) == 1, message
    assert message.startswith(f"{path}: line {line}, ")
    assert f"duplicate key {key!r}" in message
    result = _invoke(str(path))
    _check_rejected(result)
    assert f"duplicate key {key!r}" in result.stderr


@pytest.mark.parametrize(
    ("text", "value"),
    [
        pytest.param("", None, id="empty-file"),
        pytest.param("# only a comment\n", None, id="only-a-comment"),
        pytest.param("- 1\n- 2\n", [1, 2], id="a-list"),
        pytest.param("just some text\n", "just some text", id="a-scalar"),
    ],
)
def test_top_level_must_be_a_mapping(tmp_path, text, value):
    path = _write_text(tmp_path, text)
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    message = str(info.value)
    assert message == f"{path}: a case file must hold a mapping of fields (got {value!r})"
    result = _invoke(str(path))
    _check_rejected(result)
    assert result.stderr.strip() == f"error: {message}"


def test_python_tag_is_refused_not_executed(tmp_path):
    marker = tmp_path / "executed"
    text = f"name: !!python/object/apply:pathlib.Path.touch [{str(marker)!r}]\n"
    path = _write_text(tmp_path, text)
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    assert str(info.value).startswith(f"{path}: line 1, ")
    assert "could not determine a constructor for the tag" in str(info.value)
    assert not marker.exists()


# ---- an unknown packaged name --------------------------------------------------------------
def test_unknown_packaged_name_lists_the_packaged_cases(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # so "ieee40" cannot be a file by accident
    names = list(advisor.packaged_cases())
    assert "ieee39" in names
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case("ieee40")
    message = str(info.value)
    assert message.startswith("ieee40: ")
    assert "no packaged case of that name" in message
    assert f"(packaged: {', '.join(names)})" in message
    result = _invoke("ieee40")
    _check_rejected(result)
    assert result.stderr.strip() == f"error: {message}"


# ---- the real process: exit code 2, one line on stderr, no traceback ------------------------
REAL_PROCESS = [
    pytest.param(None, "no such file", id="missing-file"),
    pytest.param(CASE_TEXT.replace("  bus12:", "\tbus12:"), "line 24", id="yaml-syntax"),
    pytest.param(CASE_TEXT + "harmonics: 5\n", "duplicate key 'harmonics'", id="duplicate-key"),
    pytest.param("- 1\n", "must hold a mapping", id="not-a-mapping"),
    pytest.param(put("jobs[0].gpus", True), "jobs[0].gpus: ", id="wrong-type"),
    pytest.param(put("jobs[0].duty", 1.5), "jobs[0].duty: ", id="out-of-range"),
    pytest.param(put("jobs[0].duty", NAN), "(got nan)", id="nan"),
    pytest.param(put("sites.bus12.effciency", 0.9), "sites.bus12.effciency: ", id="unknown-key"),
    pytest.param(put("jobs[0].site", "bus13"), "(got 'bus13')", id="dangling-name"),
]


@pytest.mark.parametrize(("bad_input", "expected"), REAL_PROCESS)
def test_real_process_exits_2_without_traceback(tmp_path, bad_input, expected):
    if bad_input is None:
        path = tmp_path / "no-such-case.yaml"
    elif isinstance(bad_input, str):
        path = _write_text(tmp_path, bad_input)
    else:
        path = _bad_file(tmp_path, bad_input)
    proc = _run(str(path), "--format", "json", cwd=tmp_path)
    _check_process_rejected(proc)
    assert str(path) in proc.stderr
    assert expected in proc.stderr


# ---- once bugs: bad input that was accepted, mis-described, or leaked a traceback ------------
UNHASHABLE_KEY = "areas:\n  [a, b]: {kinetic_energy_gws: 1.0}\n"


def test_unhashable_yaml_key_is_a_case_error(tmp_path):
    path = _write_text(tmp_path, UNHASHABLE_KEY)
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    assert str(info.value).startswith(f"{path}: line 2, ")


def test_unhashable_yaml_key_real_process(tmp_path):
    path = _write_text(tmp_path, UNHASHABLE_KEY)
    proc = _run(str(path), cwd=tmp_path)
    _check_process_rejected(proc)
    assert str(path) in proc.stderr


def test_empty_observe_is_a_case_error(tmp_path):
    path = _bad_file(tmp_path, put("observe", []))
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    assert f"{path}: observe: " in str(info.value)
    assert "(got [])" in str(info.value)


def test_empty_observe_real_process(tmp_path):
    path = _bad_file(tmp_path, put("observe", []))
    proc = _run(str(path), cwd=tmp_path)
    _check_process_rejected(proc)
    assert f"{path}: observe: " in proc.stderr


@pytest.mark.parametrize(
    ("text", "mapping", "value"),
    [
        pytest.param(
            CASE_TEXT.replace("bus12", "12"),
            "sites",
            12,
            id="site-named-12",
        ),
        pytest.param(
            CASE_TEXT.replace("new_york", "no"),
            "areas",
            False,
            id="area-named-no",
        ),
    ],
)
def test_non_string_mapping_key_is_named_as_a_key(tmp_path, text, mapping, value):
    path = _write_text(tmp_path, text)
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    message = str(info.value)
    assert f"(got {value!r})" in message
    assert f"{path}: {mapping}[" not in message  # a mapping has no list index
    assert f"{path}: {mapping}: key {value!r} is not a name" in message


def test_gpu_count_beyond_int64_is_rejected_real_process(tmp_path):
    path = _bad_file(tmp_path, put("jobs[0].gpus", 2**70))
    proc = _run(str(path), "--format", "csv", cwd=tmp_path)
    _check_process_rejected(proc)
    assert f"{path}: jobs[0].gpus: " in proc.stderr
    assert f"(got {2**70!r})" in proc.stderr


def test_whole_float_gpus_out_of_range_shows_the_value_written(tmp_path):
    path = _bad_file(tmp_path, put("jobs[0].gpus", -2.0))
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    _check_message(str(info.value), path, "jobs[0].gpus", -2.0, "greater than or equal to 1")


def test_control_character_gives_one_line_with_a_location(tmp_path):
    path = _write_text(tmp_path, "name: a\x00b\n")
    with pytest.raises(advisor.CaseError) as info:
        advisor.load_case(path)
    message = str(info.value)
    assert "YAML syntax error" in message
    assert len(message.splitlines()) == 1, message
    assert "<unicode string>" not in message
    assert message.startswith(f"{path}: line 1, ")


@pytest.mark.parametrize(
    "args",
    [
        ["plot", "map", "ieee39", "--out", "{missing}/map.png"],
        ["simulate", "ieee39", "--duration", "10", "--plot", "{missing}/resp.svg"],
        ["synth", "{missing}/trace.csv"],
    ],
)
def test_a_figure_or_trace_in_a_missing_folder_is_refused_and_creates_nothing(tmp_path, args):
    # a mistyped path must not leave folders behind (a new-user trial found plot creating them)
    missing = tmp_path / "no" / "such"
    got = runner.invoke(app, [a.format(missing=missing) for a in args])
    assert got.exit_code == 2, got.output
    assert "no such folder to write into" in got.stderr
    assert "Traceback" not in got.stderr
    assert not (tmp_path / "no").exists()


def test_cases_are_parsed_by_libyaml_with_the_same_data_and_errors(monkeypatch):
    # issue 16: the pure Python YAML parser took 1.4 s of a 100-job plan; libyaml parses the
    # same text to the same data (the same resolver), and a bad file is parsed again by the pure
    # Python parser, whose messages and line numbers the tests above hold
    from advisor import case as case_module
    from advisor.case import load_case, packaged_cases

    assert yaml.__with_libyaml__, "PyYAML without libyaml: install a wheel built with it"
    for path in packaged_cases().values():
        text = path.read_text(encoding="utf-8")
        fast = yaml.load(text, Loader=case_module._FastUniqueKeyLoader)
        assert fast == yaml.load(text, Loader=case_module._UniqueKeyLoader)
    used = []
    real = yaml.load
    monkeypatch.setattr(
        yaml, "load", lambda text, Loader: used.append(Loader) or real(text, Loader)
    )
    load_case("ieee39")
    assert used == [case_module._FastUniqueKeyLoader]
