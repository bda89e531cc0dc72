"""Hardware remedies: the lowest safe power floor, the cheapest store, their costs and ranking.

The closed form (issue 6): a floor P_f scales every line by s = (P_TDP - P_f)/(P_TDP - P_idle);
the deviation is linear in the lines, so the lowest safe floor is s* = min_r b_r / D_r and the
binding row then sits exactly at the limit. Each check puts the floor back into a case (as the
job's GPU model's idle power) and screens it with the screening core, which knows nothing of
remedies. Storage is checked by subtracting its output from the ideal wave and taking the
Fourier series of what the grid then sees.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml
from scipy.optimize import linprog
from typer.testing import CliRunner

from advisor import load_case, optimize, screen
from advisor.case import case_from_dict, packaged_cases
from advisor.cli import app
from advisor.coefficients import Study
from advisor.criterion import rule_deviation_per_gpu_hz
from advisor.remedies import (
    fleet_floors,
    fleet_storage,
    floor_energy_mwh_per_day,
    floor_scale,
    lowest_safe_floor_w,
    storage_for_lines,
)

runner = CliRunner()


def case_data(name: str) -> dict:
    return yaml.safe_load(packaged_cases()[name].read_text(encoding="utf-8"))


def with_floors(data: dict, floors: dict[str, float]) -> dict:
    """The case with each named job on its own GPU model whose idle power is the floor."""
    data = copy.deepcopy(data)
    case = case_from_dict(data)
    data.setdefault("gpu_models", {})
    for job in data["jobs"]:
        if job["name"] in floors:
            gpu = case.gpu(job.get("gpu_model", "H100"))
            model = f"{job.get('gpu_model', 'H100')}-floor-{job['name']}"
            data["gpu_models"][model] = {"tdp_w": gpu.tdp_w, "idle_w": floors[job["name"]]}
            job["gpu_model"] = model
    return data


@pytest.mark.parametrize("rule", ["line", "envelope"])
def test_lowest_safe_floor_puts_the_binding_mode_exactly_at_the_limit(rule):
    data = case_data("ieee39")
    data["rule"] = rule
    case = case_from_dict(data)
    before = screen(case).jobs
    res = lowest_safe_floor_w(case, "frontier")
    floor, mwh, binding = res.exact_w, res.extra_mwh_per_day, res.binding
    # closed form: s* = 50 mHz / the largest deviation of the request
    s = 50.0 / before["deviation_mhz"].max()
    assert floor == pytest.approx(700 - s * 600, rel=1e-12)
    after = screen(case_from_dict(with_floors(data, {"frontier": floor}))).jobs
    assert after["deviation_mhz"].max() == pytest.approx(50.0, rel=1e-12)
    assert after["deviation_mhz"].max() <= 50.0 * (1 + 1e-12)
    top = after.loc[after["deviation_mhz"].idxmax()]
    assert binding == f"{top['mode']} at {top['area']}"
    # any lower floor is unsafe: the rows are linear in (P_TDP - P_floor)
    lower = screen(case_from_dict(with_floors(data, {"frontier": floor - 1.0}))).jobs
    assert lower["deviation_mhz"].max() > 50.0
    # the floor to set is rounded up to a whole watt: safe, with a little margin
    assert res.setting_w == math.ceil(floor)
    set_ = screen(case_from_dict(with_floors(data, {"frontier": res.setting_w}))).jobs
    assert set_["deviation_mhz"].max() < 50.0
    # extra energy at the setting: the mean grid-side power rises by N (P_f - P_i)(1 - d)/η
    mean_before = 100_000 * (0.8 * 700 + 0.2 * 100) / 0.9
    mean_after = 100_000 * (0.8 * 700 + 0.2 * res.setting_w) / 0.9
    assert mwh == pytest.approx((mean_after - mean_before) * 24 / 1e6, rel=1e-12)


def test_paper_case_floor_figures():
    # ieee39 (line rule): 74.76 mHz at ζ = 0.03 on resonance -> s* = 0.6688, floor 298.7 W,
    # +106.0 MWh/day for 100 000 GPUs at d = 0.8, η = 0.9
    res = lowest_safe_floor_w("ieee39", "frontier")
    assert res.exact_w == pytest.approx(298.74, abs=0.01)
    assert res.setting_w == 299.0
    assert res.extra_mwh_per_day == pytest.approx(1e5 * 199 * 0.2 / 0.9 * 24 / 1e6, rel=1e-12)


def test_floor_scale_edges():
    assert floor_scale(np.array([0.01, 0.02]), np.array([0.05, 0.05])) == 1.0  # fits already
    assert floor_scale(np.array([0.1, 0.0]), np.array([0.05, 0.05])) == pytest.approx(0.5)
    assert floor_scale(np.array([0.0, 0.0]), np.array([0.05, 0.05])) == 1.0  # reaches nothing
    assert floor_scale(np.array([0.1, 0.0]), np.array([0.05, -0.01])) is None  # over without it
    assert floor_energy_mwh_per_day(1000, 100.0, 100.0, 0.8, 0.9) == 0.0


def test_fleet_floors_are_the_least_energy_and_meet_the_rows_exactly():
    case = load_case("fleet")
    res = fleet_floors(case)
    assert res.status == "optimal"
    study = Study.from_case(case)
    k, o, j, _ = study.shape
    _, c = study.coefficients()
    # envelope: each row is the sum of every job's lines
    dev = (rule_deviation_per_gpu_hz(c, study.rule) * study.fleet.n_gpu).reshape(k * o, j)
    # an independent solve of the same programme with scipy's HiGHS
    fl = study.fleet
    full = fl.n_gpu * (fl.tdp_w - fl.idle_w) * (1 - fl.duty) / fl.efficiency * 24 / 1e6
    ref = linprog(-full, A_ub=dev, b_ub=np.full(k * o, study.limit_hz), bounds=[(0, 1)] * j)
    assert res.total_mwh_per_day >= float(full.sum() + ref.fun) - 1e-9  # settings round up
    assert ref.status == 0
    exact = fl.n_gpu * (res.floor_w - fl.idle_w) * (1 - fl.duty) / fl.efficiency * 24 / 1e6
    assert exact.sum() == pytest.approx(float(full.sum() + ref.fun), rel=1e-6)
    # screened with the floors as the jobs' idle powers: the fleet sits at the limit
    floors = {n: f for n, f, s in zip(fl.names, res.floor_w, res.scale, strict=True) if s < 1}
    assert floors  # the request is over the limit
    after = screen(case_from_dict(with_floors(case_data("fleet"), floors))).fleet
    assert after["deviation_mhz"].max() == pytest.approx(36.0, rel=1e-9)
    assert after["deviation_mhz"].max() <= 36.0 * (1 + 1e-12)


def _net_lines_hz(case_name: str, design, j: int = 0) -> np.ndarray:
    """Per row: the job's deviation (line rule) from the Fourier series of wave - store."""
    case = load_case(case_name)
    study = Study.from_case(case)
    fl = study.fleet
    t_s, d = fl.iteration_period_s[j], fl.duty[j]
    swing = fl.swing_w[j] * fl.n_gpu[j]
    m = 5 * 2**14  # d m = 65 536 whole: the edges fall on samples, lines exact to 1e-8
    t = np.arange(m) / m * t_s
    wave = swing * (t < d * t_s)
    n = study.harmonics
    spec = np.fft.rfft(wave) / m
    # the store removes share y_n of line n: its output is the same Fourier component scaled
    kept = spec.copy()
    kept[n] *= 1 - design.removed
    net = np.fft.irfft(kept, n=m) * m
    lines = 2 * np.abs(np.fft.rfft(net)[n]) / m
    _, c = study.coefficients()
    per_w = c[:, :, j, :] / (2 / math.pi * fl.swing_w[j] * np.abs(np.sin(n * math.pi * d)) / n)
    k, o, _, _ = study.shape
    with np.errstate(invalid="ignore"):
        contrib = np.nan_to_num(per_w) * lines
    return rule_deviation_per_gpu_hz(contrib.reshape(k * o, -1), study.rule), wave - net


def test_storage_brings_the_binding_row_exactly_to_the_limit():
    case = load_case("ieee39")
    study = Study.from_case(case)
    fl = study.fleet
    k, o, _, _ = study.shape
    _, c = study.coefficients()
    lines = (c[:, :, 0, :] * fl.n_gpu[0]).reshape(k * o, -1)
    design = storage_for_lines(
        lines,
        np.full(k * o, study.limit_hz),
        study.rule,
        study.harmonics,
        fl.iteration_period_s[0],
        fl.duty[0],
        fl.swing_w[0] * fl.n_gpu[0],
    )
    assert design.status == "optimal"
    dev, store = _net_lines_hz("ieee39", design)
    assert dev.max() == pytest.approx(study.limit_hz, rel=1e-6)
    # the store's output as the grid sees it (wave minus net): its peak is the rating
    assert np.abs(store).max() == pytest.approx(design.power_w, rel=2e-3)
    # the fundamental must lose x1 = A1 - limit / gain1 (the line rule, on resonance); a wave
    # with fundamental x1 peaks at no less than (π/4) x1 (a square wave), and the pure sinusoid
    # of amplitude x1 is a feasible store, so the optimum lies between
    a1 = 2 / math.pi * fl.swing_w[0] * fl.n_gpu[0] * math.sin(math.pi * 0.8)
    x1 = a1 - study.limit_hz / (lines[0, 0] / a1)
    assert math.pi / 4 * x1 <= design.power_w <= x1 * (1 + 1e-9)
    # energy per cycle: the range of the integral of its output
    soc = np.cumsum(store) * fl.iteration_period_s[0] / store.size
    assert design.energy_j == pytest.approx(np.ptp(soc), rel=5e-3)
    # a pure sinusoid of x1 would need x1 T / π
    assert design.energy_j <= x1 * fl.iteration_period_s[0] / math.pi * 1.05


def test_storage_never_acts_on_a_vanished_harmonic():
    data = case_data("ieee39")
    data["jobs"][0]["duty"] = 0.5  # even harmonics vanish
    data["jobs"][0]["iteration_period_s"] = 5.0  # harmonic 3 on the 0.6 Hz mode, 2 and 4 absent
    data["jobs"][0]["gpus"] = 400_000  # 170 mHz against 50 (the screen): a store is needed
    case = case_from_dict(data)
    res = fleet_storage(case)
    assert res is not None
    assert res[0].power_w > 0
    assert 3 in res[0].lines
    assert np.all(res[0].removed[1::2] == 0.0)


def test_instructions_are_ranked_by_cost_with_the_plans_change_marked():
    res = optimize("fleet")
    costs = res.case.costs
    inst = res.instructions
    for job, rows in inst.groupby("job", sort=False):
        assert rows["recommended"].sum() == 1
        priced = rows["cost_per_day"].dropna().to_numpy()
        assert np.all(np.diff(priced) >= 0)
        assert list(rows["rank"]) == list(range(1, len(rows) + 1))
        n = res.case.jobs[[j.name for j in res.case.jobs].index(job)].gpus
        for r in rows.itertuples():
            if r.action in ("reschedule", "resize", "defer", "reschedule+resize"):
                lost = max(0.0, -r.throughput_change) * n * 24
                assert r.cost_per_day == pytest.approx(lost * costs.lost_throughput_per_gpu_hour)
            if r.action == "power floor":
                assert r.cost_per_day == pytest.approx(r.energy_mwh_per_day * costs.energy_per_mwh)
                # set to the watt above the exact floor: within the limit, by little
                assert 0.0 <= r.margin_mhz < 0.5
        actions = set(rows["action"])
        assert {"power floor", "storage"} <= actions
    # delta's store is cheaper than its padding (−1.8 % of 16 000 GPUs at $2/GPU-h)
    delta = inst[inst["job"] == "delta"]
    assert delta.iloc[0]["action"] == "storage"
    rec = delta[delta["recommended"]].iloc[0]
    assert rec["cost_per_day"] > delta.iloc[0]["cost_per_day"]


def test_without_costs_the_plans_change_comes_first_and_remedies_can_be_left_out():
    data = case_data("fleet")
    del data["costs"]
    case = case_from_dict(data)
    res = optimize(case)
    for _, rows in res.instructions.groupby("job", sort=False):
        assert rows.iloc[0]["recommended"]
        assert rows["cost_per_day"].isna().all()
        assert list(rows["action"])[-2:] == ["power floor", "storage"]
    bare = optimize(case, remedies=False)
    assert bare.remedies is None
    assert not ({"power floor", "storage"} & set(bare.instructions["action"]))


def test_infeasible_request_still_gets_its_hardware_remedies():
    res = optimize("ieee39")
    assert res.status == "infeasible"
    floors = res.remedies["floors"]["jobs"]
    assert floors[0]["floor_w"] == lowest_safe_floor_w("ieee39", "frontier").setting_w
    out = runner.invoke(app, ["optimize", "ieee39"])
    assert out.exit_code == 1
    assert "floor at 299 W per GPU" in out.stdout


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("energy_per_mwh", -1.0, "greater than or equal to 0"),
        ("storage_round_trip_efficiency", 90, "90 % is 0.9"),
        ("price_per_mwh", 60.0, "unknown key"),
    ],
)
def test_bad_costs_are_named(tmp_path, field, value, words):
    data = case_data("fleet")
    data["costs"][field] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    out = runner.invoke(app, ["optimize", str(path)])
    assert out.exit_code == 2
    assert f"costs.{field}" in out.stderr
    assert words in out.stderr
    assert str(path) in out.stderr


def test_stacked_stores_are_each_jobs_own_optimum():
    # storage_each solves the jobs' independent programmes stacked: each design must be the one
    # storage_for_lines finds for that job alone (the objective is a sum over jobs)
    case = load_case("fleet")
    study = Study.from_case(case)
    fl = study.fleet
    k, o, j, _ = study.shape
    _, c = study.coefficients()
    lines = (c * fl.n_gpu[:, None]).reshape(k * o, j, -1)
    rng = np.random.default_rng(0)
    budgets = study.limit_hz * rng.uniform(0.2, 1.0, size=(k * o, j))
    from advisor.remedies import storage_each

    for rule in ("envelope", "line"):
        stacked = storage_each(
            lines,
            budgets,
            rule,
            study.harmonics,
            fl.iteration_period_s,
            fl.duty,
            fl.swing_w * fl.n_gpu,
        )
        for i in range(j):
            alone = storage_for_lines(
                lines[:, i, :],
                budgets[:, i],
                rule,
                study.harmonics,
                fl.iteration_period_s[i],
                fl.duty[i],
                fl.swing_w[i] * fl.n_gpu[i],
            )
            assert stacked[i].power_w == pytest.approx(alone.power_w, rel=1e-6, abs=1e-3)
            left = rule_deviation_per_gpu_hz(lines[:, i, :] * (1 - stacked[i].removed), rule)
            assert np.all(left <= budgets[:, i] * (1 + 1e-12))


def test_floors_under_the_line_rule_with_several_jobs_sit_on_the_screens_limit():
    # two jobs whose lines do not coincide: the screen adds them only where they do, so the
    # floors must come from its own rows, not from the sum of each job's largest line
    data = case_data("ieee39")
    data["jobs"].append(dict(data["jobs"][0], name="second", iteration_period_s=2.5))
    data["jobs"][0]["gpus"] = 110_000  # alone over the limit on resonance
    case = case_from_dict(data)
    before = screen(case).fleet["deviation_mhz"].max()
    assert before > 50.0
    res = lowest_safe_floor_w(case, "frontier")
    after = screen(case_from_dict(with_floors(data, {"frontier": res.exact_w}))).fleet
    assert after["deviation_mhz"].max() == pytest.approx(50.0, rel=1e-9)
    floors = fleet_floors(case)
    chosen = {
        n: f for n, f, s in zip(floors.jobs, floors.floor_w, floors.scale, strict=True) if s < 1
    }
    after = screen(case_from_dict(with_floors(data, chosen))).fleet
    assert after["deviation_mhz"].max() == pytest.approx(50.0, rel=1e-9)


def test_a_request_the_screen_finds_safe_needs_no_remedy():
    data = case_data("ieee39")
    data["jobs"][0]["gpus"] = 60_000  # 44.9 mHz on resonance at ζ = 0.03
    data["jobs"].append(dict(data["jobs"][0], name="second", iteration_period_s=2.5))
    case = case_from_dict(data)
    assert screen(case).safe
    from advisor.remedies import request_remedies

    assert request_remedies(case)["request_safe"]


def test_empty_costs_rank_as_no_costs():
    data = case_data("fleet")
    data["costs"] = {}
    res = optimize(case_from_dict(data))
    for _, rows in res.instructions.groupby("job", sort=False):
        assert rows.iloc[0]["recommended"]
