"""Scenario tables and the screen over many operating points (issue 7, first part).

References: the screen over scenarios must give, in every scenario, what the screening core
gives on a case whose modes and areas carry that scenario's values (checked one scenario at a
time below); the generators' formulas are derived in their docstrings (advisor/scenarios.py):
inertia decline E_a(s) = E_a (1 - s r), f_k(s) = f_k / sqrt(1 - s r) (omega^2 = K/M with E_eq
scaling like every E_a); Monte Carlo draws are lognormal with the case's value as median.
"""

from __future__ import annotations

import copy
import json
import os
import signal

import numpy as np
import pandas as pd
import pytest
import yaml

from advisor import optimize, screen
from advisor.case import case_from_dict, load_case, packaged_cases
from advisor.errors import CaseError
from advisor.grid import GWS_TO_J
from advisor.scenarios import Scenarios, inertia_decline, monte_carlo, read_scenarios
from advisor.sweep import (
    PLAN_JOB_COLUMNS,
    request_fits,
    sweep_optimize,
    sweep_screen,
    sweep_windows,
)


def _data(name: str) -> dict:
    return yaml.safe_load(packaged_cases()[name].read_text(encoding="utf-8"))


def _case_at(data: dict, sc: Scenarios, s: int):
    """The case with scenario s's modes and areas written into it."""
    d = copy.deepcopy(data)
    for k, m in enumerate(d["modes"]):
        m["frequency_hz"] = float(sc.frequency_hz[s, k])
        m["damping_ratio"] = float(sc.damping_ratio[s, k])
    for a, name in enumerate(d["areas"]):
        d["areas"][name]["kinetic_energy_gws"] = float(sc.kinetic_energy_j[s, a] / GWS_TO_J)
    return case_from_dict(d)


@pytest.mark.parametrize("name", ["three-area", "fleet", "ieee39"])
def test_sweep_is_the_screen_one_scenario_at_a_time(name):
    data = _data(name)
    case = case_from_dict(data)
    sc = monte_carlo(case, 12, seed=7, damping_sigma=0.3, frequency_sigma=0.1, energy_sigma=0.2)
    got = sweep_screen(case, sc)
    for s in range(len(sc)):
        ref = screen(_case_at(data, sc, s))
        jobs = got.jobs[got.jobs["hour"] == sc.hours[s]].set_index("job")
        for job, rows in ref.jobs.groupby("job"):
            worst = rows.loc[rows["deviation_mhz"].idxmax()]
            assert jobs.loc[job, "deviation_mhz"] == pytest.approx(
                worst["deviation_mhz"], rel=1e-12
            )
            assert jobs.loc[job, "verdict"] == (
                "safe" if rows["margin_mhz"].min() >= 0 else "unsafe"
            )
        fleet = got.fleet.iloc[s]
        assert fleet["deviation_mhz"] == pytest.approx(ref.fleet["deviation_mhz"].max(), rel=1e-12)
        top = ref.fleet.loc[ref.fleet["deviation_mhz"].idxmax()]
        assert (fleet["mode"], fleet["area"]) == (top["mode"], top["area"])


def test_the_case_as_its_only_scenario_gives_the_screen():
    case = load_case("three-area")
    got = sweep_screen(case, Scenarios.of_case(case, [0]))
    ref = screen(case)
    worst = ref.jobs.groupby("job")["deviation_mhz"].max()
    assert got.jobs.set_index("job")["deviation_mhz"].to_dict() == pytest.approx(
        worst.to_dict(), rel=1e-12
    )


def test_summary_counts_hours_in_violation_and_the_worst_hour():
    case = load_case("fleet")
    sc = monte_carlo(case, 40, seed=3, damping_sigma=0.4)
    got = sweep_screen(case, sc)
    for job, rows in got.jobs.groupby("job"):
        row = got.summary.set_index("job").loc[job]
        assert row["hours_in_violation"] == int((rows["verdict"] == "unsafe").sum())
        assert row["hours"] == 40
        worst = rows.loc[rows["deviation_mhz"].idxmax()]
        assert row["worst_hour"] == worst["hour"]
        assert row["worst_mode"] == worst["mode"]
    assert got.summary["hours_in_violation"].sum() > 0  # the draws do reach violations


def test_blocks_do_not_change_the_answer(monkeypatch):
    import advisor.sweep as sweep

    case = load_case("three-area")
    sc = monte_carlo(case, 30, seed=11, damping_sigma=0.2, energy_sigma=0.1)
    whole = sweep.sweep_screen(case, sc)
    monkeypatch.setattr(sweep, "BLOCK_FLOATS", 1)  # one scenario per block
    pieces = sweep.sweep_screen(case, sc)
    pd.testing.assert_frame_equal(whole.jobs, pieces.jobs)
    pd.testing.assert_frame_equal(whole.fleet, pieces.fleet)


def test_inertia_decline_follows_its_formula():
    case = load_case("ieee39")
    sc = inertia_decline(case, 4, 0.1, start=2030)
    keep = np.array([1.0, 0.9, 0.8, 0.7])
    assert list(sc.hours) == [2030, 2031, 2032, 2033]
    assert sc.kinetic_energy_j[:, 0] == pytest.approx(28.27e9 * keep, rel=1e-15)
    assert sc.kinetic_energy_j[:, 1] == pytest.approx(50.0e9 * keep, rel=1e-15)
    assert sc.frequency_hz[:, 0] == pytest.approx(0.60 / np.sqrt(keep), rel=1e-15)
    assert (sc.damping_ratio == sc.damping_ratio[0]).all()
    # at resonance the deviation is |B|^2 f_s / (8 pi E_eq zeta f_k) (eq. 6): E_eq falls as keep
    # and f_k rises as 1/sqrt(keep), so the resonant deviation rises as 1/sqrt(keep)
    e_eq = sc.equivalent_energy_j(case)
    assert e_eq[:, 0] * sc.frequency_hz[:, 0] == pytest.approx(
        e_eq[0, 0] * 0.60 * np.sqrt(keep), rel=1e-12
    )
    with pytest.raises(CaseError, match="no inertia"):
        inertia_decline(case, 11, 0.1)
    with pytest.raises(CaseError, match="share_per_step"):
        inertia_decline(case, 3, 1.5)


def test_monte_carlo_is_seeded_and_centred_on_the_case():
    case = load_case("three-area")
    a = monte_carlo(case, 20_000, seed=1, damping_sigma=0.5, frequency_sigma=0.1)
    b = monte_carlo(case, 20_000, seed=1, damping_sigma=0.5, frequency_sigma=0.1)
    c = monte_carlo(case, 20_000, seed=2, damping_sigma=0.5, frequency_sigma=0.1)
    assert np.array_equal(a.damping_ratio, b.damping_ratio)
    assert not np.array_equal(a.damping_ratio, c.damping_ratio)
    # lognormal about the case's value: the median of 20 000 draws is within 2 % of it
    z0 = np.array([m.damping_ratio for m in case.modes])
    f0 = np.array([m.frequency_hz for m in case.modes])
    assert np.median(a.damping_ratio, axis=0) == pytest.approx(z0, rel=0.02)
    assert np.median(a.frequency_hz, axis=0) == pytest.approx(f0, rel=0.01)
    assert (a.damping_ratio > 0).all()
    assert (a.damping_ratio < 1).all()
    # no energy sigma: the energies are the case's
    assert (a.kinetic_energy_j == a.kinetic_energy_j[0]).all()


def test_scenario_table_round_trip_and_fallback(tmp_path):
    case = load_case("three-area")
    sc = monte_carlo(case, 5, seed=4, damping_sigma=0.2, energy_sigma=0.1)
    path = tmp_path / "s.csv"
    sc.to_frame().to_csv(path, index=False, float_format="%.17g")
    back = read_scenarios(path, case)
    for field in ("hours", "frequency_hz", "damping_ratio", "kinetic_energy_j"):
        assert getattr(back, field) == pytest.approx(getattr(sc, field), rel=1e-15)
    # a table with one column: the rest is the case's
    path.write_text("hour,coastal.damping_ratio\n0,0.02\n1,0.03\n")
    part = read_scenarios(path, case)
    assert list(part.damping_ratio[:, 1]) == [0.02, 0.03]
    assert (part.damping_ratio[:, 0] == 0.06).all()
    assert (part.kinetic_energy_j[:, 2] == 38.0e9).all()


def test_scenario_table_from_parquet(tmp_path):
    pytest.importorskip("pyarrow")  # installed with the extra advisor[sweep], as CI does
    case = load_case("three-area")
    sc = monte_carlo(case, 5, seed=4, damping_sigma=0.2)
    path = tmp_path / "s.parquet"
    sc.to_frame().to_parquet(path)
    back = read_scenarios(path, case)
    assert back.damping_ratio == pytest.approx(sc.damping_ratio, rel=1e-15)


@pytest.mark.parametrize(
    ("text", "field", "message"),
    [
        ("coastal.damping_ratio\n0.02\n", "hour", "needs an hour column"),
        ("hour,coastal.damping\n0,0.02\n", "coastal.damping", "not a column"),
        ("hour,pacific.damping_ratio\n0,0.02\n", "pacific.damping_ratio", "not a column"),
        ("hour,coastal.damping_ratio\n0,0.02\n0,0.03\n", "hour", "repeated (line 3)"),
        ("hour,coastal.damping_ratio\n0,0.02\n1,\n", "coastal.damping_ratio", "empty (line 3)"),
        ("hour,coastal.damping_ratio\n0,abc\n", "coastal.damping_ratio", "not a finite"),
        ("hour,coastal.damping_ratio\n0,nan\n", "coastal.damping_ratio", "not a finite"),
        ("hour,coastal.damping_ratio\n0,1.2\n", "coastal.damping_ratio", "(0, 1)"),
        ("hour,north.kinetic_energy_gws\n0,-3\n", "north.kinetic_energy_gws", "above 0"),
        ("hour,coastal.frequency_hz\n0,0\n", "coastal.frequency_hz", "above 0"),
        ("hour,hour\n0,1\n", "hour", "given twice"),
        ("hour\n", "", "no rows"),
    ],
)
def test_bad_scenario_tables_name_file_column_and_value(tmp_path, text, field, message):
    case = load_case("three-area")
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(CaseError) as err:
        read_scenarios(path, case)
    msg = str(err.value)
    assert str(path) in msg
    assert field in msg
    assert message in msg


def test_missing_scenario_file(tmp_path):
    with pytest.raises(CaseError, match="no such file"):
        read_scenarios(tmp_path / "none.csv", load_case("ieee39"))


def test_scenarios_of_another_case_are_refused():
    from advisor.sweep import n_star_map

    sc = Scenarios.of_case(load_case("ieee39"), [0, 1])
    other = load_case("three-area")
    for run in (sweep_screen, sweep_windows, sweep_optimize, request_fits):
        with pytest.raises(ValueError, match="another case"):
            run(other, sc)
    with pytest.raises(ValueError, match="another case"):
        n_star_map(other, sc, 0)


def test_sweep_command(tmp_path):
    import json

    from typer.testing import CliRunner

    from advisor.cli import app

    runner = CliRunner()
    case = load_case("three-area")
    table = tmp_path / "s.csv"
    monte_carlo(case, 6, seed=9, damping_sigma=0.3).to_frame().to_csv(
        table, index=False, float_format="%.17g"
    )
    out_dir = tmp_path / "out"
    got = runner.invoke(
        app, ["sweep", "three-area", "--scenarios", str(table), "-f", "json", "--out", str(out_dir)]
    )
    assert got.exit_code == 0, got.output
    data = json.loads(got.stdout)
    ref = sweep_screen(case, read_scenarios(table, case))
    assert [r["hours_in_violation"] for r in data["summary"]] == list(
        ref.summary["hours_in_violation"]
    )
    assert [r["deviation_mhz"] for r in data["fleet"]] == pytest.approx(
        list(ref.fleet["deviation_mhz"]), rel=1e-12
    )
    names = {p.name for p in out_dir.iterdir()}
    assert {"jobs.csv", "fleet.csv", "summary.csv", "scenarios.csv"} <= names
    assert len(pd.read_csv(out_dir / "jobs.csv")) == 6 * len(case.jobs)
    # a generator instead of a table: the same draws as the library's
    mc = runner.invoke(app, ["sweep", "three-area", "--monte-carlo", "6", "--seed", "9",
                             "--damping-sigma", "0.3", "-f", "json"])  # fmt: skip
    assert json.loads(mc.stdout)["summary"] == data["summary"]


@pytest.mark.parametrize(
    "args",
    [
        [],
        ["--monte-carlo", "5", "--inertia-decline", "3"],
        ["--scenarios", "missing.csv"],
        ["--inertia-decline", "60", "--share", "0.05"],
        ["--monte-carlo", "3", "--time-limit", "5"],  # a solve's limit without --optimize
    ],
)
def test_sweep_command_bad_input(tmp_path, args):
    from typer.testing import CliRunner

    from advisor.cli import app

    out_dir = tmp_path / "out"
    got = CliRunner().invoke(app, ["sweep", "three-area", *args, "--out", str(out_dir)])
    assert got.exit_code == 2
    assert got.stderr.startswith("error:")
    assert "Traceback" not in got.stderr
    assert not out_dir.exists()


@pytest.mark.parametrize("kind", ["file", "others", "dot", "empty"])
def test_out_folder_that_cannot_be_replaced_whole_is_refused_before_work(
    tmp_path, monkeypatch, kind
):
    # --out replaces a folder whole: a file, a folder holding other files (the current folder
    # too) and an empty name are refused, exit 2, and nothing of the user's is touched
    from typer.testing import CliRunner

    from advisor.cli import app

    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("mine")
    monkeypatch.chdir(work)
    out = {"file": "notes.txt", "others": str(work), "dot": ".", "empty": ""}[kind]
    got = CliRunner().invoke(app, ["sweep", "three-area", "--monte-carlo", "3", "--out", out])
    assert got.exit_code == 2, got.output
    assert "Traceback" not in got.stderr
    assert (work / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in work.iterdir()) == ["notes.txt"]


def test_out_folder_of_our_own_files_is_replaced(tmp_path):
    from typer.testing import CliRunner

    from advisor.cli import app

    out = tmp_path / "out"
    runner = CliRunner()
    assert (
        runner.invoke(
            app, ["sweep", "three-area", "--monte-carlo", "3", "--out", str(out)]
        ).exit_code
        == 0
    )
    first = pd.read_csv(out / "fleet.csv")
    again = runner.invoke(app, ["sweep", "three-area", "--monte-carlo", "5", "--out", str(out)])
    assert again.exit_code == 0
    assert len(pd.read_csv(out / "fleet.csv")) == 5 != len(first)


def test_distributed_sweep_is_identical_to_the_serial_run():
    # dask.distributed (installed with advisor[sweep], as CI does): two worker processes, the
    # scenarios in many blocks; every table equal to the serial run's, block order kept
    distributed = pytest.importorskip("distributed")
    case = load_case("fleet")
    sc = monte_carlo(case, 300, seed=5, damping_sigma=0.3, energy_sigma=0.1)
    serial = sweep_screen(case, sc, block_floats=20_000)
    seen = []
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, dashboard_address=":0", processes=True
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        spread = sweep_screen(
            case, sc, client=client, block_floats=20_000, progress=lambda d, t: seen.append((d, t))
        )
    parts = len(seen)
    assert parts > 4  # many blocks
    assert seen[-1] == (parts, parts)
    assert [d for d, _ in seen] == list(range(1, parts + 1))
    pd.testing.assert_frame_equal(serial.jobs, spread.jobs)
    pd.testing.assert_frame_equal(serial.fleet, spread.fleet)
    pd.testing.assert_frame_equal(serial.summary, spread.summary)


@pytest.mark.slow  # waits out the connection timeout, 10 s: in CI's second step
def test_sweep_command_with_an_unreachable_scheduler():
    pytest.importorskip("distributed")  # installed with the extra advisor[sweep], as CI does
    from typer.testing import CliRunner

    from advisor.cli import app

    got = CliRunner().invoke(
        app, ["sweep", "three-area", "--monte-carlo", "3", "--scheduler", "tcp://127.0.0.1:9"]
    )
    assert got.exit_code == 2
    assert "--scheduler" in got.stderr
    assert "cannot reach" in got.stderr


def _inside(t, windows):
    return any(a <= t <= b for a, b in windows)


@pytest.mark.parametrize("name", ["three-area", "ieee39"])
def test_windows_of_one_scenario_are_outside_the_screens_danger_bands(name):
    # with the case as its only scenario, a grid period is in a safe window exactly when it is
    # outside every danger band of the job (advisor.criterion.job_danger_bands, root-found
    # edges), up to one grid step at a band's edge
    from advisor.coefficients import Study
    from advisor.criterion import job_danger_bands

    case = load_case(name)
    win = sweep_windows(case, Scenarios.of_case(case, [0]), points=300)
    study = Study.from_case(case)
    bands = job_danger_bands(study)
    k, o, j, _ = study.shape
    from advisor.criterion import SCAN_WIDEN

    periods = study.fleet.iteration_period_s  # the scan range as sweep_windows widens it
    lo_scan = min(study.scan_periods_s[0], periods.min() / SCAN_WIDEN)
    hi_scan = max(study.scan_periods_s[1], periods.max() * SCAN_WIDEN)
    checked = 0
    for jj, row in win.iterrows():
        step = row["grid_step"]
        job_bands = [b for kk in range(k) for oo in range(o) for b in bands[(kk * o + oo) * j + jj]]
        lo = row["windows_all"][0][0]
        hi = row["windows_all"][-1][1]
        for t in np.geomspace(lo, hi, 300):
            in_band = any(a < t < b for a, b in job_bands)
            near_edge = any(abs(np.log(t / e)) < 1.5 * step for b in job_bands for e in b)
            if not near_edge:
                assert _inside(t, row["windows_all"]) != in_band, (row["job"], t)
        # the edges inside the scan range are bisected: each is a band edge, to 1e-7
        edges = [e for b in job_bands for e in b]
        inner = [e for w in row["windows_all"] for e in w if lo_scan * 1.001 < e < hi_scan / 1.001]
        for e in inner:
            assert min(abs(e / b - 1) for b in edges) < 1e-7, (row["job"], e)
        checked += len(inner)
    assert checked  # edges to compare with
    assert win["windows_all"].equals(win["windows_share"])


def test_windows_over_scenarios_are_the_intersection_and_the_share():
    case = load_case("fleet")
    sc = monte_carlo(case, 40, seed=8, damping_sigma=0.4)
    every = sweep_windows(case, sc, fraction=1.0, points=200)
    share = sweep_windows(case, sc, fraction=0.5, points=200)
    ones = [sweep_windows(case, Scenarios(
        sc.hours[[s]], sc.frequency_hz[[s]], sc.damping_ratio[[s]], sc.kinetic_energy_j[[s]],
        sc.mode_names, sc.area_names, "one"), points=200) for s in range(40)]  # fmt: skip
    grid = np.geomspace(1.0, 10.0, 200)
    for j, row in every.iterrows():
        assert row["windows_all"] == row["windows_share"]  # fraction 1 is every scenario
        for t in grid:
            safe_in = [_inside(t, one.loc[j, "windows_all"]) for one in ones]
            assert _inside(t, row["windows_all"]) == all(safe_in)
            assert _inside(t, share.loc[j, "windows_share"]) == (np.mean(safe_in) >= 0.5)


def test_sweep_command_windows(tmp_path):
    import json

    from typer.testing import CliRunner

    from advisor.cli import app

    case = load_case("three-area")
    got = CliRunner().invoke(
        app,
        ["sweep", "three-area", "--monte-carlo", "30", "--seed", "4", "--damping-sigma", "0.3",
         "--windows", "--fraction", "0.8", "-f", "json", "--out", str(tmp_path / "o")],
    )  # fmt: skip
    assert got.exit_code == 0, got.output
    ref = sweep_windows(case, monte_carlo(case, 30, seed=4, damping_sigma=0.3), 0.8)
    rows = json.loads(got.stdout)["windows"]
    assert [r["windows_share"] for r in rows] == list(ref["windows_share"])
    assert [r["windows_all"] for r in rows] == list(ref["windows_all"])
    saved = pd.read_csv(tmp_path / "o" / "windows.csv")
    assert [json.loads(w) for w in saved["windows_all"]] == list(ref["windows_all"])


def test_n_star_map_is_the_screens_n_star_per_hour():
    # N*(hour, T) = limit / (the job's worst per-GPU deviation under the rule, eq. 8 extended):
    # with the case as each of three scenarios, every row is the screening core's N* at T
    from advisor.coefficients import Study
    from advisor.criterion import n_star_gpus, rule_deviation_per_gpu_hz
    from advisor.sweep import n_star_map

    case = load_case("three-area")
    study = Study.from_case(case)
    hours, periods, n_star = n_star_map(case, Scenarios.of_case(case, [0, 1, 2]), 3, points=50)
    _, c = study.coefficients(iteration_period_s=periods[:, None, None, None])  # (P,K,O,J,N)
    per_gpu = rule_deviation_per_gpu_hz(c[:, :, :, 3], study.rule).max(axis=(1, 2))
    want = n_star_gpus(study.limit_hz, per_gpu)
    assert list(hours) == [0, 1, 2]
    for row in n_star:
        assert row == pytest.approx(want, rel=1e-12)


def test_sweep_command_writes_its_figure(tmp_path):
    from typer.testing import CliRunner

    from advisor.cli import app

    out = tmp_path / "o"
    got = CliRunner().invoke(
        app, ["sweep", "three-area", "--monte-carlo", "20", "--workers", "1", "--out", str(out)]
    )
    assert got.exit_code == 0, got.output
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_case_at_is_the_case_with_the_scenarios_values():
    data = _data("three-area")
    case = case_from_dict(data)
    sc = monte_carlo(case, 3, seed=2, damping_sigma=0.3, frequency_sigma=0.1, energy_sigma=0.2)
    for s in range(3):
        got, ref = sc.case_at(case, s), _case_at(data, sc, s)
        assert got.model_dump() == ref.model_dump()
        pd.testing.assert_frame_equal(screen(got).fleet, screen(ref).fleet)
    with pytest.raises(ValueError, match="another case"):
        sc.case_at(load_case("ieee39"), 0)


# ---- the optimiser over scenarios ---------------------------------------------------------------
PLAN_SCENARIOS = {"draws": 6, "seed": 1, "damping_sigma": 0.3, "frequency_sigma": 0.1}


@pytest.fixture(scope="module")
def fleet_plans():
    """The packaged fleet (accumulation, options, padding jobs) over six draws, some of which
    the request fits, planned serially."""
    case = load_case("fleet")
    sc = monte_carlo(case, **PLAN_SCENARIOS, energy_sigma=0.1)
    return case, sc, sweep_optimize(case, sc)


def test_sweep_optimize_is_the_optimiser_one_scenario_at_a_time(fleet_plans):
    # each hour against advisor.optimize on the case carrying that hour's modes and areas; the
    # hours where the request fits take no solve and must be what the optimiser returns there
    case, sc, got = fleet_plans
    data = _data("fleet")
    fits = request_fits(case, sc)
    assert 0 < fits.sum() < len(sc)  # both kinds of hour
    assert got.hours["solved"].tolist() == (~fits).tolist()
    for s in range(len(sc)):
        ref = optimize(_case_at(data, sc, s), remedies=False)
        row = got.hours.iloc[s]
        assert row["status"] == ref.status
        assert row["objective"] == pytest.approx(ref.objective, rel=1e-12)
        assert row["upper_bound"] == pytest.approx(ref.upper_bound, rel=1e-12)
        assert row["value_share"] == pytest.approx(ref.objective / ref.requested_objective)
        plan = got.jobs[got.jobs["hour"] == sc.hours[s]].reset_index(drop=True)
        pd.testing.assert_frame_equal(
            plan.drop(columns="hour"), ref.plan[plan.columns[1:]], check_dtype=False
        )
        if fits[s]:
            assert ref.status == "optimal"
            assert ref.objective == ref.requested_objective
    unsafe = ~screen_fleet_safe(case, sc)
    assert np.all(got.hours["value_share"][unsafe] < 1.0)  # unsafe hours cost throughput
    summary = got.summary.set_index("job")
    for spec in case.jobs:
        mine = got.jobs[got.jobs["job"] == spec.name]
        assert summary.loc[spec.name, "hours_changed"] == mine["changed"].sum()
        assert summary.loc[spec.name, "least_gpus"] == mine["n_gpu"].min()


def test_sweep_optimize_tables_are_the_per_hour_plans_in_scenario_order(fleet_plans):
    # reference: advisor.optimize on each hour's case (which returns the request, unsolved,
    # where it fits), its plan and hour row, hour after hour: what a loop over the hours gives.
    # The sweep builds the hours where the request fits in one table, beside the solves, and
    # must give exactly these tables, dtypes and row order included
    case, sc, got = fleet_plans
    data = _data("fleet")
    refs = [optimize(_case_at(data, sc, s), remedies=False) for s in range(len(sc))]
    plans = [r.plan.assign(hour=h)[PLAN_JOB_COLUMNS] for r, h in zip(refs, sc.hours, strict=True)]
    pd.testing.assert_frame_equal(got.jobs, pd.concat(plans, ignore_index=True))
    assert got.jobs["hour"].tolist() == np.repeat(sc.hours, len(case.jobs)).tolist()
    assert got.hours["hour"].tolist() == sc.hours.tolist()
    assert got.hours["note"].tolist() == ["; ".join(r.notes) for r in refs]


def screen_fleet_safe(case, sc):
    return (sweep_screen(case, sc).fleet["verdict"] == "safe").to_numpy()


def _same_plans(a, b):
    pd.testing.assert_frame_equal(a.hours.drop(columns="seconds"), b.hours.drop(columns="seconds"))
    pd.testing.assert_frame_equal(a.jobs, b.jobs)
    pd.testing.assert_frame_equal(a.summary, b.summary)


@pytest.mark.slow  # 8 s: a worker killed and its tasks re-run
def test_distributed_optimisation_survives_a_killed_worker(fleet_plans):
    # two worker processes; when the first solve comes back, one worker is killed (its
    # process exits): its solve in flight is rerun elsewhere, the nanny starts a new worker,
    # and the plans equal the serial run's
    distributed = pytest.importorskip("distributed")
    case, sc, serial = fleet_plans
    killed, in_flight = [], []
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, dashboard_address=":0", processes=True
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        pids = client.run(os.getpid)  # worker address -> its process
        before = set(pids)

        def kill_one(done, total):
            if not killed:
                busy = client.processing()  # a worker holding a solve right now
                victim = next((w for w in sorted(busy) if busy[w]), sorted(pids)[0])
                in_flight.extend(busy.get(victim, ()))
                os.kill(pids[victim], signal.SIGKILL)
                killed.append(victim)

        spread = sweep_optimize(case, sc, client=client, progress=kill_one)
        client.wait_for_workers(2, timeout=60)
        after = set(client.scheduler_info()["workers"])
    assert killed
    assert killed[0] not in after
    assert after != before
    assert in_flight  # it held a solve when it died
    assert spread.failed == []
    _same_plans(serial, spread)


def test_a_task_that_keeps_failing_leaves_its_hour_failed_and_the_rest_whole(
    fleet_plans, monkeypatch
):
    distributed = pytest.importorskip("distributed")
    import advisor.sweep as sweep_module

    case, sc, serial = fleet_plans
    lost = int(np.flatnonzero(serial.hours["solved"])[0])
    real = sweep_module._plan_hour

    def flaky(case_, scenarios, s, time_limit_s):  # dask runs a copy: no counting in here
        if s == lost:
            raise MemoryError("worker out of memory")
        return real(case_, scenarios, s, time_limit_s)

    monkeypatch.setattr(sweep_module, "_plan_hour", flaky)
    with distributed.Client(processes=False, n_workers=1, dashboard_address=":0") as client:
        got = sweep_optimize(case, sc, client=client)
    assert got.failed == [sc.hours[lost]]
    row = got.hours.iloc[lost]
    assert row["status"] == "failed"
    assert "MemoryError" in row["note"]
    assert np.isnan(row["objective"])
    keep = got.hours.index != lost
    pd.testing.assert_frame_equal(
        got.hours[keep].drop(columns="seconds"), serial.hours[keep].drop(columns="seconds")
    )
    pd.testing.assert_frame_equal(
        got.jobs, serial.jobs[serial.jobs["hour"] != sc.hours[lost]].reset_index(drop=True)
    )


def test_a_lost_screen_block_is_marked_and_the_rest_kept(monkeypatch):
    distributed = pytest.importorskip("distributed")
    import advisor.sweep as sweep_module

    case = load_case("fleet")
    sc = monte_carlo(case, 60, seed=5, damping_sigma=0.3)
    serial = sweep_screen(case, sc, block_floats=20_000)
    real = sweep_module._screen_block

    def flaky(case_, scenarios, rows):
        if rows.start == 0:
            raise MemoryError("worker out of memory")
        return real(case_, scenarios, rows)

    monkeypatch.setattr(sweep_module, "_screen_block", flaky)
    with distributed.Client(processes=False, n_workers=1, dashboard_address=":0") as client:
        got = sweep_screen(case, sc, client=client, block_floats=20_000)
    first = sweep_module.blocks(case, sc, 20_000)[0]
    lost = sc.hours[first].tolist()
    assert got.failed == lost
    assert 0 < len(lost) < len(sc)
    fleet = got.fleet.set_index("hour")
    assert (fleet.loc[lost, "verdict"] == "not screened").all()
    assert fleet.loc[lost, "deviation_mhz"].isna().all()
    assert fleet.loc[lost, "mode"].isna().all()
    kept = ~got.fleet["hour"].isin(lost)
    pd.testing.assert_frame_equal(got.fleet[kept], serial.fleet[kept])
    assert (got.summary["hours"] == len(sc) - len(lost)).all()
    rest = serial.jobs[~serial.jobs["hour"].isin(lost)]
    expect = rest.groupby("job", sort=False)["deviation_mhz"].max()
    assert got.summary.set_index("job")["worst_deviation_mhz"].to_dict() == pytest.approx(
        expect.to_dict(), rel=1e-12
    )


def test_sweep_command_optimize_writes_the_plans(tmp_path, fleet_plans):
    pytest.importorskip("pyarrow")  # it reads the Parquet tables back; advisor[sweep], as CI does
    from typer.testing import CliRunner

    from advisor.cli import app

    case, _, ref = fleet_plans
    out = tmp_path / "o"
    args = ["sweep", "fleet", "--monte-carlo", "6", "--seed", "1", "--damping-sigma", "0.3",
            "--frequency-sigma", "0.1", "--energy-sigma", "0.1", "--optimize",
            "--workers", "1"]  # fmt: skip
    got = CliRunner().invoke(app, [*args, "-f", "json", "--out", str(out)])
    assert got.exit_code == 0, got.output
    data = json.loads(got.stdout)
    assert [r["objective"] for r in data["plans"]["hours"]] == list(ref.hours["objective"])
    assert [r["status"] for r in data["plans"]["hours"]] == list(ref.hours["status"])
    assert data["failed"] == []
    saved = pd.read_csv(out / "plans.csv")
    # CSV holds 10 significant digits (files.write_csv); Parquet holds the doubles
    assert saved["objective"].tolist() == pytest.approx(ref.hours["objective"].tolist(), rel=1e-9)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "plan_jobs.parquet"), ref.jobs)
    assert len(pd.read_csv(out / "plan_summary.csv")) == len(case.jobs)
    text = CliRunner().invoke(app, args)
    assert text.exit_code == 0, text.output
    fits = int((~ref.hours["solved"]).sum())
    assert f"the request fits in {fits} (" in text.stdout
    assert f"{len(ref.hours) - fits} solved (" in text.stdout
    assert f"least {ref.hours['value_share'].min():.4f}" in text.stdout


def test_windows_on_a_cluster_are_the_serial_windows():
    distributed = pytest.importorskip("distributed")
    case = load_case("three-area")
    sc = monte_carlo(case, 40, seed=3, damping_sigma=0.3, frequency_sigma=0.05)
    serial = sweep_windows(case, sc, 0.9, points=120, block_floats=5_000)
    with distributed.Client(processes=False, n_workers=2, dashboard_address=":0") as client:
        spread = sweep_windows(case, sc, 0.9, points=120, client=client, block_floats=5_000)
    pd.testing.assert_frame_equal(serial, spread)
    assert any(len(w) for w in serial["windows_all"])  # windows to compare


def test_a_network_case_is_swept_on_its_two_area_modes_and_says_so():
    from typer.testing import CliRunner

    from advisor.cli import app

    got = CliRunner().invoke(app, ["sweep", "ieee39-network", "--monte-carlo", "3", "-f", "json"])
    assert got.exit_code == 0, got.output
    data = json.loads(got.stdout)
    assert any("two-area modes" in n for n in data["notes"])
    assert "note: screened on the case's two-area modes" in got.stderr  # stderr in JSON form too
    ref = sweep_screen(load_case("ieee39-network"), monte_carlo(load_case("ieee39-network"), 3, 0))
    assert [r["deviation_mhz"] for r in data["fleet"]] == pytest.approx(
        ref.fleet["deviation_mhz"].tolist(), rel=1e-12
    )


def test_lost_windows_are_not_reported_and_the_command_exits_1(tmp_path, monkeypatch):
    # windows over fewer hours than asked would be too wide: a job whose windows task is lost
    # after its retries gets none (complete false); the other jobs' windows are the serial ones,
    # the command writes what it has, names the job on stderr and exits 1
    distributed = pytest.importorskip("distributed")
    from typer.testing import CliRunner

    import advisor.sweep as sweep_module
    from advisor.cli import app

    case = load_case("three-area")
    sc = monte_carlo(case, 30, seed=4, damping_sigma=0.3)
    serial = sweep_windows(case, sc, 0.8)
    real = sweep_module._window_block

    def flaky(case_, scenarios, rows, job, periods_s):
        if job == 1:
            raise MemoryError("worker out of memory")
        return real(case_, scenarios, rows, job, periods_s)

    monkeypatch.setattr(sweep_module, "_window_block", flaky)
    with distributed.LocalCluster(
        n_workers=1, processes=False, dashboard_address=":0"
    ) as cluster, distributed.Client(cluster) as client:  # fmt: skip
        got = sweep_windows(case, sc, 0.8, client=client)
        assert got["complete"].tolist() == [j != 1 for j in range(len(case.jobs))]
        assert got.loc[1, "windows_all"] is None
        keep = got["complete"]
        pd.testing.assert_frame_equal(got[keep], serial[keep])
        out = tmp_path / "o"
        run = CliRunner().invoke(
            app,
            ["sweep", "three-area", "--monte-carlo", "30", "--seed", "4", "--damping-sigma",
             "0.3", "--windows", "--fraction", "0.8", "--scheduler", cluster.scheduler_address,
             "--out", str(out)],
        )  # fmt: skip
    assert run.exit_code == 1, run.output
    assert case.jobs[1].name in run.stderr
    assert "lost" in run.stderr
    assert (out / "windows.csv").exists()
    assert (out / "fleet.csv").exists()


def test_a_sweep_with_every_block_lost_names_no_worst_hour(monkeypatch):
    distributed = pytest.importorskip("distributed")
    import advisor.sweep as sweep_module

    case = load_case("fleet")
    sc = monte_carlo(case, 10, seed=5, damping_sigma=0.3)

    def lost(case_, scenarios, rows):
        raise MemoryError("worker out of memory")

    monkeypatch.setattr(sweep_module, "_screen_block", lost)
    with distributed.Client(processes=False, n_workers=1, dashboard_address=":0") as client:
        got = sweep_screen(case, sc, client=client)
    assert got.failed == sc.hours.tolist()
    assert (got.summary["hours"] == 0).all()
    assert (got.summary["hours_in_violation"] == 0).all()
    assert got.summary["worst_hour"].isna().all()
    assert got.summary["worst_mode"].isna().all()
    assert got.summary["worst_area"].isna().all()
    assert (got.fleet["verdict"] == "not screened").all()


def test_a_malformed_scheduler_address_is_bad_input():
    pytest.importorskip("distributed")  # installed with the extra advisor[sweep], as CI does
    from typer.testing import CliRunner

    from advisor.cli import app

    for address in ("nonsense", "bogus://x"):
        got = CliRunner().invoke(
            app, ["sweep", "three-area", "--monte-carlo", "3", "--scheduler", address]
        )
        assert got.exit_code == 2, got.output
        assert "--scheduler" in got.stderr
        assert "Traceback" not in got.stderr


def test_without_dask_a_cluster_is_refused_naming_the_flag_asked(monkeypatch):
    import sys

    from typer.testing import CliRunner

    from advisor.cli import app

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # its import now fails
    for flags, named in (
        (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler"),
        (["--workers", "2"], "--workers"),
    ):
        got = CliRunner().invoke(app, ["sweep", "three-area", "--monte-carlo", "3", *flags])
        assert got.exit_code == 2, got.output
        assert f"error: {named}: a dask cluster needs the extra" in got.stderr
        assert "advisor[sweep]" in got.stderr


def test_where_the_command_runs_its_tasks():
    # this process for one task, for --workers 1, and for a screen of fewer blocks than make
    # a cluster pay (CHEAP_TASKS_FOR_A_CLUSTER); no cluster is started by these calls
    from advisor.cli import CHEAP_TASKS_FOR_A_CLUSTER, _Engine

    with _Engine(None, None) as engine:
        assert engine.client(0) is None
        assert engine.client(1) is None
        assert engine.client(CHEAP_TASKS_FOR_A_CLUSTER - 1, cheap=True) is None
    with _Engine(1, None) as engine:
        assert engine.client(10_000) is None


def test_a_bad_cell_names_its_value_plainly(tmp_path):
    case = load_case("three-area")
    table = tmp_path / "s.csv"
    frame = Scenarios.of_case(case, [0, 1]).to_frame()
    frame.loc[1, f"{case.modes[0].name}.damping_ratio"] = 1.5
    frame.to_csv(table, index=False)
    with pytest.raises(CaseError) as err:
        read_scenarios(table, case)
    assert "(got 1.5)" in str(err.value)
    assert "line 3" in str(err.value)


def test_a_local_cluster_starts_while_the_dashboard_port_is_taken():
    # distributed's scheduler serves HTTP on 8787 unless told otherwise and warns when that port
    # is taken (another cluster, a second sweep): the command's cluster asks for any free port
    distributed = pytest.importorskip("distributed")  # advisor[sweep], as CI does
    import socket

    from typer.testing import CliRunner

    from advisor.cli import app

    assert distributed
    held = socket.socket()
    try:
        held.bind(("", 8787))
        held.listen()
    except OSError:
        pass  # already taken by someone else: the condition this test sets up
    try:
        got = CliRunner().invoke(
            app, ["sweep", "three-area", "--monte-carlo", "3", "--workers", "2", "-f", "json"]
        )
    finally:
        held.close()
    assert got.exit_code == 0, got.output
    assert "already in use" not in got.stderr


def test_an_inertia_share_out_of_range_names_the_flag():
    from typer.testing import CliRunner

    from advisor.cli import app

    got = CliRunner().invoke(app, ["sweep", "fleet", "--inertia-decline", "3", "--share", "2"])
    assert got.exit_code == 2
    assert "error: --share: must lie in [0, 1) (got 2.0)" in got.stderr
