"""The stores' linear programme, built as sparse matrices for HiGHS (issue 16), against the
cvxpy formulation it replaced.

The reference below is the cvxpy programme of ``advisor.remedies._storage`` as it stood before
issue 16 (commit 72b0401), copied here with its own line waves and its own fitting onto the
rows, so that it shares nothing with the code under test but the coefficient tensors and the
case's prices. Both are evaluated by the programme's own objective, computed here from a
design's shares on the programme's grid (:func:`objective`): the rating in swings and the
energy in swing-periods, weighted as the docstring of ``remedies._storage`` states.

The new path must equal the reference (objective to 1e-6, rating and energy per job) on the
small cases. On larger fleets the old programme, as cvxpy handed it to HiGHS unscaled (ratings
of 1e7 W beside shares of one), stops short of the optimum while HiGHS calls it optimal: its
fleet store costs 0.84 % more than the optimum on 30 jobs of the benchmark fleet and 2.4 % more
on 100. There the reference is the same cvxpy programme restated in swings (``scaled``), which
HiGHS solves accurately: the new objective equals it to 1e-15 on 10, 30 and 100 jobs (measured),
and the new design is feasible in the old programme's own constraints.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cvxpy as cp
import highspy
import numpy as np
import pytest
import scipy.sparse as sp
import yaml

from advisor import load_case
from advisor.case import Costs, case_from_dict, packaged_cases
from advisor.coefficients import Study
from advisor.criterion import rule_deviation_per_gpu_hz
from advisor.forcing import harmonic_amplitude_w
from advisor.optimizer import status as st
from advisor.remedies import _storage, fleet_storage, storage_each, storage_for_lines

M = 128  # the programme's grid (remedies.STORAGE_GRID_POINTS)
J_PER_KWH = 3.6e6


# ---- the reference: the cvxpy programme as it was -------------------------------------------
def ref_line_waves(harmonics, period_s, duty, swing_w, points):
    """Line n of the square wave over one period and its integral: (N, M) [W], (N, M) [J]."""
    n = np.asarray(harmonics, float)[:, None]
    t = np.arange(points)[None, :] * period_s / points
    amp = harmonic_amplitude_w(n, duty, swing_w) * np.sign(np.sin(n * math.pi * duty))
    arg = 2 * math.pi * n * (t - 0.5 * duty * period_s) / period_s
    return amp * np.cos(arg), amp * np.sin(arg) * period_s / (2 * math.pi * n)


def ref_fit_shares(dev, ys, budget, rule):
    """The shares onto the rows by one factor, found by bisection (the old loop)."""

    def excess(shares, active, f):
        left = np.where(active, f * (1 - shares), 1 - shares)
        used = rule_deviation_per_gpu_hz(dev * left[None], rule).sum(axis=1)
        return float(np.max(used - budget))

    for drop in (1e-3, 1e-6, 0.0):
        shares = np.where(ys < drop, 0.0, ys)
        active = shares > 0
        if excess(shares, active, 0.0) > 0:
            continue
        lo, hi = 0.0, 1.0
        if excess(shares, active, 1.0) <= 0:
            return shares
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if excess(shares, active, mid) <= 0 else (lo, mid)
        return np.where(active, 1 - lo * (1 - shares), 0.0)
    return ys


def reference(dev, budget, rule, harmonics, periods, duties, swings, costs=None, scaled=False):
    """The old cvxpy programme: (shares (J, N) or None per job, the cvxpy problem, its
    variables (y, rating, e_hi, e_lo)); None for a hopeless request, no problem when none is
    needed.

    ``scaled``: the same programme restated with the rating in swings and the energy in
    swing-periods (each job's point rows divided by its swing, or swing-period), so that their
    coefficients are near one and HiGHS solves it accurately; the rating and energy variables
    returned are then in those units."""
    r_rows, n_jobs, n_lines = dev.shape
    independent = budget.ndim == 2
    per_job = rule_deviation_per_gpu_hz(dev, rule)
    if independent:
        hopeless = np.any(budget < 0, axis=0)
        fits = np.all(per_job <= budget, axis=0) & ~hopeless
        live = ~(fits | hopeless)
    else:
        if np.any(budget < 0):
            return None
        hopeless = np.zeros(n_jobs, bool)
        live = np.ones(n_jobs, bool)
        if np.all(per_job.sum(axis=1) <= budget):
            live[:] = False
    if not live.any():
        return [None if h else np.zeros(n_lines) for h in hopeless], None, None
    costs_ = costs or Costs()
    c_p = costs_.storage_power_per_kw_day or 0.0
    c_e = costs_.storage_energy_per_kwh_day or 0.0
    blocks_u, blocks_s, upper = [], [], []
    for i in range(n_jobs):
        u, big_u = ref_line_waves(harmonics, periods[i], duties[i], swings[i], M)
        blocks_u.append(sp.csr_array(u.T))
        blocks_s.append(sp.csr_array(big_u.T))
        present = np.abs(u).max(axis=1) > 0
        reaches = dev[:, i, :].max(axis=0) > 0
        upper.append(np.where(present & reaches & live[i], 1.0, 0.0))
    p_unit = np.maximum(np.asarray(swings, float), 1.0)
    e_unit = p_unit * np.asarray(periods, float)
    if scaled:
        blocks_u = [b / p for b, p in zip(blocks_u, p_unit, strict=True)]
        blocks_s = [b / e for b, e in zip(blocks_s, e_unit, strict=True)]
    out_w = sp.block_diag(blocks_u, format="csr")
    soc_j = sp.block_diag(blocks_s, format="csr")
    repeat = sp.kron(sp.eye(n_jobs, format="csr"), np.ones((M, 1)), format="csr")
    y = cp.Variable(n_jobs * n_lines)
    rating = cp.Variable(n_jobs)
    e_hi, e_lo = cp.Variable(n_jobs), cp.Variable(n_jobs)
    w, soc = out_w @ y, soc_j @ y
    cons = [y >= 0, y <= np.concatenate(upper)]
    cons += [w <= repeat @ rating, -w <= repeat @ rating]
    cons += [soc <= repeat @ e_hi, soc >= repeat @ e_lo]
    if scaled:  # the rating and energy in watts and joules again, for the objective
        rating_w, e_hi_j, e_lo_j = (
            cp.multiply(u, v) for u, v in ((p_unit, rating), (e_unit, e_hi), (e_unit, e_lo))
        )
    else:
        rating_w, e_hi_j, e_lo_j = rating, e_hi, e_lo
    price_scale = max(c_p, c_e) * p_unit / 1e3
    if np.all(price_scale > 0):
        cost = c_p * rating_w / 1e3 + c_e * (e_hi_j - e_lo_j) / J_PER_KWH
        objective = cp.sum(cp.multiply(1 / price_scale, cost)) + 1e-6 * cp.sum(
            cp.multiply(1 / p_unit, rating_w)
        )
    else:
        objective = cp.sum(cp.multiply(1 / p_unit, rating_w)) + 1e-3 * cp.sum(
            cp.multiply(1 / e_unit, e_hi_j - e_lo_j)
        )
    flat = dev.reshape(r_rows, n_jobs * n_lines)
    if independent:
        jobs = np.flatnonzero(live)
        if rule == "envelope":
            blocks = sp.block_diag([sp.csr_array(dev[:, i, :]) for i in jobs], format="csr")
            cols = np.concatenate([i * n_lines + np.arange(n_lines) for i in jobs])
            need = np.concatenate([dev[:, i, :].sum(axis=1) - budget[:, i] for i in jobs])
            cons.append(blocks @ y[cols] >= need)
        else:
            rr, ii, nn = np.nonzero((dev > 0) & live[None, :, None])
            cons.append(cp.multiply(dev[rr, ii, nn], 1 - y[ii * n_lines + nn]) <= budget[rr, ii])
    elif rule == "envelope":
        cons.append(flat @ y >= flat.sum(axis=1) - budget)
    else:
        top = cp.Variable(r_rows * n_jobs)
        rr, cc = np.nonzero(flat > 0)
        cons.append(cp.multiply(flat[rr, cc], 1 - y[cc]) <= top[rr * n_jobs + cc // n_lines])
        per_row = sp.kron(sp.eye(r_rows, format="csr"), np.ones((1, n_jobs)), format="csr")
        cons += [top >= 0, per_row @ top <= budget]
    prob = cp.Problem(cp.Minimize(objective), cons)
    prob.solve(solver=cp.HIGHS)
    assert prob.status == cp.OPTIMAL
    shares = np.clip(np.asarray(y.value, float), 0.0, 1.0).reshape(n_jobs, n_lines)
    if independent:
        ys = shares.copy()
        for i in np.flatnonzero(live):
            ys[i] = ref_fit_shares(dev[:, i : i + 1], shares[i : i + 1], budget[:, i], rule)[0]
    else:
        ys = ref_fit_shares(dev, shares, budget, rule)
    out = [None if hopeless[i] else ys[i] for i in range(n_jobs)]
    return out, prob, (y, rating, e_hi, e_lo)


def objective(shares, periods, duties, swings, harmonics, costs=None):
    """The programme's objective of each job's shares on its grid of M points: rating over the
    swing and energy over swing-period, weighted by the prices (scaled by the larger and the
    swing, 1e-6 of the rating besides) or, without prices, the rating and 1e-3 of the energy."""
    costs = costs or Costs()
    c_p = costs.storage_power_per_kw_day or 0.0
    c_e = costs.storage_energy_per_kwh_day or 0.0
    out = []
    for i, y in enumerate(shares):
        if y is None:
            out.append(0.0)
            continue
        u, big_u = ref_line_waves(harmonics, periods[i], duties[i], swings[i], M)
        p, e = np.abs(y @ u).max(), np.ptp(y @ big_u)
        p_unit = max(swings[i], 1.0)
        if max(c_p, c_e) > 0:
            scale = max(c_p, c_e) * p_unit / 1e3
            out.append((c_p * p / 1e3 + c_e * e / J_PER_KWH) / scale + 1e-6 * p / p_unit)
        else:
            out.append(p / p_unit + 1e-3 * e / (p_unit * periods[i]))
    return np.array(out)


def fine(y, period, duty, swing, harmonics):
    """Rating [W] and energy [J] of shares on the 8x finer grid (the old rule)."""
    u, big_u = ref_line_waves(harmonics, period, duty, swing, 8 * M)
    return float(np.abs(y @ u).max()), float(np.ptp(y @ big_u))


# ---- the cases ------------------------------------------------------------------------------
def case_data(name: str) -> dict:
    return yaml.safe_load(packaged_cases()[name].read_text(encoding="utf-8"))


def tensors(case):
    """The jobs' lines per row at their requests [Hz], (R, J, N), and the job facts."""
    study = Study.from_case(case)
    fl = study.fleet
    k, o, j, _ = study.shape
    _, c = study.coefficients()
    lines = (c * fl.n_gpu[:, None]).reshape(k * o, j, -1)
    return study, lines, (study.harmonics, fl.iteration_period_s, fl.duty, fl.swing_w * fl.n_gpu)


def vanished_case(rule):
    """ieee39 at duty 0.5 (even harmonics vanish), harmonic 3 on the 0.6 Hz mode (T = 5 s):
    170 mHz against 50 at 400 000 GPUs (the screen), so a store is needed."""
    data = case_data("ieee39")
    data["rule"] = rule
    data["jobs"][0].update(duty=0.5, iteration_period_s=5.0, gpus=400_000)
    return case_from_dict(data)


def two_job_case(rule):
    """ieee39 with a second job whose lines do not coincide with the first's."""
    data = case_data("ieee39")
    data["rule"] = rule
    data["jobs"].append(dict(data["jobs"][0], name="second", iteration_period_s=2.5))
    data["jobs"][0]["gpus"] = 130_000
    return case_from_dict(data)


def compare(new, ref, facts, costs, exact=True):
    """New designs against the reference's shares, job by job."""
    harmonics, periods, duties, swings = facts
    ref_shares = ref[0]
    assert len(new) == len(ref_shares)
    for d, y in zip(new, ref_shares, strict=True):
        if y is None:
            assert d is None
            continue
        assert d.status == st.OPTIMAL
        if exact and not y.any():
            assert d.power_w == 0.0
            assert d.energy_j == 0.0
            assert not d.removed.any()
    got = objective([d and d.removed for d in new], periods, duties, swings, harmonics, costs)
    want = objective(ref_shares, periods, duties, swings, harmonics, costs)
    # never worse than the reference, and where its solve is accurate, no better either
    assert got.sum() <= want.sum() * (1 + 1e-6) + 1e-12
    if exact:
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-12)
        for i, (d, y) in enumerate(zip(new, ref_shares, strict=True)):
            if d is None or not y.any():
                continue
            p, e = fine(y, periods[i], duties[i], swings[i], harmonics)
            assert d.power_w == pytest.approx(p, rel=1e-5)
            # the energy is priced at 1e-3 of the rating without prices: its optimum is flat
            assert d.energy_j == pytest.approx(e, rel=1e-3 if costs is None else 1e-5)
    return got, want


@pytest.mark.parametrize("rule", ["line", "envelope"])
@pytest.mark.parametrize("priced", [False, True])
def test_one_job_store_equals_the_cvxpy_programme(rule, priced):
    case = load_case("ieee39")
    study, lines, facts = tensors(case)
    costs = load_case("fleet").costs if priced else None
    budget = np.full(lines.shape[0], study.limit_hz)
    h, t, d, s = facts
    new = storage_for_lines(lines[:, 0], budget, rule, h, t[0], d[0], s[0], costs)
    ref = reference(lines, budget, rule, h, t, d, s, costs)
    compare([new], ref, facts, costs)
    assert new.power_w > 0


@pytest.mark.parametrize("rule", ["line", "envelope"])
def test_shared_budget_stores_equal_the_cvxpy_programme(rule):
    # the fleet case (priced) and two ieee39 jobs (no prices), every job on the same rows
    for case in (load_case("fleet"), two_job_case(rule)):
        study, lines, facts = tensors(case)
        budget = np.full(lines.shape[0], study.limit_hz)
        new = _storage(lines, budget, rule, *facts, case.costs)
        if case.rule == rule:  # the public wrapper is the same programme
            assert [d.power_w for d in fleet_storage(case, study)] == [d.power_w for d in new]
        ref = reference(lines, budget, rule, *facts, case.costs)
        compare(new, ref, facts, case.costs)
        assert any(d.power_w > 0 for d in new)


@pytest.mark.parametrize("rule", ["line", "envelope"])
def test_independent_stores_equal_the_cvxpy_programme(rule):
    # each job of the fleet against its own budgets, with a hopeless job (a row over without
    # it: None), a job that reaches no row (its lines zero: a zero store) and a job that fits
    case = load_case("fleet")
    study, lines, facts = tensors(case)
    rng = np.random.default_rng(1)
    budgets = study.limit_hz * rng.uniform(0.2, 1.0, size=lines.shape[:2])
    budgets[3, 0] = -1e-3  # hopeless
    lines = lines.copy()
    lines[:, 1, :] = 0.0  # reaches no row
    budgets[:, 2] = 10.0  # fits as it is
    new = storage_each(lines, budgets, rule, *facts, case.costs)
    ref = reference(lines, budgets, rule, *facts, case.costs)
    compare(new, ref, facts, case.costs)
    assert new[0] is None
    assert new[1].power_w == 0.0
    assert new[2].power_w == 0.0
    assert any(d is not None and d.power_w > 0 for d in new[3:])


@pytest.mark.parametrize("rule", ["line", "envelope"])
def test_a_vanished_harmonic_is_left_alone_and_the_optimum_kept(rule):
    case = vanished_case(rule)
    study, lines, facts = tensors(case)
    budget = np.full(lines.shape[0], study.limit_hz)
    new = fleet_storage(case, study)
    ref = reference(lines, budget, case.rule, *facts, case.costs)
    compare(new, ref, facts, case.costs)
    assert np.all(new[0].removed[1::2] == 0.0)
    assert new[0].power_w > 0


def test_the_benchmark_fleet_store_is_the_optimum_the_old_solve_missed():
    # 30 jobs of the benchmark fleet (one store per job, the rows shared). The old
    # programme as cvxpy handed it to HiGHS (ratings of 1e7 W beside shares of one) stops 0.8 %
    # above the optimum with the status "optimal"; the same programme restated in swings
    # (``scaled``) is solved accurately, and the new path must find its optimum. Its design must
    # also satisfy the old programme's own constraints (evaluated by cvxpy).
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_optimize

    case = case_from_dict(bench_optimize.fleet_data(30, 0, 3.0))
    study, lines, facts = tensors(case)
    budget = np.full(lines.shape[0], study.limit_hz)
    new = fleet_storage(case, study)
    scaled = reference(lines, budget, case.rule, *facts, case.costs, scaled=True)
    got, want = compare(new, scaled, facts, case.costs, exact=False)
    assert got.sum() == pytest.approx(want.sum(), rel=1e-7)
    old = reference(lines, budget, case.rule, *facts, case.costs)
    _, prob, (y, rating, e_hi, e_lo) = old
    harmonics, periods, duties, swings = facts
    ys = np.stack([d.removed for d in new])
    grid = [ref_line_waves(harmonics, periods[i], duties[i], swings[i], M) for i in range(len(new))]
    w = np.stack([ys[i] @ g[0] for i, g in enumerate(grid)])
    soc = np.stack([ys[i] @ g[1] for i, g in enumerate(grid)])
    y.value, rating.value = ys.ravel(), np.abs(w).max(axis=1)
    e_hi.value, e_lo.value = soc.max(axis=1), soc.min(axis=1)
    for con in prob.constraints:
        assert float(np.max(con.violation())) <= 1e-9 * max(1.0, float(np.abs(swings).max()))
    assert prob.objective.value == pytest.approx(got.sum(), rel=1e-9)
    assert got.sum() <= objective(old[0], periods, duties, swings, harmonics, case.costs).sum()


# ---- statuses -------------------------------------------------------------------------------
def test_highs_statuses_map_to_the_advisors():
    m = highspy.HighsModelStatus
    assert st.from_highs(m.kOptimal, True) == st.OPTIMAL
    assert st.from_highs(m.kOptimal, False) == st.FEASIBLE  # a point that is not proven
    assert st.from_highs(m.kInfeasible, False) == st.INFEASIBLE
    assert st.from_highs(m.kIterationLimit, True) == st.FEASIBLE
    assert st.from_highs(m.kTimeLimit, False) == st.FAILED
    for bad in (m.kUnbounded, m.kUnboundedOrInfeasible, m.kSolveError, m.kUnknown, m.kNotset):
        assert st.from_highs(bad, True) == st.FAILED


def test_a_solve_cut_short_is_never_reported_optimal(monkeypatch):
    from advisor import remedies

    monkeypatch.setitem(remedies.HIGHS_OPTIONS, "simplex_iteration_limit", 1)
    monkeypatch.setitem(remedies.HIGHS_OPTIONS, "presolve", "off")
    case = load_case("fleet")
    designs = fleet_storage(case)
    assert designs
    for d in designs:
        assert d.status != st.OPTIMAL
        if d.status == st.FAILED:
            assert math.isnan(d.power_w)
            assert np.all(np.isnan(d.removed))
