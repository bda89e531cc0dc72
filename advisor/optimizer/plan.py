"""The fleet optimiser: the plan with the most throughput that keeps every mode within the limit.

.. math::

    \\max \\sum_j p_j N_j \\min(1, \\theta_j(x_j)) \\quad\\text{s.t.}\\quad
    \\sum_j N_j c_{kjo}(x_j) \\le \\Delta f_\\max \\;\\forall k, o, \\qquad
    \\underline N_j \\le N_j \\le \\overline N_j,\\ N_j \\in \\mathbb Z,

with :math:`c_{kjo}(x)` the per-GPU deviation of job j's lines at schedule x under the case's
rule (``envelope``: the sum over its harmonics; ``line``: its largest line, so the fleet's lines
are summed across jobs whatever their frequencies, which is conservative against the screen's
fleet check). Steps:

1. schedule options from each job's knob (:mod:`advisor.optimizer.options`);
2. an upper bound: the LP relaxation with Clarabel, over padding *cells* (rigorous bounds);
3. the exact discrete optimum with HiGHS, and a tie-break among plans of equal value that keeps
   requested schedules and moves jobs least; a rounding of the relaxation if the time runs out;
4. for padding jobs, continuous refinement with casadi and IPOPT (:mod:`advisor.optimizer.refine`);
5. a re-check of the plan by the screening core; instructions, safe windows, or a diagnosis.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import linprog

from ..case import Case, PaddingSchedule, load_case
from ..coefficients import Study, line_coefficients_hz
from ..criterion import fleet_deviation_hz
from ..errors import CaseError
from ..jsonable import jsonable
from ..margin import study_margins
from ..remedies import request_remedies
from ..smoothing import fleet_amplitudes_w
from . import status as st
from .discrete import FIT_RTOL, Programme, Solution, fit_sizes
from .instructions import instructions, safe_windows, time_domain_rows
from .options import (
    PADDING_GRID_POINTS,
    Options,
    fleet_options,
    option_coefficients_hz,
    padding_cell_bounds,
    padding_grid_s,
)
from .placement import Placement, capacity_rows, capacity_use, placed_case, placement
from .startup import constraining, mean_step_hz, startup_rows
from .tighten import rounding_start

__all__ = ["PADDING_COLUMNS", "OptimizeResult", "optimize"]

#: Columns the padding grids of all padding jobs may take together in the mixed-integer
#: programme (each padding job gets between 25 and 400 periods).
PADDING_COLUMNS = 4000

#: The note of a plan that is the request, which fits: no solver ran.
REQUEST_FITS_NOTE = "the request fits every mode: it is the plan"

#: Branch-and-bound nodes of the tie-break solve (among plans of the optimum's value, the one
#: that moves jobs least): a budget independent of the machine, so plans are reproducible.
TIE_BREAK_NODES = 100

PLAN_COLUMNS = [
    "job",
    "site",
    "n_gpu",
    "iteration_period_s",
    "duty",
    "throughput",
    "changed",
    "steps",
    "requested_gpus",
    "requested_period_s",
    "requested_site",
]
INSTRUCTION_COLUMNS = [
    "rank",
    "job",
    "action",
    "detail",
    "throughput_change",
    "margin_mhz",
    "binding",
    "recommended",
    "cost_per_day",
    "energy_mwh_per_day",
    "power_floor_w",
    "storage_mw",
    "storage_kwh",
]


@dataclass
class OptimizeResult:
    """What the optimiser found.

    Attributes
    ----------
    status : str
        ``optimal`` (proven), ``feasible`` (a checked plan, no proof), ``infeasible`` or
        ``failed``.
    objective : float or None
        :math:`\\sum_j p_j N_j \\min(1, \\theta_j)` of the plan [priority-weighted GPUs].
    upper_bound : float or None
        A proven upper bound of the objective over every admissible plan.
    gap : float or None
        ``(upper_bound - objective) / upper_bound``.
    plan, instructions : pandas.DataFrame
        The plan (one row per job) and the ranked instructions.
    windows : dict
        Per job, the safe intervals of T_iter given the rest of the plan [s].
    diagnosis : dict or None
        Why no plan fits, when infeasible.
    remedies : dict or None
        The hardware alternatives for the whole request, no schedule changed
        (:func:`advisor.remedies.request_remedies`); None when not asked for.
    time_domain : dict or None
        The plan simulated from rest (:func:`advisor.simulate.time_domain_check`, its JSON
        form: does the start-up exceed the limit, and what fixes it), with ``startup``
        (:func:`advisor.simulate.startup_runs`: the case's stagger beside every job starting
        together) and ``stops`` (:func:`advisor.simulate.stops_summary`: per job, the peak
        after it stops at once in steady state); None when not checked
        (no plan, ``remedies=False``, or a plan on a network response).
    network : dict or None
        Planned on a network grid: the model, the operating point it was linearised about and
        the outputs' machines (:func:`advisor.network.lines.network_provenance`).
    least_margin_mhz : float or None
        The plan's least margin left over the optimiser's own rows (every mode and observed
        area, under the case's rule), on the model it was planned on: each row's planning limit
        (the limit less its planning margin, :mod:`advisor.margin`) less its deviation [mHz].
    margins : list of dict
        Per optimiser row (mode, area): ``limit_mhz``, ``margin_kept_mhz`` (the planning
        margin), ``deviation_mhz`` of the plan, ``margin_mhz`` (what is left) [mHz].
    site_windows : dict
        Per job with candidate sites: per site (the planned one and every other candidate),
        the safe intervals of T_iter there beside the rest of the plan [s].
    negotiation : dict or None
        With ``negotiate``: the value of each job's flexibility and the cost of forcing each
        site and schedule it does not use (:func:`advisor.optimizer.negotiate.negotiate`).
    hours : pandas.DataFrame or None
        A plan robust over scenarios (:func:`advisor.optimizer.robust.optimize_robust`): per
        listed hour ``hour, deviation_mhz, margin_mhz, mode, area``, its least margin.
    robust : dict or None
        That plan's summary: hours listed, distinct, entered the programme, rounds, the least
        margin and its quantiles over the hours.
    """

    case: Case
    status: str
    objective: float | None
    upper_bound: float | None
    gap: float | None
    solve_seconds: float
    plan: pd.DataFrame
    instructions: pd.DataFrame
    windows: dict[str, list[list[float]]]
    diagnosis: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)
    requested_objective: float = 0.0
    least_margin_mhz: float | None = None
    site_windows: dict[str, dict[str, list[list[float]]]] = field(default_factory=dict)
    negotiation: dict[str, Any] | None = None
    remedies: dict[str, Any] | None = None
    time_domain: dict[str, Any] | None = None
    network: dict[str, Any] | None = None
    hours: pd.DataFrame | None = None
    robust: dict[str, Any] | None = None
    margins: list[dict[str, Any]] = field(default_factory=list)

    def status_reason(self) -> str | None:
        """Why a plan is ``feasible`` and not ``optimal``, in one line (None otherwise).

        A time limit stops the proof; a padding job's period is a continuum, of which the
        mixed-integer solve proves the optimum only on a grid (the refinement off the grid is
        checked but not proven); otherwise the solver's gap is above :data:`status.MIP_REL_GAP`.
        """
        if self.status != st.FEASIBLE:
            return None
        gap = (
            f"within {100 * self.gap:.3f} % of the proven bound"
            if self.gap is not None
            else "with no proven upper bound"
        )
        if any("time limit" in n for n in self.notes):
            return f"feasible, not optimal: the solve stopped at its time limit; {gap}"
        padding = [j.name for j in self.case.jobs if _pads(j)]
        if padding:
            return (
                f"feasible, not optimal: the padded period of {', '.join(padding)} is "
                f"continuous, optimality is proven only on its grid; refined off it, {gap}"
            )
        return f"feasible, not optimal: the solver's gap is above its tolerance; {gap}"

    def capped_throughput_note(self) -> str | None:
        """Where a plan's θ exceeds 1: that the objective counts it as 1 (None otherwise).

        θ is a job's throughput relative to its request; the objective and the instructions'
        ``throughput_change`` take min(1, θ), so a faster schedule shows as +0.0 %.
        """
        if self.plan.empty:
            return None
        fast = self.plan[self.plan["throughput"] > 1.0 + 1e-12]
        if fast.empty:
            return None
        names = ", ".join(f"{r.job} {r.throughput:.3f}" for r in fast.itertuples(index=False))
        return (
            f"θ is throughput relative to the request, capped at 1 in the objective and the "
            f"instructions: {names} runs faster than asked, and its change shows as +0.0 %"
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (non-finite numbers as None)."""
        return jsonable(
            {
                "case": self.case.name,
                "status": self.status,
                "status_reason": self.status_reason(),
                "objective": self.objective,
                "upper_bound": self.upper_bound,
                "gap": self.gap,
                "solve_seconds": self.solve_seconds,
                "requested_objective": self.requested_objective,
                "least_margin_mhz": self.least_margin_mhz,
                "margins": self.margins,
                "plan": self.plan.to_dict(orient="records"),
                "instructions": self.instructions.to_dict(orient="records"),
                "safe_windows": self.windows,
                "safe_windows_by_site": self.site_windows,
                "diagnosis": self.diagnosis,
                "remedies": self.remedies,
                "time_domain": self.time_domain,
                "notes": self.notes,
                **({} if self.network is None else {"network": self.network}),
                **({} if self.negotiation is None else {"negotiation": self.negotiation}),
                **({} if self.robust is None else {"robust": self.robust}),
                **({} if self.hours is None else {"hours": self.hours.to_dict(orient="records")}),
            }
        )


@dataclass(frozen=True)
class _Problem:
    """The programme of a case and what its rows and columns stand for.

    With a :class:`~advisor.optimizer.placement.Placement`, ``study`` is the study of its
    expanded fleet (one job per (job, site) column), the options carry their column, and the
    programme's rows are the deviation rows (``deviation``, ``row_names``) followed by the
    sites' capacity rows (``capacity_names``).

    With ``extra`` (:class:`ExtraRows`, the scenario-robust plan's hours), the programme's rows
    are the case's deviation rows, then the extra rows (their names follow the case's in
    ``row_names``), then the capacity rows; ``deviation`` holds the case's rows only.

    With a planning margin (:mod:`advisor.margin`) the programme's right-hand side
    ``limit_hz`` (and ``study.limit_hz``) is the least planning limit of any row, and each
    deviation row r is scaled by ``row_scale[r]`` = that limit / row r's planning limit (at
    most 1), so that ``sum_x C_rx m_x <= limit_hz`` is row r within its own planning limit
    (the trick of the capacity rows, :func:`~advisor.optimizer.placement.capacity_rows`).
    ``deviation`` holds the scaled rows, as the programme does.
    """

    case: Case
    study: Study
    opts: Options
    deviation: NDArray  # (R, X): the deviation rows only
    programme: Programme
    row_names: list[tuple[str, str]]
    placement: Placement | None = None
    capacity_names: tuple[tuple[str, str], ...] = ()
    extra: ExtraRows | None = None
    n_extra: int = 0
    row_scale: NDArray | None = None  # (R,), per deviation row; None: every row 1

    @property
    def row_limit_hz(self) -> NDArray:
        """Each deviation row's planning limit, the limit less its margin, shape (R,) [Hz]."""
        scale = np.ones(self.deviation.shape[0]) if self.row_scale is None else self.row_scale
        return self.programme.limit_hz / scale


class ExtraRows(Protocol):
    """More deviation rows for the programme: ``rows(case, columns, periods_s, duties)`` gives
    the per-GPU deviation [Hz] of each (column, period, duty) of ``case``'s study on each extra
    row, shape (R_e, n), and their names, as ``(mode, area)`` pairs the diagnosis prints. Every
    row is held within the case's limit, like the case's own rows."""

    def __call__(
        self, case: Case, columns: NDArray, periods_s: NDArray, duties: NDArray
    ) -> tuple[NDArray, list[tuple[str, str]]]: ...


def _build(
    case: Case,
    study: Study,
    padding_points: int = PADDING_GRID_POINTS,
    pl: Placement | None = None,
    extra: ExtraRows | None = None,
) -> _Problem:
    """The programme of a case (``study`` its study, or its placement's expanded study);
    ``extra`` adds rows (:class:`ExtraRows`) after the case's deviation rows."""
    opts = fleet_options(
        case if pl is None else pl.expanded, padding_points, None if pl is None else pl.owner
    )
    k, o, _, _ = study.shape
    c = option_coefficients_hz(study, opts.columns, opts.period_s, opts.duty)
    # a planning margin per row: the rows scaled to the least planning limit (_Problem's doc)
    row_limit = study_margins(case, study).planning_limit_hz.reshape(k * o)
    least = float(row_limit.min())
    row_scale = least / row_limit
    study = replace(study, limit_hz=least)
    deviation = c.reshape(k * o, -1) * row_scale[:, None]
    priority = np.array([j.priority for j in case.jobs])
    value = priority[opts.job] * np.minimum(1.0, opts.throughput)
    smallest = np.array([j.smallest_gpus for j in case.jobs], dtype=float)
    largest = np.array([j.gpus for j in case.jobs], dtype=float)
    rows, cap_names, closed = np.zeros((0, opts.job.size)), [], np.zeros(opts.job.size, bool)
    if pl is not None:
        rows, cap_names, closed = capacity_rows(pl, opts.columns, study.limit_hz)
    more, more_names = np.zeros((0, opts.job.size)), []
    if extra is not None:
        more, more_names = extra(
            case if pl is None else pl.expanded, opts.columns, opts.period_s, opts.duty
        )
        # a scenario hour's rows are the case's modes and areas again: the same margins
        more = more * np.tile(row_scale, more.shape[0] // (k * o))[:, None]
    # optimize --startup: the start-up bound's rows, named like the deviation rows and after
    # them (and after the extra rows), before the capacities (advisor.optimizer.startup); each
    # within its mode's planning limit, as the deviation rows
    start = startup_rows(study, opts.columns, opts.period_s, opts.duty)
    if start.size:
        start = start * row_scale[:, None]
    rows = np.vstack([start, rows])
    prog = Programme(
        deviation=np.vstack([deviation, more, rows]),
        limit_hz=study.limit_hz,
        value=value,
        job=opts.job,
        smallest=smallest,
        largest=largest,
        lowest=smallest[opts.job] if closed.any() else None,
        highest=np.where(closed, 0.0, largest[opts.job]) if closed.any() else None,
    )
    names = [(m, study.grid.area_names[a]) for m in study.grid.mode_names for a in study.observed]
    own = list(names)
    if start.size:
        names += [(f"{m} start-up", a) for m, a in own]
    return _Problem(case, study, opts, deviation, prog, own + list(more_names) + names[len(own):],
                    pl, tuple(cap_names), extra, len(more_names), row_scale)  # fmt: skip


def _startup_row_count(p: _Problem) -> int:
    """Rows of ``optimize --startup``, right after the deviation rows and the extra rows (0
    without it)."""
    k, o, _, _ = p.study.shape
    return len(p.row_names) - k * o - p.n_extra


def _relaxation(p: _Problem) -> Programme:
    """The programme whose LP relaxation bounds every admissible plan, padding cells included."""
    cols_dev, cols_val, cols_job, cols_lo, cols_hi = [], [], [], [], []
    k, o, _, _ = p.study.shape
    prog = p.programme
    lo_x, hi_x = prog.sizes()
    columns = p.opts.columns
    for v in np.unique(columns):  # each job at each of its sites
        xs = np.flatnonzero(columns == v)
        j = int(p.opts.job[xs[0]])
        job = p.case.jobs[j]
        if _pads(job):
            t0 = job.requested_period_s
            grid = padding_grid_s(t0, job.schedule.max_iteration_period_s, 4 * xs.size)
            if grid.size < 2:
                grid = np.array([t0, t0])
            c_low, theta_high = padding_cell_bounds(
                p.study, int(v), grid[:-1], grid[1:], job.requested_duty * t0, t0
            )
            cells = grid.size - 1
            # the capacity rows do not depend on the schedule: the column's own, per cell; an
            # extra row (a scenario's) has no cell bound here: 0, which bounds it below; the
            # start-up rows (first after those) do, bounded below over a cell by the rule's
            # deviation (each line's start-up bound is at least its steady line) and the least
            # mean step; every row scaled by its planning margin as in _build
            scale = _scale(p)[:, None]
            c_low = c_low.reshape(k * o, -1) * scale
            cap = prog.deviation[k * o + p.n_extra :, xs[:1]].repeat(cells, axis=1)
            n_start = _startup_row_count(p)
            if n_start:
                least = mean_step_hz(p.study, int(v), job.requested_duty * t0 / grid[1:])
                cap[:n_start] = c_low + least.reshape(k * o, -1) * scale
            cols_dev.append(np.vstack([c_low, np.zeros((p.n_extra, cells)), cap]))
            cols_val.append(job.priority * np.minimum(1.0, theta_high))
            cols_job.append(np.full(cells, j))
            cols_lo.append(np.full(cells, lo_x[xs[0]]))
            cols_hi.append(np.full(cells, hi_x[xs[0]]))
        else:
            cols_dev.append(prog.deviation[:, xs])
            cols_val.append(prog.value[xs])
            cols_job.append(np.full(xs.size, j))
            cols_lo.append(lo_x[xs])
            cols_hi.append(hi_x[xs])
    return Programme(
        deviation=np.concatenate(cols_dev, axis=1),
        limit_hz=prog.limit_hz,
        value=np.concatenate(cols_val),
        job=np.concatenate(cols_job),
        smallest=prog.smallest,
        largest=prog.largest,
        lowest=None if prog.lowest is None else np.concatenate(cols_lo),
        highest=None if prog.highest is None else np.concatenate(cols_hi),
    )


def _scale(p: _Problem) -> NDArray:
    """The planning margin's scale of each deviation row (:class:`_Problem`), shape (R,)."""
    return np.ones(p.deviation.shape[0]) if p.row_scale is None else p.row_scale


def _move_cost(opts: Options, home: NDArray | None = None) -> NDArray:
    """Cost of leaving the request, lexicographic: first the number of jobs moved to another
    site, then the number whose schedule changes, then how far the schedules move (log period
    and duty). One site move costs more than every schedule change together, one schedule
    change more than every distance together. ``home``: per option, whether it is at its job's
    requested site (default: every option is)."""
    j = opts.job
    req_t = np.zeros(j.max() + 1)
    req_d = np.zeros(j.max() + 1)
    req_t[j[opts.is_request]] = opts.period_s[opts.is_request]
    req_d[j[opts.is_request]] = opts.duty[opts.is_request]
    far = np.abs(np.log(opts.period_s / req_t[j])) + np.abs(opts.duty - req_d[j])
    per_job = np.zeros(j.max() + 1)
    np.maximum.at(per_job, j, far)
    one_move = 1.0 + float(per_job.sum())
    # the request's schedule: the first option of each (job, site) column
    schedule = np.where(opts.place == 0, 0.0, one_move + far)
    if home is None:
        return schedule
    per_job = np.zeros(j.max() + 1)
    np.maximum.at(per_job, j, schedule)
    one_site = 1.0 + float(per_job.sum())
    return schedule + np.where(home, 0.0, one_site)


def _home(p: _Problem) -> NDArray | None:
    """Per option, whether it is at its job's requested site (None: no placement)."""
    return None if p.placement is None else p.placement.requested[p.opts.columns]


def _round(p: _Problem, relaxed: Solution) -> Solution | None:
    """A feasible plan from a relaxation: each job's heaviest option, then whole sizes.

    With the options fixed, the sizes' LP is solved to a vertex (HiGHS's dual simplex, through
    scipy), where at most as many jobs as rows sit strictly between their bounds; those are
    floored, and the room left on the rows is filled greedily (:func:`_fill`). On 100 jobs x 12
    options this lands within about 1e-5 of the optimum, which leaves :meth:`Programme.restrict`
    little to keep.
    """
    prog = p.programme
    weight = relaxed.m if relaxed.m is not None else relaxed.z
    choice = np.array([xs[np.argmax(weight[xs])] for xs in map(p.opts.of, range(prog.n_jobs))])
    dev = prog.deviation[:, choice]
    value = prog.value[choice]
    lo_x, hi_x = prog.sizes()
    lo, hi = lo_x[choice], hi_x[choice]
    if np.any(lo > hi):  # an option closed to this job (a site with no room)
        return None
    rows = np.flatnonzero(np.any(dev > 0, axis=1))
    start = time.perf_counter()
    res = linprog(
        -value / prog.value_scale,
        A_ub=dev[rows] / prog.limit_hz if rows.size else None,
        b_ub=np.ones(rows.size) if rows.size else None,
        bounds=np.column_stack([lo, hi]),
        method="highs-ds",
    )
    if res.status != 0 or res.x is None:  # infeasible at the heaviest options, or a failure
        return None
    m = np.clip(np.floor(res.x * (1 + 1e-12)), lo, hi)
    m = fit_sizes(dev, m, lo, prog.limit_hz)
    if m is None:
        return None
    m = _fill(dev, value, m.astype(float), hi, prog.limit_hz)
    z = np.zeros(prog.job.size)
    z[choice] = 1
    mm = np.zeros(prog.job.size)
    mm[choice] = m
    seconds = time.perf_counter() - start
    return Solution(st.FEASIBLE, float(prog.value @ mm), None, z, mm, seconds, "rounded relaxation")


def _fill(dev: NDArray, value: NDArray, sizes: NDArray, largest: NDArray, limit_hz: float):
    """Whole GPUs added where the rows leave room, the most valuable per limit used first.

    Each job in turn (by value per GPU over its largest share of the room left) takes the
    whole GPUs that fit on every row, up to its largest size; the rows stay :data:`FIT_RTOL` of
    the limit inside it.
    """
    sizes = sizes.copy()
    room = limit_hz * (1 - FIT_RTOL) - dev @ sizes
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.max(np.where(dev > 0, dev / np.maximum(room, 1e-300)[:, None], 0.0), axis=0)
        order = np.argsort(-np.where(share > 0, value / share, np.inf), kind="stable")
    for j in order:
        if sizes[j] >= largest[j] or value[j] <= 0:
            continue
        load = dev[:, j]
        on = load > 0
        fits = np.floor(np.min(room[on] / load[on])) if on.any() else largest[j] - sizes[j]
        add = float(np.clip(fits, 0.0, largest[j] - sizes[j]))
        while add > 0 and np.any(load * add > room):  # round-off at the last GPU
            add -= 1.0
        if add > 0:
            sizes[j] += add
            room -= load * add
    return sizes


def _is_plan_of(prog: Programme, choice: NDArray) -> bool:
    """Whether ``choice`` gives each job of ``prog`` one of its own options."""
    choice = np.asarray(choice, int)
    return bool(
        choice.shape == (prog.n_jobs,)
        and np.all((choice >= 0) & (choice < prog.job.size))
        and np.all(prog.job[np.clip(choice, 0, prog.job.size - 1)] == np.arange(prog.n_jobs))
    )


def _one_hot(p: _Problem, choice: NDArray, gpus: NDArray, value: float, detail: str) -> Solution:
    """A plan (each job's option and size) as a point of the programme."""
    z, m = np.zeros(p.programme.job.size), np.zeros(p.programme.job.size)
    z[choice], m[choice] = 1.0, gpus
    return Solution(st.FEASIBLE, value, None, z, m, 0.0, detail)


#: The heuristic step keeps only the options a plan this share of the way from the rounding to
#: the Lagrangian bound could use (the rounding's own kept too) and stops at GUESS_GAP.
GUESS_SHARE = 0.1
GUESS_GAP = 1e-5

#: Under a time limit, the exact step runs only with at least this much of it left [s].
MIN_SOLVE_S = 0.5


def _within(gap: float, bound: float, worth: float) -> bool:
    """Whether a plan worth ``worth`` is proven within a relative ``gap`` of ``bound``, for a
    gap wider than the optimum's (at MIP_REL_GAP itself the exact step decides)."""
    return gap > st.MIP_REL_GAP and bound > 0 and bound - worth <= gap * bound


def _stopped_within(incumbent: Solution, gap: float, bound: float, worth: float) -> Solution:
    """The incumbent as the search's answer at the gap asked, with the Lagrangian bound."""
    proven = (bound - worth) / bound
    detail = f"{st.WITHIN_GAP} ({gap:g}): {incumbent.detail}, proven gap {proven:.2e}"
    return replace(incumbent, bound=max(bound, worth), detail=detail)


def _solve_restricted(
    p: _Problem,
    own: Solution,
    time_limit_s: float | None,
    gap: float = st.MIP_REL_GAP,
    start: tuple[NDArray, NDArray] | None = None,
) -> Solution:
    """The mixed-integer programme solved over what a plan better than an incumbent can use.

    A rounding of the relaxation at its vertex is a plan worth V_0 (:func:`_round`). A
    heuristic step: HiGHS solves the programme restricted to the options a plan worth
    L - GUESS_SHARE (L - V_0) could use (L the Lagrangian bound at the vertex's multipliers;
    the rounding's options kept at their full sizes), from the rounding, to a gap of
    GUESS_GAP: a plan worth V_1 >= V_0. The exact step: :meth:`Programme.restrict` keeps the
    options and sizes of every plan worth at least V_1 (weak duality), and HiGHS solves that to
    MIP_REL_GAP from the incumbent. A plan left out is worth less than V_1, so the bound of the
    whole programme is the larger of HiGHS's bound and V_1. Without a relaxation or a rounding,
    the whole programme is solved.

    With a ``gap`` wider than MIP_REL_GAP asked, each step stops at it, and a plan already within
    it of the Lagrangian bound (the rounding's or the heuristic's) ends the search, its bound the
    Lagrangian's: on the 100-job placement benchmark the rounding alone is within 8.0e-4, where
    HiGHS's root, at 612 options, does not move the bound in 29 s.

    ``start`` (each job's option and size, indices of this programme) is a plan known to fit
    it, e.g. the last round's of a scenario-robust loop: where it fits every row and is worth
    more than the rounding, it is the incumbent instead.

    Measured on the benchmark fleets (12 options per job; seconds of the plan's solves, the
    exact step alone against heuristic then exact): 100 jobs 3.4 against 1.9, 300 jobs 3.7
    against 2.8, 1 000 jobs 15.3 against 7.2; the exact step keeps 43 %, 48 % and 63 % of the
    options after the rounding, 16 %, 16 % and 16 % after the heuristic.
    """
    prog = p.programme
    if not st.has_solution(own.status) or own.duals is None:
        return prog.solve(time_limit_s=time_limit_s, rel_gap=gap)
    vertex = prog.vertex()
    usable = st.has_solution(vertex.status) and vertex.duals is not None
    rounded = _round(p, rounding_start(prog, vertex if usable else own, p.placement is not None))
    fitted = _fit(p, rounded) if rounded is not None else None
    if fitted is None:
        return prog.solve(time_limit_s=time_limit_s, rel_gap=gap)
    choice, gpus, worth, _ = fitted
    incumbent = _one_hot(p, choice, gpus, worth, "rounded relaxation")
    if start is not None and _is_plan_of(prog, start[0]):
        given = _fit(p, _one_hot(p, start[0], start[1], 0.0, "plan given"))
        if given is not None and given[2] > worth:
            choice, gpus, worth, _ = given
            incumbent = _one_hot(p, choice, gpus, worth, "plan given")
    # HiGHS's multipliers at the vertex (exact to the simplex's tolerance; any y >= 0 is valid)
    y = vertex.duals if usable else own.duals
    total = prog.lagrangian_bound(y)
    if _within(gap, total, worth):
        return _stopped_within(incumbent, gap, total, worth)
    begin = time.perf_counter()
    if total > worth:
        guess, cols = prog.restrict(y, total - GUESS_SHARE * (total - worth), keep=choice)
        first = guess.solve(
            time_limit_s=time_limit_s, start=prog.take(incumbent, cols),
            rel_gap=max(GUESS_GAP, gap),
        )  # fmt: skip
        better = _fit(p, prog.expand(first, cols, prog.job.size)) if first.m is not None else None
        if better is not None and better[2] > worth:
            choice, gpus, worth, _ = better
            incumbent = _one_hot(p, choice, gpus, worth, "restricted heuristic")
            if _within(gap, total, worth):
                return _stopped_within(incumbent, gap, total, worth)
    if time_limit_s is not None:
        time_limit_s -= time.perf_counter() - begin
        if time_limit_s < MIN_SOLVE_S:
            # the limit used up: HiGHS's presolve alone would overrun it (by 3 s on 100 jobs x 4
            # sites); the incumbent stands, with the Lagrangian bound, which holds for any y
            return replace(
                incumbent, bound=max(total, worth), detail="at its time limit, with the incumbent"
            )
    sub, cols = prog.restrict(y, worth)
    sol = sub.solve(time_limit_s=time_limit_s, start=prog.take(incumbent, cols), rel_gap=gap)
    if not st.has_solution(sol.status) or sol.objective is None:
        if sol.status == st.INFEASIBLE:  # round-off against the incumbent: solve it all
            return prog.solve(time_limit_s=time_limit_s, rel_gap=gap)
        return sol
    sol = prog.expand(sol, cols, prog.job.size)
    if sol.bound is not None:
        sol = replace(sol, bound=max(sol.bound, worth))
    return sol


def _tie_break(p: _Problem, own: Solution, choice, gpus, worth: float, cap: float | None):
    """Fewest moves among the plans worth at least ``worth``, within a node budget.

    Solved over the options and sizes such plans can use (:meth:`Programme.restrict`, exact),
    starting from the plan found, which is one of them, in two stages:

    1. every job at its planned size, its option free: a programme in the choices alone
       (0.07 s on 300 jobs), exact among the plans of the same sizes;
    2. starting from stage 1's plan, the sizes free at the options whose weight per GPU an
       option of another job shares (the same priority and throughput: GPUs can move between
       them at no cost in value), the other options at the planned sizes. A plan of equal value
       reached by changing sizes at options of unshared weights needs the jobs' weights in an
       integer relation to within 1e-9 of the plan's value; it is not searched. With no shared
       weight stage 2 is skipped (the whole programme's tie-break, sizes free everywhere, took
       2.4 s on 300 jobs within its node budget and found nothing stage 1 had not).
    """
    prog = p.programme
    plan = _one_hot(p, choice, gpus, float(prog.value[choice] @ gpus), "plan")
    move = _move_cost(p.opts, _home(p))
    if own.duals is None:
        sub, cols = prog, np.arange(prog.job.size)
    else:
        sub, cols = prog.restrict(own.duals, worth)
        if not np.all(np.isin(choice, cols)):  # round-off: the plan must be a point of it
            sub, cols = prog, np.arange(prog.job.size)
    # stage 1: the planned sizes, at the options that admit them
    size = gpus[sub.job].astype(float)
    lo, hi = sub.sizes()
    admit = np.flatnonzero((lo <= size) & (size <= hi))
    fixed = Programme(sub.deviation[:, admit], sub.limit_hz, sub.value[admit], sub.job[admit],
                      sub.smallest, sub.largest, size[admit], size[admit])  # fmt: skip
    at = cols[admit]
    best = prog.expand(
        fixed.solve(
            time_limit_s=cap,
            move_cost=move[at],
            value_at_least=worth,
            node_limit=TIE_BREAK_NODES,
            start=prog.take(plan, at),
        ),
        at,
        prog.job.size,
    )
    if not st.has_solution(best.status):
        best = plan
    shared = _shared_weights(sub)
    if not shared.any():
        return _fewest_gpus_changed(p, best, worth, cap)
    # stage 2: the options whose weight another job shares at their sizes, the others fixed
    lo2, hi2 = np.where(shared, lo, size), np.where(shared, hi, size)
    keep = np.flatnonzero(lo2 <= hi2)
    free = Programme(sub.deviation[:, keep], sub.limit_hz, sub.value[keep], sub.job[keep],
                     sub.smallest, sub.largest, lo2[keep], hi2[keep])  # fmt: skip
    at = cols[keep]
    tie = free.solve(
        time_limit_s=cap,
        move_cost=move[at],
        value_at_least=worth,
        node_limit=TIE_BREAK_NODES,
        start=prog.take(best, at),
    )
    best = prog.expand(tie, at, prog.job.size) if st.has_solution(tie.status) else best
    return _fewest_gpus_changed(p, best, worth, cap)


def _fewest_gpus_changed(p: _Problem, best: Solution, worth: float, cap: float | None):
    r"""Stage 3 of the tie-break: at the sites and schedules chosen, the sizes that change the
    fewest GPUs among the plans worth at least ``worth``.

    A job's GPUs changed are ``gpus - N`` (a plan never asks for more than the request), so the
    fewest in all is the most GPUs in all: the programme with every job held to its chosen
    option (the others closed: a lower size bound above the upper leaves z = 0) maximises
    :math:`\sum m` under the value row, from the plan, within the node budget. It changes a
    plan only where GPUs can move between options of different weights at no loss of value
    (the weights in integer relation); otherwise the plan is its own optimum.
    """
    prog = p.programme
    if best.z is None or best.m is None:
        return best
    lo, hi = (a.copy() for a in prog.sizes())
    closed = best.z < 0.5
    lo[closed], hi[closed] = 1.0, 0.0
    held = replace(prog, lowest=lo, highest=hi)
    more = held.solve(
        time_limit_s=cap,
        move_cost=np.zeros(prog.job.size),
        size_cost=-np.ones(prog.job.size),
        value_at_least=worth,
        node_limit=TIE_BREAK_NODES,
        start=best,
    )
    if not st.has_solution(more.status) or more.m is None or more.m.sum() <= best.m.sum():
        return best
    return more


def _shared_weights(prog: Programme) -> NDArray:
    """Per option: whether an option of another job carries the same weight per GPU (1e-12)."""
    keys = np.round(prog.value / prog.value_scale, 12)
    pairs = np.unique(np.column_stack([keys, prog.job]), axis=0)
    values, jobs_per_value = np.unique(pairs[:, 0], return_counts=True)
    return np.isin(keys, values[jobs_per_value > 1])


def _elapsed(start: float) -> float:
    return time.perf_counter() - start


def _left(time_limit_s: float | None, start: float) -> float | None:
    """What is left of the time limit [s] (None: no limit)."""
    return None if time_limit_s is None else max(0.01, time_limit_s - _elapsed(start))


def _pads(job) -> bool:
    """A padding job with a period range to move in (max above the request)."""
    sched = job.schedule
    return isinstance(sched, PaddingSchedule) and (
        sched.max_iteration_period_s > job.requested_period_s
    )


def _fit(p: _Problem, sol: Solution):
    """A solver's point as a plan that meets every row exactly: (choice, gpus, value, sol)."""
    choice, gpus = _plan_arrays(p, sol)
    prog = p.programme
    fitted = fit_sizes(prog.deviation[:, choice], gpus, prog.smallest, prog.limit_hz)
    if fitted is None:
        return None
    return choice, fitted, float(prog.value[choice] @ fitted), sol


def _passes_screen(
    p: _Problem, gpus: NDArray, periods: NDArray, duties: NDArray, columns: NDArray | None = None
) -> bool:
    """The plan through the screening core: the optimiser's rows, the screen's fleet rule and
    the sites' capacities. ``columns``: each job's column of the study's fleet (default the
    job; a placement's (job, site) column)."""
    jobs = np.arange(len(p.case.jobs)) if columns is None else np.asarray(columns, int)
    if p.placement is not None:
        sites = [p.placement.site[v] for v in jobs]
    else:
        sites = [job.site for job in p.case.jobs]
    if not all(u["within"] for u in capacity_use(p.case, sites, gpus)):
        return False
    k, o, _, _ = p.study.shape
    limit = p.row_limit_hz  # each row's planning limit, as the screen's verdict: no tolerance
    c = option_coefficients_hz(p.study, jobs, periods, duties).reshape(k * o, -1)
    if np.any(c @ gpus.astype(float) > limit):
        return False
    fl = p.study.fleet
    f_hz, lines = line_coefficients_hz(
        p.study.grid,
        p.study.harmonics,
        np.arange(k)[:, None, None],
        fl.area_index[jobs][None, None, :],
        p.study.observed[None, :, None],
        periods,
        duties,
        fl.swing_w[jobs],
        amplitude_w=fleet_amplitudes_w(
            fl, p.study.harmonics, periods, duties, jobs=jobs[None, None, :]
        ),
    )
    fleet = fleet_deviation_hz(
        f_hz, lines, gpus, p.study.rule, coincidence_hz=p.study.grid.coincidence_hz(f_hz[0, 0])
    )
    return bool(np.all(fleet <= limit.reshape(k, o)))


def _keep_requests(p: _Problem, choice: NDArray, gpus: NDArray) -> NDArray:
    """Greedy tie-break: move a job back towards its request where that loses no value."""
    prog = p.programme
    cost = _move_cost(p.opts, _home(p))
    choice = choice.copy()
    used = prog.deviation[:, choice] @ gpus
    for j in np.argsort(-cost[choice]):
        x = choice[j]
        if cost[x] == 0 or gpus[j] == 0:
            continue
        for y in sorted(p.opts.of(j), key=lambda y: cost[y]):
            if cost[y] >= cost[x]:
                break
            if prog.value[y] < prog.value[x] * (1 - 1e-12):
                continue
            trial = used + (prog.deviation[:, y] - prog.deviation[:, x]) * gpus[j]
            if np.all(trial <= prog.limit_hz * (1 - FIT_RTOL)):
                choice[j], used = y, trial
                break
    return choice


def _plan_arrays(p: _Problem, sol: Solution) -> tuple[NDArray, NDArray]:
    choice = np.array([xs[np.argmax(sol.z[xs])] for xs in map(p.opts.of, range(len(p.case.jobs)))])
    gpus = np.round(sol.m[choice]).astype(int)
    return choice, gpus


def optimize(
    case: str | Path | Case,
    time_limit_s: float | None = None,
    remedies: bool = True,
    two_area: bool = False,
    negotiate: bool = False,
    gap: float | None = None,
    startup: bool = False,
) -> OptimizeResult:
    """Choose each job's site, schedule and size for the most throughput within every mode's
    limit.

    Parameters
    ----------
    case : str, pathlib.Path or Case
        A case file, packaged case name or loaded case (jobs may carry ``schedule``,
        ``min_gpus`` and ``priority``).
    time_limit_s : float, optional
        Wall-time limit of the mixed-integer solve [s]; past it the best plan found (or a rounding
        of the relaxation) is returned as ``feasible`` with its gap.
    remedies : bool
        Also price the hardware remedies: a power floor and a store per changed job in the
        instructions, and floors and stores for the whole request (``remedies``).
    two_area : bool
        On a case with a network grid (``grid: {model: network, ...}``), plan on its two-area
        ``areas`` and ``modes`` instead of the network's response (which needs
        ``advisor[network]``).
    negotiate : bool
        Also the negotiation table (``negotiation``): per job the value of its flexibility, and
        per site and schedule it does not use the cost of forcing it, by warm-started solves
        within a node budget (:mod:`advisor.optimizer.negotiate`).
    gap : float, optional
        The relative gap at which the search stops, in [0, 1): a plan proven within it of the
        bound (weak duality at the relaxation's multipliers, or HiGHS's own bound) ends the
        search. Default :data:`~advisor.optimizer.status.MIP_REL_GAP`, the optimum; a plan
        stopped at a wider gap is ``feasible`` with its proven gap, never ``optimal``, and is not
        tie-broken among plans of equal value.
    startup : bool
        Also bound the start-up from rest: a row per mode and observed area whose per-GPU
        coefficients bound each option's peak from rest at full swing, whatever the jobs'
        phases and start times (:mod:`advisor.optimizer.startup`); two-area modes only.

    Returns
    -------
    OptimizeResult
    """
    if startup:
        loaded = load_case(case)
        if loaded.grid is not None and not two_area:
            raise CaseError.single(
                loaded.source,
                "grid",
                "optimize --startup bounds the start-up on the two-area modes: add --two-area",
            )
        with constraining():
            result = optimize(case, time_limit_s, remedies, two_area, negotiate, gap)
        result.notes.append(
            "the start-up from rest is bounded (--startup): every job's mean step and lines "
            "switched on at full swing, summed, within the limit"
        )
        return result
    case = load_case(case)
    gap = st.MIP_REL_GAP if gap is None else float(gap)
    if not 0.0 <= gap < 1.0:
        msg = f"gap must be in [0, 1) (got {gap})"
        raise ValueError(msg)
    pl = _placing(case)
    if case.grid is not None and not two_area:
        from ..network.lines import case_network

        model = case_network(case)  # the request's operating point
        study_of = _network_study_of(model)
        where = f"planned on the network response of {case.grid.case}"
        result = _optimize(case, study_of(_expanded(case, pl)), time_limit_s, remedies, study_of,
                           negotiate, gap=gap)  # fmt: skip
        study, result = _plan_at_its_operating_point(
            case, result, time_limit_s, remedies, negotiate, gap=gap
        )
    else:
        study_of = Study.from_case
        where = "planned on the case's two-area modes" if case.grid is not None else None
        result = _optimize(
            case,
            study_of(_expanded(case, pl)),
            time_limit_s,
            remedies,
            negotiate=negotiate,
            gap=gap,
        )
        study = Study.from_case(case)
    if remedies:
        result.remedies = request_remedies(case, study)
        if case.grid is None or two_area:
            _check_time_domain(result)
    if where:
        result.notes.append(where)
    result.network = getattr(study.grid, "provenance", None)
    return result


def _expanded(case: Case, pl: Placement | None) -> Case:
    """The case whose study the programme is built on: its placement's columns, if any."""
    return case if pl is None else pl.expanded


def _network_study_of(model):
    """Studies of cases on one linearisation of the network (not each case's own)."""
    from ..network.lines import network_study

    return lambda c: network_study(c, model)


#: Times a network plan is re-planned on the network linearised at its own operating point
#: before the optimiser gives up (each costs a load, a power flow and an eigensolve).
OPERATING_POINT_ROUNDS = 3


def _plan_at_its_operating_point(
    case: Case,
    result: OptimizeResult,
    time_limit_s: float | None,
    remedies: bool,
    negotiate: bool = False,
    gap: float = st.MIP_REL_GAP,
) -> tuple[Study, OptimizeResult]:
    """A network plan that holds at its own operating point.

    The network is linearised about the request's operating point (every site's mean draw at
    the requested sizes and duties), but a plan that resizes or reschedules jobs moves the mean
    draws, and the response with them (a lighter load gave up to 17 % more at bus 21 of
    IEEE 39). So the plan is screened again on the network linearised at its own mean draws
    (:func:`advisor.network.screen.network_screen` of the planned case): where it passes, it
    stands; where it fails, the fleet is planned again on that linearisation, and so on, at most
    :data:`OPERATING_POINT_ROUNDS` times. A plan still failing at its own operating point is
    reported ``failed``, never as a plan.
    """
    from ..network.lines import case_network, network_study
    from ..network.screen import network_screen
    from ..simulate import planned_case

    pl = _placing(case)
    study = network_study(case)
    for _ in range(OPERATING_POINT_ROUNDS):
        if result.plan.empty or not (result.plan["n_gpu"] > 0).any():
            return study, result
        planned = planned_case(case, result)
        check = network_screen(planned)
        loads = ", ".join(
            f"bus {b} {w:,.1f} MW"
            for b, w in check.network["operating_point"]["added_loads_mw"].items()
        )
        if check.safe:
            least = min(check.jobs["margin_mhz"].min(), check.fleet["margin_mhz"].min())
            planned_on = (
                ""
                if result.least_margin_mhz is None
                else f"; on the linearisation it was planned on, {result.least_margin_mhz:.3f} mHz"
            )
            result.notes.append(
                f"the plan screened again on the network linearised at its own operating "
                f"point ({loads or 'no load added'}): within the limit, least margin "
                f"{least:.3f} mHz{planned_on}"
            )
            return study, result
        worst = check.fleet.sort_values("margin_mhz").iloc[0]
        note = (
            f"a plan exceeded the limit at its own operating point ({loads}; fleet "
            f"{worst['deviation_mhz']:.2f} mHz at {worst['area']}): planned again on the "
            "network linearised there"
        )
        study_of = _network_study_of(case_network(planned))
        study = study_of(case)
        result = _optimize(case, study_of(_expanded(case, pl)), time_limit_s, remedies, study_of,
                           negotiate, gap=gap)  # fmt: skip
        result.notes.append(note)
    planned_some = not result.plan.empty and (result.plan["n_gpu"] > 0).any()
    if planned_some and not network_screen(planned_case(case, result)).safe:
        result.notes.append(
            f"after {OPERATING_POINT_ROUNDS} re-linearisations the plan still exceeds the "
            "limit at its own operating point: no plan is reported"
        )
        result.status = st.FAILED
        result.plan = result.plan.iloc[0:0]
        result.instructions = result.instructions.iloc[0:0]
        result.windows = {}
    return study, result


def _check_time_domain(result: OptimizeResult) -> None:
    """Simulate the plan from rest; where it exceeds the limit, say so and add the fix
    (a soft start, :func:`~advisor.optimizer.instructions.time_domain_rows`) to the
    instructions, beside each job's own rows."""
    from ..simulate import (
        planned_case,
        simulate,
        startup_runs,
        stop_check,
        stops_summary,
        time_domain_check,
    )

    if result.plan.empty or not (result.plan["n_gpu"] > 0).any():
        return
    planned = planned_case(result.case, result)
    sim = simulate(planned)
    check = time_domain_check(sim)
    result.time_domain = check.to_dict()
    runs = startup_runs(planned, sim)
    result.time_domain["startup"] = runs
    stops = stops_summary(stop_check(planned))
    result.time_domain["stops"] = stops
    over = [s for s in stops if s["exceeds"]]
    if over:
        result.notes.append(
            "a job stopping at once in steady state (a crash, the end of its run, a checkpoint "
            "pause) takes the deviation over the limit: "
            + ", ".join(
                f"{s['job']} up to {s['bound_mhz']:.2f} mHz on {s['mode']} at {s['area']}"
                for s in over
            )
            + f" against {runs['limit_mhz']:g} mHz (time_domain.stops)"
        )
    if runs["together_exceeds"] and not check.exceeds:
        result.notes.append(
            f"started together the plan peaks at {runs['together_peak_mhz']:.2f} mHz against "
            f"{runs['limit_mhz']:g} mHz; with the case's start times (stagger "
            f"{runs['stagger_s']:g} s) it stays within: keep to them"
        )
    rows = time_domain_rows(
        result.case,
        result.plan["n_gpu"].to_numpy(),
        result.plan["throughput"].to_numpy(float),
        check,
        result.plan["iteration_period_s"].to_numpy(float),
    )
    if not rows:
        return
    extra = pd.DataFrame(
        [{"rank": 0, **{c: getattr(a, c) for c in INSTRUCTION_COLUMNS[1:]}} for a in rows],
        columns=INSTRUCTION_COLUMNS,
    )
    inst = result.instructions
    order = {j.name: i for i, j in enumerate(result.case.jobs)}
    # each job's soft start right after its recommended change (first when it has no rows)
    pieces = []
    for name in sorted(set(inst["job"]) | set(extra["job"]), key=order.__getitem__):
        own = inst[inst["job"] == name]
        rec = np.flatnonzero(own["recommended"].to_numpy(bool))
        cut = int(rec[-1]) + 1 if rec.size else 0
        pieces += [own.iloc[:cut], extra[extra["job"] == name], own.iloc[cut:]]
    merged = pd.concat([p for p in pieces if not p.empty], ignore_index=True)
    merged["cost_per_day"] = merged["cost_per_day"].astype(float)
    merged["rank"] = merged.groupby("job", sort=False).cumcount() + 1
    result.instructions = merged


def _placing(case: Case) -> Placement | None:
    """The case's placement when it has a site to move to or a capacity to keep, else None."""
    pl = placement(case)
    return pl if pl.moves or pl.capacities else None


def _placed(p: _Problem, choice: NDArray, study_of, points: int) -> tuple[_Problem, NDArray]:
    """The problem of the case with every job at its chosen site, and the choice in it.

    Each (job, site) column holds the job's options in the same order at every site, so an
    option's place within its column carries over to the placed case, where the job is
    requested at that site.
    """
    if p.placement is None:
        return p, choice
    columns = p.opts.columns[choice]
    placed = placed_case(p.case, [p.placement.site[v] for v in columns])
    q = _build(placed, study_of(placed), points, extra=p.extra)
    place = p.opts.place[choice]
    out = np.array([q.opts.of(j)[0] + int(place[j]) for j in range(len(columns))])
    return q, out


def _optimize(
    case: Case,
    study: Study,
    time_limit_s: float | None,
    remedies: bool,
    study_of=Study.from_case,
    negotiate: bool = False,
    gap: float = st.MIP_REL_GAP,
    extra: ExtraRows | None = None,
    start_plan: tuple[NDArray, NDArray] | None = None,
) -> OptimizeResult:
    """The plan of a case (module doc); ``study`` is the study of its placement's expanded
    fleet where it has one (:func:`_placing`), and ``study_of`` gives the study of a case on
    the same grid (the plan's, with every job at its chosen site)."""
    if time_limit_s is not None and not math.isfinite(time_limit_s):
        time_limit_s = None
    start = time.perf_counter()
    pl = _placing(case)
    n_pad = sum(len(j.candidate_sites) * _pads(j) for j in case.jobs)
    has_padding = n_pad > 0
    # as fine a padding grid as a budget of columns allows
    points = int(np.clip(PADDING_COLUMNS // max(1, n_pad), PADDING_GRID_POINTS, 400))
    p = _build(case, study, padding_points=points, pl=pl, extra=extra)
    prog = p.programme
    notes: list[str] = list(study_margins(case, study).notes)  # a margin raised, if any
    requested = float(sum(j.priority * j.gpus for j in case.jobs))

    # the request is worth sum_j p_j N_j, which bounds every plan (N_j <= the request,
    # min(1, theta) <= 1): when it fits, it is the proven optimum and no solver is needed
    ask = np.flatnonzero(p.opts.is_request)  # one column per job, in job order
    ask_gpus = prog.largest.astype(int)
    periods, duties = p.opts.period_s[ask], p.opts.duty[ask]
    if np.all(prog.deviation[:, ask] @ ask_gpus <= prog.limit_hz) and _passes_screen(
        p, ask_gpus, periods, duties, p.opts.columns[ask]
    ):
        value = float(prog.value[ask] @ ask_gpus)
        notes.append(REQUEST_FITS_NOTE)
        table = _negotiation(p, ask, ask_gpus, value) if negotiate else None
        q, ask = _placed(p, ask, study_of, points)
        out = _result(q, ask, ask_gpus, periods, duties, q.opts.throughput[ask], st.OPTIMAL,
                      value, requested, 0.0, notes, start, requested, remedies,
                      case, study_of)  # fmt: skip
        out.negotiation = table
        return out

    bound = _relaxation(p).relax()
    upper = bound.bound if bound.status == st.OPTIMAL else None
    if bound.status == st.INFEASIBLE:  # a relaxation of every admissible plan, padding included
        return _infeasible(p, start, requested, "the relaxation is infeasible", time_limit_s)
    if upper is None:
        notes.append(f"no upper bound: the relaxation ended {bound.detail}")

    own = bound if not has_padding else prog.relax()  # the discrete programme's own relaxation
    sol = _solve_restricted(p, own, _left(time_limit_s, start), gap, start_plan)
    if sol.status == st.INFEASIBLE and not has_padding:
        why = "the mixed-integer programme is infeasible"
        return _infeasible(p, start, requested, why, time_limit_s)
    if not has_padding and sol.bound is not None:
        # HiGHS's MIP bound holds for the discrete problem, which is the whole problem here
        upper = sol.bound if upper is None else min(upper, sol.bound)
    candidates = [sol] if st.has_solution(sol.status) else []
    if sol.detail.startswith(st.WITHIN_GAP):
        notes.append(f"the search stopped {sol.detail}")
    elif sol.status != st.OPTIMAL and sol.status != st.INFEASIBLE:
        notes.append(f"the mixed-integer solve ended {sol.detail} (time limit)")
        # the programme's own relaxation, solved above: not solved again
        rounded = _round(p, own) if st.has_solution(own.status) else None
        if rounded is not None:
            candidates.append(rounded)
    if not candidates and has_padding:
        # nothing on the padding grid; the relaxation over cells does not rule a plan out, so
        # look again on a grid eight times finer before giving up
        points *= 8
        p = _build(case, study, padding_points=points, pl=pl, extra=extra)
        prog = p.programme
        retry = prog.solve(time_limit_s=_left(time_limit_s, start))
        if st.has_solution(retry.status):
            candidates.append(retry)
            notes.append("no plan on the padding grid; found on a grid eight times finer")
    if not candidates:
        if sol.status == st.INFEASIBLE:
            return _failed(
                p,
                start,
                requested,
                "no plan found on a fine padding grid, but the "
                "relaxation over the whole period range does not prove infeasibility",
            )
        return _failed(p, start, requested, f"the mixed-integer solve ended {sol.detail}")

    fitted = [f for f in (_fit(p, c) for c in candidates) if f is not None]
    if not fitted:
        return _failed(p, start, requested, "the solver's plan cannot be fitted within the limit")
    choice, gpus, value, source = max(fitted, key=lambda f: f[2])
    if source is not sol and source.detail == "rounded relaxation":
        notes.append("plan from a rounding of the relaxation")

    # among plans of equal value, keep requests and move least: a second solve within a budget
    # of branch-and-bound nodes (not of wall time, so that the plan is the same on every
    # machine and under any load; only the caller's time limit can cut it), then a greedy pass
    if source is sol and sol.status == st.OPTIMAL:
        cap = None if time_limit_s is None else time_limit_s - _elapsed(start)
        tol = 1e-9 * max(1.0, abs(value))
        if cap is None or cap > 0.05:
            tie = _tie_break(p, own, choice, gpus, value - tol, cap)
            tied = _fit(p, tie) if st.has_solution(tie.status) else None
            if tied is not None and tied[2] >= value - tol:
                choice, gpus, value, _ = tied
    choice = _keep_requests(p, choice, gpus)
    grid_plan = (choice.copy(), np.asarray(gpus).copy())  # in this programme's options
    table = _negotiation(p, choice, gpus, value) if negotiate else None
    p, choice = _placed(p, choice, study_of, points)  # from here each job at its site
    periods, duties = p.opts.period_s[choice], p.opts.duty[choice]
    thetas = p.opts.throughput[choice]
    status = st.FEASIBLE
    if has_padding and _startup_row_count(p):  # the refinement knows the deviation rows only
        notes.append("with --startup the padded periods stay on their grid (not refined off it)")
    elif has_padding:
        from .refine import refine_padding

        better = refine_padding(p, choice, gpus, periods, duties, upper)
        # the refinement knows the modes' rows, not the sites' capacities nor the extra rows:
        # kept within them
        if (
            better is not None
            and _within_capacity(p.case, better[3])
            and _within_extra(p, better[3], better[0], better[1])
        ):
            periods, duties, thetas, gpus, note = better
            notes.append(note)

    if not _passes_screen(p, gpus, periods, duties):
        return _failed(p, start, requested, "the plan failed the screening core's re-check")
    priority = np.array([j.priority for j in case.jobs])
    objective = float(np.sum(priority * gpus * np.minimum(1.0, thetas)))
    if upper is not None and upper < objective:
        if upper < objective * (1 - 1e-7):
            notes.append(f"bound {upper:,.3f} below the plan's value: no bound reported")
            upper = None
        else:  # HiGHS's MIP bound is proven to its own tolerance (MIP_REL_GAP)
            upper = objective
    gap = None if upper is None else (0.0 if upper <= 0 else max(0.0, (upper - objective) / upper))
    proven = gap is not None and gap <= st.MIP_REL_GAP and not has_padding
    if status in (st.OPTIMAL, st.FEASIBLE):
        status = st.OPTIMAL if proven else st.FEASIBLE

    out = _result(p, choice, gpus, periods, duties, thetas, status, objective, upper, gap,
                  notes, start, requested, remedies, case, study_of)  # fmt: skip
    out.negotiation = table
    out._grid_plan = grid_plan  # a warm start for a next solve of the same programme
    return out


def _negotiation(p: _Problem, choice: NDArray, gpus: NDArray, value: float) -> dict[str, Any]:
    """The negotiation table of the plan (``choice``, ``gpus`` in ``p``), as JSON data."""
    from .negotiate import negotiate

    return negotiate(p, choice, np.asarray(gpus, float), value).to_dict()


def _within_extra(p: _Problem, gpus: NDArray, periods: NDArray, duties: NDArray) -> bool:
    """Whether the jobs of ``p.case`` (each its own column) at these schedules and sizes keep
    the extra rows (:class:`ExtraRows`) within the limit; True without them."""
    if p.extra is None:
        return True
    rows, _ = p.extra(p.case, np.arange(len(p.case.jobs)), periods, duties)
    return bool(np.all(rows @ np.asarray(gpus, float) <= p.programme.limit_hz))


def _within_capacity(case: Case, gpus: NDArray) -> bool:
    """Whether every site's jobs (each at its ``site``) keep its capacities."""
    return all(u["within"] for u in capacity_use(case, None, gpus))


def _result(p: _Problem, choice, gpus, periods, duties, thetas, status, objective, upper, gap,
            notes, start, requested, remedies, origin: Case,
            study_of=Study.from_case) -> OptimizeResult:  # fmt: skip
    """The plan as a result: its table, instructions and safe windows.

    ``p`` is the problem with every job at its planned site; ``origin`` the case as
    requested (where each job asked to run), which the result carries.
    """
    case, prog = p.case, p.programme
    plan = _plan_table(p, choice, gpus, periods, duties, thetas, origin)
    moved = {
        j: (a.site, b.site)
        for j, (a, b) in enumerate(zip(origin.jobs, case.jobs, strict=True))
        if a.site != b.site
    }
    opts, deviation, choice = _with_plan_columns(p, choice, periods, duties, thetas)
    inst = instructions(
        case,
        opts,
        deviation,
        prog.limit_hz,
        choice,
        gpus,
        p.row_names,
        study=p.study if remedies else None,
        moved=moved,
    )
    inst_df = pd.DataFrame(
        [{"rank": 0, **{c: getattr(a, c) for c in INSTRUCTION_COLUMNS[1:]}} for a in inst],
        columns=INSTRUCTION_COLUMNS,
    )
    inst_df["cost_per_day"] = inst_df["cost_per_day"].astype(float)
    if not inst_df.empty:
        inst_df["rank"] = inst_df.groupby("job", sort=False).cumcount() + 1
    windows = safe_windows(case, p.study, opts, deviation, prog.limit_hz, choice, gpus)
    site_windows = _candidate_windows(p, origin, opts, deviation, choice, gpus, windows, study_of)
    # the rows are scaled by the planning margin (_build): back to Hz, each row's own limit
    used = deviation[:, choice] @ np.asarray(gpus, float) / _scale(p)
    left = p.row_limit_hz - used
    least = float(left.min()) * 1e3 if used.size else None
    limit = p.case.max_deviation_mhz
    margins = [
        {
            "mode": mode,
            "area": area,
            "limit_mhz": limit,
            "margin_kept_mhz": limit - float(row) * 1e3,
            "deviation_mhz": float(u) * 1e3,
            "margin_mhz": float(m) * 1e3,
        }
        for (mode, area), row, u, m in zip(
            p.row_names[: p.deviation.shape[0]], p.row_limit_hz, used, left, strict=True
        )
    ]
    return OptimizeResult(
        case=origin,
        status=status,
        objective=objective,
        upper_bound=upper,
        gap=gap,
        solve_seconds=time.perf_counter() - start,
        plan=plan,
        instructions=inst_df,
        windows={j.name: w for j, w in zip(case.jobs, windows, strict=True)},
        notes=notes,
        requested_objective=requested,
        least_margin_mhz=least,
        site_windows=site_windows,
        margins=margins,
    )


def _candidate_windows(p, origin, opts, deviation, choice, gpus, windows, study_of):
    """Per job with candidate sites, its safe windows at each of them beside the plan [s].

    The budget each job has on each row is the plan's (every other job as planned); every
    (job, other candidate site) column of the placement is evaluated in one pass, as a case of
    those columns (:func:`~advisor.optimizer.instructions.safe_windows` with each column
    standing for its job: the plan's budgets); none at a site whose capacity the job's planned
    size would break there. Empty without candidate sites.
    """
    case, limit = p.case, p.programme.limit_hz
    out = {
        job.name: {job.site: windows[j]}
        for j, job in enumerate(case.jobs)
        if len(origin.jobs[j].candidate_sites) > 1
    }
    if not out:
        return {}
    pl = placement(origin)
    planned = [job.site for job in case.jobs]
    cols = [c for c, (j, s) in enumerate(zip(pl.owner, pl.site, strict=True)) if s != planned[j]]
    if not cols:
        return out
    variant = pl.expanded.model_copy(update={"jobs": [pl.expanded.jobs[c] for c in cols]})
    variant._source = origin.source
    of = pl.owner[cols]
    found = safe_windows(variant, study_of(variant), opts, deviation, limit, choice, gpus, of=of)
    for c, j, w in zip(cols, of, found, strict=True):
        # at its planned size there, beside the plan: no window where that breaks the site's
        # capacity (whatever the period)
        there = pl.site[c]
        moved = [there if i == j else s for i, s in enumerate(planned)]
        room = next(u for u in capacity_use(origin, moved, gpus) if u["site"] == there)
        out[case.jobs[j].name][there] = w if room["within"] else []
    return out


def _with_plan_columns(p: _Problem, choice, periods, duties, thetas):
    """Options and deviations with the refined schedules of the plan added as columns."""
    opts = p.opts
    moved = np.flatnonzero(
        ~np.isclose(opts.period_s[choice], periods, rtol=1e-12, atol=0)
        | ~np.isclose(opts.duty[choice], duties, rtol=1e-12, atol=0)
    )
    if moved.size == 0:
        return opts, p.deviation, choice
    k, o, _, _ = p.study.shape
    extra = option_coefficients_hz(p.study, moved, periods[moved], duties[moved])
    new = Options(
        job=np.concatenate([opts.job, moved]),
        period_s=np.concatenate([opts.period_s, periods[moved]]),
        duty=np.concatenate([opts.duty, duties[moved]]),
        throughput=np.concatenate([opts.throughput, thetas[moved]]),
        steps=np.concatenate([opts.steps, opts.steps[choice[moved]]]),
        is_request=np.concatenate([opts.is_request, np.zeros(moved.size, bool)]),
        knob=opts.knob,
    )
    choice = choice.copy()
    choice[moved] = opts.job.size + np.arange(moved.size)
    extra = extra.reshape(k * o, -1) * _scale(p)[:, None]  # as the rows (_build)
    return new, np.concatenate([p.deviation, extra], axis=1), choice


def _plan_table(p, choice, gpus, periods, duties, thetas, origin: Case) -> pd.DataFrame:
    rows = []
    for j, job in enumerate(p.case.jobs):
        requested_site = origin.jobs[j].site
        moved = requested_site != job.site or not (
            math.isclose(periods[j], job.requested_period_s, rel_tol=1e-12)
            and math.isclose(duties[j], job.requested_duty, rel_tol=1e-12)
        )
        steps = int(p.opts.steps[choice[j]]) if p.opts.knob[j] == "accumulation" else None
        rows.append(
            {
                "job": job.name,
                "site": job.site,
                "n_gpu": int(gpus[j]),
                "iteration_period_s": float(periods[j]),
                "duty": float(duties[j]),
                "throughput": float(thetas[j]),
                "changed": bool(moved or gpus[j] != job.gpus),
                "steps": steps,
                "requested_gpus": job.gpus,
                "requested_period_s": job.requested_period_s,
                "requested_site": requested_site,
            }
        )
    table = pd.DataFrame(rows, columns=PLAN_COLUMNS)
    table["steps"] = pd.Series([r["steps"] for r in rows], dtype=object)
    return table


def _empty(p: _Problem, start: float, requested: float, status: str, notes, diagnosis=None):
    return OptimizeResult(
        case=p.case,
        status=status,
        objective=None,
        upper_bound=None,
        gap=None,
        solve_seconds=time.perf_counter() - start,
        plan=pd.DataFrame(columns=PLAN_COLUMNS),
        instructions=pd.DataFrame(columns=INSTRUCTION_COLUMNS),
        windows={},
        diagnosis=diagnosis,
        notes=notes,
        requested_objective=requested,
    )


def _failed(p: _Problem, start: float, requested: float, why: str) -> OptimizeResult:
    return _empty(p, start, requested, st.FAILED, [why])


def _infeasible(
    p: _Problem, start: float, requested: float, why: str, time_limit_s: float | None = None
) -> OptimizeResult:
    from .diagnosis import diagnose

    return _empty(p, start, requested, st.INFEASIBLE, [why], diagnose(p, time_limit_s))
