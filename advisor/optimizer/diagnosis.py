"""Why no plan fits: the binding modes and areas, the jobs whose minimum sizes cause it, and the
smallest change that restores feasibility.

An elastic version of the programme lets each (mode, area) row exceed the limit by a slack and
minimises the total slack (in units of the limit): the rows left with slack are the binding ones,
and the jobs that load them at their smallest admissible sizes are the cause. For each such job
a second programme asks how large that job may be with every other job kept at its smallest
admissible size and best schedule: that is the ``min_gpus`` it would need (0 means defer it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from . import status as st
from .discrete import Programme, quiet_stdout

if TYPE_CHECKING:
    from .plan import _Problem

__all__ = ["diagnose"]


def _elastic(prog: Programme, time_limit_s: float = 30.0):
    x = prog.job.size
    z = cp.Variable(x, boolean=True)
    m = cp.Variable(x, integer=True)
    rows = np.flatnonzero(np.any(prog.deviation > 0, axis=1))
    slack = cp.Variable(rows.size, nonneg=True)
    assign = sp.csr_matrix((np.ones(x), (prog.job, np.arange(x))), shape=(prog.n_jobs, x))
    lo, hi = prog.smallest[prog.job], prog.largest[prog.job]
    scaled = prog.deviation[rows] / prog.limit_hz
    cons = [assign @ z == 1, m >= cp.multiply(lo, z), m <= cp.multiply(hi, z)]
    cons.append(scaled @ m <= 1.0 + slack)
    problem = cp.Problem(cp.Minimize(cp.sum(slack) + 1e-9 * cp.sum(m)), cons)
    with quiet_stdout():
        problem.solve(solver=cp.HIGHS, time_limit=time_limit_s, output_flag=False)
    if not st.has_solution(st.from_cvxpy(problem.status)) or slack.value is None:
        return None
    full = np.zeros(prog.deviation.shape[0])
    full[rows] = slack.value
    return full, np.round(z.value), np.round(m.value)


def _largest_alone(prog: Programme, j: int) -> int | None:
    """Largest size of job j with every other job at its smallest size and best schedule."""
    smallest = prog.smallest.copy()
    smallest[j] = 0
    value = np.where(prog.job == j, 1.0, 0.0)
    sol = Programme(prog.deviation, prog.limit_hz, value, prog.job, smallest, prog.largest).solve(
        time_limit_s=30.0
    )
    if not st.has_solution(sol.status):
        return None
    return round(sol.objective)


def diagnose(p: _Problem) -> dict[str, Any]:
    """The diagnosis of an infeasible fleet (see the module docstring)."""
    prog = p.programme
    names = [j.name for j in p.case.jobs]
    elastic = _elastic(prog)
    if elastic is None:
        return {"message": "no diagnosis: the elastic programme did not solve", "binding": []}
    slack, _, m = elastic
    binding = []
    causes: dict[int, float] = {}
    for r in np.flatnonzero(slack > 1e-9):
        mode, area = p.row_names[r]
        load = prog.deviation[r] * m  # per option
        per_job = np.bincount(prog.job, weights=load, minlength=prog.n_jobs)
        order = np.argsort(-per_job)
        jobs = [
            {
                "job": names[j],
                "deviation_mhz": float(per_job[j]) * 1e3,
                "min_gpus": int(prog.smallest[j]),
            }
            for j in order
            if per_job[j] > 0
        ]
        for j in order:
            if per_job[j] > 0:
                causes[int(j)] = causes.get(int(j), 0.0) + float(per_job[j])
        binding.append(
            {
                "mode": mode,
                "area": area,
                "deviation_mhz": float((1 + slack[r]) * prog.limit_hz) * 1e3,
                "limit_mhz": prog.limit_hz * 1e3,
                "excess_mhz": float(slack[r] * prog.limit_hz) * 1e3,
                "jobs": jobs,
            }
        )
    changes = []
    for j in sorted(causes, key=lambda j: -causes[j])[:5]:
        fits = _largest_alone(prog, j)
        if fits is None:
            continue
        action = "defer it" if fits == 0 else f"lower its min_gpus to {fits:,}"
        changes.append(
            {
                "job": names[j],
                "min_gpus": int(prog.smallest[j]),
                "min_gpus_that_fits": fits,
                "gpus_removed": int(prog.smallest[j]) - fits,
                "detail": f"{names[j]}: {action} (from {int(prog.smallest[j]):,})",
            }
        )
    changes.sort(key=lambda c: c["gpus_removed"])
    worst = max(binding, key=lambda b: b["excess_mhz"]) if binding else None
    message = "no plan keeps every mode within the limit at the jobs' min_gpus" + (
        f": {worst['mode']} at {worst['area']} exceeds it by {worst['excess_mhz']:.2f} mHz"
        if worst
        else ""
    )
    return {
        "message": message,
        "binding": binding,
        "changes": changes,
        "smallest_change": changes[0]["detail"] if changes else None,
    }
