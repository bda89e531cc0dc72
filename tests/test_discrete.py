"""The restricted programme and the vertex of the relaxation (advisor.optimizer.discrete).

References: every integer plan of small programmes enumerated by brute force (itertools over
each job's option and size), and scipy's ``linprog`` for the relaxation's optimum.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from advisor.optimizer import status as st
from advisor.optimizer.discrete import Programme


def small_programme(seed: int) -> Programme:
    """Four jobs of three options, sizes 0-6 GPUs (job 0 at least 2), two rows that bind."""
    rng = np.random.default_rng(seed)
    jobs, per_job = 4, 3
    job = np.repeat(np.arange(jobs), per_job)
    deviation = rng.uniform(0.0, 1.0, (2, job.size)) * 0.05 / 10.0  # ~ a tenth of a limit/GPU
    value = rng.uniform(0.5, 1.5, job.size)
    smallest = np.array([2.0, 0.0, 0.0, 0.0])
    return Programme(deviation=deviation, limit_hz=0.05, value=value, job=job,
                     smallest=smallest, largest=np.full(jobs, 6.0))  # fmt: skip


def every_plan(prog: Programme) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every integer plan meeting the rows, by brute force (each combination of options, then
    every whole size of every job within its bounds at once): options (P, J), sizes (P, J),
    values (P,)."""
    lo, hi = prog.sizes()
    per_job = [np.flatnonzero(prog.job == j) for j in range(prog.n_jobs)]
    options, sizes = [], []
    for combo in itertools.product(*per_job):
        xs = list(combo)
        grids = np.meshgrid(*[np.arange(lo[x], hi[x] + 1) for x in xs], indexing="ij")
        m = np.stack([g.ravel() for g in grids], axis=1)  # (plans, jobs)
        ok = np.all(m @ prog.deviation[:, xs].T <= prog.limit_hz * (1 + 1e-12), axis=1)
        sizes.append(m[ok])
        options.append(np.tile(xs, (int(ok.sum()), 1)))
    options, sizes = np.concatenate(options), np.concatenate(sizes).astype(float)
    return options, sizes, np.sum(prog.value[options] * sizes, axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_restrict_keeps_every_plan_worth_the_floor_and_drops_something(seed):
    """Weak duality (Programme.restrict's docstring): every plan worth at least the floor uses
    only options kept, at sizes within their tightened bounds; at a floor near the optimum the
    restriction removes options or narrows sizes (else the test would prove nothing)."""
    prog = small_programme(seed)
    options, sizes, values = every_plan(prog)
    best = values.max()
    y = prog.vertex().duals
    assert y is not None
    for floor in (0.0, 0.9 * best, 0.99 * best, best):
        sub, cols = prog.restrict(y, floor)
        lo, hi = sub.sizes()
        where = np.full(prog.job.size, -1)
        where[cols] = np.arange(cols.size)
        worth = values >= floor
        at = where[options[worth]]
        assert np.all(at >= 0)  # every option of every such plan is kept
        assert np.all(lo[at] <= sizes[worth])
        assert np.all(sizes[worth] <= hi[at])
    sub, cols = prog.restrict(y, best)
    lo, hi = sub.sizes()
    full_lo, full_hi = prog.sizes()
    narrowed = cols.size < prog.job.size or np.any(lo > full_lo[cols]) or np.any(hi < full_hi[cols])
    assert narrowed


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_restricted_solve_finds_the_brute_force_optimum(seed):
    """Solving the programme restricted at a plan's value finds the best plan (brute force)."""
    prog = small_programme(seed)
    values = every_plan(prog)[2]
    best = values.max()
    worst_kept = float(np.median(values))  # a middling plan as floor
    sub, cols = prog.restrict(prog.vertex().duals, worst_kept)
    sol = sub.solve()
    assert sol.status == st.OPTIMAL
    assert sol.objective == pytest.approx(best, rel=1e-9)
    full = prog.expand(sol, cols, prog.job.size)
    assert float(prog.value @ full.m) == pytest.approx(best, rel=1e-9)
    assert np.all(prog.deviation @ full.m <= prog.limit_hz * (1 + 1e-9))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_vertex_is_the_relaxation_optimum_and_its_duals_bound_every_plan(seed):
    """The relaxation at a vertex (HiGHS's simplex) has linprog's optimum, and the Lagrangian
    bound of its multipliers is above every integer plan and within round-off of that optimum
    (LP duality: the bound of the optimal multipliers is the LP optimum)."""
    prog = small_programme(seed)
    x = prog.job.size
    lo, hi = prog.sizes()
    assign = np.zeros((prog.n_jobs, 2 * x))
    assign[prog.job, np.arange(x)] = 1.0
    a_ub = np.vstack([
        np.hstack([np.diag(lo), -np.eye(x)]),  # lo z - m <= 0
        np.hstack([-np.diag(hi), np.eye(x)]),  # m - hi z <= 0
        np.hstack([np.zeros((2, x)), prog.deviation / prog.limit_hz]),
    ])  # fmt: skip
    b_ub = np.concatenate([np.zeros(2 * x), np.ones(2)])
    ref = linprog(np.concatenate([np.zeros(x), -prog.value]), A_ub=a_ub, b_ub=b_ub,
                  A_eq=assign, b_eq=np.ones(prog.n_jobs), bounds=(0, None))  # fmt: skip
    assert ref.status == 0
    vertex = prog.vertex()
    assert vertex.objective == pytest.approx(-ref.fun, rel=1e-9)
    best = every_plan(prog)[2].max()
    assert vertex.bound >= best
    assert vertex.bound == pytest.approx(-ref.fun, rel=1e-7)
    # at a vertex at most as many jobs as rows split their choice
    split = [j for j in range(prog.n_jobs) if np.max(vertex.z[prog.job == j]) < 1 - 1e-9]
    assert len(split) <= 2


def linked_relaxation_optimum(prog: Programme) -> float:
    """The one-hot model's LP relaxation (z, m; lo z <= m <= hi z) by scipy's linprog."""
    x = prog.job.size
    lo, hi = prog.sizes()
    assign = np.zeros((prog.n_jobs, 2 * x))
    assign[prog.job, np.arange(x)] = 1.0
    a_ub = np.vstack([
        np.hstack([np.diag(lo), -np.eye(x)]),
        np.hstack([-np.diag(hi), np.eye(x)]),
        np.hstack([np.zeros((prog.deviation.shape[0], x)), prog.deviation / prog.limit_hz]),
    ])  # fmt: skip
    b_ub = np.concatenate([np.zeros(2 * x), np.ones(prog.deviation.shape[0])])
    ref = linprog(np.concatenate([np.zeros(x), -prog.value]), A_ub=a_ub, b_ub=b_ub,
                  A_eq=assign, b_eq=np.ones(prog.n_jobs), bounds=(0, None))  # fmt: skip
    assert ref.status == 0
    return -float(ref.fun)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_the_hull_relaxation_has_the_one_hot_relaxations_optimum(seed):
    """Clarabel on the hull form (each option's weight at its smallest and largest size,
    ``Programme._hull``) has linprog's optimum of the one-hot model's relaxation: the
    perspective relaxation of a union of segments is their convex hull. Its point is a point of
    the one-hot relaxation, and its Lagrangian bound holds above every integer plan."""
    prog = small_programme(seed)
    if seed >= 4:  # jobs with a minimum above zero everywhere, and options of one size
        prog = Programme(prog.deviation, prog.limit_hz, prog.value, prog.job,
                         np.array([2.0, 1.0, 3.0, 6.0]), prog.largest)  # fmt: skip
    want = linked_relaxation_optimum(prog)
    relax = prog.relax()
    assert relax.status == st.OPTIMAL
    assert relax.objective == pytest.approx(want, rel=1e-6)  # Clarabel's tolerances
    assert relax.bound >= every_plan(prog)[2].max()
    assert relax.bound == pytest.approx(want, rel=1e-6)
    lo, hi = prog.sizes()
    z, m = relax.z, relax.m
    assert np.allclose(np.bincount(prog.job, weights=z, minlength=prog.n_jobs), 1.0, atol=1e-6)
    assert np.all(m >= lo * z - 1e-6)
    assert np.all(m <= hi * z + 1e-6)
    assert np.all(prog.deviation @ m <= prog.limit_hz * (1 + 1e-6))
    vertex = prog.vertex()  # the same hull as HiGHS's LP: its point reads back the same way
    assert vertex.objective == pytest.approx(want, rel=1e-9)
    assert np.all(vertex.m >= lo * vertex.z - 1e-9)
    assert np.all(vertex.m <= hi * vertex.z + 1e-9)


@pytest.mark.parametrize(
    ("model", "has_point", "proven", "expected"),
    [
        ("kOptimal", True, True, st.OPTIMAL),
        ("kOptimal", True, False, st.FEASIBLE),  # stopped at HiGHS's absolute gap
        ("kTimeLimit", True, True, st.FEASIBLE),
        ("kSolutionLimit", True, False, st.FEASIBLE),  # the node budget
        ("kTimeLimit", False, False, st.FAILED),  # a limit before any incumbent
        ("kInfeasible", False, False, st.INFEASIBLE),
        ("kUnboundedOrInfeasible", False, False, st.FAILED),  # not proven infeasible
        ("kUnbounded", True, True, st.FAILED),
        ("kSolveError", True, True, st.FAILED),
        ("kSomethingNew", True, True, st.FAILED),
    ],
)
def test_highs_statuses_map_in_one_place(model, has_point, proven, expected):
    """status.from_highs: optimal only when HiGHS says so *and* the gap is proven; a point
    without a proof is feasible; infeasible only when proven; anything else failed."""
    assert st.from_highs(model, has_point=has_point, proven=proven) == expected


def test_restrict_keeps_the_options_it_is_told_to_at_their_full_sizes():
    """``keep``: with a floor above every plan (1.1 x the brute-force optimum) nothing would be
    left; the options kept are there, at their full size bounds, so the incumbent they hold is
    still a point of the restricted programme (the heuristic step of plan._solve_restricted)."""
    prog = small_programme(0)
    options, _, values = every_plan(prog)
    best = values.max()
    y = prog.vertex().duals
    sub, cols = prog.restrict(y, 1.1 * best)
    assert cols.size == 0
    plan = options[np.argmax(values)]
    sub, cols = prog.restrict(y, 1.1 * best, keep=plan)
    np.testing.assert_array_equal(cols, np.sort(plan))
    lo, hi = sub.sizes()
    full_lo, full_hi = prog.sizes()
    np.testing.assert_array_equal(lo, full_lo[cols])
    np.testing.assert_array_equal(hi, full_hi[cols])


def test_a_hull_relaxation_clarabel_fails_falls_back_to_the_one_hot_form(monkeypatch):
    """Where Clarabel does not solve the hull form (seen on a network case's padding cells),
    the one-hot form gives the same optimum and a valid bound; a failure is never a bound."""
    import cvxpy as cp

    prog = small_programme(1)
    want = linked_relaxation_optimum(prog)

    def failing(self):
        raise cp.SolverError("Solver 'CLARABEL' failed.")

    monkeypatch.setattr(Programme, "_hull", failing)
    relax = prog.relax()
    assert relax.status == st.OPTIMAL
    assert relax.objective == pytest.approx(want, rel=1e-6)
    assert relax.bound >= every_plan(prog)[2].max()
    monkeypatch.setattr(Programme, "_linked", failing)
    assert prog.relax().status == st.FAILED
    assert prog.relax().bound is None
