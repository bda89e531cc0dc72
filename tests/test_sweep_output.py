"""What ``advisor sweep`` tells its user (issue 13, item 10).

The plans' summary said "2 optimal, 4 feasible (in 2 of them the request fits, no solve)",
which reads as if the request fitted in two of the feasible hours; the hours where the request
fits are optimal and take no solve. The sentence now counts those hours and the solved ones
apart, each with its statuses, from the plans table's ``solved`` and ``status`` columns. And
without pyarrow the Parquet tables were skipped without a word, although the README says CSV
and Parquet are written: the command now says so on stderr.
"""

from __future__ import annotations

import json

import pandas as pd
import pandas.io.parquet
import pytest
from typer.testing import CliRunner

from advisor.cli import SWEEP_TABLES, _plans_sentence, app

runner = CliRunner()


def _hours(rows: list[tuple[bool, str]]) -> pd.DataFrame:
    """A plans table (only the columns the sentence reads): (solved, status) per scenario."""
    return pd.DataFrame(
        {
            "hour": range(len(rows)),
            "solved": [s for s, _ in rows],
            "status": [st for _, st in rows],
        }
    )


@pytest.mark.parametrize(
    ("rows", "sentence"),
    [
        pytest.param(
            [(False, "optimal")] * 2 + [(True, "feasible")] * 4,
            "The optimiser in 6 scenarios: the request fits in 2 (2 optimal, no solve); "
            "4 solved (4 feasible).",
            id="issue-example",
        ),
        pytest.param(
            [
                (True, "failed"),
                (True, "optimal"),
                (True, "feasible"),
                (True, "infeasible"),
                (True, "feasible"),
            ],
            "The optimiser in 5 scenarios: 5 solved (1 optimal, 2 feasible, 1 infeasible, "
            "1 failed).",
            id="all-solved",
        ),
        pytest.param(
            [(False, "optimal")] * 3,
            "The optimiser in 3 scenarios: the request fits in all 3 (3 optimal, no solve).",
            id="all-fit",
        ),
        pytest.param(
            [(False, "optimal"), (True, "optimal"), (True, "optimal")],
            "The optimiser in 3 scenarios: the request fits in 1 (1 optimal, no solve); "
            "2 solved (2 optimal).",
            id="optimal-both-ways",
        ),
    ],
)
def test_plans_sentence_counts_fitting_and_solved_hours_apart(rows, sentence):
    """Expected sentences counted by hand from each constructed table."""
    assert _plans_sentence(_hours(rows)) == sentence


def _sweep(tmp_path, *extra: str):
    out = tmp_path / "out"
    args = ["sweep", "three-area", "--monte-carlo", "3", "--seed", "2", "--out", str(out)]
    return runner.invoke(app, [*args, *extra]), out


@pytest.fixture
def no_pyarrow(monkeypatch, tmp_path):
    """pandas finds no Parquet engine, as without the extra advisor[sweep]: each engine's
    import fails, and pandas itself raises its ImportError. (pyarrow cannot be hidden from the
    whole process: pandas' string columns use it.)"""

    def missing(self, *args, **kwargs):
        raise ImportError("Missing optional dependency (hidden by the test)")

    for engine in (pandas.io.parquet.PyArrowImpl, pandas.io.parquet.FastParquetImpl):
        monkeypatch.setattr(engine, "__init__", missing)
    with pytest.raises(ImportError, match="Unable to find a usable engine"):
        pd.DataFrame({"a": [1]}).to_parquet(tmp_path / "never-written.parquet")


def test_without_pyarrow_the_csv_is_written_and_stderr_says_parquet_is_not(tmp_path, no_pyarrow):
    result, out = _sweep(tmp_path)
    assert result.exit_code == 0, result.output
    names = {p.name for p in out.iterdir()}
    assert {f"{t}.csv" for t in ("jobs", "fleet", "summary")} <= names
    assert not any(n.endswith(".parquet") for n in names)
    assert "no Parquet tables" in result.stderr
    assert "only CSV" in result.stderr
    assert "pip install 'advisor[sweep]'" in result.stderr  # not eaten as markup
    assert "Parquet" not in result.stdout
    assert result.stderr.count("no Parquet tables") == 1


def test_without_pyarrow_json_output_says_so_too(tmp_path, no_pyarrow):
    result, out = _sweep(tmp_path, "-f", "json")
    assert result.exit_code == 0, result.output
    notes = json.loads(result.stdout)["notes"]
    assert any("no Parquet tables" in n for n in notes)
    assert "no Parquet tables" in result.stderr
    assert (out / "jobs.csv").is_file()


def test_with_pyarrow_parquet_is_written_and_nothing_said(tmp_path):
    pytest.importorskip("pyarrow")  # installed with the extra advisor[sweep], as CI does
    result, out = _sweep(tmp_path)
    assert result.exit_code == 0, result.output
    assert {f"{t}.parquet" for t in ("jobs", "fleet", "summary")} <= {p.name for p in out.iterdir()}
    assert "Parquet" not in result.stderr
    assert set(SWEEP_TABLES) >= {"jobs", "fleet", "summary"}
