"""Tests for what the mutation run (``benchmarks/mutation.py``) found untested in ``forcing``,
``coefficients`` and ``optimizer/discrete`` (those of ``grid`` and ``criterion`` are in their own
test files).

Each one kills a mutant that survived the run's test subset (listed in
``benchmarks/results/mutation.json``); the references are stated per test.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from advisor.case import case_from_dict
from advisor.coefficients import Study
from advisor.forcing import GPU_CATALOGUE, harmonic_frequency_hz, swing_per_gpu_w
from advisor.optimizer import status as st
from advisor.optimizer.discrete import Programme, fit_sizes

from .conftest import two_area_data


def test_harmonic_frequency_is_n_over_the_period():
    """Harmonic n of a square wave of period T sits at n f_c = n / T (paper Sec. III-D, "harmonic
    n ... at frequency n f_c"): at T = 2.5 s the lines 1..4 are at 0.4, 0.8, 1.2, 1.6 Hz."""
    got = harmonic_frequency_hz(np.arange(1, 5), 2.5)
    assert got == pytest.approx([0.4, 0.8, 1.2, 1.6], rel=1e-12)


def test_idle_equal_to_tdp_is_no_swing_not_an_error():
    """idle_w may equal tdp_w (the check is "must not exceed"): the swing (P_TDP - P_idle) / eta of
    the paper's eq. for Delta P is then exactly zero."""
    assert float(swing_per_gpu_w(400.0, 400.0, 0.9)) == 0.0
    with pytest.raises(ValueError, match="must not exceed"):
        swing_per_gpu_w(400.0, 400.5, 0.9)


@pytest.mark.parametrize(
    ("name", "tdp_w"),
    [
        # NVIDIA data sheets: H100 SXM5 700 W, H200 SXM 700 W, A100 SXM4 400 W, B200 1000 W
        ("H100", 700.0),
        ("H200", 700.0),
        ("A100", 400.0),
        ("B200", 1000.0),
    ],
)
def test_catalogue_tdp_is_the_data_sheet_figure(name, tdp_w):
    """The built-in models' TDP is the vendor's data-sheet maximum power."""
    assert GPU_CATALOGUE[name].tdp_w == tdp_w


def test_h200_idle_is_the_h100_idle_of_the_paper():
    """The H200's idle is taken as the H100's, which is the paper's Table I figure (about 100 W)."""
    assert GPU_CATALOGUE["H200"].idle_w == GPU_CATALOGUE["H100"].idle_w == 100.0


def test_efficiency_is_in_the_half_open_interval():
    """eta_PS is in (0, 1] (the check's message): a lossless chain, eta = 1, is allowed and the
    grid-side swing is then the board swing P_TDP - P_idle; eta = 0 is refused (no division by
    zero into an infinite swing)."""
    assert float(swing_per_gpu_w(700.0, 100.0, 1.0)) == pytest.approx(600.0, rel=1e-12)
    with pytest.raises(ValueError, match=r"efficiency must be in \(0, 1\]"):
        swing_per_gpu_w(700.0, 100.0, 0.0)
    with pytest.raises(ValueError, match=r"efficiency must be in \(0, 1\]"):
        swing_per_gpu_w(700.0, 100.0, 1.01)


def test_the_study_keeps_the_case_scan_range():
    """The scan range of a study is the case's ``scan_periods_s`` as given, both ends: a case
    asking for [1.5, 8] s scans from 1.5 s to 8 s."""
    study = Study.from_case(case_from_dict(two_area_data(scan_periods_s=[1.5, 8.0])))
    assert study.scan_periods_s == (1.5, 8.0)


def test_fit_sizes_sheds_from_the_job_loading_the_row_most():
    """fit_sizes by hand, in units of u = 2^-20 Hz (about 1e-6 Hz, a GPU's deviation; a power of
    two, so every sum here is exact). A plan must be FIT_RTOL = 1e-12 of the limit inside it,
    so a row exactly on the limit is over by 1e-12 of it. One row, 1 u and 2 u per GPU, limit
    12 u, planned 10 and 2 GPUs: the row is 14 u, 2 u (and 1.2e-11 u) over; job 0 loads it most
    (10 u against 4 u) and sheds ceil(2 + 1.2e-11) = 3 GPUs: (7, 2), 11 u. One job of 3 u per GPU
    planned at 5 (15 u, limit 10 u) sheds ceil(5 / 3) = 2: 3 GPUs. It sheds just enough at once,
    not a GPU at a time: at 10 and 4 GPUs (18 u, 6 u over) job 0 (10 u against 8 u) sheds 7,
    (3, 4); one GPU at a time would alternate between the jobs and stop at (5, 3). Over the
    limit by u/16 (6e-8 Hz) is over: with the limit 12 u - u/16, (8, 2), at 12 u, sheds one,
    (7, 2); with the limit 12 u + u/16 it is within and stays. A solver's whole number a little
    under (3.9999999) is that whole number, a half (4.5) is floored; below the smallest sizes no
    plan fits."""
    u, one = 2.0**-20, np.zeros(1)
    got = fit_sizes(np.array([[1.0, 2.0]]) * u, np.array([10.0, 2.0]), np.zeros(2), 12 * u)
    assert got.tolist() == [7, 2]
    got = fit_sizes(np.array([[1.0, 2.0]]) * u, np.array([10.0, 4.0]), np.zeros(2), 12 * u)
    assert got.tolist() == [3, 4]
    got = fit_sizes(np.array([[1.0, 2.0]]) * u, np.array([8.0, 2.0]), np.zeros(2), 12 * u - u / 16)
    assert got.tolist() == [7, 2]
    got = fit_sizes(np.array([[1.0, 2.0]]) * u, np.array([8.0, 2.0]), np.zeros(2), 12 * u + u / 16)
    assert got.tolist() == [8, 2]
    assert fit_sizes(np.array([[3 * u]]), np.array([5.0]), one, 10 * u).tolist() == [3]
    assert fit_sizes(np.array([[u]]), np.array([3.9999999]), one, 100 * u).tolist() == [4]
    assert fit_sizes(np.array([[u]]), np.array([4.5]), one, 100 * u).tolist() == [4]
    assert fit_sizes(np.array([[3 * u]]), np.array([5.0]), np.array([4.0]), 10 * u) is None


def test_lagrangian_bound_by_hand():
    """Programme.lagrangian_bound written out. One row of 0.5, 1.0 and 0.25 limits per GPU (limit
    1 Hz); job 0 has two options worth 2 and 3 per GPU, sizes 2 to 4; job 1 one option worth 1,
    sizes 0 to 10. The bound is sum(y) + sum_j max_x (v_x - w_x) N_x, w = y x the row, N_x the
    largest size where the priced value is positive and the smallest otherwise:

    - y = 2: w = (1, 2, 0.5), priced (1, 1, 0.5) > 0: 2 + max(4, 4) + 5 = 11;
    - y = 5: w = (2.5, 5, 1.25), priced (-0.5, -2, -0.25) < 0: 5 + max(-1, -4) + 0 = 4;
    - y = -3 is no multiplier (y >= 0): as y = 0, 0 + max(8, 12) + 10 = 22;
    - with no row (all deviations zero) y is ignored: 12 + 10 = 22.

    Each is a bound, so never below the exact value (every figure here is exact in binary
    floating point), and only a round-off above it."""
    prog = Programme(
        deviation=np.array([[0.5, 1.0, 0.25]]),
        limit_hz=1.0,
        value=np.array([2.0, 3.0, 1.0]),
        job=np.array([0, 0, 1]),
        smallest=np.array([2.0, 0.0]),
        largest=np.array([4.0, 10.0]),
    )
    for y, exact in ((2.0, 11.0), (5.0, 4.0), (-3.0, 22.0)):
        got = prog.lagrangian_bound(np.array([y]))
        assert exact <= got <= exact * (1 + 1e-9), y
    free = Programme(
        deviation=np.zeros((1, 3)),
        limit_hz=1.0,
        value=prog.value,
        job=prog.job,
        smallest=prog.smallest,
        largest=prog.largest,
    )
    got = free.lagrangian_bound(np.zeros(0))
    assert 22.0 <= got <= 22.0 * (1 + 1e-9)
    # the relaxation of the unlimited programme: every job at its best option's largest size,
    # worth 22, and its bound is that (no row to price)
    rel = free.relax()
    assert rel.objective == pytest.approx(22.0, rel=1e-6)
    assert 22.0 <= rel.bound <= 22.0 * (1 + 1e-9)


def scaled_programme() -> Programme:
    """Four jobs of two options on two binding rows, worth 3 to 9 per GPU (so the solvers'
    objective scale, the largest weight, is not 1), sizes 0 to 50."""
    rng = np.random.default_rng(5)
    job = np.repeat(np.arange(4), 2)
    return Programme(
        deviation=rng.uniform(0.5, 1.5, (2, job.size)) * 0.05 / 100,
        limit_hz=0.05,
        value=rng.uniform(3.0, 9.0, job.size),
        job=job,
        smallest=np.zeros(4),
        largest=np.full(4, 50.0),
    )


def test_solve_and_relaxation_report_values_in_the_programmes_units():
    """With weights of 3 to 9 per GPU (scaled inside the solvers by the largest): the plan's
    objective is the optimum of the same programme solved by scipy's milp, HiGHS's bound is at
    or above it within MIP_REL_GAP, and the relaxation's value and its Lagrangian bound are at or
    above it (an upper bound of the integer optimum) and below the sum of every job's best
    option at its largest size (no multiplier can price a plan above that). Each solve's
    ``seconds`` lies within the wall time around it."""
    prog = scaled_programme()
    best = scipy_optimum(prog)
    start = time.perf_counter()
    sol = prog.solve()
    wall = time.perf_counter() - start
    assert sol.status == st.OPTIMAL
    assert 0.0 <= sol.seconds <= wall
    assert sol.objective == pytest.approx(best, rel=1e-9)
    assert best * (1 - 1e-9) <= sol.bound <= best * (1 + 2 * st.MIP_REL_GAP)
    top = sum(prog.value[prog.job == j].max() * prog.largest[j] for j in range(prog.n_jobs))
    start = time.perf_counter()
    rel = prog.relax()
    wall = time.perf_counter() - start
    assert rel.status == st.OPTIMAL
    assert 0.0 <= rel.seconds <= wall
    assert best * (1 - 1e-7) <= rel.objective <= top
    assert best * (1 - 1e-9) <= rel.bound <= top
    assert rel.bound == pytest.approx(rel.objective, rel=1e-5)  # the optimal multipliers


def test_the_tie_break_keeps_the_value_and_takes_the_cheapest_moves():
    """The tie-break stage on the same programme: among the plans worth at least the optimum
    (less 1e-9 of it), the least move cost. Each job's second option costs 1 to move to, so
    the cheapest plan of all takes every first option; the plan returned must still be worth
    the optimum (the value constraint in the programme's units, not the solvers' scaled ones)."""
    prog = scaled_programme()
    best = scipy_optimum(prog)
    move = np.tile([0.0, 1.0], prog.n_jobs)
    sol = prog.solve(move_cost=move, value_at_least=best * (1 - 1e-9))
    assert sol.status == st.OPTIMAL
    assert sol.objective >= best * (1 - 1e-9)


def test_programmes_with_nothing_to_weigh_or_nothing_to_limit():
    """Edge programmes the plan can meet. Every weight zero (no job's request is worth anything):
    any plan is optimal, worth 0, and the objective is not divided by a zero scale. A row no
    option loads (a mode no job reaches) limits nothing: the programme is the one without it,
    same optimum and a relaxation bound at or above it. A programme whose data holds a NaN is
    refused by the relaxation as ``failed`` (not raised), its ``seconds`` within the wall time."""
    prog = scaled_programme()
    zero = Programme(prog.deviation, prog.limit_hz, np.zeros_like(prog.value), prog.job,
                     prog.smallest, prog.largest)  # fmt: skip
    sol = zero.solve()
    assert sol.status == st.OPTIMAL
    assert sol.objective == 0.0
    padded = Programme(np.vstack([prog.deviation, np.zeros(prog.job.size)]), prog.limit_hz,
                       prog.value, prog.job, prog.smallest, prog.largest)  # fmt: skip
    best = scipy_optimum(prog)
    assert padded.solve().objective == pytest.approx(best, rel=1e-9)
    rel = padded.relax()
    assert rel.status == st.OPTIMAL
    assert rel.bound >= best * (1 - 1e-9)
    bad = Programme(np.array([[np.nan, 1.0]]), 1.0, np.ones(2), np.array([0, 1]), np.zeros(2),
                    np.full(2, 5.0))  # fmt: skip
    start = time.perf_counter()
    rel = bad.relax()
    wall = time.perf_counter() - start
    assert rel.status == st.FAILED
    assert 0.0 <= rel.seconds <= wall


def test_an_infeasible_programme_has_no_bound():
    """Two jobs of at least 2 GPUs at 1 Hz per GPU each, limit 1 Hz: even the smallest plan,
    4 Hz, is over, so no plan exists. The solve says ``infeasible`` and reports no bound (None,
    not the -inf that HiGHS's dual bound of an infeasible minimisation, +inf, would become)."""
    prog = Programme(np.array([[1.0, 1.0]]), 1.0, np.ones(2), np.array([0, 1]), np.full(2, 2.0),
                     np.full(2, 5.0))  # fmt: skip
    sol = prog.solve()
    assert sol.status == st.INFEASIBLE
    assert sol.bound is None


def test_quiet_stdout_silences_descriptor_1_when_stdout_is_no_file(monkeypatch, capfd):
    """HiGHS and IPOPT print from C++ straight to file descriptor 1. When ``sys.stdout`` is not a
    real file (a test runner's or a notebook's buffer: ``fileno()`` raises), quiet_stdout must
    still silence descriptor 1 itself, and restore it afterwards."""
    import io
    import os

    from advisor.optimizer.discrete import quiet_stdout

    monkeypatch.setattr("sys.stdout", io.StringIO())
    with quiet_stdout():
        os.write(1, b"a banner from C++\n")
    os.write(1, b"after\n")
    assert capfd.readouterr().out == "after\n"


def small_objective_programme() -> Programme:
    """Six jobs of three options on four binding rows, whose plan is worth about 0.13 in the
    solver's units: job 0's only option is worth 1 per GPU (so the objective's scale, its largest
    weight, is 1) but takes 2 limits per GPU, so it holds none; the other options are worth
    0.5e-5 to 1.5e-5 per GPU, and the rows hold about half of their largest sizes."""
    rng = np.random.default_rng(3)  # one on which HiGHS stops at its absolute gap
    jobs, per_job, rows = 6, 3, 4
    job = np.repeat(np.arange(jobs), per_job)
    deviation = rng.uniform(0.5, 1.5, (rows, job.size)) * 2 * 0.05 / (3000 * jobs)
    value = rng.uniform(0.5, 1.5, job.size) * 1e-5
    value[0], deviation[:, 0] = 1.0, 0.1
    return Programme(deviation=deviation, limit_hz=0.05, value=value, job=job,
                     smallest=np.zeros(jobs), largest=np.full(jobs, 3000.0))  # fmt: skip


def scipy_optimum(prog: Programme) -> float:
    """The programme's optimum written directly for ``scipy.optimize.milp`` (columns z then m),
    with the objective multiplied by 1e5 so that it is of order 1e4 and no default gap of the
    solver is met before the proof (mip_rel_gap 1e-12), and the rows in units of 1e-4 limits so
    that the solver's absolute feasibility tolerance (1e-6 in HiGHS) is 1e-10 of the limit."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    x, jobs = prog.job.size, prog.n_jobs
    lo, hi = prog.smallest[prog.job], prog.largest[prog.job]
    assign = np.zeros((jobs, 2 * x))
    assign[prog.job, np.arange(x)] = 1.0
    eye, zero = np.eye(x), np.zeros((prog.deviation.shape[0], x))
    constraints = [
        LinearConstraint(assign, 1, 1),  # one option per job
        LinearConstraint(np.hstack([np.diag(lo), -eye]), -np.inf, 0),  # lo z <= m
        LinearConstraint(np.hstack([-np.diag(hi), eye]), -np.inf, 0),  # m <= hi z
        LinearConstraint(np.hstack([zero, prog.deviation / prog.limit_hz * 1e4]), -np.inf, 1e4),
    ]
    res = milp(
        np.concatenate([np.zeros(x), -prog.value * 1e5]),
        constraints=constraints,
        integrality=np.ones(2 * x),
        bounds=Bounds(0, np.concatenate([np.ones(x), hi])),
        options={"mip_rel_gap": 1e-12},
    )
    assert res.status == 0
    return -res.fun / 1e5


def test_a_solve_stopped_with_its_gap_open_is_not_optimal():
    """``optimal`` only with the relative MIP gap proven within MIP_REL_GAP (status.py). HiGHS
    also stops, and calls the solve optimal, at its default absolute gap of 1e-6, which the
    advisor does not set: on a plan worth 0.13 that is a relative gap near 1e-5, a hundred times
    MIP_REL_GAP. The advisor must then report ``feasible``. (A node or time budget needs no such
    care: HiGHS reports a limit, which status.py maps to ``feasible`` whatever the gap.)
    Reference: the optimum of the same programme written for scipy's milp (here the plan returned
    happens to be optimal, yet HiGHS's own bound, 4e-6 above it, does not prove it)."""
    prog = small_objective_programme()
    sol = prog.solve()
    best = scipy_optimum(prog)
    assert sol.detail == "optimal"  # HiGHS stopped at its absolute gap and called it optimal
    assert sol.objective <= best * (1 + 1e-9)  # the plan is one of the programme's
    assert sol.bound >= best * (1 - 1e-9)  # HiGHS's bound is a bound
    assert sol.bound - sol.objective > 10 * st.MIP_REL_GAP * sol.objective  # the gap is open
    assert sol.status == st.FEASIBLE


def test_weights_in_any_units_are_solved_alike():
    """The solvers see the weights divided by the largest (``value_scale``), so a programme's
    units do not matter: the programme above without job 0's option worth 1 has weights of
    0.5e-5 to 1.5e-5 per GPU; scaled to the largest it is solved to a proven optimum, the same
    plan as with the weights multiplied by 1e5, not stopped at HiGHS's absolute gap (1e-6, about
    1e-5 of a plan worth 0.13 in those units, as in the test above)."""
    prog = small_objective_programme()
    prog = Programme(prog.deviation[:, 3:], prog.limit_hz, prog.value[3:], prog.job[3:] - 1,
                     prog.smallest[1:], prog.largest[1:])  # fmt: skip
    assert prog.value.max() < 2e-5
    big = Programme(prog.deviation, prog.limit_hz, prog.value * 1e5, prog.job, prog.smallest,
                    prog.largest)  # fmt: skip
    sol, ref = prog.solve(), big.solve()
    assert ref.status == st.OPTIMAL
    assert sol.status == st.OPTIMAL
    np.testing.assert_array_equal(sol.m, ref.m)
