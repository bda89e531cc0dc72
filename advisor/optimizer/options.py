"""Schedule options from the knobs job owners really have, and their coefficients.

Each job's admissible schedules become a finite table of options (period T, duty d, relative
throughput θ, and the owner's own words for it); the request is always option 0 with θ = 1:

``fixed`` (no ``schedule``)
    the request only.
``options``
    the request and the listed schedules.
``accumulation``
    every gradient-accumulation step count g in ``steps``: T = g·micro_batch_s + allreduce_s,
    d = g·micro_batch_s / T, θ = d(g) / d(requested_steps).
``padding``
    a grid of periods over [T_request, max_iteration_period_s] with t_comp fixed: d = t_comp/T,
    θ = T_request / T. The grid points are options for the discrete plan; the *cells* between
    them carry a rigorous lower bound of the per-GPU deviation and an upper bound of θ, so a
    relaxation over cells bounds the continuous problem (:func:`padding_cell_bounds`).

The per-GPU deviation of option x of job j on mode k at observed area o under the case's rule is
``c[k, o, x]``, read off the shared coefficient tensor
(:func:`advisor.coefficients.line_coefficients_hz`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..case import AccumulationSchedule, Case, OptionsSchedule, PaddingSchedule
from ..coefficients import Study, line_coefficients_hz
from ..criterion import rule_deviation_per_gpu_hz
from ..forcing import harmonic_amplitude_w
from ..smoothing import fleet_amplitudes_w

__all__ = [
    "PADDING_GRID_POINTS",
    "Options",
    "fleet_options",
    "option_coefficients_hz",
    "padding_cell_bounds",
]

#: Grid points over a padding job's period range for the discrete plan (ends included).
PADDING_GRID_POINTS = 25


@dataclass(frozen=True)
class Options:
    """Every admissible schedule of every job, as flat columns (length X).

    Attributes
    ----------
    job : numpy.ndarray of int
        The job each option belongs to.
    period_s, duty, throughput : numpy.ndarray
        Iteration period [s], compute duty [-], throughput relative to the request θ [-].
    steps : numpy.ndarray
        Gradient-accumulation steps of an accumulation option, else 0.
    is_request : numpy.ndarray of bool
        Option 0 of each job: its request.
    knob : tuple of str
        Per job: ``fixed``, ``options``, ``accumulation`` or ``padding``.
    column : numpy.ndarray of int, optional
        With candidate sites: the (job, site) column of each option, its index in the fleet
        of :attr:`advisor.optimizer.placement.Placement.expanded` (the coefficients' job
        index); by default the job itself.
    """

    job: NDArray
    period_s: NDArray
    duty: NDArray
    throughput: NDArray
    steps: NDArray
    is_request: NDArray
    knob: tuple[str, ...]
    column: NDArray | None = None

    def of(self, j: int) -> NDArray:
        """Indices of the options of job ``j`` (its request first)."""
        return np.flatnonzero(self.job == j)

    @property
    def columns(self) -> NDArray:
        """The coefficients' job index of each option (:attr:`column`, or the job)."""
        return self.job if self.column is None else self.column

    @property
    def place(self) -> NDArray:
        """Each option's place in its (job, site) column's schedule table, the request's
        schedule 0: the same at every site of a job, since each column lists the job's options
        in the same order."""
        columns = self.columns
        first = np.r_[True, columns[1:] != columns[:-1]]
        start = np.maximum.accumulate(np.where(first, np.arange(columns.size), 0))
        return np.arange(columns.size) - start


def _job_table(job, padding_points: int) -> tuple[list[float], list[float], list[float], list[int]]:
    t0, d0 = job.requested_period_s, job.requested_duty
    sched = job.schedule
    periods, duties, thetas, steps = [t0], [d0], [1.0], [0]
    if isinstance(sched, OptionsSchedule):
        for opt in sched.options:
            periods.append(opt.iteration_period_s)
            duties.append(opt.duty)
            thetas.append(opt.throughput)
            steps.append(0)
    elif isinstance(sched, AccumulationSchedule):
        steps[0] = sched.requested_steps
        lo, hi = sched.steps
        for g in range(lo, hi + 1):
            if g == sched.requested_steps:
                continue
            periods.append(sched.period_s(g))
            duties.append(sched.duty(g))
            thetas.append(sched.duty(g) / d0)
            steps.append(g)
    elif isinstance(sched, PaddingSchedule):
        t_comp = d0 * t0
        grid = padding_grid_s(t0, sched.max_iteration_period_s, padding_points)
        for t in grid[1:]:
            periods.append(float(t))
            duties.append(t_comp / t)
            thetas.append(t0 / t)
            steps.append(0)
    return periods, duties, thetas, steps


def padding_grid_s(requested_s: float, longest_s: float, points: int) -> NDArray:
    """Periods of a padding job's grid: geometric over [requested, longest], ends included."""
    if longest_s <= requested_s:
        return np.array([requested_s])
    return np.geomspace(requested_s, longest_s, max(points, 2))


def fleet_options(
    case: Case, padding_points: int = PADDING_GRID_POINTS, owner: NDArray | None = None
) -> Options:
    """The admissible schedules of every job of a case.

    With ``owner`` (the job of each job of ``case``, which is then a placement's expanded
    case, :mod:`advisor.optimizer.placement`), the options of each (job, site) column, with
    ``job`` the owner and ``column`` the column; the request is the first option of a job's
    first column (its requested site).
    """
    cols: dict[str, list] = {
        k: [] for k in ("job", "column", "period", "duty", "theta", "steps", "req")
    }
    knobs: dict[int, str] = {}
    for v, job in enumerate(case.jobs):
        j = v if owner is None else int(owner[v])
        periods, duties, thetas, steps = _job_table(job, padding_points)
        first = j not in knobs
        cols["job"] += [j] * len(periods)
        cols["column"] += [v] * len(periods)
        cols["period"] += periods
        cols["duty"] += duties
        cols["theta"] += thetas
        cols["steps"] += steps
        cols["req"] += [first] + [False] * (len(periods) - 1)
        knobs.setdefault(j, job.schedule.kind if job.schedule is not None else "fixed")
    return Options(
        column=None if owner is None else np.array(cols["column"], dtype=int),
        job=np.array(cols["job"], dtype=int),
        period_s=np.array(cols["period"], dtype=float),
        duty=np.array(cols["duty"], dtype=float),
        throughput=np.array(cols["theta"], dtype=float),
        steps=np.array(cols["steps"], dtype=int),
        is_request=np.array(cols["req"], dtype=bool),
        knob=tuple(knobs[j] for j in range(len(knobs))),
    )


def option_coefficients_hz(
    study: Study, job: NDArray, period_s: NDArray, duty: NDArray, rule: str | None = None
) -> NDArray:
    """Per-GPU deviation under the rule of each (job, period, duty) column, shape (K, O, X) [Hz].

    Columns broadcast: ``job``, ``period_s`` and ``duty`` of shape (X,).
    """
    k = len(study.grid.mode_names)
    fl = study.fleet
    job = np.asarray(job, dtype=int)
    _, c = line_coefficients_hz(
        study.grid,
        study.harmonics,
        np.arange(k)[:, None, None],
        fl.area_index[job][None, None, :],
        study.observed[None, :, None],
        np.asarray(period_s, float)[None, None, :],
        np.asarray(duty, float)[None, None, :],
        fl.swing_w[job][None, None, :],
        amplitude_w=fleet_amplitudes_w(
            fl,
            study.harmonics,
            np.asarray(period_s, float)[None, None, :],
            np.asarray(duty, float)[None, None, :],
            jobs=job[None, None, :],
        ),
    )
    return rule_deviation_per_gpu_hz(c, rule or study.rule)


def padding_cell_bounds(
    study: Study, j: int, lo_s: NDArray, hi_s: NDArray, t_comp_s: float, requested_s: float
) -> tuple[NDArray, NDArray]:
    """Rigorous bounds over cells [lo, hi] of a padding job's period (t_comp fixed).

    On a cell, the per-GPU deviation of every line is at least (lowest amplitude) × (lowest
    gain): the amplitude :math:`|\\sin(n\\pi t_c / T)|` is concave between its zeros, so its
    minimum over the cell is at an end, or 0 if the cell holds a zero; the least gain over the
    cell's band of line frequencies is the grid's own bound (a mode's gain is unimodal in
    frequency, so at an end; the network's from its partial fractions). Under the
    ``envelope`` rule the bound of the sum is the sum of the bounds, under ``line`` the largest.
    Throughput :math:`\\theta = T_\\mathrm{req}/T` is at most its value at the cell's lower end.

    Returns
    -------
    c_low : numpy.ndarray
        Lower bound of the per-GPU deviation under the rule, shape (K, O, cells) [Hz].
    theta_high : numpy.ndarray
        Upper bound of θ on each cell, shape (cells,) [-].
    """
    lo_s, hi_s = np.asarray(lo_s, float), np.asarray(hi_s, float)
    n = study.harmonics.astype(float)
    fl, grid = study.fleet, study.grid
    # amplitude per harmonic at both ends and whether the cell holds a zero of sin(nπ t_c/T)
    x_hi = n[None, :] * t_comp_s / lo_s[:, None]  # (cells, N): the larger argument
    x_lo = n[None, :] * t_comp_s / hi_s[:, None]
    holds_zero = np.floor(x_hi) >= np.ceil(x_lo)
    amp = np.minimum(
        harmonic_amplitude_w(n, t_comp_s / lo_s[:, None], fl.swing_w[j]),
        harmonic_amplitude_w(n, t_comp_s / hi_s[:, None], fl.swing_w[j]),
    )
    amp = np.where(holds_zero, 0.0, amp)  # (cells, N)
    # the least gain over each cell's band of line frequencies, per mode and observed area
    g_low = grid.gain_lower_bound_hz_per_w(
        n[None, None, :] / hi_s[None, :, None],
        n[None, None, :] / lo_s[None, :, None],
        fl.area_index[j],
        study.observed[:, None, None],
    )  # (K, O, cells, N)
    c_low = rule_deviation_per_gpu_hz(g_low * amp[None, None], study.rule)
    return c_low, requested_s / lo_s
