"""The screen's tables and its JSON, CSV and table output through the command line."""

from __future__ import annotations

import csv
import doctest
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import advisor
from advisor import coefficients, criterion, forcing, grid, load_case, screen
from advisor.cli import app
from advisor.screen import FLEET_COLUMNS, JOB_COLUMNS

runner = CliRunner()

REQUIRED_JOB_KEYS = {
    "job",
    "mode",
    "area",
    "n_gpu",
    "iteration_period_s",
    "duty",
    "n_star",
    "n_star_harmonic",
    "n_star_min",
    "deviation_mhz",
    "verdict",
    "danger_bands",
    "crossing_time_s",
    "tie_line_mw",
}


def run_json(*args: str) -> dict:
    res = runner.invoke(app, ["screen", *args, "--format", "json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_default_command_screens_ieee39():
    out = run_json()
    assert out["case"] == "IEEE 39-bus, seed case study"
    assert {r["mode"] for r in out["jobs"]} == {
        "inter-area-z0.03",
        "inter-area-z0.05",
        "inter-area-z0.10",
    }


@pytest.mark.parametrize("name", ["ieee39", "three-area"])
def test_json_contract(name):
    out = run_json(name)
    case = load_case(name)
    n_rows = len(case.jobs) * len(case.modes) * len(case.observed_areas)
    assert len(out["jobs"]) == n_rows
    assert len(out["fleet"]) == len(case.modes) * len(case.observed_areas)
    for row in out["jobs"]:
        assert set(row) >= REQUIRED_JOB_KEYS
        assert row["verdict"] in ("safe", "unsafe")
        assert (row["verdict"] == "safe") == (row["deviation_mhz"] <= case.max_deviation_mhz)
        assert all(lo < hi for lo, hi in row["danger_bands"])
    for row in out["fleet"]:
        assert {"mode", "area", "deviation_mhz", "verdict"} <= set(row)


def test_area_outside_a_mode_gives_null_not_a_huge_number():
    out = run_json("three-area")
    # the coastal area takes no part in the north-south mode
    rows = [r for r in out["jobs"] if r["mode"] == "north-south" and r["area"] == "coastal"]
    assert rows
    for r in rows:
        assert r["n_star"] is None
        assert r["n_star_harmonic"] is None
        assert r["n_star_min"] is None
        assert r["deviation_mhz"] == 0.0
        assert r["verdict"] == "safe"
        assert r["danger_bands"] == []
        assert r["crossing_time_s"] is None
    # a job whose site is outside a mode drives no tie-line swing on it
    delta = [r for r in out["jobs"] if r["job"] == "delta" and r["mode"] == "north-south"]
    assert all(r["tie_line_mw"] == 0.0 for r in delta)


def test_participation_on_both_sides_of_a_mode():
    # three-area: atlas at north (group 1 of north-south, 45 GW s against 108 GW s).
    # Observed at north the deviation carries b_north² ; at central b_north·|b_central|:
    # the ratio is b_north/|b_central| = (108/153)/(45/153) = 2.4.
    res = screen("three-area").jobs.set_index(["job", "mode", "area"])
    north = res.loc[("atlas", "north-south", "north"), "deviation_mhz"]
    central = res.loc[("atlas", "north-south", "central"), "deviation_mhz"]
    assert north / central == pytest.approx(108 / 45, rel=1e-12)


def test_fleet_envelope_is_sum_of_jobs_and_can_fail_when_every_job_passes():
    res = screen("three-area")
    jobs, fleet = res.jobs, res.fleet.set_index(["mode", "area"])
    by = jobs.groupby(["mode", "area"])["deviation_mhz"].sum()
    for key, dev in by.items():
        assert fleet.loc[key, "deviation_mhz"] == pytest.approx(dev, rel=1e-12)
    # every job alone passes on the coastal mode at the coastal area; together they do not
    coastal = jobs[(jobs["mode"] == "coastal") & (jobs["area"] == "coastal")]
    assert (coastal["verdict"] == "safe").all()
    assert fleet.loc[("coastal", "coastal"), "verdict"] == "unsafe"
    assert not res.safe


def test_screen_accepts_path_name_and_case(tmp_path):
    copy = tmp_path / "copy.yaml"
    copy.write_text(advisor.packaged_cases()["ieee39"].read_text())
    by_name = screen("ieee39")
    assert by_name.jobs.equals(screen(load_case("ieee39")).jobs)
    by_path = screen(copy)
    assert by_path.case.source == str(copy)
    assert by_path.jobs.drop(columns="danger_bands").equals(
        by_name.jobs.drop(columns="danger_bands")
    )
    assert list(by_path.jobs.columns) == JOB_COLUMNS
    assert list(by_path.fleet.columns) == FLEET_COLUMNS


def flat(bands):
    return [edge for band in bands for edge in band]


def test_csv_round_trips():
    res = runner.invoke(app, ["screen", "three-area", "--format", "csv"])
    assert res.exit_code == 0
    rows = list(csv.DictReader(io.StringIO(res.stdout)))
    assert list(rows[0]) == JOB_COLUMNS
    table = screen("three-area").jobs
    assert len(rows) == len(table)
    for got, want in zip(rows, table.itertuples(index=False), strict=True):
        assert flat(json.loads(got["danger_bands"])) == pytest.approx(flat(want.danger_bands))
        assert float(got["deviation_mhz"]) == pytest.approx(want.deviation_mhz, rel=1e-9)
    fleet = runner.invoke(app, ["screen", "three-area", "--format", "csv", "--table", "fleet"])
    assert list(next(csv.DictReader(io.StringIO(fleet.stdout)))) == FLEET_COLUMNS


def test_table_output_names_the_verdicts():
    res = runner.invoke(app, ["screen", "ieee39"])
    assert res.exit_code == 0
    assert "UNSAFE" in res.stdout
    assert "safe" in res.stdout
    assert "[1.612, 1.723]" in res.stdout  # the fundamental band of Table III


def test_check_flag_sets_exit_code():
    assert runner.invoke(app, ["screen", "ieee39", "--check"]).exit_code == 1
    assert runner.invoke(app, ["screen", "ieee39"]).exit_code == 0


def test_json_has_no_nan_or_infinity():
    res = runner.invoke(app, ["screen", "three-area", "--format", "json"])
    assert "NaN" not in res.stdout
    assert "Infinity" not in res.stdout
    out = json.loads(res.stdout)
    for row in out["jobs"]:
        for v in row.values():
            assert not (isinstance(v, float) and not math.isfinite(v))


def test_screen_is_vectorised_over_jobs_consistently():
    # the job table row of each job equals screening that job alone
    case = load_case("three-area")
    together = screen(case).jobs
    for i, job in enumerate(case.jobs):
        data = case.model_dump()
        data["jobs"] = [data["jobs"][i]]
        alone = screen(advisor.case.case_from_dict(data)).jobs
        mine = together[together["job"] == job.name].reset_index(drop=True)
        for col in ("n_star", "n_star_harmonic", "n_star_min", "deviation_mhz", "tie_line_mw"):
            assert np.allclose(mine[col], alone[col], rtol=1e-13, equal_nan=True), col
        for b_mine, b_alone in zip(mine["danger_bands"], alone["danger_bands"], strict=True):
            # edges are bisected to 1e-9 s, so they agree to that, not to the last bit
            assert flat(b_mine) == pytest.approx(flat(b_alone), abs=2e-9)


@pytest.mark.parametrize("module", [forcing, grid, criterion, coefficients, advisor.case])
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0


@pytest.mark.parametrize("name", ["ieee39", "three-area"])
def test_committed_example_reports_are_current(name):
    # reports/ holds generated example reports (reports/README.md); they must match the code
    path = Path(__file__).resolve().parents[1] / "reports" / f"{name}-screen.json"
    committed = json.loads(path.read_text())
    current = screen(name).to_dict()
    assert committed.keys() == current.keys()
    assert len(committed["jobs"]) == len(current["jobs"])
    rows = zip(
        committed["jobs"] + committed["fleet"], current["jobs"] + current["fleet"], strict=True
    )
    for old, new in rows:
        assert old.keys() == new.keys()
        for key, value in old.items():
            if isinstance(value, float):
                assert new[key] == pytest.approx(value, rel=1e-9), key
            elif key == "danger_bands":
                assert flat(new[key]) == pytest.approx(flat(value), abs=1e-8)
            else:
                assert new[key] == value, key


def test_table_hides_rows_outside_a_mode_unless_all():
    short = runner.invoke(app, ["screen", "three-area"]).stdout
    full = runner.invoke(app, ["screen", "three-area", "--all"]).stdout
    hidden = int((screen("three-area").jobs["deviation_mhz"] == 0).sum())
    assert hidden > 0
    assert f"{hidden} rows where the job does not reach the mode" in short
    assert full.count("│ atlas ") == 8  # 2 modes × 4 areas
    assert short.count("│ atlas ") == 3  # north-south at north, central, south
    # the summary names every unsafe row
    assert "atlas on north-south at north" in short
    assert "fleet on coastal at coastal" in short


def test_narrow_band_is_printed_with_enough_digits():
    from advisor.cli import _bands_text

    assert _bands_text([[1.666474, 1.666860]], (1.0, 10.0)) == "[1.66647, 1.66686]"
    assert _bands_text([[2.951, 10.0]], (1.0, 10.0)) == "[2.951, 10.000*]"


def test_size_limits_are_shown_as_whole_gpus_that_pass(tmp_path):
    # issue 13, item 5: the paper's job on resonance (zeta = 0.03) has N* rule 66 876.7 GPUs;
    # the screen shows the floor, the largest whole cluster that passes (the JSON keeps the real
    # number), checked here by screening that size and one more with the library
    import math

    from advisor.case import case_from_dict, load_case
    from advisor.report import report

    real = screen("ieee39").jobs.set_index("mode").loc["inter-area-z0.03"]
    floor = math.floor(real["n_star_harmonic"])
    assert floor < real["n_star_harmonic"] < floor + 1

    def deviation_at(gpus: int) -> float:
        data = load_case("ieee39").model_dump()
        data["jobs"][0]["gpus"] = gpus
        rows = screen(case_from_dict(data)).jobs.set_index("mode")
        return rows.loc["inter-area-z0.03", "deviation_mhz"]

    assert deviation_at(floor) <= 50.0 < deviation_at(floor + 1)

    res = runner.invoke(app, ["screen", "ieee39"])
    line = next(x for x in res.output.splitlines() if "inter-area-z0.03" in x and "│" in x)
    cells = [c.strip() for c in line.strip("│ ").split("│")]
    assert cells[6:9] == [
        f"{math.floor(real[c]):,d}" for c in ("n_star", "n_star_harmonic", "n_star_min")
    ]
    assert f"N* rule {floor:,d};" in res.output
    assert f"{floor + 1:,d}" not in res.output
    data = json.loads(runner.invoke(app, ["screen", "ieee39", "--format", "json"]).output)
    row = next(r for r in data["jobs"] if r["mode"] == "inter-area-z0.03")
    assert row["n_star_harmonic"] == pytest.approx(real["n_star_harmonic"], rel=1e-12)

    page = (report("ieee39", tmp_path / "r") / "report.html").read_text()
    assert f"<td>{floor:,d}</td>" in page
    assert f"{floor + 1:,d}" not in page


@pytest.mark.parametrize("width", [80, 100, 120])
def test_the_job_table_keeps_every_column_whole_in_a_narrow_terminal(width):
    # a new-user trial: at 80-120 columns rich squeezed the names and the verdict to nothing
    # and cut numbers ("111,4…"); now the table is split into parts that each fit, every part
    # repeating the row's job, mode and area
    import math

    got = runner.invoke(app, ["screen", "three-area"], env={"COLUMNS": str(width)})
    assert got.exit_code == 0
    lines = got.stdout.splitlines()
    assert max(len(line) for line in lines) <= width
    text = got.stdout
    for header in ("GPUs", "T_iter s", "N* fund.", "N* rule", "N*_min", "Δf mHz", "verdict",
                   "danger bands s", "t_cross s", "tie MW"):  # fmt: skip
        assert header in text, header
    rows = screen("three-area").jobs
    rows = rows[rows["deviation_mhz"] > 0]
    parts = text.count("Jobs, each alone at its requested schedule (")
    assert parts >= 2
    for r in rows.itertuples(index=False):
        row_starts = [ln for ln in lines if ln.startswith(f"│ {r.job} ")]
        assert (
            len([ln for ln in row_starts if f" {r.mode} " in ln and f" {r.area} " in ln]) >= parts
        )
        for number in (
            f"{r.n_gpu:,d}",
            f"{math.floor(r.n_star_harmonic):,d}",
            f"{r.deviation_mhz:.2f}",
        ):
            assert number in text, number
    assert "…" not in text  # nothing cut


def test_a_wide_terminal_gets_the_job_table_whole():
    got = runner.invoke(app, ["screen", "three-area"], env={"COLUMNS": "250"})
    assert "Jobs, each alone at its requested schedule (" not in got.stdout
    assert "Jobs, each alone at its requested schedule" in got.stdout


def test_a_passing_screen_points_to_the_start_up_check(tmp_path):
    # the screen is the steady state; a start from rest can exceed the limit although every row
    # passes (tests/test_simulate.py builds such a case), so a passing table says where to look
    import yaml

    from advisor.case import case_from_dict
    from tests.conftest import two_area_data

    data = two_area_data()
    data["jobs"][0]["gpus"] = 20_000
    assert screen(case_from_dict(data)).safe
    path = tmp_path / "case.yaml"
    path.write_text(yaml.safe_dump(data))
    got = runner.invoke(app, ["screen", str(path)])
    assert got.exit_code == 0
    assert "advisor simulate checks the start" in " ".join(got.stdout.split())


def test_table_choice_without_csv_is_refused():
    # --table picks the CSV table; with another format it used to be ignored without a word
    got = runner.invoke(app, ["screen", "ieee39", "--table", "fleet"])
    assert got.exit_code == 2
    assert "error: --table: applies to --format csv only (got 'fleet')" in got.stderr
    csv_out = runner.invoke(app, ["screen", "ieee39", "--format", "csv", "--table", "fleet"])
    assert csv_out.exit_code == 0
    assert csv_out.stdout.splitlines()[0].startswith("mode,area,deviation_mhz")
