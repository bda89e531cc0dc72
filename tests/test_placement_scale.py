"""Placement at scale (issue 17, item 6): the dive that rounds the relaxation, and the benchmark.

References, independent of :mod:`advisor.optimizer.tighten`: scipy's ``linprog`` (HiGHS) for
the relaxation's optimum and for the sizes' LP at fixed options, written out here from the
programme's arrays; every plan of small programmes enumerated (``tests/test_discrete.py``'s
``every_plan``) for the plan's optimum.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from advisor import optimize
from advisor.case import case_from_dict
from advisor.coefficients import Study
from advisor.optimizer import plan as plan_module
from advisor.optimizer import tighten
from advisor.optimizer.discrete import Programme
from tests.test_discrete import every_plan
from tests.test_placement import _random_fleet, enumerate_placements

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_placement


def relaxation_lp(prog: Programme) -> float:
    """The LP relaxation's optimum, by scipy: columns [z, m], one option per job (z sums to 1),
    lo z <= m <= hi z, every row sum_x C_rx m_x <= limit, 0 <= z <= 1."""
    x = prog.job.size
    lo, hi = prog.sizes()
    assign = sp.csr_matrix((np.ones(x), (prog.job, np.arange(x))), shape=(prog.n_jobs, x))
    eye = sp.identity(x, format="csr")
    a_ub = sp.vstack([
        sp.hstack([sp.diags(lo), -eye]),  # lo z - m <= 0
        sp.hstack([-sp.diags(hi), eye]),  # m - hi z <= 0
        sp.hstack([sp.csr_matrix(prog.deviation.shape), sp.csr_matrix(prog.deviation)]),
    ])  # fmt: skip
    b_ub = np.concatenate([np.zeros(2 * x), np.full(prog.deviation.shape[0], prog.limit_hz)])
    res = linprog(
        np.concatenate([np.zeros(x), -prog.value]),
        A_ub=a_ub,
        b_ub=b_ub,
        A_eq=sp.hstack([assign, sp.csr_matrix((prog.n_jobs, x))]),
        b_eq=np.ones(prog.n_jobs),
        bounds=[(0, 1)] * x + [(0, None)] * x,
        method="highs",
    )
    assert res.status == 0
    return float(-res.fun)


def sizes_lp(prog: Programme, choice: np.ndarray) -> float:
    """The best continuous sizes at fixed options (one per job), by scipy."""
    lo, hi = prog.sizes()
    res = linprog(
        -prog.value[choice],
        A_ub=prog.deviation[:, choice],
        b_ub=np.full(prog.deviation.shape[0], prog.limit_hz),
        bounds=np.column_stack([lo[choice], hi[choice]]),
        method="highs",
    )
    assert res.status == 0
    return float(-res.fun)


def placement_like(seed: int) -> Programme:
    """Four jobs of four options (two 'sites' of two schedules each), three mode rows and a
    capacity row per site (every option at a site loads it by one GPU's share); one job of
    fixed size (min = max), capacities that bind (six GPUs a site, up to 18 asked)."""
    rng = np.random.default_rng(seed)
    jobs, per_job, sites = 4, 4, 2
    job = np.repeat(np.arange(jobs), per_job)
    site = np.tile(np.repeat(np.arange(sites), per_job // sites), jobs)
    limit = 0.05
    modes = rng.uniform(0.0, 1.0, (3, job.size)) * limit / 8.0
    capacity = np.zeros((sites, job.size))
    capacity[site, np.arange(job.size)] = limit / 6.5  # six whole GPUs per site
    smallest = np.array([3.0, 0.0, 2.0, 0.0])
    largest = np.array([3.0, 5.0, 5.0, 5.0])
    return Programme(deviation=np.vstack([modes, capacity]), limit_hz=limit,
                     value=rng.uniform(0.5, 1.5, job.size), job=job, smallest=smallest,
                     largest=largest)  # fmt: skip


@pytest.mark.parametrize("seed", range(6))
def test_the_dive_ends_at_one_option_per_job_within_the_relaxation(seed):
    """The dive's point: one option per job, every row within the limit and every size within
    its option's bounds (a point of the relaxation, so worth at most its optimum), and worth
    exactly the sizes' LP at its options (scipy): the dive stops at an LP optimum."""
    prog = placement_like(seed)
    start = prog.vertex()
    dived = tighten.dive(prog, start)
    z, m = dived.z, dived.m
    lo, hi = prog.sizes()
    per_job = np.bincount(prog.job, weights=(z > tighten.DIVE_TOL).astype(float))
    assert np.all(per_job == 1)
    assert np.allclose(np.bincount(prog.job, weights=z), 1.0, atol=1e-9)
    assert np.all(prog.deviation @ m <= prog.limit_hz * (1 + 1e-9))
    assert np.all(m >= lo * z - 1e-7)
    assert np.all(m <= hi * z + 1e-7)
    assert dived.objective <= relaxation_lp(prog) * (1 + 1e-9)
    choice = np.array([np.flatnonzero((prog.job == j) & (z > 0.5))[0] for j in range(4)])
    assert dived.objective == pytest.approx(sizes_lp(prog, choice), rel=1e-7)


@pytest.mark.parametrize("seed", range(6))
def test_the_plan_rounded_from_the_dive_is_a_plan_and_below_the_optimum(seed):
    """Rounded by the plan's own rounding, the dive's point is an integer plan (whole GPUs,
    rows within the limit) worth at most the enumerated optimum (every plan, brute force)."""
    prog = placement_like(seed)
    _, _, values = every_plan(prog)
    dived = tighten.dive(prog, prog.vertex())
    m = np.floor(dived.m + 1e-9)
    assert np.all(prog.deviation @ m <= prog.limit_hz * (1 + 1e-12))
    assert float(prog.value @ m) <= values.max() * (1 + 1e-12)


def test_a_step_budget_stops_the_dive():
    """With no fixing allowed, the dive returns the relaxation's own point (split jobs kept)."""
    prog = placement_like(0)
    start = prog.vertex()
    stopped = tighten.dive(prog, start, max_steps=0)
    assert stopped.objective == pytest.approx(start.objective, rel=1e-9)


def benchmark_programme(n_jobs: int, fewest: int, most: int):
    """The placement benchmark's fleet as the plan builds it (plan._build)."""
    case = case_from_dict(bench_placement.placement_fleet(n_jobs, fewest, most))
    pl = plan_module._placing(case)
    return plan_module._build(case, Study.from_case(pl.expanded), pl=pl)


def test_the_dive_rounds_the_benchmark_fleet_close_to_the_relaxation():
    """On the benchmark's 30 jobs x 3-5 sites x 12 options (capacities that bind) the plan's
    rounding of the vertex keeps less than 98.5 % of the relaxation's optimum (scipy); from the
    dive it keeps more than 99 %. Measured: 2.3 % and 0.47 % below it (8.0 % and 1.0 % on
    the same jobs with 4 sites each)."""
    p = benchmark_programme(30, 3, 5)
    bound = relaxation_lp(p.programme)
    vertex = p.programme.vertex()
    plain = plan_module._round(p, vertex)
    dived = plan_module._round(p, tighten.dive(p.programme, vertex))
    assert plain is not None
    assert dived is not None
    assert plain.objective < 0.985 * bound
    assert dived.objective > 0.99 * bound


def test_the_optimiser_rounds_from_the_dive_when_it_places(monkeypatch):
    """With a placement the plan's incumbent comes from the dive (one call), and the plan is
    still the enumerated optimum (tests/test_placement.py's enumeration, fleets whose request
    does not fit); without a placement the rounding starts from the vertex itself."""
    calls = []
    real = tighten.dive

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(tighten, "dive", counted)
    data = _random_fleet(0)
    best, _ = enumerate_placements(data)
    result = optimize(case_from_dict(data), remedies=False)
    assert result.status == "optimal"
    assert not result.notes
    assert len(calls) == 1
    assert best * (1 - 1e-6) - 1e-6 <= result.objective <= best * (1 + 1e-9) + 1e-6
    vertex = placement_like(0).vertex()
    assert tighten.rounding_start(placement_like(0), vertex, placing=False) is vertex
    assert len(calls) == 1


def test_the_greedy_baseline_sends_a_job_where_the_margin_is():
    """Two identical jobs, each may run at sa or sb; sa holds 50 000 GPUs (tests/test_placement's
    sites): the larger goes first to the site with the most margin; the second, which does not
    fit whole beside it at sa, goes to sb if the first took sa."""
    from tests.test_placement import _job, placement_data

    data = placement_data(limit_mhz=50_000.0)  # no mode near its limit: capacities decide
    data["sites"]["sb"].update(capacity_mw=100.0, base_load_mw=0.0)
    data["jobs"] = [
        _job("big", "sa", ["sa", "sb"], 40_000, 3.0, 0.5),
        _job("small", "sa", ["sa", "sb"], 20_000, 3.0, 0.5),
    ]
    sites = bench_placement.greedy_sites(case_from_dict(data))
    # big: sa leaves 1 - 40/50 = 0.2 of its GPUs, sb 1 - 40e3*700/0.9/1e8 = 0.689 of its MW
    assert sites[0] == "sb"
    # small at sb: 1 - 60e3*700/0.9/1e8 = 0.533 left; at sa 1 - 20/50 = 0.6: sa
    assert sites[1] == "sa"


def test_the_benchmark_refuses_a_plan_over_a_capacity_or_off_its_sites():
    """The benchmark's verification (bench_placement.verify_plan) passes the optimiser's plan of
    a small fleet (sa, which holds 50 000 GPUs, full) and refuses it with 8 GPUs more at sa, or
    with a job at a site it may not use."""
    from tests.test_placement import _job, placement_data

    data = placement_data(limit_mhz=20.0)
    data["jobs"] = [
        _job("a1", "sc", ["sc", "sa"], 40_000, 1 / 0.6, 0.5),
        _job("a2", "sc", ["sc", "sa"], 40_000, 1 / 0.6, 0.5),
    ]
    result = optimize(case_from_dict(data), remedies=False)
    plan = bench_placement.plan_records(result)
    bench_placement.verify_plan(data, plan, result.objective)
    at_sa = sum(r["n_gpu"] for r in plan if r["site"] == "sa")
    assert at_sa == 50_000  # full
    over = [dict(r) for r in plan]
    smaller = min((r for r in over if r["site"] == "sa"), key=lambda r: r["n_gpu"])
    smaller["n_gpu"] += 8  # still within its job's 40 000, over sa's 50 000
    with pytest.raises(AssertionError, match="site sa: 50008 GPUs over 50000"):
        bench_placement.verify_plan(data, over, result.objective + 8)
    off = [dict(r, site="sb") if i == 0 else dict(r) for i, r in enumerate(plan)]
    with pytest.raises(AssertionError, match="not a candidate"):
        bench_placement.verify_plan(data, off, result.objective)
