"""Plans robust over scenarios (issue 18, item 3; advisor.optimizer.robust).

References, independent of the cutting-plane loop under test:

- the optimum of the *whole* robust programme written at once (the case's rows and every hour's
  rows from the start), solved by scipy's ``milp``;
- the screening core (``advisor.screen``) of the plan, as a schema-v1 case requested as planned,
  at every listed hour (``Scenarios.case_at``), row by row.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from scipy.optimize import Bounds, LinearConstraint, milp
from typer.testing import CliRunner

from advisor.case import case_from_dict
from advisor.cli import app
from advisor.coefficients import Study
from advisor.optimizer import plan as plan_module
from advisor.optimizer.robust import _HourRows, merge_hours, optimize_robust
from advisor.scenarios import Scenarios, monte_carlo
from advisor.screen import screen
from advisor.simulate import planned_case
from tests.test_optimize import grid_data

runner = CliRunner()


def fleet(seed: int) -> dict:
    """Three jobs in three areas, each with two or three schedule options, a limit the request
    breaks in most hours."""
    rng = np.random.default_rng(seed)
    data = grid_data(rule="envelope", limit=float(rng.uniform(15.0, 30.0)))
    for i, site in enumerate(["sa", "sb", "sc"]):
        options = [
            {"iteration_period_s": float(rng.uniform(1.2, 8.0)),
             "duty": float(rng.uniform(0.3, 0.9)), "throughput": float(rng.uniform(0.7, 1.0))}
            for _ in range(int(rng.integers(1, 3)))
        ]  # fmt: skip
        gpus = int(rng.integers(10_000, 60_000))
        data["jobs"].append({
            "name": f"j{i}", "site": site, "gpus": gpus,
            "iteration_period_s": float(rng.uniform(1.2, 8.0)),
            "duty": float(rng.uniform(0.3, 0.9)),
            "min_gpus": int(rng.choice([0, gpus // 4])),
            "schedule": {"kind": "options", "options": options},
        })  # fmt: skip
    return data


def hours_of(case, seed: int, n: int = 24) -> Scenarios:
    """``n`` hours drawn about the case's modes, the first two repeated at the end."""
    sc = monte_carlo(case, n, seed, damping_sigma=0.25, frequency_sigma=0.05, energy_sigma=0.1)
    pick = np.r_[np.arange(n), 0, 1]
    out = sc.take(pick, source="test")
    return Scenarios(np.arange(pick.size, dtype=float), out.frequency_hz, out.damping_ratio,
                     out.kinetic_energy_j, out.mode_names, out.area_names, "test")  # fmt: skip


def whole_programme_optimum(case, scenarios: Scenarios) -> float | None:
    """The robust programme with every hour's rows from the start, by scipy's milp (one option
    per job, whole GPUs, every row within the limit less HiGHS's margin of the optimiser)."""
    study = Study.from_case(case)
    p = plan_module._build(case, study, extra=_HourRows(scenarios, list(range(len(scenarios)))))
    prog = p.programme
    x = prog.job.size
    lo, hi = prog.sizes()
    assign = np.zeros((prog.n_jobs, 2 * x))
    assign[prog.job, np.arange(x)] = 1.0
    eye = np.eye(x)
    rows = prog.deviation / prog.limit_hz
    res = milp(
        np.concatenate([np.zeros(x), -prog.value]),
        constraints=[
            LinearConstraint(assign, 1, 1),
            LinearConstraint(np.hstack([np.diag(lo), -eye]), -np.inf, 0),
            LinearConstraint(np.hstack([-np.diag(hi), eye]), -np.inf, 0),
            LinearConstraint(np.hstack([np.zeros_like(rows), rows]), -np.inf, 1.0 - 1e-9),
        ],
        integrality=np.ones(2 * x),
        bounds=Bounds(0, np.concatenate([np.ones(x), hi])),
        options={"mip_rel_gap": 1e-12},
    )
    return None if res.status == 2 else -float(res.fun)


def assert_safe_in_every_hour(case, result, scenarios: Scenarios) -> None:
    planned = planned_case(case, result)
    for s in range(len(scenarios)):
        out = screen(scenarios.case_at(planned, s))
        assert out.safe, f"hour {s}"


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_robust_plan_is_the_whole_programmes_optimum_and_safe_every_hour(seed):
    case = case_from_dict(fleet(seed))
    scenarios = hours_of(case, seed)
    best = whole_programme_optimum(case, scenarios)
    result = optimize_robust(case, scenarios, remedies=False)
    if best is None:
        assert result.status == "infeasible"
        return
    assert result.status == "optimal"
    assert result.objective == pytest.approx(best, rel=1e-7)
    assert result.upper_bound >= best * (1 - 1e-9)
    assert_safe_in_every_hour(case, result, scenarios)
    # the loop entered only some of the distinct hours, and merged the two repeated ones
    assert result.robust["hours_listed"] == len(scenarios)
    assert result.robust["hours_distinct"] == len(scenarios) - 2
    assert result.robust["hours_in_programme"] < result.robust["hours_distinct"]


def test_the_hours_table_is_the_screens_margin_at_every_hour():
    """Each listed hour's margin is the screen's least fleet margin there (the case's rule)."""
    case = case_from_dict(fleet(1))
    scenarios = hours_of(case, 1)
    result = optimize_robust(case, scenarios, remedies=False)
    planned = planned_case(case, result)
    assert list(result.hours["hour"]) == list(scenarios.hours)
    for s in range(len(scenarios)):
        out = screen(scenarios.case_at(planned, s))
        least = float(out.fleet["margin_mhz"].min())
        assert result.hours.loc[s, "margin_mhz"] == pytest.approx(least, abs=1e-9)
    assert result.robust["least_margin_mhz"] == pytest.approx(result.hours["margin_mhz"].min())
    # the repeated hours (the last two) have the margins of the hours they repeat
    assert result.hours["margin_mhz"].iloc[-2] == result.hours["margin_mhz"].iloc[0]


def test_the_nominal_plan_breaks_some_hour_and_the_robust_one_gives_up_throughput():
    """The premise: the plan at the case's modes alone is over the limit in some listed hour;
    the robust plan is worth no more than it (a plan safe in more rows)."""
    case = case_from_dict(fleet(0))
    scenarios = hours_of(case, 0)
    nominal = plan_module.optimize(case, remedies=False)
    planned = planned_case(case, nominal)
    assert not all(screen(scenarios.case_at(planned, s)).safe for s in range(len(scenarios)))
    robust = optimize_robust(case, scenarios, remedies=False)
    assert robust.objective <= nominal.objective * (1 + 1e-12)


def test_merging_keeps_the_first_of_each_and_maps_every_hour():
    case = case_from_dict(fleet(0))
    scenarios = hours_of(case, 0, n=5)
    distinct, of_hour = merge_hours(scenarios)
    assert len(distinct) == 5
    assert list(of_hour) == [0, 1, 2, 3, 4, 0, 1]
    np.testing.assert_array_equal(distinct.frequency_hz, scenarios.frequency_hz[:5])


def test_a_loop_that_adds_no_hour_is_caught(monkeypatch):
    """Seeded bug: a loop that enters no hour's rows plans at the case's modes alone; the
    re-check at every hour finds that plan over the limit, and no plan is reported."""
    from advisor.optimizer import robust

    case = case_from_dict(fleet(0))
    scenarios = hours_of(case, 0)
    monkeypatch.setattr(robust, "_worst_hours", lambda over, excess, known: [])
    result = optimize_robust(case, scenarios, remedies=False)
    assert result.status == "failed"  # the re-check at every hour refuses it
    assert result.plan.empty


def write_hours(case, scenarios: Scenarios, path, energies: bool = True) -> None:
    """The hours as a scenario table file (the sweep's columns)."""
    import pandas as pd

    cols = {"hour": scenarios.hours}
    for k, m in enumerate(case.modes):
        cols[f"{m.name}.frequency_hz"] = scenarios.frequency_hz[:, k]
        cols[f"{m.name}.damping_ratio"] = scenarios.damping_ratio[:, k]
    if energies:
        for a, name in enumerate(case.areas):
            cols[f"{name}.kinetic_energy_gws"] = scenarios.kinetic_energy_j[:, a] / 1e9
    pd.DataFrame(cols).to_csv(path, index=False)


def test_the_command_plans_over_a_scenario_file(tmp_path):
    data = fleet(2)
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    case = case_from_dict(data)
    scenarios = hours_of(case, 2, n=8)
    table = tmp_path / "hours.csv"
    write_hours(case, scenarios, table)
    res = runner.invoke(app, ["optimize", str(path), "--scenarios", str(table), "-f", "json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["robust"]["hours_listed"] == 10
    assert len(out["hours"]) == 10
    assert min(h["margin_mhz"] for h in out["hours"]) >= 0.0
    table_out = runner.invoke(app, ["optimize", str(path), "--scenarios", str(table)])
    assert table_out.exit_code == 0
    assert "listed hours" in table_out.output
    bad = tmp_path / "bad.csv"
    bad.write_text("hour,m9.frequency_hz\n0,0.5\n", encoding="utf-8")
    res = runner.invoke(app, ["optimize", str(path), "--scenarios", str(bad)])
    assert res.exit_code == 2
    assert "m9" in res.output
    assert "Traceback" not in res.output
    res = runner.invoke(app, ["optimize", str(path), "--share", "0.9"])
    assert res.exit_code == 2
    assert "needs --scenarios" in res.output
    res = runner.invoke(
        app, ["optimize", str(path), "--scenarios", str(table), "--share", "0.5", "-f", "json"]
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["robust"]["share_asked"] == 0.5
    assert out["robust"]["hours_safe"] >= 5  # of 10


def test_the_report_shows_the_margin_over_the_hours(tmp_path):
    data = fleet(3)
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    case = case_from_dict(data)
    scenarios = hours_of(case, 3, n=6)
    table = tmp_path / "hours.csv"
    write_hours(case, scenarios, table, energies=False)
    out = tmp_path / "rep"
    res = runner.invoke(
        app, ["report", str(path), "--plan", "--scenarios", str(table), "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "Robust over the listed hours" in page
    data_out = json.loads((out / "report.json").read_text(encoding="utf-8"))
    robust = data_out["optimize"]["robust"]
    assert robust["hours_listed"] == 8
    hours = data_out["optimize"]["hours"]
    assert robust["least_margin_mhz"] == pytest.approx(min(h["margin_mhz"] for h in hours))
    assert "--scenarios" in data_out["inputs"]["command"]
    res = runner.invoke(app, ["report", str(path), "--scenarios", str(table), "--out", str(out)])
    assert res.exit_code == 2
    assert "needs --plan" in res.output


def subset_optimum(case, scenarios: Scenarios, keep: np.ndarray) -> float | None:
    """The whole programme's optimum over the hours where ``keep`` (scipy's milp)."""
    sub = scenarios.take(np.flatnonzero(keep), source="subset")
    return whole_programme_optimum(case, sub)


@pytest.mark.parametrize("seed", [pytest.param(2, marks=pytest.mark.slow), 3])
def test_a_plan_for_a_share_of_the_hours_is_bracketed_by_the_enumerated_optimum(seed):
    """``share``: safe in at least q of the listed hours. Reference: every subset of the six
    hours with at least q * 6 of them, each solved whole by scipy's milp; the best of those is
    the share's optimum. The plan is worth at most it and at least the plan safe in every
    hour; the bound reported is at least it; the hours the plan keeps, counted by the screen
    at every hour, are at least q * 6."""
    import itertools

    case = case_from_dict(fleet(seed))
    scenarios = hours_of(case, seed, n=6)
    distinct, _ = merge_hours(scenarios)
    six = Scenarios(
        distinct.hours, distinct.frequency_hz, distinct.damping_ratio,
        distinct.kinetic_energy_j, distinct.mode_names, distinct.area_names, "six",
    )  # fmt: skip
    q = 0.5
    best = None
    for size in range(3, 7):
        for keep_idx in itertools.combinations(range(6), size):
            keep = np.zeros(6, bool)
            keep[list(keep_idx)] = True
            v = subset_optimum(case, six, keep)
            if v is not None:
                best = v if best is None else max(best, v)
    every = optimize_robust(case, six, remedies=False)
    result = optimize_robust(case, six, remedies=False, share=q)
    assert best is not None
    assert result.objective <= best * (1 + 1e-9) + 1e-6
    if every.objective is not None:
        assert result.objective >= every.objective * (1 - 1e-12)
    assert result.upper_bound >= best * (1 - 1e-9)
    planned = planned_case(case, result)
    safe = sum(screen(six.case_at(planned, s)).safe for s in range(6))
    assert safe >= 3
    assert result.robust["hours_safe"] == safe
    assert result.robust["hours_allowed_over"] == 3
    # on these two fleets the plan safe everywhere binds on some hour: removing it pays
    assert result.robust["hours_removed"] >= 1
    assert result.objective > every.objective


def test_the_hours_keep_the_planning_margin():
    """With ``planning_margin_share`` (issue 18, item 1) every hour's rows are held within the
    limit less the margin: the screen (which applies the margin) finds the plan safe in every
    hour, and no hour's deviation is above 0.8 of the limit."""
    data = fleet(1)
    data["planning_margin_share"] = 0.2
    case = case_from_dict(data)
    scenarios = hours_of(case, 1)
    result = optimize_robust(case, scenarios, remedies=False)
    assert result.status == "optimal"
    assert_safe_in_every_hour(case, result, scenarios)
    assert result.hours["deviation_mhz"].max() <= 0.8 * case.max_deviation_mhz * (1 + 1e-9)
    assert result.hours["margin_mhz"].min() >= 0.0
    plain = optimize_robust(case_from_dict(fleet(1)), scenarios, remedies=False)
    assert result.objective < plain.objective  # the margin costs throughput here
