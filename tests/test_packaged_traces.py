"""Packaged power traces by name, from anywhere (issue 13, item 8).

The README's ``verify`` example named ``cases/telemetry/frontier-node.csv``, a path relative to
the repository, so it failed anywhere else; the traces are packaged into the wheel (pyproject's
force-include of ``cases/`` as ``advisor/cases``) but could not be named as the packaged cases
are. A bare name now resolves to a packaged trace, ``advisor cases`` lists them beside the cases,
and a name that is neither a file nor a packaged trace is a ``CaseError`` listing them.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from advisor.case import packaged_cases
from advisor.cli import app
from advisor.errors import CaseError
from advisor.telemetry import packaged_traces, read_trace, resolve_trace

ROOT = Path(__file__).resolve().parents[1]
TELEMETRY = ROOT / "cases" / "telemetry"
runner = CliRunner()


def _documented_traces() -> set[str]:
    """The traces cases/telemetry/README.md documents (its table's first column)."""
    text = (TELEMETRY / "README.md").read_text(encoding="utf-8")
    return set(re.findall(r"^\| `([\w-]+)\.csv` \|", text, flags=re.M))


def test_packaged_traces_are_the_documented_ones():
    names = _documented_traces()
    assert names == {"frontier-clean", "frontier-field", "frontier-node"}
    got = packaged_traces()
    assert set(got) == names
    for name, path in got.items():
        assert path.is_file()
        assert path.name == f"{name}.csv"


@pytest.mark.parametrize("name", ["frontier-clean", "frontier-node"])
def test_a_name_reads_the_same_samples_as_the_file(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing of that name here
    by_name = read_trace(name)
    by_path = read_trace(TELEMETRY / f"{name}.csv")
    # the packaged copy: the source tree's file in an editable install, the wheel's otherwise
    assert Path(by_name.source).name == f"{name}.csv"
    assert Path(by_name.source).read_bytes() == (TELEMETRY / f"{name}.csv").read_bytes()
    assert by_name.power_w.shape == by_path.power_w.shape
    assert (by_name.power_w == by_path.power_w).all()
    assert (by_name.time_s == by_path.time_s).all()


def test_a_file_wins_over_a_packaged_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shutil.copy(TELEMETRY / "frontier-clean.csv", tmp_path / "frontier-node")
    assert resolve_trace("frontier-node") == Path("frontier-node")
    assert read_trace("frontier-node").source == "frontier-node"


@pytest.mark.parametrize(
    ("given", "words"),
    [
        ("frontier-nod", "no such file, and no packaged trace of that name"),
        ("traces/frontier-node.csv", "no such file"),
        ("frontier-node.csv", "no such file"),
    ],
)
def test_neither_a_file_nor_a_packaged_trace(given, words, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(CaseError) as err:
        read_trace(given)
    message = str(err.value)
    assert message.startswith(f"{given}: ")
    assert words in message
    for name in ("frontier-clean", "frontier-field", "frontier-node"):
        assert name in message


def test_command_refuses_an_unknown_trace_with_exit_2(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["verify", "frontier-nod", "--case", "ieee39", "--job", "frontier"])
    assert result.exit_code == 2
    assert result.stdout == ""
    assert "error: frontier-nod: no such file, and no packaged trace" in result.stderr
    assert "frontier-node" in result.stderr
    assert "Traceback" not in result.stderr


def _trace_source(data: dict) -> str:
    """The trace's file as ``advisor verify --format json`` names it."""
    return data["trace"]


def _readme_verify_examples() -> list[list[str]]:
    """The README's ``$ advisor verify ...`` lines with nothing to fill in (no CAPITALS)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    lines = re.findall(r"^\$ (advisor verify .*)$", text, flags=re.M)
    return [shlex.split(x, comments=True)[1:] for x in lines if not re.search(r"\b[A-Z]{3,}\b", x)]


def test_readme_verify_example_runs_from_another_folder(tmp_path, monkeypatch):
    examples = _readme_verify_examples()
    assert examples, "the README has no runnable advisor verify example"
    monkeypatch.chdir(tmp_path)
    for args in examples:
        result = runner.invoke(app, [*args, "--format", "json"])
        # 1: the node trace conforms and is unsafe (cases/telemetry/README.md); 2 is bad input
        assert result.exit_code in (0, 1), (args, result.stderr)
        assert _trace_source(json.loads(result.stdout)).startswith(str(ROOT))


def test_cases_lists_cases_and_traces_apart():
    result = runner.invoke(app, ["cases"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    heads = [i for i, x in enumerate(lines) if not x.startswith(" ")]
    assert len(heads) == 2
    assert lines[heads[0]].startswith("Packaged cases")
    assert lines[heads[1]].startswith("Packaged power traces")
    cases = dict(x.split() for x in lines[heads[0] + 1 : heads[1]])
    traces = dict(x.split() for x in lines[heads[1] + 1 :])
    assert cases == {k: str(v) for k, v in packaged_cases().items()}
    assert set(traces) == _documented_traces()
    assert all(Path(p).is_file() for p in [*cases.values(), *traces.values()])


def _wheel_layout(site: Path) -> None:
    """The package as the wheel lays it out: ``advisor/`` and, from pyproject's force-include,
    ``cases/`` as ``advisor/cases``."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    wheel = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["hatch"][
        "build"
    ]["targets"]["wheel"]
    for package in wheel["packages"]:
        shutil.copytree(
            ROOT / package, site / package, ignore=shutil.ignore_patterns("__pycache__")
        )
    for source, target in wheel["force-include"].items():
        shutil.copytree(ROOT / source, site / target)


def test_installed_layout_finds_its_traces_from_anywhere(tmp_path):
    """Outside the repository, with the package laid out as the wheel installs it, the packaged
    traces (and cases) are those inside the package; the README's example runs."""
    site, elsewhere = tmp_path / "site", tmp_path / "elsewhere"
    site.mkdir()
    elsewhere.mkdir()
    _wheel_layout(site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    run = [sys.executable, "-c", "from advisor.cli import main; main()"]
    proc = subprocess.run(
        [*run, "verify", "frontier-node", "--case", "ieee39", "--job", "frontier", "-f", "json"],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        env=env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 1, proc.stderr  # conforms, unsafe
    data = json.loads(proc.stdout)
    assert _trace_source(data) == str(
        site / "advisor" / "cases" / "telemetry" / "frontier-node.csv"
    )
    listed = subprocess.run(
        [*run, "cases"],
        capture_output=True,
        text=True,
        cwd=elsewhere,
        env=env,
        timeout=60,
        check=True,
    ).stdout
    paths = [x.split()[1] for x in listed.splitlines() if x.startswith(" ")]
    assert len(paths) == len(packaged_cases()) + len(packaged_traces())
    assert all(p.startswith(str(site / "advisor" / "cases")) for p in paths)
