r"""Time-domain check: the forced modal oscillators driven by the jobs' actual square waves.

Each mode k is the two-group oscillator of the paper's eq. (4) (``eq:swing_forced``),

.. math::

    \ddot\delta + 2\zeta_k\omega_k\dot\delta + \omega_k^2\delta
    = \frac{\omega_s}{2E_\mathrm{eq}} \sum_j b_{k,\mathrm{site}(j)} \Delta P_j\, s_j(t),

observed in area o as :math:`\Delta f_o = b_{k o}\,\dot\delta / (2\pi)` (signed participations,
so jobs on opposite sides of a mode drive it in antiphase). Each job draws its idle floor (part of
the operating point) until ``start_s``, then enters its first compute phase (``phase_s`` shifts
where in its cycle it starts), so the mean of its swing arrives as a step, as in the paper's
Sec. IV-D (crossing at 9.8 s).

The input is piecewise constant, so the state is propagated exactly from switching instant to
switching instant with the oscillator's closed-form transition (the matrix exponential of a
damped oscillator), and the extrema of :math:`\dot\delta` inside every segment are found in closed
form: no step-size error, no fixed-step loop over time.

References
----------
.. [1] C. Chaudhary et al., "A Pre-Dispatch Resonance Safety Criterion for AI Training
   Clusters", Sec. III-A and IV-D (``../shared/paper``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import brentq

from .case import Case, load_case
from .coefficients import Study
from .grid import time_constant_s

__all__ = ["RESULT_COLUMNS", "SimulationResult", "simulate", "square_wave_switches"]

RESULT_COLUMNS = [
    "mode",
    "area",
    "peak_mhz",
    "steady_peak_mhz",
    "crossing_time_s",
    "startup_overshoot",
]


def square_wave_switches(
    period_s: float, duty: float, start_s: float, phase_s: float, end_s: float
) -> tuple[NDArray, NDArray]:
    """Switching instants of one job's square wave in [start, end) and the level after each.

    At ``start_s`` the job is ``phase_s`` into its cycle (0: the start of a compute phase); it
    computes (level 1) for ``duty * period_s`` of each cycle and idles (level 0) the rest.

    Returns
    -------
    times : numpy.ndarray
        Increasing instants [s], the first one ``start_s``.
    levels : numpy.ndarray
        0 or 1, the level from each instant on.
    """
    if end_s <= start_s:
        return np.empty(0), np.empty(0)
    t_on = duty * period_s
    p = phase_s % period_s
    cycle0 = start_s - p  # the instant the current cycle began
    n = math.ceil((end_s - cycle0) / period_s) + 1
    k = np.arange(n)
    ons = cycle0 + k * period_s
    offs = ons + t_on
    times = np.concatenate([ons, offs])
    levels = np.concatenate([np.ones(n), np.zeros(n)])
    keep = (times > start_s) & (times < end_s)
    order = np.argsort(times[keep], kind="stable")
    first_level = 1.0 if p < t_on else 0.0
    return (
        np.concatenate([[start_s], times[keep][order]]),
        np.concatenate([[first_level], levels[keep][order]]),
    )


@dataclass(frozen=True)
class SimulationResult:
    """Peaks of the simulated frequency deviation.

    Attributes
    ----------
    case : Case
    duration_s : float
        Simulated time [s].
    results : pandas.DataFrame
        One row per mode × observed area (:data:`RESULT_COLUMNS`): ``peak_mhz`` the largest
        :math:`|\\Delta f|` over the run, ``steady_peak_mhz`` over its last quarter,
        ``crossing_time_s`` the first time :math:`|\\Delta f|` exceeds the limit (``nan`` if
        never), ``startup_overshoot`` the peak over the steady peak.
    traces : dict
        Per mode: ``time_s`` and ``speed_rad_s`` (:math:`\\dot\\delta`) sampled at the switching
        instants and extrema, for plots.
    """

    case: Case
    duration_s: float
    results: pd.DataFrame
    traces: dict[str, dict[str, NDArray]]

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (non-finite numbers as None)."""
        rows = []
        for r in self.results.to_dict(orient="records"):
            rows.append(
                {
                    k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                    for k, v in r.items()
                }
            )
        return {"case": self.case.name, "duration_s": self.duration_s, "results": rows}


def _input_steps(study: Study, case: Case, end_s: float) -> tuple[NDArray, NDArray]:
    """Instants where any job switches, and the modal input after each, shape (S,), (S, K) [W]."""
    fl = study.fleet
    b = study.grid.participation[:, fl.area_index]  # (K, J)
    all_t, all_du = [], []
    for j, job in enumerate(case.jobs):
        swing = fl.n_gpu[j] * fl.swing_w[j]
        t, level = square_wave_switches(
            fl.iteration_period_s[j], fl.duty[j], job.start_s, job.phase_s, end_s
        )
        if t.size == 0:
            continue
        dlevel = np.diff(np.concatenate([[0.0], level]))
        all_t.append(t)
        all_du.append(dlevel[:, None] * swing * b[None, :, j])
    if not all_t:
        return np.zeros(1), np.zeros((1, b.shape[0]))
    t = np.concatenate(all_t)
    du = np.concatenate(all_du)
    uniq, inverse = np.unique(t, return_inverse=True)
    steps = np.zeros((uniq.size, du.shape[1]))
    np.add.at(steps, inverse, du)
    return uniq, np.cumsum(steps, axis=0)


def _propagate(t: NDArray, accel: NDArray, end_s: float, wk: float, zeta: float):
    """State at every switching instant of one mode (exact), and each segment's data.

    ``accel`` is the forcing :math:`\\omega_s b P / (2 E_\\mathrm{eq})` after each instant
    [rad/s²]; before ``t[0]`` it is 0 and the oscillator is at rest.
    """
    edges = np.concatenate([t, [end_s]])
    h = np.diff(edges)
    sigma = zeta * wk
    wd = wk * math.sqrt(1.0 - zeta * zeta)
    e = np.exp(-sigma * h)
    c, s = np.cos(wd * h), np.sin(wd * h)
    y_eq = accel / (wk * wk)
    n = t.size
    y0 = np.empty(n)  # displacement from the segment's equilibrium at its start
    v0 = np.empty(n)
    delta, v = 0.0, 0.0  # at rest before the first switch
    ee, cc, ss, yq = e.tolist(), c.tolist(), s.tolist(), y_eq.tolist()
    w2 = wk * wk
    for i in range(n):  # the recurrence is sequential; each step is a few flops
        y = delta - yq[i]
        y0[i], v0[i] = y, v
        yy = ee[i] * (y * cc[i] + (v + sigma * y) / wd * ss[i])
        v = ee[i] * (v * cc[i] - (w2 * y + sigma * v) / wd * ss[i])
        delta = yy + yq[i]
    return edges, h, y0, v0, sigma, wd


def _speed(tau: NDArray, y0: NDArray, v0: NDArray, sigma: float, wd: float, wk: float):
    """:math:`\\dot\\delta` at ``tau`` into segments with initial (y0, v0) [rad/s]."""
    return np.exp(-sigma * tau) * (
        v0 * np.cos(wd * tau) - (wk * wk * y0 + sigma * v0) / wd * np.sin(wd * tau)
    )


def _extrema(h, y0, v0, sigma, wd, wk):
    """Every extremum of the speed inside every segment: (segment index, tau)."""
    a0 = -2.0 * sigma * v0 - wk * wk * y0  # the initial acceleration
    theta0 = np.mod(np.arctan2(a0 * wd, wk * wk * v0 + sigma * a0), np.pi)
    count = np.floor((wd * h - theta0) / np.pi).astype(int) + 1
    count = np.maximum(count, 0)
    seg = np.repeat(np.arange(h.size), count)
    first = np.repeat(np.cumsum(count) - count, count)
    k = np.arange(seg.size) - first
    tau = (theta0[seg] + k * np.pi) / wd
    inside = tau <= h[seg]
    return seg[inside], tau[inside]


def simulate(
    case: str | Path | Case,
    duration_s: float | None = None,
    plan: bool = False,
) -> SimulationResult:
    """Simulate the case's jobs (or the optimiser's plan) exactly; peaks per mode and area.

    Parameters
    ----------
    case : str, pathlib.Path or Case
    duration_s : float, optional
        Simulated time [s]; default ten times the slowest modal time constant, at least 120 s.
    plan : bool
        Simulate the plan of :func:`advisor.optimize` instead of the request.
    """
    case = load_case(case)
    if plan:
        case = _planned_case(case)
    study = Study.from_case(case)
    grid = study.grid
    taus = time_constant_s(grid.frequency_hz, grid.damping_ratio)
    if duration_s is None:
        duration_s = float(max(120.0, 10.0 * float(np.max(taus))))
    end = float(duration_s)
    t, u = _input_steps(study, case, end)
    rows, traces = [], {}
    limit = study.limit_hz
    for k, mode in enumerate(grid.mode_names):
        wk = 2.0 * math.pi * grid.frequency_hz[k]
        zeta = float(grid.damping_ratio[k])
        gain = 2.0 * math.pi * grid.nominal_frequency_hz / (2.0 * grid.equivalent_energy_j[k])
        edges, h, y0, v0, sigma, wd = _propagate(t, gain * u[:, k], end, wk, zeta)
        seg, tau = _extrema(h, y0, v0, sigma, wd, wk)
        # candidate points: every segment start and end, every extremum
        at_start = v0
        at_end = _speed(h, y0, v0, sigma, wd, wk)
        at_ext = _speed(tau, y0[seg], v0[seg], sigma, wd, wk)
        times = np.concatenate([edges[:-1], edges[1:], edges[seg] + tau])
        speeds = np.abs(np.concatenate([at_start, at_end, at_ext]))
        order = np.argsort(times, kind="stable")
        times, speeds = times[order], speeds[order]
        traces[mode] = {
            "time_s": times,
            "speed_rad_s": np.concatenate([at_start, at_end, at_ext])[order],
        }
        steady = times >= 0.75 * end
        for o in study.observed:
            b = abs(grid.participation[k, o])
            scale = b / (2.0 * math.pi)
            peak = float(speeds.max()) * scale if speeds.size else 0.0
            steady_peak = float(speeds[steady].max()) * scale if steady.any() else 0.0
            crossing = _crossing(times, speeds * scale, limit, edges, y0, v0, sigma, wd, wk, scale)
            rows.append(
                {
                    "mode": mode,
                    "area": grid.area_names[o],
                    "peak_mhz": peak * 1e3,
                    "steady_peak_mhz": steady_peak * 1e3,
                    "crossing_time_s": crossing,
                    "startup_overshoot": peak / steady_peak if steady_peak > 0 else math.nan,
                }
            )
    return SimulationResult(case, end, pd.DataFrame(rows, columns=RESULT_COLUMNS), traces)


def _crossing(times, dev, limit, edges, y0, v0, sigma, wd, wk, scale) -> float:
    """First instant |Δf| exceeds the limit: bracketed between candidate points, then brentq."""
    over = np.flatnonzero(dev > limit)
    if over.size == 0:
        return math.nan
    i = int(over[0])
    if i == 0:
        return float(times[0])
    lo, hi = float(times[i - 1]), float(times[i])
    # consecutive candidates never straddle a switching instant (every instant is a candidate)
    seg = int(np.searchsorted(edges, lo, side="right") - 1)
    seg = min(max(seg, 0), y0.size - 1)

    def f(t: float) -> float:
        tau = np.array([t - edges[seg]])
        return float(abs(_speed(tau, y0[seg], v0[seg], sigma, wd, wk)[0]) * scale) - limit

    if f(lo) > 0:
        return lo
    return float(brentq(f, lo, hi, xtol=1e-9))


def _planned_case(case: Case) -> Case:
    """The case with every job at the optimiser's planned schedule and size."""
    from .case import case_from_dict
    from .optimizer import optimize

    result = optimize(case)
    if result.plan.empty:
        msg = f"no plan to simulate: the optimiser ended {result.status}"
        raise ValueError(msg)
    data = case.model_dump()
    jobs = []
    for job, row in zip(data["jobs"], result.plan.itertuples(index=False), strict=True):
        if row.n_gpu == 0:
            continue
        jobs.append(
            dict(
                job,
                gpus=int(row.n_gpu),
                iteration_period_s=float(row.iteration_period_s),
                duty=float(row.duty),
                schedule=None,
                min_gpus=None,
            )
        )
    data["jobs"] = jobs
    return case_from_dict(data, case.source)
