"""The fleet optimiser against small fleets whose optimum is found by enumeration.

Reference: for a fleet of options and accumulation jobs, every combination of one option per job
is enumerated, and for each the best sizes come from an LP in the sizes (scipy's linprog, no
cvxpy): real sizes, so the enumerated optimum E bounds the whole-GPU optimum from above, and
flooring each size loses less than one GPU per job, so the whole-GPU optimum is at least
E - sum_j p_j. The optimiser must land in [E - sum_j p_j, E].
"""

from __future__ import annotations

import itertools
import json
import math
from collections import Counter

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from typer.testing import CliRunner

from advisor import optimize, screen
from advisor.case import case_from_dict, load_case, packaged_cases
from advisor.cli import app
from advisor.coefficients import Study
from advisor.optimizer import status as status_map
from advisor.optimizer.options import (
    fleet_options,
    option_coefficients_hz,
    padding_cell_bounds,
)
from advisor.optimizer.plan import _build, _relaxation, _round

runner = CliRunner()


def grid_data(rule: str = "envelope", limit: float = 30.0) -> dict:
    return {
        "name": "small fleet",
        "max_deviation_mhz": limit,
        "rule": rule,
        "harmonics": 6,
        "areas": {
            "a": {"kinetic_energy_gws": 20.0},
            "b": {"kinetic_energy_gws": 35.0},
            "c": {"kinetic_energy_gws": 12.0},
        },
        "modes": [
            {"name": "m1", "frequency_hz": 0.3, "damping_ratio": 0.05, "between": [["a"], ["b"]]},
            {"name": "m2", "frequency_hz": 0.6, "damping_ratio": 0.04, "between": [["c"], ["b"]]},
        ],
        "observe": ["a", "b", "c"],
        "sites": {
            "sa": {"area": "a", "efficiency": 0.9},
            "sb": {"area": "b", "efficiency": 0.9},
            "sc": {"area": "c", "efficiency": 0.9},
        },
        "jobs": [],
    }


option = st.fixed_dictionaries(
    {
        "iteration_period_s": st.floats(1.2, 8.0),
        "duty": st.floats(0.3, 0.9),
        "throughput": st.floats(0.7, 1.1),
    }
)
job_spec = st.fixed_dictionaries(
    {
        "site": st.sampled_from(["sa", "sb", "sc"]),
        "gpus": st.integers(5_000, 60_000),
        "min_frac": st.sampled_from([0.0, 0.5, 1.0]),
        "period": st.floats(1.2, 8.0),
        "duty": st.floats(0.3, 0.9),
        "priority": st.sampled_from([0.5, 1.0, 2.0]),
        "options": st.lists(option, min_size=0, max_size=3),
        "accumulation": st.booleans(),
    }
)


def fleet_data(specs: list[dict], rule: str = "envelope", limit: float = 30.0) -> dict:
    data = grid_data(rule, limit)
    for i, s in enumerate(specs):
        job = {
            "name": f"j{i}",
            "site": s["site"],
            "gpus": s["gpus"],
            "min_gpus": math.floor(s["min_frac"] * s["gpus"]),
            "priority": s["priority"],
        }
        if s["accumulation"]:
            job["schedule"] = {
                "kind": "accumulation",
                "micro_batch_s": 0.3,
                "allreduce_s": 0.5,
                "steps": [2, 6],
                "requested_steps": 4,
            }
        else:
            job.update(iteration_period_s=s["period"], duty=s["duty"])
            if s["options"]:
                job["schedule"] = {"kind": "options", "options": s["options"]}
        data["jobs"].append(job)
    return data


def enumerate_optimum(case, inside: float = 0.0) -> float | None:
    """Best objective over every combination of options, sizes from an LP (see module doc),
    every row at most the limit less ``inside`` of it."""
    study = Study.from_case(case)
    opts = fleet_options(case)
    k, o, _, _ = study.shape
    dev = option_coefficients_hz(study, opts.job, opts.period_s, opts.duty).reshape(k * o, -1)
    jobs = case.jobs
    best = None
    for combo in itertools.product(*[opts.of(j) for j in range(len(jobs))]):
        combo = np.array(combo)
        value = np.array(
            [jobs[j].priority * min(1.0, opts.throughput[x]) for j, x in enumerate(combo)]
        )
        res = linprog(
            -value,
            # rows in units of the limit, so that the LP's absolute tolerance (1e-7) is 1e-7 of
            # it (in Hz it was a few per cent of a limit of a few mHz)
            A_ub=dev[:, combo] / study.limit_hz,
            b_ub=np.full(k * o, 1.0 - inside),
            bounds=[(jb.smallest_gpus, jb.gpus) for jb in jobs],
            method="highs",
        )
        if res.status == 0 and (best is None or -res.fun > best):
            best = -res.fun
    return best


def plan_passes_screen(case, result) -> bool:
    """Screen the plan itself: every job at its planned schedule and size, the fleet together."""
    data = case.model_dump()
    jobs = []
    for job, row in zip(data["jobs"], result.plan.itertuples(index=False), strict=True):
        if row.n_gpu == 0:
            continue
        job = dict(
            job,
            gpus=int(row.n_gpu),
            iteration_period_s=float(row.iteration_period_s),
            duty=float(row.duty),
            schedule=None,
            min_gpus=None,
        )
        jobs.append(job)
    if not jobs:
        return True
    data["jobs"] = jobs
    res = screen(case_from_dict(data))
    return bool((res.fleet["verdict"] == "safe").all())


#: The four kinds of fleet the enumeration and bound tests draw, by where the limit L sits among
#: the loads of the fleet (largest row of sum_j c_j N_j, the package's per-GPU coefficients):
#: ``fits`` L at or above the request's load; ``schedule`` the request at full size is over L but
#: another choice of schedules at full size is within it (only a changed schedule fits);
#: ``binds`` no choice of schedules fits at full size but one fits at the smallest sizes (the
#: limit cuts a size); ``infeasible`` not even the smallest sizes fit under any schedule.
KINDS = ("fits", "schedule", "binds", "infeasible")


def fleet_loads(case) -> dict[str, float]:
    """The request's load and the smallest largest-row load over every choice of schedules, at
    full and at the smallest sizes [Hz] (the boundaries between the :data:`KINDS`)."""
    study = Study.from_case(case)
    opts = fleet_options(case)
    k, o, _, _ = study.shape
    dev = option_coefficients_hz(study, opts.job, opts.period_s, opts.duty).reshape(k * o, -1)
    full = np.array([j.gpus for j in case.jobs], float)
    small = np.array([j.smallest_gpus for j in case.jobs], float)
    combos = [np.array(c) for c in itertools.product(*[opts.of(j) for j in range(len(full))])]
    return {
        "request": float((dev[:, np.flatnonzero(opts.is_request)] @ full).max()),
        "full": min(float((dev[:, c] @ full).max()) for c in combos),
        "smallest": min(float((dev[:, c] @ small).max()) for c in combos),
    }


def kind_of(loads: dict[str, float], limit_hz: float) -> str:
    if limit_hz >= loads["request"]:
        return "fits"
    if limit_hz >= loads["full"]:
        return "schedule"
    if limit_hz >= loads["smallest"]:
        return "binds"
    return "infeasible"


@st.composite
def fleets(draw, kind: str, max_jobs: int = 3):
    """(specs, rule, limit [mHz], kind reached): a fleet of :data:`job_spec` and a limit placed
    inside the interval of ``kind``. For ``schedule`` job 0 is put on resonance with mode m2
    (site c, T = 1/0.6 s) with options off it, for ``binds`` job 0 may shrink to 0 and for
    ``infeasible`` it may not shrink, so that the kind's interval is rarely empty; where it is,
    the fleet is of another kind, and the tests count the kinds they actually ran."""
    specs = draw(st.lists(job_spec, min_size=1, max_size=max_jobs))
    if kind == "schedule":
        opts = draw(st.lists(option, min_size=1, max_size=3))
        specs[0] = dict(
            specs[0], site="sc", period=1 / 0.6, duty=0.5, accumulation=False, options=opts
        )
    if kind == "binds":
        specs[0] = dict(specs[0], min_frac=0.0)
    if kind == "infeasible":
        specs[0] = dict(specs[0], min_frac=1.0)
    rule = draw(st.sampled_from(["envelope", "line"]))
    u = draw(st.floats(0.05, 0.95))
    loads = fleet_loads(case_from_dict(fleet_data(specs, rule)))
    lo, hi = {
        "fits": (loads["request"] * 1.01, loads["request"] * 2.0),
        "schedule": (loads["full"], loads["request"]),
        "binds": (loads["smallest"], loads["full"]),
        "infeasible": (loads["smallest"] * 0.3, loads["smallest"] * 0.99),
    }[kind]
    limit_hz = lo + u * (hi - lo)
    if limit_hz <= 0:  # a fleet that does not reach any observed area: everything fits
        limit_hz = 0.030
    return specs, rule, limit_hz * 1e3, kind_of(loads, limit_hz)


def assert_kind_reached(seen: Counter, kind: str, share: float = 0.8) -> None:
    """At least ``share`` of the examples drawn for ``kind`` are of that kind."""
    total = sum(seen.values())
    assert total >= 4, seen
    assert seen[kind] >= share * total, (kind, dict(seen))


@pytest.mark.parametrize("kind", KINDS)
def test_optimiser_matches_enumeration(kind):
    """The optimiser's objective against the enumeration, over fleets of every kind (the limit
    binding, infeasible, only a changed schedule fitting, the request fitting), six of each, of
    which at least 80 % must be of the kind drawn: the proportions are asserted, so a change of the
    strategy cannot make the test trivial (it once drew 37 of 40 fleets whose request fits)."""
    seen: Counter = Counter()

    # no example database: the kinds are counted over the examples of one run, which replayed
    # knife edges (not counted) would crowd out; a failure prints its blob to reproduce it
    @settings(max_examples=6, deadline=None, database=None, print_blob=True)
    @given(fleets(kind))
    def check(fleet):
        specs, rule, limit_mhz, reached = fleet
        case = case_from_dict(fleet_data(specs, rule, limit_mhz))
        best = enumerate_optimum(case)
        result = optimize(case, remedies=False)
        inside = None if best is None else enumerate_optimum(case, inside=1e-6)
        if best is not None and inside is None:
            # plans exist only on the limit itself, within 1e-6 of it (beyond the LP's own
            # tolerance; hypothesis shrinks to such knife edges): the screen's own sums decide
            # to the last bit (one such fleet, 4e-16 mHz over by the screen, is infeasible for
            # the optimiser as for the screen)
            assert result.status in ("infeasible", "optimal")
            return  # not counted among the kinds drawn: it is no example of any
        seen[reached] += 1
        if reached == "infeasible":
            assert best is None
        if best is None:
            assert reached == "infeasible"
            assert result.status == "infeasible"
            assert result.diagnosis["binding"]
            return
        slack = sum(j.priority for j in case.jobs)  # less than one GPU per job lost to flooring
        # an optimum only on the limit itself (hypothesis found 625 GPUs at a margin of exactly
        # 0 mHz, 624 inside): the optimiser keeps its rows 1e-9 inside the limit
        # (discrete.ROW_MARGIN; "optimal" is proven among the plans that keep that share), so
        # it may stop short of proving it, and says "feasible"
        on_edge = inside < best * (1 - 1e-7) - 1e-9
        assert result.status == "optimal" or (on_edge and result.status == "feasible")
        assert best - slack - 1e-6 <= result.objective <= best * (1 + 1e-9) + 1e-6
        # the bound is a true bound, and the plan passes the screening core
        assert result.upper_bound >= result.objective
        # (HiGHS's bound is over the plans 1e-9 of the limit inside it, discrete.ROW_MARGIN:
        # the enumeration's best at the limit itself may be a GPU above it, within the slack)
        assert result.upper_bound >= (best - slack) * (1 - 1e-12)
        assert plan_passes_screen(case, result)
        # sizes within their bounds, schedules admissible
        opts = fleet_options(case)
        asked = fits = True
        for j, (job, row) in enumerate(zip(case.jobs, result.plan.itertuples(), strict=True)):
            assert job.smallest_gpus <= row.n_gpu <= job.gpus
            xs = opts.of(j)
            assert np.any(np.isclose(opts.period_s[xs], row.iteration_period_s, rtol=1e-12))
            asked &= bool(np.isclose(row.iteration_period_s, opts.period_s[xs[0]], rtol=1e-12))
            fits &= row.n_gpu == job.gpus
        if reached == "binds":  # no schedule fits at full size: the plan cuts a job
            assert not fits
        if reached == "schedule" and fits:  # at full size, the plan is not the request
            assert not asked

    check()
    assert_kind_reached(seen, kind)


@pytest.mark.parametrize("kind", KINDS)
def test_relaxation_bound_is_never_below_the_optimum(kind):
    """The relaxation's bound against the optimum, over the same kinds of fleet in asserted
    proportions (with up to four jobs, five of each kind)."""
    seen: Counter = Counter()

    @settings(max_examples=5, deadline=None)
    @given(fleets(kind, max_jobs=4))
    def check(fleet):
        specs, rule, limit_mhz, reached = fleet
        seen[reached] += 1
        case = case_from_dict(fleet_data(specs, rule, limit_mhz))
        p = _build(case, Study.from_case(case))
        bound = _relaxation(p).relax()
        result = optimize(case, remedies=False)
        if reached == "infeasible":
            assert result.status == "infeasible"
        if result.status == "optimal":
            assert bound.status == "optimal"
            assert bound.bound >= result.objective
            # and the bound from the LP's multipliers is at least the LP's own optimum, up to
            # the interior-point tolerance
            assert bound.bound >= bound.objective * (1 - 1e-6)

    check()
    assert_kind_reached(seen, kind)


def test_request_kept_when_it_fits():
    # a fleet that fits as requested: the plan is the request and there is nothing to say
    specs = [
        {
            "site": "sa",
            "gpus": 2000,
            "min_frac": 1.0,
            "period": 5.0,
            "duty": 0.8,
            "priority": 1.0,
            "options": [{"iteration_period_s": 6.0, "duty": 0.8, "throughput": 1.0}],
            "accumulation": False,
        },
    ]
    res = optimize(case_from_dict(fleet_data(specs)))
    assert res.status == "optimal"
    assert not res.plan["changed"].any()
    assert res.instructions.empty
    assert res.objective == pytest.approx(2000)


def test_equal_value_plans_keep_the_request():
    # option 1 has the same throughput (capped at 1) as the request: both fit; keep the request
    specs = [
        {
            "site": "sb",
            "gpus": 3000,
            "min_frac": 1.0,
            "period": 5.0,
            "duty": 0.8,
            "priority": 1.0,
            "options": [{"iteration_period_s": 5.5, "duty": 0.8, "throughput": 1.05}],
            "accumulation": False,
        },
    ]
    res = optimize(case_from_dict(fleet_data(specs)), remedies=False)
    assert res.plan.loc[0, "iteration_period_s"] == 5.0


def test_packaged_fleet_plan():
    case = load_case("fleet")
    before = screen(case)
    assert not before.safe  # the request violates the limit
    res = optimize(case)
    assert res.status in ("optimal", "feasible")
    assert plan_passes_screen(case, res)
    assert res.objective <= res.upper_bound
    assert res.gap < 0.01
    # atlas moves its accumulation steps, delta pads: both get a recommended instruction first
    first = res.instructions[res.instructions["recommended"]].set_index("job")
    assert "gradient accumulation" in first.loc["atlas", "detail"]
    assert "pad the communication phase" in first.loc["delta", "detail"]
    # the safe windows of each job hold its planned period
    for row in res.plan.itertuples(index=False):
        windows = res.windows[row.job]
        assert any(lo - 1e-6 <= row.iteration_period_s <= hi + 1e-6 for lo, hi in windows)


def test_accumulation_options_follow_the_knob():
    # T = g·micro_batch_s + allreduce_s, d = g·micro_batch_s / T, θ = d(g) / d(requested)
    case = load_case("fleet")
    opts = fleet_options(case)
    xs = opts.of(0)  # atlas: micro_batch 0.45 s, allreduce 0.75 s, steps 3..14, requested 7
    g = opts.steps[xs]
    assert sorted(g.tolist()) == list(range(3, 15))
    assert g[0] == 7  # the request first
    assert np.allclose(opts.period_s[xs], g * 0.45 + 0.75)
    assert np.allclose(opts.duty[xs], g * 0.45 / (g * 0.45 + 0.75))
    assert np.allclose(opts.throughput[xs], opts.duty[xs] / (7 * 0.45 / (7 * 0.45 + 0.75)))


@settings(max_examples=40, deadline=None)
@given(st.floats(1.2, 6.0), st.floats(1.01, 2.0), st.floats(0.3, 0.9), st.integers(2, 30))
def test_padding_cell_bounds_are_rigorous(t0, stretch, duty, cells):
    # sample each cell densely: the true deviation never falls below the bound, nor θ above it
    data = grid_data()
    data["jobs"] = [
        {
            "name": "p",
            "site": "sc",
            "gpus": 1000,
            "iteration_period_s": t0,
            "duty": duty,
            "schedule": {"kind": "padding", "max_iteration_period_s": t0 * stretch},
        }
    ]
    study = Study.from_case(case_from_dict(data))
    edges = np.geomspace(t0, t0 * stretch, cells + 1)
    t_comp = duty * t0
    c_low, theta_high = padding_cell_bounds(study, 0, edges[:-1], edges[1:], t_comp, t0)
    for i in range(cells):
        t = np.linspace(edges[i], edges[i + 1], 200)
        c = option_coefficients_hz(study, np.zeros(t.size, int), t, t_comp / t)
        assert np.all(c >= c_low[:, :, i : i + 1] * (1 - 1e-12))
        assert np.all(t0 / t <= theta_high[i] * (1 + 1e-15))


def test_padding_refinement_beats_the_grid_and_fits():
    case = load_case("fleet")
    res = optimize(case, remedies=False)
    delta = res.plan.set_index("job").loc["delta"]
    p = _build(case, Study.from_case(case))
    grid = p.opts.period_s[p.opts.of(3)]
    assert not np.any(np.isclose(grid, delta["iteration_period_s"], rtol=1e-9))  # off the grid
    assert any("IPOPT" in n for n in res.notes)
    assert plan_passes_screen(case, res)


def test_infeasible_fleet_is_diagnosed():
    # one job whose minimum size alone exceeds the limit on m1 at area a, at every schedule
    specs = [
        {
            "site": "sa",
            "gpus": 400_000,
            "min_frac": 1.0,
            "period": 3.333,
            "duty": 0.5,
            "priority": 1.0,
            "options": [],
            "accumulation": False,
        },
        {
            "site": "sb",
            "gpus": 1000,
            "min_frac": 0.0,
            "period": 5.0,
            "duty": 0.8,
            "priority": 1.0,
            "options": [],
            "accumulation": False,
        },
    ]
    data = fleet_data(specs)
    res = optimize(case_from_dict(data), remedies=False)
    assert res.status == "infeasible"
    d = res.diagnosis
    assert d["binding"]
    assert {(b["mode"], b["area"]) for b in d["binding"]} >= {("m1", "a")}
    assert d["binding"][0]["jobs"][0]["job"] == "j0"
    fix = d["changes"][0]
    assert fix["job"] == "j0"
    assert 0 < fix["min_gpus_that_fits"] < 400_000
    # the proposed fix works: with that min_gpus the fleet is feasible, and one more is not
    for extra, want in ((0, "optimal"), (50, "infeasible")):
        data["jobs"][0]["min_gpus"] = fix["min_gpus_that_fits"] + extra
        assert optimize(case_from_dict(data), remedies=False).status == want
    out = runner.invoke(app, ["optimize", "--format", "json", "/dev/null"])
    assert out.exit_code == 2


def test_cli_json_contract_and_exit_codes(tmp_path):
    res = runner.invoke(app, ["optimize", "--format", "json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert {
        "status",
        "objective",
        "upper_bound",
        "gap",
        "solve_seconds",
        "plan",
        "instructions",
    } <= set(out)
    assert out["status"] in ("optimal", "feasible")
    for row in out["plan"]:
        assert {"job", "n_gpu", "iteration_period_s", "duty", "throughput", "changed"} <= set(row)
    for row in out["instructions"]:
        assert {"rank", "job", "action", "detail", "throughput_change", "margin_mhz"} <= set(row)
    # infeasible: exit code 1, with a diagnosis
    data = load_case("fleet").model_dump()
    data["jobs"][0]["min_gpus"] = 60_000
    data["jobs"][0]["gpus"] = 60_000
    data["max_deviation_mhz"] = 5.0
    path = tmp_path / "tight.yaml"
    import yaml

    path.write_text(yaml.safe_dump(data))
    res = runner.invoke(app, ["optimize", str(path), "--format", "json"])
    assert res.exit_code == 1
    assert json.loads(res.stdout)["diagnosis"]["binding"]


def test_time_limit_still_returns_a_checked_plan():
    res = optimize("fleet", time_limit_s=0.01)
    assert res.status in ("optimal", "feasible")
    assert plan_passes_screen(load_case("fleet"), res)


def test_status_map_never_calls_an_unproven_solve_optimal():
    assert status_map.from_cvxpy("optimal") == "optimal"
    assert status_map.from_cvxpy("optimal", proven=False) == "feasible"
    assert status_map.from_cvxpy("optimal_inaccurate") == "feasible"
    assert status_map.from_cvxpy("user_limit") == "feasible"
    assert status_map.from_cvxpy("infeasible") == "infeasible"
    assert status_map.from_cvxpy("infeasible_inaccurate") == "failed"
    assert status_map.from_cvxpy("unbounded") == "failed"
    assert status_map.from_cvxpy(None) == "failed"
    assert status_map.from_cvxpy("something new") == "failed"
    assert status_map.from_ipopt("Solve_Succeeded") == "optimal"
    assert status_map.from_ipopt("Maximum_Iterations_Exceeded") == "failed"
    assert status_map.from_ipopt("Anything_Else") == "failed"


def test_line_rule_plans_pass_the_screen_fleet_check():
    # one slow job on a well-damped mode (harmonics closer than ζ f_k): the optimiser's plan
    # and the screen's fleet check must agree
    data = grid_data(rule="line", limit=50.0)
    data["modes"][0].update(frequency_hz=1.0, damping_ratio=0.15)
    data["jobs"] = [
        {
            "name": "slow",
            "site": "sa",
            "gpus": 2_000_000,
            "min_gpus": 0,
            "iteration_period_s": 7.5,
            "duty": 0.8,
        }
    ]
    case = case_from_dict(data)
    res = optimize(case, remedies=False)
    assert res.status == "optimal"
    assert plan_passes_screen(case, res)


def test_a_time_limit_returns_at_least_the_rounding():
    rng = np.random.default_rng(3)
    specs = []
    for _ in range(60):
        opts = [
            {
                "iteration_period_s": float(rng.uniform(1.2, 9)),
                "duty": float(rng.uniform(0.3, 0.9)),
                "throughput": float(rng.uniform(0.85, 1.0)),
            }
            for _ in range(11)
        ]
        specs.append(
            {
                "site": str(rng.choice(["sa", "sb", "sc"])),
                "gpus": int(rng.integers(5, 40)) * 1000,
                "min_frac": 0.0,
                "period": float(rng.uniform(1.2, 9)),
                "duty": float(rng.uniform(0.3, 0.9)),
                "priority": float(rng.choice([0.5, 1, 2])),
                "options": opts,
                "accumulation": False,
            }
        )
    case = case_from_dict(fleet_data(specs, limit=10.0))
    res = optimize(case, time_limit_s=0.01, remedies=False)
    # 0.01 s is too short for HiGHS to prove anything on this fleet; it starts from the
    # rounding of the relaxation, so the plan is at least that good, and never called optimal
    assert res.status == "feasible"
    assert any("time limit" in n for n in res.notes)
    p = _build(case, Study.from_case(case))
    rounded = _round(p, p.programme.vertex())
    assert rounded is not None
    assert res.objective >= rounded.objective * (1 - 1e-12)
    assert res.gap is not None
    assert res.gap > 0
    assert plan_passes_screen(case, res)


def test_tie_break_moves_the_fewest_jobs_first():
    # the move cost is lexicographic: one more moved job costs more than any distances
    from advisor.optimizer.plan import _move_cost

    case = load_case("fleet")
    opts = fleet_options(case)
    cost = _move_cost(opts)
    far = np.zeros(opts.job.size)
    for j in range(len(case.jobs)):
        xs = opts.of(j)
        far[xs] = np.abs(np.log(opts.period_s[xs] / opts.period_s[xs[0]])) + np.abs(
            opts.duty[xs] - opts.duty[xs[0]]
        )
    total_far = sum(far[opts.of(j)].max() for j in range(len(case.jobs)))
    assert np.all(cost[opts.is_request] == 0)
    assert cost[~opts.is_request].min() > total_far
    assert np.allclose(cost[~opts.is_request] - far[~opts.is_request], 1 + total_far)


def test_diagnosis_lowers_several_minima_when_no_single_job_can():
    # three identical jobs, each alone fits, no two fit at their minimum: no single job's
    # min_gpus change suffices if every pair exceeds, so the diagnosis lowers several together
    job = {
        "site": "sa",
        "gpus": 30_000,
        "min_frac": 1.0,
        "period": 3.333,
        "duty": 0.5,
        "priority": 1.0,
        "options": [],
        "accumulation": False,
    }
    data = fleet_data([job, job, job])
    study = Study.from_case(case_from_dict(data))
    one = float(option_coefficients_hz(study, [0], [3.333], [0.5])[0, 0, 0]) * 30_000
    data["max_deviation_mhz"] = one * 1e3 * 1.6  # one job fits, two at full size do not
    res = optimize(case_from_dict(data), remedies=False)
    assert res.status == "infeasible"
    changes = res.diagnosis["changes"]
    assert changes
    for c in changes:
        i = int(c["job"][1:])
        data["jobs"][i]["min_gpus"] = c["min_gpus_that_fits"]
    assert optimize(case_from_dict(data), remedies=False).status == "optimal"


def test_extreme_priorities_do_not_crash():
    specs = [
        {
            "site": "sa",
            "gpus": 10_000,
            "min_frac": 0.0,
            "period": 3.333,
            "duty": 0.5,
            "priority": 1.0,
            "options": [],
            "accumulation": False,
        },
    ]
    data = fleet_data(specs)
    data["jobs"][0]["priority"] = 1e20
    res = optimize(case_from_dict(data), remedies=False)
    assert res.status in ("optimal", "feasible")


def test_committed_fleet_report_is_current():
    # reports/fleet-optimize.json is generated (reports/README.md); it must match the code
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "reports" / "fleet-optimize.json"
    committed = json.loads(path.read_text())
    current = optimize("fleet").to_dict()
    assert committed["status"] == current["status"]
    assert current["objective"] == pytest.approx(committed["objective"], rel=1e-9)
    assert current["upper_bound"] == pytest.approx(committed["upper_bound"], rel=1e-6)
    for old, new in zip(committed["plan"], current["plan"], strict=True):
        assert old["n_gpu"] == new["n_gpu"]
        assert new["iteration_period_s"] == pytest.approx(old["iteration_period_s"], rel=1e-6)
    assert [r["detail"] for r in committed["instructions"]] == [
        r["detail"] for r in current["instructions"]
    ]


def test_a_request_that_fits_is_the_proven_optimum_even_with_padding():
    # the request's value sum_j p_j N_j bounds every plan (sizes at most the request, throughput
    # capped at 1), so a request that fits is optimal with gap 0, padding job or not
    data = yaml.safe_load(packaged_cases()["fleet"].read_text(encoding="utf-8"))
    assert any(j.get("schedule", {}).get("kind") == "padding" for j in data["jobs"])
    for job in data["jobs"]:
        job["gpus"] = job["gpus"] // 4
        job.pop("min_gpus", None)
    case = case_from_dict(data)
    assert screen(case).safe
    res = optimize(case, remedies=False)
    requested = sum(j.priority * j.gpus for j in case.jobs)
    assert res.status == "optimal"
    assert res.objective == res.upper_bound == pytest.approx(requested, rel=1e-15)
    assert res.gap == 0.0
    assert not res.plan["changed"].any()
    assert res.plan["n_gpu"].tolist() == [j.gpus for j in case.jobs]
    assert res.instructions.empty


def test_the_tie_break_has_a_node_budget_not_a_clock(monkeypatch):
    # the plan must not depend on the machine's load: without a caller's time limit the
    # tie-break solve is bounded by branch-and-bound nodes only (a wall-time cap made two runs
    # of one case return different plans of equal value on a busy machine, issue 7 benchmark)
    from advisor.optimizer import discrete
    from advisor.optimizer.plan import TIE_BREAK_NODES

    calls = []
    real = discrete.Programme.solve

    def spy(self, time_limit_s=None, move_cost=None, value_at_least=None, node_limit=None,
            **kwargs):  # fmt: skip
        calls.append((move_cost is not None, time_limit_s, node_limit))
        return real(self, time_limit_s, move_cost, value_at_least, node_limit, **kwargs)

    monkeypatch.setattr(discrete.Programme, "solve", spy)
    first = optimize(load_case("fleet"), remedies=False)
    assert (True, None, TIE_BREAK_NODES) in calls
    assert all(limit is None for _, limit, _ in calls)
    again = optimize(load_case("fleet"), remedies=False)
    pd.testing.assert_frame_equal(first.plan, again.plan)
    calls.clear()
    optimize(load_case("fleet"), remedies=False, time_limit_s=30.0)
    tie = [c for c in calls if c[0]]
    assert tie
    assert 0 < tie[0][1] <= 30.0  # only what is left of the caller's limit


def _overshooting_request() -> dict:
    """The paper's two-area case, envelope rule, 40 mHz, one job at T = 1.75 s (outside the
    danger band around the resonant 1.667 s) asking 100 000 GPUs of which 10 000 must run: the
    plan caps it at the floor of its N*, zero margin in steady state, and its start from rest
    beats above the limit (issue 13, item 3; tests/test_simulate.py builds the same case)."""
    from tests.conftest import two_area_data

    data = two_area_data(rule="envelope", max_deviation_mhz=40.0)
    data["jobs"][0].update(iteration_period_s=1.75, gpus=100_000, min_gpus=10_000)
    return data


def test_a_plan_whose_start_overshoots_carries_a_soft_start_instruction(tmp_path):
    from advisor.simulate import planned_case, simulate, time_domain_check

    case = case_from_dict(_overshooting_request())
    res = optimize(case)
    n_star = screen(case).jobs.iloc[0]["n_star_harmonic"]
    assert res.plan["n_gpu"].iloc[0] == math.floor(n_star)  # zero margin
    # the plan simulated here, independently of the optimiser's own check
    sim = simulate(planned_case(case, res))
    row = sim.results.iloc[0]
    assert row["steady_peak_mhz"] <= 40.0 < row["peak_mhz"]
    check = time_domain_check(sim)
    assert {k: res.time_domain[k] for k in check.to_dict()} == check.to_dict()
    soft = res.instructions[res.instructions["action"] == "soft start"]
    assert len(soft) == 1
    r = soft.iloc[0]
    assert bool(r["recommended"])
    assert "soft start over 21 s" in r["detail"]  # computed: tests/test_startup_remedies.py
    assert r["detail"].startswith(check.remedy())
    # right after the plan's change: the plan's own row first, then its soft start
    assert res.instructions["action"].tolist()[:2] == ["resize", "soft start"]
    assert res.instructions["rank"].tolist() == list(range(1, len(res.instructions) + 1))
    assert res.to_dict()["time_domain"]["startup_exceeds"] is True

    path = tmp_path / "startup.yaml"
    path.write_text(yaml.safe_dump(_overshooting_request()))
    out = runner.invoke(app, ["optimize", str(path)])
    assert out.exit_code == 0, out.output
    text = " ".join(out.output.split())
    assert f"TIME DOMAIN: as planned, {check.sentence()}." in text
    assert "soft start" in text


def test_a_plan_within_the_limit_from_rest_gets_no_soft_start():
    res = optimize("fleet")
    assert res.time_domain is not None
    assert res.time_domain["exceeds"] is False
    assert "soft start" not in res.instructions["action"].tolist()


def test_a_feasible_status_and_a_capped_theta_are_explained():
    # issue 13, item 11: the packaged fleet's plan is feasible (delta pads a continuous period,
    # refined off the grid), not optimal, and atlas's 8 accumulation steps run at theta > 1,
    # which the objective caps at 1 (its instruction reads +0.0 %)
    res = optimize("fleet")
    assert res.status == "feasible"
    pads = [
        j.name for j in res.case.jobs if j.schedule is not None and j.schedule.kind == "padding"
    ]
    assert pads == ["delta"]
    reason = res.status_reason()
    assert reason.startswith("feasible, not optimal: the padded period of delta is continuous")
    assert f"within {100 * res.gap:.3f} % of the proven bound" in reason
    assert res.to_dict()["status_reason"] == reason
    atlas = res.plan.set_index("job").loc["atlas"]
    assert atlas["throughput"] > 1
    rec = res.instructions[(res.instructions["job"] == "atlas") & res.instructions["recommended"]]
    assert rec["throughput_change"].iloc[0] == 0.0  # min(1, theta) - 1
    note = res.capped_throughput_note()
    assert f"atlas {atlas['throughput']:.3f}" in note
    assert "capped at 1" in note
    out = " ".join(runner.invoke(app, ["optimize"]).output.split())
    assert reason in out
    assert note in out
    # a proven optimum needs no reason, a plan with theta <= 1 no note
    fits = optimize(case_from_dict(_overshooting_request() | {"max_deviation_mhz": 400.0}))
    assert fits.status == "optimal"
    assert fits.status_reason() is None
    assert fits.capped_throughput_note() is None


def test_library_text_in_the_tables_is_printed_as_is_not_as_markup(capsys):
    # a note, an instruction's detail or a diagnosis may hold brackets (pip install
    # 'advisor[network]'): rich would take [network] for markup and drop it (issue 13, item 6's
    # kind of damage, outside the help texts)
    import dataclasses

    from advisor.cli import _print_optimize_table

    result = optimize("fleet", remedies=False)
    said = "needs the extra: pip install 'advisor[network]' [bold]as typed[/bold]"
    instructions = result.instructions.copy()
    instructions.loc[instructions.index[0], "detail"] = said
    shown = dataclasses.replace(result, notes=[said], instructions=instructions)
    _print_optimize_table(shown)
    out = " ".join(capsys.readouterr().out.split())
    assert out.count("pip install 'advisor[network]' [bold]as typed[/bold]") == 2


def test_found_by_hypothesis_a_plan_on_the_limit_and_a_start_presolve_solves():
    """Two fleets hypothesis found (test_optimiser_matches_enumeration), against the enumeration.

    One job whose limit binds exactly at 250 GPUs: the optimiser's sums put it within 1e-12 over
    the limit and it was called optimal, while the screen, whose verdict has no tolerance, found
    it unsafe; plans now keep every row 1e-12 of the limit inside (discrete.FIT_RTOL), so 249.
    Two jobs where HiGHS's presolve solves the whole programme: HiGHS 1.16 then returned the
    start it was given (the rounding, 17 030.5) as its point with the optimum's objective
    (17 997); the point is now checked against the objective and solved again without it."""
    one = [{"site": "sa", "gpus": 5000, "min_frac": 0.0, "period": 1.2, "duty": 0.9,
            "priority": 0.5, "options": [], "accumulation": False}]  # fmt: skip
    case = case_from_dict(fleet_data(one, "envelope", 0.014012319497662499))
    res = optimize(case, remedies=False)
    best = enumerate_optimum(case)
    assert res.status == "optimal"
    assert best - 0.5 <= res.objective <= best  # at most one GPU of priority 0.5 below
    assert plan_passes_screen(case, res)
    two = [
        {"site": "sc", "gpus": 5000, "min_frac": 0.0, "period": 1.6666666666666667, "duty": 0.5,
         "priority": 0.5, "options": [{"iteration_period_s": 2.0, "duty": 0.5, "throughput": 1.0}],
         "accumulation": False},
        {"site": "sa", "gpus": 30994, "min_frac": 0.0, "period": 2.0, "duty": 0.5,
         "priority": 0.5, "options": [], "accumulation": True},
    ]  # fmt: skip
    case = case_from_dict(fleet_data(two, "envelope", 8.142916519681956))
    res = optimize(case, remedies=False)
    assert res.status == "optimal"
    assert res.objective == pytest.approx(enumerate_optimum(case), rel=1e-12)
    assert plan_passes_screen(case, res)


def _tie_fleet(seed: int):
    """3 jobs of 12-20 GPUs of one priority, every option's throughput 1 (so that GPUs move
    between jobs at no cost in value and plans of equal value abound), the limit at 60 % of the
    request's worst row; with every plan enumerated (each combination of options, every whole
    size, every row 1e-9 of the limit inside it as in the programme): the best value, and each
    plan of that value as (options, sizes, move cost)."""
    from advisor.optimizer.plan import _move_cost

    rng = np.random.default_rng(seed)
    specs = [
        {
            "site": site,
            "gpus": int(rng.integers(12, 21)),
            "min_frac": 0.0,
            "period": float(rng.uniform(1.5, 6)),
            "duty": 0.6,
            "priority": 1.0,
            "options": [
                {"iteration_period_s": float(t), "duty": 0.6, "throughput": 1.0}
                for t in rng.uniform(1.5, 6, 2)
            ],
            "accumulation": False,
        }
        for site in ("sa", "sb", "sc")
    ]
    case = case_from_dict(fleet_data(specs))
    study = Study.from_case(case)
    opts = fleet_options(case)
    k, o, _, _ = study.shape
    dev = option_coefficients_hz(study, opts.job, opts.period_s, opts.duty).reshape(k * o, -1)
    ask = np.flatnonzero(opts.is_request)
    limit_mhz = 0.6 * float((dev[:, ask] @ [s["gpus"] for s in specs]).max()) * 1e3
    case = case_from_dict(fleet_data(specs, limit=limit_mhz))
    limit = limit_mhz * 1e-3 * (1 - 1e-9)
    cost = _move_cost(opts)
    grids = np.meshgrid(*[np.arange(s["gpus"] + 1) for s in specs], indexing="ij")
    sizes = np.stack([g.ravel() for g in grids], axis=1).astype(float)
    plans = []
    for combo in itertools.product(*[opts.of(j) for j in range(3)]):
        combo = list(combo)
        ok = np.all(sizes @ dev[:, combo].T <= limit, axis=1)
        for m in sizes[ok]:
            plans.append((combo, m, float(m.sum()), float(cost[combo].sum())))
    best = max(v for *_, v, _ in plans)
    top = [(c, m, k) for c, m, v, k in plans if v >= best - 1e-9]
    return case, opts, cost, best, top


@pytest.mark.parametrize("seed", range(6))
def test_the_tie_break_finds_the_fewest_moves_of_an_enumeration(seed):
    """The optimiser's plan: the best value of the enumeration (_tie_fleet), and moves as few
    and as short as those of any plan of that value."""
    case, opts, cost, best, top = _tie_fleet(seed)
    res = optimize(case, remedies=False)
    assert res.status == "optimal"
    assert res.objective == pytest.approx(best, abs=1e-9)
    chosen = []
    for j, row in enumerate(res.plan.itertuples(index=False)):
        xs = opts.of(j)
        match = np.isclose(opts.period_s[xs], row.iteration_period_s, rtol=1e-12)
        chosen.append(int(xs[np.flatnonzero(match)[0]]))
    assert float(cost[chosen].sum()) == pytest.approx(min(k for *_, k in top), rel=1e-12)


def test_the_tie_break_from_the_costliest_plan_of_the_best_value():
    """plan._tie_break started from the plan of the best value with the most moves (fleets of
    _tie_fleet) returns a plan of that value with the fewest moves of the enumeration, also
    where no plan of the fewest moves has the start's sizes, so that GPUs must move between
    jobs (stage 2, the shared weights): seeds 7, 11, 13, 18 are such fleets (a search of
    seeds 0-39 found them), 0-2 are not."""
    from advisor.optimizer.plan import _build, _tie_break

    needs_sizes = 0
    for seed in (0, 1, 2, 7, 11, 13, 18):
        case, _, cost, best, top = _tie_fleet(seed)
        fewest = min(k for *_, k in top)
        sized = {tuple(m) for _, m, k in top if k <= fewest * (1 + 1e-12)}
        # the costliest start, one whose sizes no plan of the fewest moves has where there is one
        starts = sorted(top, key=lambda t: (tuple(t[1]) not in sized, t[2]), reverse=True)
        combo, m, _ = starts[0]
        needs_sizes += tuple(m) not in sized
        p = _build(case, Study.from_case(case))
        tie = _tie_break(p, p.programme.relax(), np.array(combo), m.astype(int), best * (1 - 1e-9),
                         None)  # fmt: skip
        assert tie.status in ("optimal", "feasible")
        assert float(p.programme.value @ tie.m) >= best * (1 - 1e-9)
        assert float(cost @ tie.z) == pytest.approx(fewest, rel=1e-12)
    assert needs_sizes == 4
