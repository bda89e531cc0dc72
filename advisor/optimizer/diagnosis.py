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
from .discrete import ROW_MARGIN, ROW_UNITS, Programme, quiet_stdout

if TYPE_CHECKING:
    from .plan import _Problem

__all__ = ["diagnose"]


def _solve_quiet(problem: cp.Problem, time_limit_s: float) -> bool:
    """Solve with HiGHS; True when it returned a feasible point (not merely a time-out)."""
    try:
        with quiet_stdout():
            problem.solve(
                solver=cp.HIGHS,
                time_limit=time_limit_s,
                output_flag=False,
                mip_rel_gap=st.MIP_REL_GAP,
            )
    except (cp.SolverError, ValueError, ArithmeticError):
        return False
    info = problem.solver_stats.extra_stats if problem.solver_stats else None
    point = getattr(info, "primal_solution_status", 2) == 2
    return st.has_solution(st.from_cvxpy(problem.status)) and point


def _base(prog: Programme):
    x = prog.job.size
    z = cp.Variable(x, boolean=True)
    m = cp.Variable(x, integer=True)
    rows = np.flatnonzero(np.any(prog.deviation > 0, axis=1))
    assign = sp.csr_matrix((np.ones(x), (prog.job, np.arange(x))), shape=(prog.n_jobs, x))
    # rows in units of 1/ROW_UNITS limit, as the plan's programme (discrete.ROW_UNITS)
    scaled = prog.deviation[rows] * (ROW_UNITS / prog.limit_hz)
    return z, m, rows, assign, scaled, prog.smallest[prog.job], prog.largest[prog.job]


def _elastic(prog: Programme, time_limit_s: float):
    """Least total excess over the rows (in units of the limit), sizes at least their minimum."""
    z, m, rows, assign, scaled, lo, hi = _base(prog)
    slack = cp.Variable(rows.size, nonneg=True)
    cons = [assign @ z == 1, m >= cp.multiply(lo, z), m <= cp.multiply(hi, z)]
    cons.append(scaled @ m <= ROW_UNITS * (1.0 + slack))
    small = 1e-9 / max(1.0, float(hi.max()))
    problem = cp.Problem(cp.Minimize(cp.sum(slack) + small * cp.sum(m)), cons)
    if not _solve_quiet(problem, time_limit_s) or slack.value is None:
        return None
    full = np.zeros(prog.deviation.shape[0])
    full[rows] = slack.value
    return full, np.round(m.value)


def _fewest_gpus_removed(prog: Programme, time_limit_s: float):
    """Lower several jobs' minimum sizes at once: the fewest GPUs below the minima that fit."""
    z, m, rows, assign, scaled, lo, hi = _base(prog)
    cut = cp.Variable(prog.job.size, nonneg=True)  # GPUs below the minimum, per option
    cons = [assign @ z == 1, m >= cp.multiply(lo, z) - cut, m <= cp.multiply(hi, z), cut <= lo]
    if rows.size:
        # as the plan's rows: ROW_MARGIN inside the limit, so that the minima it proposes fit
        cons.append(scaled @ m <= ROW_UNITS * (1.0 - ROW_MARGIN))
    problem = cp.Problem(cp.Minimize(cp.sum(cut)), cons)
    if not _solve_quiet(problem, time_limit_s) or cut.value is None:
        return None
    return np.bincount(prog.job, weights=np.ceil(cut.value - 1e-6), minlength=prog.n_jobs)


def _largest_alone(prog: Programme, j: int, time_limit_s: float) -> int | None:
    """Largest size of job j with every other job at its smallest size and best schedule."""
    smallest = prog.smallest.copy()
    smallest[j] = 0
    value = np.where(prog.job == j, 1.0, 0.0)
    sol = Programme(prog.deviation, prog.limit_hz, value, prog.job, smallest, prog.largest).solve(
        time_limit_s=time_limit_s
    )
    if sol.status != st.OPTIMAL:
        return None
    return round(sol.objective)


def _capacity_binding(p: _Problem, c: int, per_job, order, slack: float) -> dict[str, Any]:
    """A binding capacity row as the diagnosis names it: the site, what it holds, the jobs."""
    kind, site = p.capacity_names[c]
    spec = p.case.sites[site]
    names = [j.name for j in p.case.jobs]
    if kind == "capacity_gpus":
        limit, unit, scale = float(spec.capacity_gpus), "GPUs", spec.capacity_gpus + 0.5
    else:
        room = spec.capacity_mw - (spec.base_load_mw or 0.0)
        limit, unit, scale = float(spec.capacity_mw), "MW", room
    # rows are in units where the limit stands for the capacity (placement.capacity_rows)
    to_unit = scale / p.programme.limit_hz
    need = float(sum(per_job[j] for j in order)) * to_unit
    base = 0.0 if kind == "capacity_gpus" else float(spec.base_load_mw or 0.0)
    return {
        "capacity": kind,
        "site": site,
        "limit": limit,
        "unit": unit,
        "needed": need + base,
        "excess": float(slack) * scale,
        "jobs": [
            {
                "job": names[j],
                "needs": float(per_job[j]) * to_unit,
                "min_gpus": int(p.programme.smallest[j]),
            }
            for j in order
        ],
        "detail": f"site {site} needs {need + base:,.1f} {unit} of its {limit:,.0f} {unit} "
        f"({kind}) at the jobs' min_gpus",
    }


def _change(name: str, was: int, fits: int, detail: str) -> dict[str, Any]:
    return {
        "job": name,
        "min_gpus": was,
        "min_gpus_that_fits": fits,
        "gpus_removed": was - fits,
        "detail": detail,
    }


def diagnose(p: _Problem, time_limit_s: float | None = None) -> dict[str, Any]:
    """The diagnosis of an infeasible fleet (see the module docstring).

    Each of its solves is limited to ``time_limit_s`` (default 30 s).
    """
    limit_s = 30.0 if time_limit_s is None else max(1.0, float(time_limit_s))
    prog = p.programme
    names = [j.name for j in p.case.jobs]
    elastic = _elastic(prog, limit_s)
    if elastic is None:
        return {"message": "no diagnosis: the elastic programme did not solve", "binding": []}
    slack, m = elastic
    binding = []
    causes: dict[int, float] = {}
    n_dev = len(p.row_names)
    for r in np.flatnonzero(slack > 1e-9):
        per_job = np.bincount(prog.job, weights=prog.deviation[r] * m, minlength=prog.n_jobs)
        order = [int(j) for j in np.argsort(-per_job) if per_job[j] > 0]
        for j in order:
            causes[j] = causes.get(j, 0.0) + float(per_job[j])
        if r >= n_dev:  # a site's capacity (rows in units where the limit is the capacity)
            binding.append(_capacity_binding(p, r - n_dev, per_job, order, slack[r]))
            continue
        mode, area = p.row_names[r]
        binding.append(
            {
                "mode": mode,
                "area": area,
                "deviation_mhz": float((1 + slack[r]) * prog.limit_hz) * 1e3,
                "limit_mhz": prog.limit_hz * 1e3,
                "excess_mhz": float(slack[r] * prog.limit_hz) * 1e3,
                "jobs": [
                    {
                        "job": names[j],
                        "deviation_mhz": float(per_job[j]) * 1e3,
                        "min_gpus": int(prog.smallest[j]),
                    }
                    for j in order
                ],
            }
        )
    changes = []
    for j in sorted(causes, key=lambda j: -causes[j])[:5]:
        fits = _largest_alone(prog, j, limit_s)
        if fits is None:
            continue
        was = int(prog.smallest[j])
        action = "defer it" if fits == 0 else f"lower its min_gpus to {fits:,}"
        changes.append(_change(names[j], was, fits, f"{names[j]}: {action} (from {was:,})"))
    changes.sort(key=lambda c: c["gpus_removed"])
    smallest = changes[0]["detail"] if changes else None
    if not changes:
        # no single job can restore feasibility: lower several minima together
        cuts = _fewest_gpus_removed(prog, limit_s)
        if cuts is not None and cuts.sum() > 0:
            parts = []
            for j in np.flatnonzero(cuts > 0):
                was = int(prog.smallest[j])
                fits = int(was - cuts[j])
                parts.append(f"{names[j]} to {fits:,}")
                detail = (
                    f"{names[j]}: lower its min_gpus to {fits:,} (from {was:,}), with the others"
                )
                changes.append(_change(names[j], was, fits, detail))
            smallest = "lower the min_gpus of " + ", ".join(parts) + " together"
    modes = [b for b in binding if "mode" in b]
    caps = [b for b in binding if "capacity" in b]
    worst = max(modes, key=lambda b: b["excess_mhz"]) if modes else None
    message = "no plan keeps every mode within the limit at the jobs' min_gpus"
    if caps and not modes:
        message = "no plan keeps every site within its capacity at the jobs' min_gpus"
    if worst:
        message += (
            f": {worst['mode']} at {worst['area']} exceeds it by {worst['excess_mhz']:.2f} mHz"
        )
    for cap in caps:
        message += f"; {cap['detail']}"
    return {"message": message, "binding": binding, "changes": changes, "smallest_change": smallest}
