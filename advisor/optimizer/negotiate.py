"""What to negotiate: the value of each job's flexibility, and the cost of forcing each choice.

Operators negotiate with job owners (a schedule, a site) and with the grid. For a plan of value
:math:`V` (the optimiser's, :func:`advisor.optimizer.optimize`), each row here is the same
programme with one job's choice *forced*, solved again:

``request``
    the job pinned to its request (its requested site and schedule; its size still free
    within ``[min_gpus, gpus]``): :math:`V - V_\\mathrm{pinned}` is what the fleet gains from
    that job's flexibility;
``site``
    the job forced to a candidate site the plan does not use (its schedule and size free);
``schedule``
    the job forced to a schedule option the plan does not use (at any of its sites). A padding
    job's period is a continuum: its grid points are not listed.

Each forced programme is a restriction of the plan's, so its optimum is at most :math:`V` (to
the plan's own gap); its solve is warm-started from the plan with the job moved to the best
allowed option at the largest size that fits (when one fits) and stopped after a budget of
branch-and-bound nodes (the same on every machine). So each row gives the best forced plan found
(``value``) and a proven upper bound of the forced optimum (``bound``): the cost of forcing lies
in ``[V - bound, V - value]``, both reported, ``cost_low`` never more than the truth (the
figure to quote to a job owner as "at least"). A forced programme with no plan is
``infeasible`` (the choice cannot be forced at the jobs' ``min_gpus``).

Costs are in the objective's units (priority-weighted GPUs at full throughput) and as a share
of :math:`V`; with ``costs.lost_throughput_per_gpu_hour`` also per day (a priority-weighted GPU
priced as one GPU).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..case import PaddingSchedule
from ..remedies import HOURS_PER_DAY
from . import status as st
from .discrete import FIT_RTOL, Programme, Solution

__all__ = ["NEGOTIATE_NODES", "Negotiation", "negotiate"]

#: Branch-and-bound nodes of each forced solve: a budget of work, not of wall time.
NEGOTIATE_NODES = 200


@dataclass
class Negotiation:
    """The negotiation table of a plan (module doc).

    Attributes
    ----------
    plan_value : float
        :math:`V`, the plan's objective [priority-weighted GPUs].
    rows : list of dict
        Per job and forced choice: ``job``, ``kind`` (``request``, ``site``, ``schedule``),
        ``choice`` (in words), ``site`` and ``option`` (the forced site, None if free; the
        forced schedule, its place in the job's options with the request 0, None if free),
        ``status``, ``value``, ``bound``, ``cost_low``, ``cost_high``,
        ``cost_share_low``, ``cost_per_day_low`` (None without the price), ``nodes``.
    node_limit : int
        Nodes each forced solve may explore.
    solves : int
        Forced programmes solved (rows whose answer needs no solve are not counted).
    proven : int
        Of those, the ones proven: optimal within the plan's gap, or infeasible.
    """

    plan_value: float
    rows: list[dict[str, Any]]
    node_limit: int
    solves: int
    proven: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "plan_value": self.plan_value,
            "node_limit": self.node_limit,
            "solves": self.solves,
            "proven": self.proven,
            "rows": self.rows,
        }


def _forced(prog: Programme, j: int, allowed: NDArray) -> Programme:
    """The programme with job j's options outside ``allowed`` closed (a size bound below its
    lower bound: ``lo z <= m <= hi z`` with lo > hi leaves z = 0)."""
    lo, hi = (a.copy() for a in prog.sizes())
    out = (prog.job == j) & ~allowed
    lo[out], hi[out] = 1.0, 0.0
    return replace(prog, lowest=lo, highest=hi)


def _start(prog: Programme, choice: NDArray, gpus: NDArray, j: int, allowed: NDArray):
    """The plan with job j at its best allowed option at the largest size that fits, or None."""
    lo, hi = prog.sizes()
    others = prog.deviation[:, choice] @ gpus - prog.deviation[:, choice[j]] * gpus[j]
    room = prog.limit_hz * (1.0 - FIT_RTOL) - others
    best = None
    for y in np.flatnonzero(allowed & (prog.job == j)):
        load = prog.deviation[:, y]
        with np.errstate(divide="ignore", invalid="ignore"):
            fits = np.where(load > 0, room / load, np.inf).min()
        n = math.floor(min(hi[y], fits)) if np.isfinite(fits) else hi[y]
        while n >= lo[y] and np.any(load * n > room):
            n -= 1
        if n < lo[y] or n < 0:
            continue
        if best is None or prog.value[y] * n > prog.value[best[0]] * best[1]:
            best = (int(y), float(n))
    if best is None:
        return None
    z, m = np.zeros(prog.job.size), np.zeros(prog.job.size)
    z[choice], m[choice] = 1.0, gpus
    z[choice[j]], m[choice[j]] = 0.0, 0.0
    z[best[0]], m[best[0]] = 1.0, best[1]
    return Solution(st.FEASIBLE, float(prog.value @ m), None, z, m, 0.0, "plan, job moved")


def negotiate(p, choice: NDArray, gpus: NDArray, plan_value: float,
              node_limit: int = NEGOTIATE_NODES) -> Negotiation:  # fmt: skip
    """The negotiation table (module doc) of a plan of the programme ``p``.

    Parameters
    ----------
    p : advisor.optimizer.plan._Problem
        The plan's programme (with its placement's columns, if any).
    choice, gpus : numpy.ndarray
        The plan in it: each job's option and size.
    plan_value : float
        :math:`V` [priority-weighted GPUs].
    node_limit : int
        Nodes each forced solve may explore.
    """
    prog, opts, case = p.programme, p.opts, p.case
    columns = opts.columns
    offset = opts.place
    site_of = (
        np.array([p.placement.site[v] for v in columns], dtype=object)
        if p.placement is not None
        else np.array([case.jobs[j].site for j in opts.job], dtype=object)
    )
    price = None if case.costs is None else case.costs.lost_throughput_per_gpu_hour
    rows: list[dict[str, Any]] = []
    solves = proven = 0
    for j, job in enumerate(case.jobs):
        mine = opts.job == j
        x_plan = int(choice[j])
        asks: list[tuple[str, str, str | None, int | None, NDArray]] = []
        at_request = bool(opts.is_request[x_plan])
        asks.append(("request", f"pinned to its request at {job.site}", job.site, 0,
                     mine & opts.is_request))  # fmt: skip
        for s in job.candidate_sites:
            if s != site_of[x_plan]:
                asks.append(("site", f"forced to site {s}", s, None, mine & (site_of == s)))
        if not isinstance(job.schedule, PaddingSchedule):
            for k in np.unique(offset[mine]):
                if k != offset[x_plan]:
                    x = int(np.flatnonzero(mine & (offset == k))[0])
                    words = f"forced to T_iter {opts.period_s[x]:.3f} s, duty {opts.duty[x]:.2f}"
                    asks.append(("schedule", words, None, int(k), mine & (offset == k)))
        for kind, words, site, option, allowed in asks:
            if kind == "request" and at_request:
                sol = Solution(st.OPTIMAL, plan_value, plan_value, None, None, 0.0, "the plan")
            else:
                forced = _forced(prog, j, allowed)
                sol = forced.solve(
                    node_limit=node_limit, start=_start(forced, choice, gpus, j, allowed)
                )
                solves += 1
                proven += sol.status in (st.OPTIMAL, st.INFEASIBLE)
            value = sol.objective if st.has_solution(sol.status) else None
            bound = (
                sol.bound
                if sol.bound is not None
                else (value if sol.status == st.OPTIMAL else None)
            )
            if bound is not None:
                bound = min(bound, plan_value)  # a restriction of the plan's programme
            low = None if bound is None else max(0.0, plan_value - bound)
            high = None if value is None else max(0.0, plan_value - value)
            rows.append(
                {
                    "job": job.name,
                    "kind": kind,
                    "choice": words,
                    "site": site,
                    "option": option,
                    "status": sol.status,
                    "value": value,
                    "bound": bound,
                    "cost_low": low,
                    "cost_high": high,
                    "cost_share_low": None if low is None or plan_value <= 0 else low / plan_value,
                    "cost_per_day_low": None
                    if low is None or price is None
                    else low * HOURS_PER_DAY * price,
                    "nodes": sol.nodes,
                }
            )
    return Negotiation(plan_value, rows, node_limit, solves, proven)
