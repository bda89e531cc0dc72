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
from .coefficients import Fleet, Study
from .grid import time_constant_s
from .smoothing import job_breakpoints_smoothed

__all__ = [
    "RESULT_COLUMNS",
    "SimulationResult",
    "TimeDomainCheck",
    "job_breakpoints",
    "modal_speed",
    "planned_case",
    "shortest_soft_start_s",
    "shortest_stagger_s",
    "simulate",
    "soft_start_lost_s",
    "square_wave_switches",
    "staggered_case",
    "startup_runs",
    "steady_bound_mhz",
    "stop_check",
    "stops_summary",
    "time_domain_check",
    "together_case",
]

#: Resolution of the computed soft start and stagger [s]: the length stated is a whole multiple
#: of it, simulated within the limit, and one step shorter is simulated over it.
REMEDY_RESOLUTION_S = 0.1

#: Phases of the later jobs' cycles at which a stagger is simulated (:func:`shortest_stagger_s`).
STAGGER_PHASES = 8

#: The longest soft start or stagger sought, in slowest modal time constants 1/(ζ ω_k) [-].
REMEDY_MAX_TAUS = 40.0

RESULT_COLUMNS = [
    "mode",
    "area",
    "peak_mhz",
    "steady_peak_mhz",
    "steady_bound_mhz",
    "crossing_time_s",
    "startup_overshoot",
    "startup_violation",
    "soft_start_s",
    "soft_start_peak_mhz",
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
        ``steady_bound_mhz`` the most the steady state can reach (:func:`steady_bound_mhz`:
        each job's own steady peak, added; unsynchronised jobs beat up to it over long times,
        so the last quarter of one run can be below it), ``crossing_time_s`` the first time
        :math:`|\\Delta f|` exceeds the limit (``nan`` if never), ``startup_overshoot`` the
        peak over the steady bound, ``startup_violation`` whether the start-up exceeds the limit
        although the steady state (its bound) does not, and then ``soft_start_s`` and
        ``soft_start_peak_mhz``: the peak left by ramping the jobs in.
    traces : dict
        Per mode: ``time_s`` and ``speed_rad_s`` (:math:`\\dot\\delta`) sampled at the switching
        instants and extrema, for plots.
    started_soft_s : float
        The soft start this run was asked for [s] (0: every job starts from rest at full swing).
    stagger_s, stagger_peak_mhz : float
        Where the start-up exceeds the limit and the case has two jobs or more: the shortest
        stagger between consecutive jobs' starts (:func:`shortest_stagger_s`) and the run's
        largest peak with it [mHz] (``nan``: not sought, or none up to
        :data:`REMEDY_MAX_TAUS` time constants).
    """

    case: Case
    duration_s: float
    results: pd.DataFrame
    traces: dict[str, dict[str, NDArray]]
    started_soft_s: float = 0.0
    stagger_s: float = math.nan
    stagger_peak_mhz: float = math.nan

    def deviation_mhz(self, mode: str, area: str, times_s: NDArray) -> NDArray:
        """The signed frequency deviation of ``area`` on ``mode`` at any instants [mHz]."""
        edges, y0, v0, vp, sigma, wd, wk = self.traces[mode]["segments"]
        study = Study.from_case(self.case)
        k = study.grid.mode_names.index(mode)
        o = study.grid.area_names.index(area)
        t = np.asarray(times_s, float)
        seg = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, y0.size - 1)
        v = _speed(t - edges[seg], y0[seg], v0[seg], sigma, wd, wk) + vp[seg]
        before = t < edges[0]
        v = np.where(before, 0.0, v)
        return study.grid.participation[k, o] * v / (2.0 * math.pi) * 1e3

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (non-finite numbers as None)."""
        rows = []
        for r in self.results.to_dict(orient="records"):
            clean = {}
            for k, v in r.items():
                if isinstance(v, (bool, np.bool_)):
                    clean[k] = bool(v)
                elif isinstance(v, (float, np.floating)):
                    clean[k] = float(v) if math.isfinite(v) else None
                else:
                    clean[k] = v
            rows.append(clean)
        return {"case": self.case.name, "duration_s": self.duration_s, "results": rows}


def job_breakpoints(
    period_s: float,
    duty: float,
    start_s: float,
    phase_s: float,
    end_s: float,
    swing_w: float,
    ramp_s: float = 0.0,
    soft_start_s: float = 0.0,
) -> tuple[NDArray, NDArray, NDArray]:
    """One job's power deviation from its floor as breakpoints of a piecewise-linear signal.

    The ideal square wave (``ramp_s = 0``) jumps by ±``swing_w``; with a transition ramp each
    edge is a linear ramp of ``ramp_s`` seconds starting at the nominal instant. A soft start
    raises the swing cycle by cycle, to ``(c + 1) T / soft_start_s`` of full in cycle c.

    Returns
    -------
    times, jumps, slope_changes : numpy.ndarray
        Instants [s], the jump of the power there [W] and the change of its slope [W/s].
    """
    if end_s <= start_s:
        return np.empty(0), np.empty(0), np.empty(0)
    t_on = duty * period_s
    if ramp_s > 0 and ramp_s >= min(t_on, period_s - t_on):
        msg = f"ramp_s {ramp_s:g} s must be shorter than both phases of the cycle"
        raise ValueError(msg)
    p = phase_s % period_s
    cycle0 = start_s - p
    n = math.ceil((end_s - cycle0) / period_s) + 1
    k = np.arange(n)
    ons = cycle0 + k * period_s
    offs = ons + t_on
    if soft_start_s > 0:
        amp = swing_w * np.minimum(1.0, (k + 1) * period_s / soft_start_s)
    else:
        amp = np.full(n, float(swing_w))
    # the cycle the job starts in: enters at its start as if an edge were there
    ons = np.maximum(ons, start_s)
    keep_on = (ons < offs) & (ons < end_s) & (offs > start_s)
    keep_off = (offs > start_s) & (offs < end_s) & keep_on
    if ramp_s == 0:
        times = np.concatenate([ons[keep_on], offs[keep_off]])
        jumps = np.concatenate([amp[keep_on], -amp[keep_off]])
        slopes = np.zeros(times.size)
    else:
        r = amp / ramp_s
        times = np.concatenate(
            [ons[keep_on], ons[keep_on] + ramp_s, offs[keep_off], offs[keep_off] + ramp_s]
        )
        slopes = np.concatenate([r[keep_on], -r[keep_on], -r[keep_off], r[keep_off]])
        jumps = np.zeros(times.size)
    order = np.argsort(times, kind="stable")
    return times[order], jumps[order], slopes[order]


def _stopped(t: NDArray, jump: NDArray, slope: NDArray, stop_s: float):
    """One job's breakpoints with the job stopped at ``stop_s``: its power back to its floor
    there in one step (its swing and its mean gone at once), nothing after."""
    before = t < stop_s
    t, jump, slope = t[before], jump[before], slope[before]
    level = float(jump.sum() + np.sum(slope * (stop_s - t)))
    rate = float(slope.sum())
    return np.append(t, stop_s), np.append(jump, -level), np.append(slope, -rate)


def _modal_input(
    study: Study, case: Case, end_s: float, ramp_s: float, comm_power_w, soft_s, stops=None
):
    """Breakpoints of every mode's input and its value and slope after each [W], [W/s];
    ``stops`` maps a job's index to the instant it stops at (:func:`_stopped`)."""
    fl = study.fleet
    b = study.grid.participation[:, fl.area_index]  # (K, J)
    ts, jumps, slopes = [], [], []
    for j, job in enumerate(case.jobs):
        swing = fl.n_gpu[j] * fl.swing_w[j]
        if comm_power_w is not None:
            board = fl.tdp_w[j] - fl.idle_w[j]
            swing *= max(0.0, fl.tdp_w[j] - max(comm_power_w, fl.idle_w[j])) / board
        smoothed = job_breakpoints_smoothed(fl, j, job, end_s, soft_s)  # its own ramps, levels
        t, jump, slope = smoothed or job_breakpoints(
            fl.iteration_period_s[j],
            fl.duty[j],
            job.start_s,
            job.phase_s,
            end_s,
            swing,
            ramp_s,
            soft_s,
        )
        if stops and j in stops:
            t, jump, slope = _stopped(t, jump, slope, stops[j])
        ts.append(t)
        jumps.append(jump[:, None] * b[None, :, j])
        slopes.append(slope[:, None] * b[None, :, j])
    k = b.shape[0]
    t = np.concatenate(ts) if ts else np.empty(0)
    if t.size == 0:
        return np.zeros(1), np.zeros((1, k)), np.zeros((1, k))
    uniq, inverse = np.unique(t, return_inverse=True)
    dj = np.zeros((uniq.size, k))
    ds = np.zeros((uniq.size, k))
    np.add.at(dj, inverse, np.concatenate(jumps))
    np.add.at(ds, inverse, np.concatenate(slopes))
    slope = np.cumsum(ds, axis=0)
    h = np.diff(uniq)
    # value after each breakpoint: previous value, plus the ramp over the segment, plus the jump
    ramp = np.vstack([np.zeros((1, k)), slope[:-1] * h[:, None]])
    value = np.cumsum(ramp + dj, axis=0)
    return uniq, value, slope


def _propagate(t: NDArray, accel: NDArray, slope: NDArray, end_s: float, wk: float, zeta: float):
    r"""State at every breakpoint of one mode (exact), and each segment's data.

    ``accel`` and ``slope`` are the forcing :math:`\omega_s b P / (2 E_\mathrm{eq})` after
    each breakpoint [rad/s²] and its rate [rad/s³]; before ``t[0]`` the oscillator is at rest.
    On a segment the forcing is :math:`a + r\tau`, whose particular solution is
    :math:`\delta_p = (a + r\tau)/\omega_k^2 - 2\sigma r/\omega_k^4`,
    :math:`\dot\delta_p = r/\omega_k^2`; the rest decays as a free damped oscillation.
    Returns the homogeneous parts (y0, vh0) at each segment start and the particular speed.
    """
    edges = np.concatenate([t, [end_s]])
    h = np.diff(edges)
    sigma = zeta * wk
    wd = wk * math.sqrt(1.0 - zeta * zeta)
    w2 = wk * wk
    dp0 = accel / w2 - 2.0 * sigma * slope / (w2 * w2)  # particular displacement at start
    vp = slope / w2  # particular speed (constant on a segment)
    dp1 = dp0 + vp * h  # particular displacement at the end
    # In complex form z = v_h - conj(p) y, p = -σ + iω_d, the free oscillation is z' = p z, so
    # from one segment to the next z[i+1] = exp(p h[i]) z[i] + c[i], where c carries the jump of
    # the particular solution at the breakpoint (δ and its rate are continuous). The linear
    # recurrence is solved with cumulative sums, in blocks short enough (σ·span <= 300) that the
    # growing factors exp(-p T) stay finite.
    p = complex(-sigma, wd)
    pc = p.conjugate()
    n = t.size
    dy = np.append(dp1[:-1] - dp0[1:], 0.0)  # jump of y across each breakpoint
    dv = np.append(vp[:-1] - vp[1:], 0.0)  # jump of v_h
    c_next = dv - pc * dy  # carried into segment i + 1
    z = np.empty(n, dtype=complex)
    z_start = (0.0 - vp[0]) - pc * (0.0 - dp0[0])  # at rest before the first breakpoint
    cum = np.concatenate([[0.0], np.cumsum(h)])  # time from t[0] to each segment start
    b = 0
    while b < n:
        limit = cum[b] + 300.0 / max(sigma, 1e-12)
        e_ = int(np.searchsorted(cum, limit, side="right"))
        e_ = max(b + 1, min(n, e_ - 1))
        tau = cum[b:e_] - cum[b]  # (e_-b,) from the block start
        # z[n] = exp(p τ_n) (z_b + Σ_{m<n} c_m exp(-p τ_{m+1}))
        grow = np.exp(-p * (cum[b + 1 : e_ + 1] - cum[b]))
        terms = c_next[b:e_] * grow
        partial = np.concatenate([[0.0], np.cumsum(terms[:-1])])
        z[b:e_] = np.exp(p * tau) * (z_start + partial)
        # the state entering the next block
        z_start = np.exp(p * h[e_ - 1]) * z[e_ - 1] + c_next[e_ - 1]
        b = e_
    y0 = z.imag / wd
    vh0 = z.real - sigma * y0
    return edges, h, y0, vh0, vp, sigma, wd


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


def modal_speed(
    t: NDArray, accel: NDArray, slope: NDArray, end_s: float, wk: float, zeta: float
) -> tuple[NDArray, NDArray, tuple]:
    r""":math:`\dot\delta` of one mode at every breakpoint and every extremum in between.

    Parameters
    ----------
    t : numpy.ndarray
        Breakpoints of the piecewise-linear forcing [s].
    accel, slope : numpy.ndarray
        Forcing after each breakpoint [rad/s²] and its rate of change [rad/s³].
    end_s : float
        End of the run [s].
    wk, zeta : float
        Modal angular frequency [rad/s] and damping ratio [-].

    Returns
    -------
    times : numpy.ndarray
        Increasing instants [s]; between two of them the speed is monotone.
    speed : numpy.ndarray
        :math:`\dot\delta` there [rad/s] (signed).
    segments : tuple
        The segment data, for locating crossings.
    """
    edges, h, y0, v0, vp, sigma, wd = _propagate(t, accel, slope, end_s, wk, zeta)
    seg, tau = _extrema(h, y0, v0, sigma, wd, wk)
    at_start = v0 + vp
    at_end = _speed(h, y0, v0, sigma, wd, wk) + vp
    at_ext = _speed(tau, y0[seg], v0[seg], sigma, wd, wk) + vp[seg]
    times = np.concatenate([edges[:-1], edges[1:], edges[seg] + tau])
    signed = np.concatenate([at_start, at_end, at_ext])
    order = np.argsort(times, kind="stable")
    return times[order], signed[order], (edges, y0, v0, vp, sigma, wd, wk)


@dataclass(frozen=True)
class _OneJob:
    """What :func:`_modal_input` reads of a case (its jobs), for one job alone."""

    job: Any

    @property
    def jobs(self) -> list:
        return [self.job]


def steady_bound_mhz(
    case: Case, duration_s: float, ramp_s: float = 0.0, comm_power_w: float | None = None
) -> NDArray:
    r"""The most the fleet's steady state can reach, per mode and observed area [mHz].

    Each job alone settles to a periodic response :math:`y_j(t)` of its own period; the fleet's
    steady response is their sum, so :math:`|\sum_j y_j(t)| \le \sum_j \max_t |y_j(t)|` at
    every instant (the triangle inequality), and where the periods are incommensurate the
    relative phases come arbitrarily close to any alignment, so the sum of peaks is also the
    supremum: unsynchronised jobs beat up to it, over times as long as the inverse of their
    frequency differences, which one run's last quarter need not reach. Each job's peak is the
    last quarter of its own run from ``t = 0`` over ``duration_s`` (at least 7.5 modal time
    constants at the default duration, so the start's transient has decayed to
    :math:`e^{-7.5} \approx 5.5\times10^{-4}` of itself), with the same ramps and
    communication power; how a job starts does not change its steady state.

    Returns
    -------
    numpy.ndarray
        Shape (rows,), in the order of :func:`simulate`'s rows (mode, then observed area).
    """
    import dataclasses

    study = Study.from_case(case)
    grid, fl = study.grid, study.fleet
    end = float(duration_s)
    quarter = 0.75 * end
    gains = 2.0 * math.pi * grid.nominal_frequency_hz / (2.0 * grid.equivalent_energy_j)
    peaks = np.zeros(len(grid.mode_names))  # sum over jobs of each one's steady speed peak
    for j, job in enumerate(case.jobs):
        # the job alone, started at t = 0 (how it starts does not move its steady state)
        only = {f.name: getattr(fl, f.name)[j : j + 1] for f in dataclasses.fields(fl)}
        one = dataclasses.replace(study, fleet=Fleet(**only))
        alone = job.model_copy(update={"start_s": 0.0, "phase_s": 0.0})
        t, u, du = _modal_input(one, _OneJob(alone), end, ramp_s, comm_power_w, 0.0)
        for k in range(len(grid.mode_names)):
            wk = 2.0 * math.pi * grid.frequency_hz[k]
            times, signed, segs = modal_speed(
                t, gains[k] * u[:, k], gains[k] * du[:, k], end, wk, float(grid.damping_ratio[k])
            )
            times, signed = _with_point(times, signed, segs, quarter)
            steady = times >= quarter
            peaks[k] += float(np.abs(signed[steady]).max()) if steady.any() else 0.0
    return np.array(
        [
            abs(grid.participation[k, o]) / (2.0 * math.pi) * peaks[k] * 1e3
            for k in range(len(grid.mode_names))
            for o in study.observed
        ]
    )


def planning_limit_mhz(case: Case) -> float:
    """The limit the time-domain checks hold a run to: the case's, less the largest planning
    margin any mode and observed area keeps (:mod:`advisor.margin`) [mHz].

    A run's peak is checked against one limit over every mode and area, so the least planning
    limit holds each of them; with no margin it is ``max_deviation_mhz`` itself.
    """
    from .margin import study_margins

    margins = study_margins(case, Study.from_case(case))
    if not margins.any:
        return float(case.max_deviation_mhz)
    return float(case.max_deviation_mhz) - float(np.max(margins.kept_hz)) * 1e3


def simulate(
    case: str | Path | Case,
    duration_s: float | None = None,
    plan: bool = False,
    ramp_s: float = 0.0,
    comm_power_w: float | None = None,
    soft_start_s: float = 0.0,
    soft_start_check_s: float | None = None,
    _bound: bool = True,
) -> SimulationResult:
    """Simulate the case's jobs (or the optimiser's plan) exactly; peaks per mode and area.

    Parameters
    ----------
    case : str, pathlib.Path or Case
    duration_s : float, optional
        Simulated time [s]; default ten times the slowest modal time constant or thirty of the
        longest iteration periods, at least 120 s. With many unsynchronised jobs the lines beat
        and the peak keeps growing with the run towards the envelope deviation of the screen.
    plan : bool
        Simulate the plan of :func:`advisor.optimize` instead of the request.
    ramp_s : float
        Non-ideal forcing: every transition a linear ramp of this length [s].
    comm_power_w : float, optional
        Non-ideal forcing: board power in the communication phase above idle [W per GPU].
    soft_start_s : float
        Ramp every job in over this time, cycle by cycle [s].
    soft_start_check_s : float, optional
        Where the start-up transient exceeds the limit although the steady state does not
        (``startup_violation``), the run is repeated with every job ramped in over this time
        and ``soft_start_peak_mhz`` says what the soft start leaves; by default the time is
        computed, the shortest soft start whose simulated peak stays within the limit
        (:func:`shortest_soft_start_s`), and with two jobs or more the shortest stagger of
        their starts too (:func:`shortest_stagger_s`); :func:`time_domain_check` puts both in
        words.

    A case's ``startup.stagger_s`` is folded into the jobs' ``start_s`` first
    (:func:`staggered_case`). The default duration is lengthened by ``soft_start_s``, so that
    the ramp is followed by as long a run as a start at full swing.

    Both non-ideal options lower the spectral lines: the ideal square wave is the upper bound
    the screen rests on. An uncertain mode (intervals of frequency and damping) is simulated
    at its nominal mode, the midpoint of its box (:attr:`advisor.grid.ModalGrid.frequency_hz`):
    a run is one signal of many lines, and no single mode of the box is the worst for all of
    them; the screen's per-line worst over the box is the safety figure.
    """
    case = load_case(case)
    if plan:
        case = planned_case(case)
    given = case  # its stagger, if any, not yet folded in
    case = staggered_case(case)
    study = Study.from_case(case)
    grid = study.grid
    if duration_s is None:
        duration_s = default_duration_s(case) + float(soft_start_s)
    end = float(duration_s)
    t, u, du = _modal_input(study, case, end, ramp_s, comm_power_w, soft_start_s)
    rows, traces = [], {}
    # the least planning limit (planning_limit_mhz); exactly the study's with no margin
    limit = study.limit_hz - (float(case.max_deviation_mhz) - planning_limit_mhz(case)) / 1e3
    for k, mode in enumerate(grid.mode_names):
        wk = 2.0 * math.pi * grid.frequency_hz[k]
        zeta = float(grid.damping_ratio[k])
        gain = 2.0 * math.pi * grid.nominal_frequency_hz / (2.0 * grid.equivalent_energy_j[k])
        times, signed, segs = modal_speed(t, gain * u[:, k], gain * du[:, k], end, wk, zeta)
        # the start of the last quarter is a candidate too: the steady window may open on a
        # falling flank
        quarter = 0.75 * end
        times, signed = _with_point(times, signed, segs, quarter)
        speeds = np.abs(signed)
        traces[mode] = {"time_s": times, "speed_rad_s": signed, "segments": segs}
        steady = times >= quarter
        for o in study.observed:
            b = abs(grid.participation[k, o])
            scale = b / (2.0 * math.pi)
            peak = float(speeds.max()) * scale if speeds.size else 0.0
            steady_peak = float(speeds[steady].max()) * scale if steady.any() else 0.0
            crossing = _crossing(times, speeds * scale, limit, segs, scale) if b else math.nan
            rows.append(
                {
                    "mode": mode,
                    "area": grid.area_names[o],
                    "peak_mhz": peak * 1e3,
                    "steady_peak_mhz": steady_peak * 1e3,
                    "crossing_time_s": crossing,
                }
            )
    table = pd.DataFrame(rows, columns=RESULT_COLUMNS)
    lim_mhz = limit * 1e3
    bound = table["steady_peak_mhz"].to_numpy(float)
    if _bound and len(case.jobs) > 1:
        bound = np.maximum(bound, steady_bound_mhz(case, end, ramp_s, comm_power_w))
    table["steady_bound_mhz"] = bound
    with np.errstate(divide="ignore", invalid="ignore"):
        table["startup_overshoot"] = np.where(bound > 0, table["peak_mhz"] / bound, np.nan)
    table["startup_violation"] = (table["peak_mhz"] > lim_mhz) & (bound <= lim_mhz)
    table["soft_start_s"] = math.nan
    table["soft_start_peak_mhz"] = math.nan
    stagger = (math.nan, math.nan)
    if table["startup_violation"].any() and soft_start_s == 0 and _bound:
        if soft_start_check_s:  # the soft start asked for
            soft = float(soft_start_check_s)
            again = simulate(case, end + soft, False, ramp_s, comm_power_w, soft, _bound=False)
            peaks = again.results["peak_mhz"].to_numpy()
        else:  # the shortest that keeps the run within the limit
            soft, peaks = shortest_soft_start_s(case, end, ramp_s, comm_power_w)
        table["soft_start_s"] = soft
        table["soft_start_peak_mhz"] = peaks
        if len(case.jobs) > 1:
            s_, p_ = shortest_stagger_s(given, end, ramp_s, comm_power_w)
            stagger = (s_, float(p_.max()))
    return SimulationResult(case, end, table, traces, float(soft_start_s), *stagger)


def default_duration_s(case: Case) -> float:
    """The default run [s]: ten of the slowest modal time constants, or thirty of the longest
    iteration periods, at least 120 s."""
    study = Study.from_case(case)
    taus = time_constant_s(study.grid.frequency_hz, study.grid.damping_ratio)
    longest = float(study.fleet.iteration_period_s.max())
    return float(max(120.0, 10.0 * float(np.max(taus)), 30.0 * longest))


def staggered_case(case: Case, stagger_s: float | None = None) -> Case:
    """The case with a start stagger folded into its jobs' ``start_s``.

    Job i (in the case's order, from 0) starts ``i * stagger_s`` after its own ``start_s``;
    ``stagger_s`` defaults to the case's ``startup.stagger_s`` (0 without a ``startup``
    block). The case returned has no ``startup`` block, so folding twice adds nothing.
    """
    if stagger_s is None:
        stagger_s = case.startup.stagger_s if case.startup is not None else 0.0
    if case.startup is None and stagger_s == 0:
        return case
    jobs = [
        j.model_copy(update={"start_s": j.start_s + i * float(stagger_s)})
        for i, j in enumerate(case.jobs)
    ]
    return case.model_copy(update={"jobs": jobs, "startup": None})


def together_case(case: Case) -> Case:
    """The case with every job starting at t = 0 (no stagger, every ``start_s`` 0)."""
    jobs = [j.model_copy(update={"start_s": 0.0}) for j in case.jobs]
    return case.model_copy(update={"jobs": jobs, "startup": None})


def _slowest_tau_s(case: Case) -> float:
    grid = Study.from_case(case).grid
    return float(np.max(time_constant_s(grid.frequency_hz, grid.damping_ratio)))


def _shortest(peaks_of, limit_mhz: float, from_s: float, first_s: float, cap_s: float):
    """The shortest length on the grid of :data:`REMEDY_RESOLUTION_S` above ``from_s`` whose
    run stays within the limit, by bisection on the simulation.

    ``peaks_of(x)`` simulates with length ``x`` and returns the rows' peaks [mHz]; ``from_s``
    is taken to exceed the limit (the run that asked for a remedy). The bracket is found by
    doubling from ``first_s`` up to ``cap_s``, then halved to one step: the length returned is
    simulated within the limit and one step shorter is simulated over it. The peak is not
    proven monotone in the length, so a shorter length outside the bracket may pass too; the
    length returned is never unsafe, being the one simulated. Returns ``(cap_s, its peaks)``
    when even ``cap_s`` exceeds the limit.
    """
    step = REMEDY_RESOLUTION_S
    k_lo = math.floor(from_s / step + 1e-9)
    cap = max(k_lo + 1, math.ceil(cap_s / step - 1e-9))
    k_hi = min(cap, max(k_lo + 1, math.ceil(first_s / step - 1e-9)))
    seen: dict[int, NDArray] = {}

    def peaks(k: int) -> NDArray:
        if k not in seen:
            seen[k] = np.asarray(peaks_of(round(k * step, 9)), float)
        return seen[k]

    while peaks(k_hi).max() > limit_mhz:
        if k_hi >= cap:
            return round(k_hi * step, 9), peaks(k_hi)
        k_lo, k_hi = k_hi, min(cap, 2 * k_hi)
    while k_hi - k_lo > 1:
        mid = (k_lo + k_hi) // 2
        if peaks(mid).max() <= limit_mhz:
            k_hi = mid
        else:
            k_lo = mid
    return round(k_hi * step, 9), peaks(k_hi)


def shortest_soft_start_s(
    case: Case, duration_s: float, ramp_s: float = 0.0, comm_power_w: float | None = None
) -> tuple[float, NDArray]:
    """The shortest soft start (every job's swing ramped in cycle by cycle, to
    ``(c + 1) T / soft_start_s`` of full in cycle c) whose run from rest stays within the limit.

    Bisection on the simulation (:func:`_shortest`, to :data:`REMEDY_RESOLUTION_S`), each run
    ``duration_s`` longer than its ramp, from five of the slowest modal time constants up to
    :data:`REMEDY_MAX_TAUS` of them.

    Returns
    -------
    soft_start_s : float
        The length [s] (the cap if none within it suffices).
    peaks_mhz : numpy.ndarray
        Every row's peak of the run with it [mHz], in :func:`simulate`'s order.
    """
    tau = _slowest_tau_s(case)

    def peaks_of(soft: float) -> NDArray:
        run = simulate(case, duration_s + soft, False, ramp_s, comm_power_w, soft, _bound=False)
        return run.results["peak_mhz"].to_numpy(float)

    return _shortest(peaks_of, planning_limit_mhz(case), 0.0, 5.0 * tau, REMEDY_MAX_TAUS * tau)


def shortest_stagger_s(
    case: Case, duration_s: float, ramp_s: float = 0.0, comm_power_w: float | None = None
) -> tuple[float, NDArray]:
    """The shortest stagger between consecutive jobs' starts (in the case's order, on top of
    each job's ``start_s``) whose run stays within the limit, by bisection on the simulation
    from the case's own ``startup.stagger_s`` (:func:`_shortest`), each run ``duration_s``
    longer than the last job's delay, up to :data:`REMEDY_MAX_TAUS` slowest time constants.

    A stagger is kept to a second, not to the instant of a cycle: a job that starts a fraction
    of a period later only shifts its phase against the others, which can lower the peak at
    one stagger and not at the next. So each stagger is simulated at
    :data:`STAGGER_PHASES` phases of the later jobs (job i's ``phase_s`` moved by
    ``i m / STAGGER_PHASES`` of its period, m = 0, 1, ...), and its peak is the largest: a
    sample of the phases, exhaustive for none but two jobs' relative phase on that grid.

    Returns ``(stagger_s, every row's peak with it [mHz])``, the cap if none within it suffices.
    """
    tau = _slowest_tau_s(case)
    given = case.startup.stagger_s if case.startup is not None else 0.0
    n = len(case.jobs)

    def shifted(m: int) -> Case:
        jobs = [
            j.model_copy(
                update={
                    "phase_s": j.phase_s + (i * m / STAGGER_PHASES % 1.0) * j.requested_period_s
                }
            )
            for i, j in enumerate(case.jobs)
        ]
        return case.model_copy(update={"jobs": jobs})

    phased = [shifted(m) for m in range(STAGGER_PHASES)]

    def peaks_of(stagger: float) -> NDArray:
        peaks = [
            simulate(
                staggered_case(c, stagger), duration_s + (n - 1) * stagger, False, ramp_s,
                comm_power_w, 0.0, _bound=False,
            ).results["peak_mhz"].to_numpy(float)
            for c in phased
        ]  # fmt: skip
        return np.max(peaks, axis=0)

    first = max(2.0 * given, tau)
    return _shortest(peaks_of, planning_limit_mhz(case), given, first, REMEDY_MAX_TAUS * tau)


def soft_start_lost_s(period_s: float, soft_start_s: float) -> float:
    r"""Seconds of full compute a job loses per start to a soft start [s].

    In cycle c of the ramp the job runs at :math:`a_c = \min(1, (c+1)T/S)` of its swing (its
    compute taken to scale with the power above its floor), so it loses
    :math:`\sum_c T (1 - a_c)`; for S a whole number m of periods that is
    :math:`T (m - 1) / 2`, about half the ramp.
    """
    if soft_start_s <= 0:
        return 0.0
    c = np.arange(math.ceil(soft_start_s / period_s) + 1)
    share = np.minimum(1.0, (c + 1) * period_s / soft_start_s)
    return float(np.sum(period_s * (1.0 - share)))


@dataclass(frozen=True)
class TimeDomainCheck:
    """What a simulation from rest says beyond the steady-state screen, in one place.

    Attributes
    ----------
    limit_mhz : float
        The case's limit [mHz].
    peak_mhz : float
        The largest peak of the run over every mode and observed area [mHz].
    mode, area : str
        The row of that peak.
    crossing_time_s : float
        When that row first exceeds the limit [s] (``nan`` if never).
    steady_exceeds : bool
        Some row's steady state exceeds the limit: in the run's last quarter, or in its bound
        (``steady_bound_mhz``: the jobs' own steady peaks added, which unsynchronised jobs beat
        up to).
    startup_exceeds : bool
        Some row exceeds the limit only while starting (``startup_violation``).
    soft_start_s : float
        Length of the soft start the run was repeated with [s] (``nan`` if it was not).
    soft_start_peak_mhz : float
        The largest peak of that repeated run over every row [mHz] (``nan`` if not run).
    started_soft_s : float
        The soft start the run itself had [s] (0: from rest at full swing).
    steady_bound_mhz, steady_bound_mode, steady_bound_area : float, str, str
        The largest steady bound over the rows [mHz] and its row.
    stagger_s, stagger_peak_mhz : float
        The shortest stagger between consecutive jobs' starts that keeps the run within the
        limit, and the run's peak with it [mHz] (``nan``: not sought; see
        :attr:`SimulationResult.stagger_s`).
    at_midpoint : bool
        The case has uncertain modes (intervals): the run is at their midpoints, and a run within
        the limit there says nothing of the rest of the box, which the screen holds.
    """

    limit_mhz: float
    peak_mhz: float
    mode: str
    area: str
    crossing_time_s: float
    steady_exceeds: bool
    startup_exceeds: bool
    soft_start_s: float
    soft_start_peak_mhz: float
    started_soft_s: float = 0.0
    steady_bound_mhz: float = 0.0
    steady_bound_mode: str = ""
    steady_bound_area: str = ""
    stagger_s: float = math.nan
    stagger_peak_mhz: float = math.nan
    at_midpoint: bool = False

    @property
    def exceeds(self) -> bool:
        """The run from rest exceeds the limit somewhere (the verdict must not be green)."""
        return self.steady_exceeds or self.startup_exceeds

    @property
    def soft_start_suffices(self) -> bool:
        """Only the start-up exceeds, and the soft start tried brings every row within."""
        return (
            self.startup_exceeds
            and not self.steady_exceeds
            and math.isfinite(self.soft_start_peak_mhz)
            and self.soft_start_peak_mhz <= self.limit_mhz
        )

    @property
    def stagger_suffices(self) -> bool:
        """Only the start-up exceeds, and the stagger found brings every row within."""
        return (
            self.startup_exceeds
            and not self.steady_exceeds
            and math.isfinite(self.stagger_peak_mhz)
            and self.stagger_peak_mhz <= self.limit_mhz
        )

    def _stagger_text(self) -> str:
        return (
            f"start the jobs {self.stagger_s:g} s apart in the case's order (simulated, the "
            f"peak is then {self.stagger_peak_mhz:.2f} mHz)"
        )

    def _fixes(self) -> str:
        """The start-up remedies that suffice, in words ("" when none does)."""
        fixes = []
        if self.soft_start_suffices:
            fixes.append(f"start every job with {self._soft_start_text()}")
        if self.stagger_suffices:
            fixes.append(self._stagger_text())
        return ", or ".join(fixes)

    @property
    def size_share(self) -> float:
        """The share of every job's GPUs at which the run from rest peaks at the limit [-].

        The response is linear in the sizes, so scaling every job by
        ``limit_mhz / peak_mhz`` scales every peak to at most the limit (floored to 0.1 %).
        """
        most = max(self.peak_mhz, self.steady_bound_mhz)
        if most <= 0:
            return 1.0
        return math.floor(1000.0 * self.limit_mhz / most) / 1000.0

    def _soft_start_text(self) -> str:
        return (
            f"a soft start over {self.soft_start_s:g} s (its power swing ramped in cycle by "
            f"cycle; simulated, the peak is then {self.soft_start_peak_mhz:.2f} mHz)"
        )

    def remedy(self) -> str:
        """The change that removes the excess, in words ("" when nothing exceeds)."""
        if not self.exceeds:
            return ""
        smaller = (
            f"run every job at no more than {100 * self.size_share:.1f} % of its GPUs "
            "(the response is linear in the sizes)"
        )
        if self._fixes():
            return self._fixes()
        if self.startup_exceeds and not self.steady_exceeds and self.started_soft_s > 0:
            return (
                f"start with a soft start longer than {self.started_soft_s:g} s, checked with "
                f"advisor simulate --soft-start, or {smaller}"
            )
        if self.startup_exceeds and not self.steady_exceeds:
            return (
                f"a soft start over {self.soft_start_s:g} s is not enough (it still peaks at "
                f"{self.soft_start_peak_mhz:.2f} mHz); start with a longer one, checked with "
                f"advisor simulate --soft-start, or {smaller}"
            )
        return smaller

    def sentence(self) -> str:
        """The time-domain verdict in one sentence, the same in the report and the terminal."""
        said = self._sentence()
        if self.at_midpoint:
            said += (
                " (simulated at the midpoint of the uncertain modes; the screen and the plan "
                "hold the whole box)"
            )
        return said

    def _sentence(self) -> str:
        where = (
            f"{self.peak_mhz:.2f} mHz against {self.limit_mhz:g} mHz on {self.mode} at "
            f"{self.area}"
            + (
                f", first at {self.crossing_time_s:.1f} s"
                if math.isfinite(self.crossing_time_s)
                else ""
            )
        )
        if not self.exceeds:
            start = (
                f"with a soft start over {self.started_soft_s:g} s"
                if self.started_soft_s > 0
                else "from rest"
            )
            bound = (
                f"; its steady state reaches at most {self.steady_bound_mhz:.2f} mHz, each "
                "job's own peak added"
                if self.steady_bound_mhz > self.peak_mhz
                else ""
            )
            return (
                f"the simulation {start} stays within the limit (peak {self.peak_mhz:.2f} mHz "
                f"against {self.limit_mhz:g} mHz{bound})"
            )
        if self.steady_exceeds and self.steady_bound_mhz > self.limit_mhz >= self.peak_mhz:
            return (
                f"the simulation stays within the limit (peak {self.peak_mhz:.2f} mHz), but the "
                f"jobs' steady responses reach {self.steady_bound_mhz:.2f} mHz against "
                f"{self.limit_mhz:g} mHz on {self.steady_bound_mode} at "
                f"{self.steady_bound_area} when their phases align (each job's own steady peak, "
                f"added; unsynchronised jobs beat up to it): {self.remedy()}"
            )
        if self.steady_exceeds:
            return f"the simulated steady state exceeds the limit ({where}): {self.remedy()}"
        if self.soft_start_suffices or self.stagger_suffices:
            fixes = self._fixes().replace("start every job with", "every job is started with")
            fixes = fixes.replace("start the jobs", "the jobs are started")
            return (
                f"steady state within the limit; start-up from rest exceeds it ({where}) unless "
                f"{fixes}"
            )
        start = (
            f"start-up with a soft start over {self.started_soft_s:g} s"
            if self.started_soft_s > 0
            else "start-up from rest"
        )
        return f"steady state within the limit; {start} exceeds it ({where}): {self.remedy()}"

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (non-finite numbers as None), with the sentence and the remedy."""
        out: dict[str, Any] = {}
        for key in self.__dataclass_fields__:
            v = getattr(self, key)
            out[key] = None if isinstance(v, float) and not math.isfinite(v) else v
        out["exceeds"] = self.exceeds
        out["soft_start_suffices"] = self.soft_start_suffices
        out["stagger_suffices"] = self.stagger_suffices
        out["sentence"] = self.sentence()
        out["remedy"] = self.remedy()
        return out


def time_domain_check(sim: SimulationResult) -> TimeDomainCheck:
    """The one decision of whether a simulation from rest exceeds the limit, and what fixes it.

    Every place that states a verdict (the report's banners and assumptions, the optimiser's
    instructions, ``advisor simulate`` and ``advisor optimize``) words it from this.
    """
    limit_mhz = planning_limit_mhz(sim.case)
    res = sim.results
    i = int(res["peak_mhz"].to_numpy().argmax())
    worst = res.iloc[i]
    bound_row = res.iloc[int(res["steady_bound_mhz"].to_numpy().argmax())]
    soft = res["soft_start_peak_mhz"].to_numpy(float)
    ran = np.isfinite(soft)
    return TimeDomainCheck(
        limit_mhz=limit_mhz,
        peak_mhz=float(worst["peak_mhz"]),
        mode=str(worst["mode"]),
        area=str(worst["area"]),
        crossing_time_s=float(worst["crossing_time_s"]),
        steady_exceeds=bool(
            ((res["steady_peak_mhz"] > limit_mhz) | (res["steady_bound_mhz"] > limit_mhz)).any()
        ),
        startup_exceeds=bool(res["startup_violation"].any()),
        soft_start_s=float(res["soft_start_s"].max()) if ran.any() else math.nan,
        soft_start_peak_mhz=float(soft[ran].max()) if ran.any() else math.nan,
        started_soft_s=float(sim.started_soft_s),
        steady_bound_mhz=float(bound_row["steady_bound_mhz"]),
        steady_bound_mode=str(bound_row["mode"]),
        steady_bound_area=str(bound_row["area"]),
        stagger_s=float(sim.stagger_s),
        stagger_peak_mhz=float(sim.stagger_peak_mhz),
        at_midpoint=any(getattr(m, "uncertain", False) for m in sim.case.modes),
    )


#: Columns of :func:`stop_check`.
STOP_COLUMNS = [
    "job",
    "mode",
    "area",
    "stop_s",
    "peak_mhz",
    "bound_mhz",
    "before_peak_mhz",
    "exceeds",
]

#: Instants per period at which a job's stop is sampled for :func:`stop_check`'s bound.
STOP_SAMPLES = 512

#: Up to this many jobs :func:`stop_check` also simulates each stop in the whole fleet (one run
#: per job: 7.9 s for 100 jobs on the shared machine); beyond, the bound alone [jobs].
STOP_SIMULATED_JOBS = 20


def _free_amplitudes(t, u, du, end_s, wk, zeta, times):
    r"""Per instant, the amplitude of the free oscillation a stop there would leave [rad/s].

    At a stop the job's forcing vanishes and its state :math:`(\delta, \dot\delta)` decays
    freely, :math:`\dot\delta(\tau) = e^{-\sigma\tau}(v\cos\omega_d\tau
    - \frac{\omega_k^2\delta + \sigma v}{\omega_d}\sin\omega_d\tau)`, so
    :math:`|\dot\delta| \le \sqrt{v^2 + ((\omega_k^2\delta + \sigma v)/\omega_d)^2}`
    (Cauchy-Schwarz). ``t, u, du`` the forcing's breakpoints, value and slope [rad/s², rad/s³].
    """
    edges, _, y0, v0, vp, sigma, wd = _propagate(t, u, du, end_s, wk, zeta)
    w2 = wk * wk
    dp0 = u / w2 - 2.0 * sigma * du / (w2 * w2)
    i = np.clip(np.searchsorted(edges, times, side="right") - 1, 0, y0.size - 1)
    tau = times - edges[i]
    z0 = (v0[i] + sigma * y0[i]) + 1j * wd * y0[i]  # z = v_h - conj(p) y
    z = np.exp(complex(-sigma, wd) * tau) * z0
    y = z.imag / wd + dp0[i] + vp[i] * tau
    v = z.real - sigma * (z.imag / wd) + vp[i]
    return np.sqrt(v * v + ((w2 * y + sigma * v) / wd) ** 2)


def stop_check(
    case: str | Path | Case,
    after_s: float | None = None,
    ramp_s: float = 0.0,
    comm_power_w: float | None = None,
) -> pd.DataFrame:
    r"""Each job stopping at once in steady state (a crash, the end of its run, a checkpoint
    pause: its swing and its mean load gone in one step), simulated exactly.

    The jobs start as the case says (its stagger folded in) and run until the last start plus
    the default duration (:func:`default_duration_s`, at least ten of the slowest modal time
    constants: the start's transient has decayed to :math:`e^{-10}` of itself); there job j
    alone stops, the others run on for ``after_s`` more (default half the default duration).

    Returns
    -------
    pandas.DataFrame
        One row per job, mode and observed area (:data:`STOP_COLUMNS`): ``stop_s`` the instant
        [s], ``peak_mhz`` the largest :math:`|\Delta f|` from the stop to the end,
        ``before_peak_mhz`` the largest over the quarter of the run before the stop (the steady
        state the stop leaves), ``bound_mhz`` the most a stop at any instant of the cycles can
        give, and ``exceeds`` whether that bound is over the limit.

    The simulated stop is one instant of the cycles; the peak after a stop moves with it (27.4
    to 44.8 mHz over eight instants of the zero-margin job's 1.75 s cycle). So ``bound_mhz``
    bounds every instant: after the stop the others run on, at most their own steady peaks
    added (:func:`steady_bound_mhz`'s triangle inequality), and the stopped job's state decays
    freely, at most the amplitude :func:`_free_amplitudes` gives it, largest over its steady
    cycle (sampled at :data:`STOP_SAMPLES` instants of it). With more than
    :data:`STOP_SIMULATED_JOBS` jobs only the bound is computed (``peak_mhz`` and
    ``before_peak_mhz`` ``nan``).
    """
    case = staggered_case(load_case(case))
    study = Study.from_case(case)
    grid = study.grid
    settle = default_duration_s(case)
    stop = max(j.start_s for j in case.jobs) + settle
    end = stop + (0.5 * settle if after_s is None else float(after_s))
    limit = planning_limit_mhz(case)
    gains = 2.0 * math.pi * grid.nominal_frequency_hz / (2.0 * grid.equivalent_energy_j)
    own, free = _own_steady(case, study, settle, ramp_s, comm_power_w)
    rows = []
    each = len(case.jobs) <= STOP_SIMULATED_JOBS
    for j, job in enumerate(case.jobs):
        if each:
            t, u, du = _modal_input(study, case, end, ramp_s, comm_power_w, 0.0, stops={j: stop})
        for k, mode in enumerate(grid.mode_names):
            if each:
                wk = 2.0 * math.pi * grid.frequency_hz[k]
                zeta = float(grid.damping_ratio[k])
                times, signed, segs = modal_speed(
                    t, gains[k] * u[:, k], gains[k] * du[:, k], end, wk, zeta
                )
                for at in (0.75 * stop, stop):
                    times, signed = _with_point(times, signed, segs, at)
                speeds = np.abs(signed)
                after = times >= stop
                before = (times >= 0.75 * stop) & (times <= stop)
            for o in study.observed:
                scale = abs(grid.participation[k, o]) / (2.0 * math.pi) * 1e3
                peak = float(speeds[after].max()) * scale if each else math.nan
                bound = (own[:, k].sum() - own[j, k] + free[j, k]) * scale
                bound = max(bound, peak) if each else bound
                rows.append(
                    {
                        "job": job.name,
                        "mode": mode,
                        "area": grid.area_names[o],
                        "stop_s": stop,
                        "peak_mhz": peak,
                        "bound_mhz": bound,
                        "before_peak_mhz": (
                            float(speeds[before].max()) * scale if each else math.nan
                        ),
                        "exceeds": bound > limit,
                    }
                )
    return pd.DataFrame(rows, columns=STOP_COLUMNS)


def _own_steady(case: Case, study: Study, duration_s: float, ramp_s, comm_power_w):
    """Per job and mode, alone from t = 0: its steady speed peak (the last quarter of its run)
    and the largest free amplitude a stop in its last cycle leaves (:func:`_free_amplitudes`),
    both [rad/s], shape (J, K)."""
    import dataclasses

    grid, fl = study.grid, study.fleet
    end = float(duration_s)
    gains = 2.0 * math.pi * grid.nominal_frequency_hz / (2.0 * grid.equivalent_energy_j)
    k_n = len(grid.mode_names)
    own, free = np.zeros((len(case.jobs), k_n)), np.zeros((len(case.jobs), k_n))
    for j, job in enumerate(case.jobs):
        only = {f.name: getattr(fl, f.name)[j : j + 1] for f in dataclasses.fields(fl)}
        one = dataclasses.replace(study, fleet=Fleet(**only))
        alone = job.model_copy(update={"start_s": 0.0, "phase_s": 0.0})
        t, u, du = _modal_input(one, _OneJob(alone), end, ramp_s, comm_power_w, 0.0)
        period = float(fl.iteration_period_s[j])
        cycle = end - period * (1.0 + np.arange(STOP_SAMPLES) / STOP_SAMPLES)
        for k in range(k_n):
            wk = 2.0 * math.pi * grid.frequency_hz[k]
            zeta = float(grid.damping_ratio[k])
            a, r = gains[k] * u[:, k], gains[k] * du[:, k]
            times, signed, segs = modal_speed(t, a, r, end, wk, zeta)
            times, signed = _with_point(times, signed, segs, 0.75 * end)
            own[j, k] = float(np.abs(signed[times >= 0.75 * end]).max())
            free[j, k] = float(_free_amplitudes(t, a, r, end, wk, zeta, cycle).max())
    return own, free


def stops_summary(table: pd.DataFrame) -> list[dict[str, Any]]:
    """Per job, the row of :func:`stop_check` with the largest bound after its stop (JSON)."""
    out = []
    for _, rows in table.groupby("job", sort=False):
        r = rows.iloc[int(rows["bound_mhz"].to_numpy().argmax())]
        out.append(
            {
                "job": str(r["job"]),
                "mode": str(r["mode"]),
                "area": str(r["area"]),
                "stop_s": float(r["stop_s"]),
                "peak_mhz": float(r["peak_mhz"]),
                "bound_mhz": float(r["bound_mhz"]),
                "before_peak_mhz": float(r["before_peak_mhz"]),
                "exceeds": bool(r["exceeds"]),
            }
        )
    return out


def startup_runs(case: Case, sim: SimulationResult) -> dict[str, Any]:
    """The start-up of ``case`` (as ``sim`` ran it, its stagger folded in) beside every job
    starting together at t = 0, in JSON form.

    Keys: ``stagger_s`` (the case's ``startup.stagger_s``, 0 without it), ``as_given_peak_mhz``
    (``sim``'s largest peak), ``together_peak_mhz`` (the run with every job at t = 0: ``sim``
    itself where no job starts late), ``together_exceeds`` and ``limit_mhz``.
    """
    limit = planning_limit_mhz(case)
    staggered = case.startup is not None and case.startup.stagger_s > 0
    late = staggered or any(j.start_s > 0 for j in case.jobs)
    peak = float(sim.results["peak_mhz"].max())
    together = peak
    if late:
        run = simulate(together_case(case), sim.duration_s, _bound=False)
        together = float(run.results["peak_mhz"].max())
    return {
        "stagger_s": float(case.startup.stagger_s) if case.startup is not None else 0.0,
        "as_given_peak_mhz": peak,
        "together_peak_mhz": together,
        "together_exceeds": together > limit,
        "limit_mhz": limit,
    }


def _with_point(times: NDArray, speed: NDArray, segs: tuple, at_s: float):
    """The candidate points with the speed at ``at_s`` added, in order."""
    edges, y0, v0, vp, sigma, wd, wk = segs
    if at_s < edges[0]:
        value = 0.0
    else:
        i = int(min(max(np.searchsorted(edges, at_s, side="right") - 1, 0), y0.size - 1))
        tau = np.array([at_s - edges[i]])
        value = float(_speed(tau, y0[i], v0[i], sigma, wd, wk)[0] + vp[i])
    k = int(np.searchsorted(times, at_s))
    return np.insert(times, k, at_s), np.insert(speed, k, value)


def _crossing(times, dev, limit, segs, scale) -> float:
    """First instant |Δf| exceeds the limit: bracketed between candidate points, then brentq."""
    edges, y0, v0, vp, sigma, wd, wk = segs
    over = np.flatnonzero(dev > limit)
    if over.size == 0:
        return math.nan
    i = int(over[0])
    if i == 0:
        return float(times[0])
    lo, hi = float(times[i - 1]), float(times[i])
    # consecutive candidates never straddle a breakpoint (every breakpoint is a candidate)
    seg = int(np.searchsorted(edges, lo, side="right") - 1)
    seg = min(max(seg, 0), y0.size - 1)

    def f(t: float) -> float:
        tau = np.array([t - edges[seg]])
        v = _speed(tau, y0[seg], v0[seg], sigma, wd, wk)[0] + vp[seg]
        return float(abs(v) * scale) - limit

    if f(lo) > 0:
        return lo
    return float(brentq(f, lo, hi, xtol=1e-9))


def planned_case(case: Case, result=None, plan: pd.DataFrame | None = None) -> Case:
    """The case with every job at the optimiser's planned site, schedule and size.

    ``result`` is an :class:`~advisor.optimizer.OptimizeResult` of this case, if one is at hand,
    or ``plan`` its plan table (one row per job, in the case's order: ``n_gpu``,
    ``iteration_period_s``, ``duty`` and, where the plan placed jobs, ``site``); otherwise the
    case is optimised here. Jobs planned at 0 GPUs are left out.
    """
    from .case import case_from_dict
    from .optimizer import optimize

    if plan is None:
        if result is None:
            result = optimize(case)
        if result.plan.empty:
            msg = f"no plan to simulate: the optimiser ended {result.status}"
            raise ValueError(msg)
        plan = result.plan
    data = case.model_dump()
    jobs = []
    for job, row in zip(data["jobs"], plan.itertuples(index=False), strict=True):
        if row.n_gpu == 0:
            continue
        jobs.append(
            dict(
                job,
                gpus=int(row.n_gpu),
                site=getattr(row, "site", job["site"]),  # where the plan placed it
                sites=None,
                iteration_period_s=float(row.iteration_period_s),
                duty=float(row.duty),
                schedule=None,
                min_gpus=None,
            )
        )
    data["jobs"] = jobs
    return case_from_dict(data, case.source)
