r"""Benchmark of the time-domain simulation against the baselines a user would write.

What is measured
----------------
For each fleet size N (default 1, 10 and 100 jobs) the case is the synthetic fleet of
``benchmarks/make_fleet.py`` (``fleet_case(N, seed)``: four areas, three modes, every area
observed), built with :func:`advisor.case.case_from_dict`. Jobs are drawn one after another, so
N = 1 is the first job of the larger fleets. Each job is an ideal square wave from t = 0. Every
method simulates the same ``--duration`` (default 60 s) from rest, in the same process; each
is timed with :func:`time.perf_counter`, garbage collection off, best of ``--repeats`` /
``--ivp-repeats`` (default 3).

*Advisor.* ``advisor.simulate.simulate(case, duration_s=--duration)``: everything the call
does (the input, every mode, the peaks, the crossings, ``steady_bound_mhz`` and, where the
start-up is flagged, the soft-start re-run). It is timed again with the private flag
``_bound=False``, which leaves out ``steady_bound_mhz`` (each job's own steady peak, which no
baseline computes); its peaks must equal the full call's to 1e-12 ("core").

*Baselines*, all on the ODE of the module docstring of :mod:`advisor.simulate`,

.. math::

    \ddot\delta_k + 2\zeta_k\omega_k\dot\delta_k + \omega_k^2\delta_k
    = \frac{\omega_s}{2E_{\mathrm{eq},k}} \sum_j b_{k,\mathrm{site}(j)} N_j\,
      \Delta P_j\, s_j(t),

with the square waves and switching instants computed here, independently of the package, and
each mode's peak :math:`\max_t|\dot\delta_k|`:

``ivp_restarted``
    :func:`scipy.integrate.solve_ivp` (``--method``, default DOP853, rtol 1e-8, atol 1e-12
    times each state's static scale), all K modes as one system of 2K states, restarted at every
    switching instant with the state carried across (as ``reference_peak`` in
    ``tests/test_simulate.py``); ``--points`` (50) dense-output samples per segment.
``ivp_events``
    One solve_ivp call over the whole run, same tolerances, the forcing looked up on its segment
    in the right-hand side (not restarted at the switches); an event per mode at zero
    acceleration finds the speed's turning points, and ``t_eval`` at the switching instants
    catches the kinks.
``lsim_dt…``
    :func:`scipy.signal.lsim` of each mode's transfer function :math:`s/(s^2 + 2\zeta\omega s +
    \omega^2)` (forcing to speed) on the grid ``0, dt, …, duration`` (``--grid-dt``, default 1 ms
    and 0.1 ms), the square waves sampled on the grid and interpolated linearly (lsim's
    default); the peak is the largest sample.
``expm_dt…``
    Matrix-exponential stepping: :func:`scipy.linalg.expm` of the augmented 2K-state system once
    (zero-order hold over one step), then a Python loop over the steps, the input of each step
    the square waves at its midpoint; the peak is the largest sample.

*Accuracy.* The exact peak is the advisor's ``peak_mhz`` (closed-form extrema on every
segment). It is checked against ``ivp_restarted`` first: every (mode, observed area) row must
agree to 0.5 %, sampled and refined (the best sample polished by a bounded scalar search on the
dense output); rows that no job reaches must be 0 on both sides; the reference input must have
as many segments as the package's breakpoints (:func:`advisor.simulate.job_breakpoints`). A
failed check raises ``AssertionError`` after the JSON is written. Each baseline's error is then
the largest :math:`|\mathrm{peak}/\mathrm{exact} - 1|` over the rows.

*Ratio.* A baseline's wall time over the advisor's (``ratio``) and over the core's
(``ratio_to_core``), same duration, same process.

How to run
----------
From the repository root, with the package installed::

    python benchmarks/bench_simulate.py
    python benchmarks/bench_simulate.py --jobs 1 10 --duration 30 --grid-dt 1e-3 \
        --out /tmp/simulate.json

Options: ``--jobs`` (default 1 10 100), ``--duration`` (every method, default 60 s),
``--grid-dt`` (lsim and expm steps, default 1e-3 1e-4 s), ``--repeats`` (advisor, default 3),
``--ivp-repeats`` (every baseline, default 3), ``--method`` (RK45 or DOP853, default DOP853),
``--points`` (samples per segment, default 50), ``--seed`` (default 0), ``--out`` (default
``benchmarks/results/simulate.json``). The JSON holds the machine facts, the load average before
and after, the settings and, for each N, the segments, the advisor's wall times, every
baseline's wall time, ratios and peak error, and the peak check row by row. A table is printed.
"""

from __future__ import annotations

import argparse
import datetime as dt
import gc
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from machine import machine_facts
from make_fleet import fleet_case
from numpy.typing import NDArray
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.optimize import minimize_scalar
from scipy.signal import lsim

from advisor.case import Case, case_from_dict
from advisor.coefficients import Study
from advisor.simulate import job_breakpoints, simulate

DEFAULT_JOBS = (1, 10, 100)
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "simulate.json"
#: The reference peak must agree with the advisor's to this relative tolerance.
PEAK_RTOL = 5e-3
#: solve_ivp's relative tolerance, and its absolute one as a fraction of each state's scale.
IVP_RTOL = 1e-8
IVP_ATOL_FRACTION = 1e-12

R = TypeVar("R")


# ---- timing -----------------------------------------------------------------------------------
def best_of(fn: Callable[[], R], repeats: int) -> tuple[float, list[float], R]:
    """Best wall time of ``repeats`` calls of ``fn`` [s], all of them, and the last result."""
    walls = []
    result: Any = None
    enabled = gc.isenabled()
    for _ in range(repeats):
        result = None
        gc.collect()
        gc.disable()
        try:
            start = time.perf_counter()
            result = fn()
            walls.append(time.perf_counter() - start)
        finally:
            if enabled:
                gc.enable()
    return min(walls), walls, result


# ---- the reference input ----------------------------------------------------------------------
def job_switches(
    period_s: float, duty: float, start_s: float, phase_s: float, end_s: float
) -> NDArray:
    """The instants in [start, end) where one job's square wave switches, ``start_s`` first.

    At ``start_s`` the job is ``phase_s`` into its cycle. It computes for ``duty * period_s``
    from the start of each cycle and idles for the rest.
    """
    if end_s <= start_s:
        return np.empty(0)
    p = phase_s % period_s
    cycle0 = start_s - p
    n = math.ceil((end_s - cycle0) / period_s) + 1
    ons = cycle0 + np.arange(n) * period_s
    edges = np.concatenate([ons, ons + duty * period_s])
    edges = edges[(edges > start_s) & (edges < end_s)]
    return np.concatenate([[start_s], np.sort(edges)])


def job_level(t: NDArray, period_s: float, duty: float, start_s: float, phase_s: float) -> NDArray:
    """The square wave s_j(t): 1 computing, 0 idle (and idle before the start)."""
    into = np.mod(t - start_s + phase_s, period_s)
    return ((t >= start_s) & (into < duty * period_s)).astype(float)


@dataclass(frozen=True)
class ModalInput:
    """Every mode's piecewise-constant forcing, independently of the package.

    Attributes
    ----------
    edges : numpy.ndarray
        Switching instants and the end (S + 1) [s].
    force : numpy.ndarray
        (S, K) forcing on each segment :math:`\\omega_s/(2E_\\mathrm{eq}) \\sum_j b N \\Delta P s_j`
        [rad/s²].
    omega, zeta : numpy.ndarray
        (K,) modal angular frequency [rad/s] and damping ratio [-].
    observe : numpy.ndarray
        (K, O) :math:`|b_{ko}|/2\\pi`: the speed [rad/s] to the deviation in area o [Hz].
    modes, areas : tuple of str
        Names of the modes and observed areas.
    """

    edges: NDArray
    force: NDArray
    omega: NDArray
    zeta: NDArray
    observe: NDArray
    modes: tuple[str, ...]
    areas: tuple[str, ...]


def switching_edges(case: Case, end_s: float) -> NDArray:
    """The union of every job's switching instants in [0, end), and the end."""
    fl = Study.from_case(case).fleet
    switches = [
        job_switches(fl.iteration_period_s[j], fl.duty[j], job.start_s, job.phase_s, end_s)
        for j, job in enumerate(case.jobs)
    ]
    return np.unique(np.concatenate([*switches, [end_s]]))


def reference_input(case: Case, end_s: float) -> ModalInput:
    """The forcing of every mode on every segment between switching instants."""
    study = Study.from_case(case)
    g, fl = study.grid, study.fleet
    edges = switching_edges(case, end_s)
    mid = 0.5 * (edges[:-1] + edges[1:])
    levels = np.column_stack(
        [
            job_level(mid, fl.iteration_period_s[j], fl.duty[j], job.start_s, job.phase_s)
            for j, job in enumerate(case.jobs)
        ]
    )  # (S, J)
    gain = 2.0 * math.pi * g.nominal_frequency_hz / (2.0 * g.equivalent_energy_j)  # (K,)
    b = g.participation[:, fl.area_index]  # (K, J)
    weight = gain[:, None] * b * (fl.n_gpu * fl.swing_w)[None, :]  # (K, J) [rad/s² per level]
    return ModalInput(
        edges=edges,
        force=levels @ weight.T,
        omega=2.0 * math.pi * np.asarray(g.frequency_hz, float),
        zeta=np.asarray(g.damping_ratio, float),
        observe=np.abs(g.participation[:, study.observed]) / (2.0 * math.pi),
        modes=tuple(g.mode_names),
        areas=tuple(g.area_names[o] for o in study.observed),
    )


def package_segments(case: Case, end_s: float) -> int:
    """Segments of the package's input: its distinct breakpoints, from each to the next or end."""
    fl = Study.from_case(case).fleet
    times = [
        job_breakpoints(
            fl.iteration_period_s[j],
            fl.duty[j],
            job.start_s,
            job.phase_s,
            end_s,
            fl.n_gpu[j] * fl.swing_w[j],
        )[0]
        for j, job in enumerate(case.jobs)
    ]
    return int(np.unique(np.concatenate(times)).size)


# ---- the reference integration ----------------------------------------------------------------
@dataclass
class IvpRun:
    """What one reference run found: peaks per mode and the solver's work."""

    peak_speed: NDArray  # (K,) largest sampled |speed| [rad/s]
    best: list[tuple[Any, float, float] | None]  # per mode: (dense output, bracket) of the peak
    nfev: int
    steps: int


def integrate(inp: ModalInput, method: str, points: int) -> IvpRun:
    """Integrate every mode over every segment with solve_ivp; sample each segment's speed."""
    k = inp.omega.size
    w2 = inp.omega**2
    damp = 2.0 * inp.zeta * inp.omega
    scale = np.abs(inp.force).max(axis=0) if inp.force.size else np.zeros(k)
    atol = IVP_ATOL_FRACTION * np.concatenate([scale / w2, scale / inp.omega])
    atol = np.maximum(atol, 1e-300)  # a mode no job reaches stays at exactly 0
    x = np.zeros(2 * k)  # displacements, then speeds; at rest before the first instant
    peak = np.zeros(k)
    best: list[tuple[Any, float, float] | None] = [None] * k
    nfev = steps = 0
    edges = inp.edges.tolist()
    for i in range(len(edges) - 1):
        a, c = edges[i], edges[i + 1]
        f = inp.force[i]

        def rhs(_t: float, y: NDArray, f: NDArray = f) -> NDArray:
            d, v = y[:k], y[k:]
            return np.concatenate([v, f - damp * v - w2 * d])

        sol = solve_ivp(rhs, (a, c), x, method=method, rtol=IVP_RTOL, atol=atol, dense_output=True)
        if not sol.success:
            msg = f"solve_ivp failed on [{a}, {c}]: {sol.message}"
            raise RuntimeError(msg)
        nfev += sol.nfev
        steps += sol.t.size - 1
        tt = np.linspace(a, c, points)
        v = np.abs(sol.sol(tt)[k:])  # (K, points)
        at = v.argmax(axis=1)
        top = v[np.arange(k), at]
        for m in np.flatnonzero(top > peak):
            j = int(at[m])
            best[m] = (sol.sol, float(tt[max(j - 1, 0)]), float(tt[min(j + 1, points - 1)]))
        peak = np.maximum(peak, top)
        x = sol.y[:, -1]
    return IvpRun(peak, best, nfev, steps)


def refined_peak(run: IvpRun, k: int) -> float:
    """Mode k's peak |speed|, polished on the dense output between the best sample's neighbours."""
    found = run.best[k]
    if found is None:
        return 0.0
    sol, lo, hi = found
    n = run.peak_speed.size
    res = minimize_scalar(
        lambda t: -abs(float(sol(t)[n + k])),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-10 * max(1.0, hi)},
    )
    return max(float(run.peak_speed[k]), -float(res.fun))


# ---- the baselines a user would write ---------------------------------------------------------
def grid_forcing(case: Case, inp: ModalInput, t: NDArray) -> NDArray:
    """Every mode's forcing sampled at the instants ``t``: (len(t), K) [rad/s²]."""
    study = Study.from_case(case)
    g, fl = study.grid, study.fleet
    levels = np.column_stack(
        [
            job_level(t, fl.iteration_period_s[j], fl.duty[j], job.start_s, job.phase_s)
            for j, job in enumerate(case.jobs)
        ]
    )  # (P, J)
    gain = 2.0 * math.pi * g.nominal_frequency_hz / (2.0 * g.equivalent_energy_j)
    weight = gain[:, None] * g.participation[:, fl.area_index] * (fl.n_gpu * fl.swing_w)[None, :]
    return levels @ weight.T


def lsim_peaks(case: Case, inp: ModalInput, end_s: float, dt_s: float) -> NDArray:
    r"""Peak |speed| per mode [rad/s] by ``scipy.signal.lsim`` of each mode's transfer function.

    The transfer function from the forcing to the speed is :math:`s/(s^2 + 2\zeta\omega s +
    \omega^2)`; the input is the square waves sampled on the grid ``0, dt, ..., end`` and
    interpolated linearly between samples (lsim's default); the peak is the largest sample.
    """
    t = np.arange(0.0, end_s + 0.5 * dt_s, dt_s)
    u = grid_forcing(case, inp, t)
    peak = np.zeros(inp.omega.size)
    for k, (w, z) in enumerate(zip(inp.omega, inp.zeta, strict=True)):
        if not np.any(u[:, k]):
            continue
        _, y, _ = lsim(([1.0, 0.0], [1.0, 2.0 * z * w, w * w]), u[:, k], t)
        peak[k] = np.abs(y).max()
    return peak


def expm_peaks(case: Case, inp: ModalInput, end_s: float, dt_s: float) -> NDArray:
    """Peak |speed| per mode [rad/s] by matrix-exponential stepping on a fixed grid.

    All modes as one linear system of 2K states; :func:`scipy.linalg.expm` of the augmented
    matrix once gives the exact step for an input held constant over each step (zero-order
    hold); the input of each step is the square waves at the step's midpoint. A Python loop
    steps the state; the peak is the largest |speed| at the grid instants.
    """
    k = inp.omega.size
    a = np.zeros((2 * k, 2 * k))
    a[:k, k:] = np.eye(k)
    a[k:, :k] = -np.diag(inp.omega**2)
    a[k:, k:] = -np.diag(2.0 * inp.zeta * inp.omega)
    b = np.vstack([np.zeros((k, k)), np.eye(k)])
    m = np.zeros((3 * k, 3 * k))
    m[: 2 * k, : 2 * k] = a * dt_s
    m[: 2 * k, 2 * k :] = b * dt_s
    em = expm(m)
    ad, bd = em[: 2 * k, : 2 * k], em[: 2 * k, 2 * k :]
    steps = round(end_s / dt_s)
    u = grid_forcing(case, inp, (np.arange(steps) + 0.5) * dt_s)
    x = np.zeros(2 * k)
    speeds = np.empty((steps, k))
    for i in range(steps):
        x = ad @ x + bd @ u[i]
        speeds[i] = x[k:]
    return np.abs(speeds).max(axis=0)


def ivp_events_peaks(inp: ModalInput, method: str) -> tuple[NDArray, int, int]:
    """Peak |speed| per mode [rad/s] by one solve_ivp call over the whole run, with events.

    The right-hand side looks the forcing up on its segment (``searchsorted``), so the solver
    is not restarted at the switches; its step control meets each jump by rejecting steps. An
    event per mode at zero acceleration finds the speed's turning points; the speed at every
    switching instant (``t_eval``) catches the kinks where the forcing jumps. Same tolerances
    as the restarted reference. Returns the peaks, right-hand-side calls and steps.
    """
    k = inp.omega.size
    w2 = inp.omega**2
    damp = 2.0 * inp.zeta * inp.omega
    scale = np.abs(inp.force).max(axis=0) if inp.force.size else np.zeros(k)
    atol = np.maximum(IVP_ATOL_FRACTION * np.concatenate([scale / w2, scale / inp.omega]), 1e-300)
    edges, force = inp.edges, inp.force
    last = force.shape[0] - 1

    def f_at(t: float) -> NDArray:
        return force[min(int(np.searchsorted(edges, t, side="right")) - 1, last)]

    def rhs(t: float, y: NDArray) -> NDArray:
        d, v = y[:k], y[k:]
        return np.concatenate([v, f_at(t) - damp * v - w2 * d])

    def turning(m: int) -> Callable[[float, NDArray], float]:
        def event(t: float, y: NDArray) -> float:
            return float(f_at(t)[m] - damp[m] * y[k + m] - w2[m] * y[m])

        return event

    sol = solve_ivp(
        rhs,
        (float(edges[0]), float(edges[-1])),
        np.zeros(2 * k),
        method=method,
        rtol=IVP_RTOL,
        atol=atol,
        t_eval=edges,
        events=[turning(m) for m in range(k)],
    )
    if not sol.success:
        msg = f"solve_ivp (one call) failed: {sol.message}"
        raise RuntimeError(msg)
    peak = np.abs(sol.y[k:]).max(axis=1)
    for m in range(k):
        if sol.y_events[m].size:
            peak[m] = max(peak[m], float(np.abs(sol.y_events[m][:, k + m]).max()))
    return peak, int(sol.nfev), int(sol.t.size)


def peak_error(peak_speed: NDArray, inp: ModalInput, table: Any) -> float:
    """Largest |peak / exact − 1| over the (mode, area) rows the fleet reaches.

    The exact peak is the advisor's ``peak_mhz`` (closed-form extrema of each segment, checked
    against the restarted solve_ivp to 0.5 % and, refined, to about 1e-10). A row no job
    reaches must be 0 for the method too, or the error is infinite.
    """
    worst = 0.0
    for k, mode in enumerate(inp.modes):
        for o, area in enumerate(inp.areas):
            exact = float(table.loc[(mode, area), "peak_mhz"])
            got = float(peak_speed[k] * inp.observe[k, o] * 1e3)
            if exact > 0:
                worst = max(worst, abs(got / exact - 1.0))
            elif got != 0.0:
                worst = math.inf
    return worst


# ---- one fleet --------------------------------------------------------------------------------
def peak_check(case: Case, inp: ModalInput, run: IvpRun, duration_s: float) -> dict[str, Any]:
    """Compare the reference peaks with the advisor's ``peak_mhz`` over the same duration."""
    table = simulate(case, duration_s=duration_s).results.set_index(["mode", "area"])
    rows = []
    for k, mode in enumerate(inp.modes):
        refined = refined_peak(run, k)
        for o, area in enumerate(inp.areas):
            adv = float(table.loc[(mode, area), "peak_mhz"])
            sampled = float(run.peak_speed[k] * inp.observe[k, o] * 1e3)
            polished = float(refined * inp.observe[k, o] * 1e3)
            if adv > 0:
                rel_s, rel_r = sampled / adv - 1.0, polished / adv - 1.0
                ok = abs(rel_s) <= PEAK_RTOL and abs(rel_r) <= PEAK_RTOL
            else:
                rel_s = rel_r = None
                ok = sampled == 0.0
            rows.append(
                {
                    "mode": mode,
                    "area": area,
                    "advisor_peak_mhz": adv,
                    "ivp_sampled_peak_mhz": sampled,
                    "ivp_refined_peak_mhz": polished,
                    "rel_diff_sampled": rel_s,
                    "rel_diff_refined": rel_r,
                    "passed": bool(ok),
                }
            )
    diffs_s = [abs(r["rel_diff_sampled"]) for r in rows if r["rel_diff_sampled"] is not None]
    diffs_r = [abs(r["rel_diff_refined"]) for r in rows if r["rel_diff_refined"] is not None]
    return {
        "duration_s": duration_s,
        "rtol": PEAK_RTOL,
        "rows_compared": len(diffs_s),
        "rows_zero": len(rows) - len(diffs_s),
        "max_abs_rel_diff_sampled": max(diffs_s, default=0.0),
        "max_abs_rel_diff_refined": max(diffs_r, default=0.0),
        "passed": all(r["passed"] for r in rows),
        "rows": rows,
    }


def bench_fleet(n_jobs: int, args: argparse.Namespace) -> dict[str, Any]:
    """Time the advisor and every baseline over the same duration; their peak errors."""
    case = case_from_dict(fleet_case(n_jobs, args.seed))
    study = Study.from_case(case)
    k, o, _, _ = study.shape
    dur = args.duration

    # the input every side sees must be the same: the same segments
    ours = int(switching_edges(case, dur).size - 1)
    theirs = package_segments(case, dur)
    if ours != theirs:
        msg = f"{n_jobs} jobs, {dur:g} s: {ours} reference segments, package has {theirs}"
        raise AssertionError(msg)

    wall, walls, res = best_of(lambda: simulate(case, duration_s=dur), args.repeats)
    table = res.results.set_index(["mode", "area"])
    # the same run without steady_bound_mhz (each job's own steady peak, which no baseline
    # computes), through the private flag: the peaks over the run must be the same
    core_wall, core_walls, core = best_of(
        lambda: simulate(case, duration_s=dur, _bound=False), args.repeats
    )
    np.testing.assert_allclose(
        core.results["peak_mhz"].to_numpy(), res.results["peak_mhz"].to_numpy(), rtol=1e-12
    )

    def run_ivp() -> tuple[ModalInput, IvpRun]:
        inp = reference_input(case, dur)
        return inp, integrate(inp, args.method, args.points)

    warm = reference_input(case, min(dur, 5.0))
    integrate(warm, args.method, args.points)  # first calls pay for imports and caches
    ivp_wall, ivp_walls, (inp, run) = best_of(run_ivp, args.ivp_repeats)
    check = peak_check(case, inp, run, dur)
    refined = np.array([refined_peak(run, m) for m in range(k)])

    baselines: dict[str, dict[str, Any]] = {}

    def record(name: str, wall_s: float, walls_s: list[float], peak: NDArray, **extra: Any) -> None:
        baselines[name] = {
            "wall_s": wall_s,
            "walls_s": walls_s,
            "sim_s_per_wall_s": dur / wall_s,
            "ratio": wall_s / wall,
            "ratio_to_core": wall_s / core_wall,
            "peak_rel_error": peak_error(peak, inp, table),
            **extra,
        }

    record(
        "ivp_restarted",
        ivp_wall,
        ivp_walls,
        run.peak_speed,
        refined_peak_rel_error=peak_error(refined, inp, table),
        rhs_evaluations=run.nfev,
        steps=run.steps,
        description=f"solve_ivp {args.method} restarted at each switch, "
        f"{args.points} dense samples per segment",
    )
    ev_wall, ev_walls, (ev_peak, ev_nfev, _) = best_of(
        lambda: ivp_events_peaks(reference_input(case, dur), args.method), args.ivp_repeats
    )
    record(
        "ivp_events",
        ev_wall,
        ev_walls,
        ev_peak,
        rhs_evaluations=ev_nfev,
        description=f"one solve_ivp {args.method} call, piecewise-constant rhs, events at zero "
        "acceleration, speed at every switch",
    )
    for dt_s in args.grid_dt:
        lw, lws, lp = best_of(lambda dt_s=dt_s: lsim_peaks(case, inp, dur, dt_s), args.ivp_repeats)
        record(
            f"lsim_dt{dt_s:g}",
            lw,
            lws,
            lp,
            grid_dt_s=dt_s,
            description=f"scipy.signal.lsim per mode, grid {dt_s:g} s, linear interpolation",
        )
        ew, ews, ep = best_of(lambda dt_s=dt_s: expm_peaks(case, inp, dur, dt_s), args.ivp_repeats)
        record(
            f"expm_dt{dt_s:g}",
            ew,
            ews,
            ep,
            grid_dt_s=dt_s,
            description=f"expm once (zero-order hold, {dt_s:g} s), Python loop over steps",
        )

    return {
        "jobs": n_jobs,
        "modes": k,
        "observed_areas": o,
        "duration_s": dur,
        "segments": ours,
        "advisor": {
            "wall_s": wall,
            "walls_s": walls,
            "sim_s_per_wall_s": dur / wall,
            "segments_per_wall_s": ours / wall,
            "soft_start_rerun": bool(res.results["soft_start_s"].notna().any()),
        },
        "advisor_core": {
            "what": "simulate(..., _bound=False): the same peaks, without steady_bound_mhz",
            "wall_s": core_wall,
            "walls_s": core_walls,
            "sim_s_per_wall_s": dur / core_wall,
        },
        "baselines": baselines,
        "peak_check": check,
    }


# ---- reporting --------------------------------------------------------------------------------
def _rate(x: float) -> str:
    """A rate with a k/M suffix."""
    if x >= 1e6:
        return f"{x / 1e6:.2f} M"
    if x >= 1e3:
        return f"{x / 1e3:.1f} k"
    return f"{x:.2f}"


def summary(result: dict[str, Any]) -> str:
    """The table of wall times, ratios and peak errors."""
    s0 = result["settings"]
    lines = [
        f"every method over {s0['duration_s']:g} simulated s; ratio = baseline wall / advisor "
        "wall (same process); error = max |peak / exact - 1| over the rows",
    ]
    for s in result["fleets"]:
        a = s["advisor"]
        lines.append(
            f"{s['jobs']} jobs, {s['segments']} segments: advisor {a['wall_s'] * 1e3:.2f} ms "
            f"({_rate(a['sim_s_per_wall_s'])} sim-s/s), without the steady bound "
            f"{s['advisor_core']['wall_s'] * 1e3:.2f} ms; peak check "
            f"{s['peak_check']['max_abs_rel_diff_refined']:.1e} "
            f"{'ok' if s['peak_check']['passed'] else 'FAILED'}"
        )
        for name, b in s["baselines"].items():
            lines.append(
                f"   {name:<16} {b['wall_s']:>8.3f} s  {b['ratio']:>8.1f}x  "
                f"{b['ratio_to_core']:>8.1f}x  "
                f"error {b['peak_rel_error']:.1e}"
            )
    return "\n".join(lines)


# ---- command line -----------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The options (see the module docstring)."""
    p = argparse.ArgumentParser(
        description="Time advisor.simulate against the baselines a user would write (solve_ivp, "
        "scipy.signal.lsim, matrix-exponential stepping) over the same simulated time, and "
        "their peak errors."
    )
    p.add_argument(
        "--jobs", type=int, nargs="+", default=list(DEFAULT_JOBS), help="fleet sizes (jobs)"
    )
    p.add_argument(
        "--duration", type=float, default=60.0, help="simulated time of every method [s]"
    )
    p.add_argument(
        "--grid-dt",
        type=float,
        nargs="+",
        default=[1e-3, 1e-4],
        help="time steps of the lsim and expm grids [s]",
    )
    p.add_argument("--repeats", type=int, default=3, help="advisor runs, best kept")
    p.add_argument("--ivp-repeats", type=int, default=3, help="baseline runs, best kept")
    p.add_argument("--method", choices=("RK45", "DOP853"), default="DOP853")
    p.add_argument("--points", type=int, default=50, help="samples of each segment's speed")
    p.add_argument("--seed", type=int, default=0, help="seed of the fleets")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON results file")
    args = p.parse_args(argv)
    if min(args.jobs) < 1:
        p.error("--jobs must be at least 1")
    if not args.duration > 0:
        p.error("--duration must be positive")
    if min(args.grid_dt) <= 0:
        p.error("--grid-dt must be positive")
    if min(args.repeats, args.ivp_repeats) < 1:
        p.error("--repeats and --ivp-repeats must be at least 1")
    if args.points < 2:
        p.error("--points must be at least 2")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, write the JSON, print the summary; raise if a peak check failed."""
    args = parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    load_before = list(os.getloadavg())
    facts = machine_facts()
    fleets = []
    for n in args.jobs:
        fleets.append(bench_fleet(n, args))
        s = fleets[-1]
        ratios = ", ".join(f"{k} {b['ratio']:.0f}x" for k, b in s["baselines"].items())
        print(
            f"{n} jobs: advisor {_rate(s['advisor']['sim_s_per_wall_s'])} sim-s/s; {ratios}; "
            f"peak check {'ok' if s['peak_check']['passed'] else 'FAILED'}",
            file=sys.stderr,
            flush=True,
        )
    result = {
        "benchmark": "bench_simulate",
        "timestamp_utc": started,
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "machine": facts,
        "settings": {
            "jobs": args.jobs,
            "duration_s": args.duration,
            "grid_dt_s": args.grid_dt,
            "repeats": args.repeats,
            "ivp_repeats": args.ivp_repeats,
            "method": args.method,
            "ivp_rtol": IVP_RTOL,
            "ivp_atol_fraction_of_scale": IVP_ATOL_FRACTION,
            "points_per_segment": args.points,
            "peak_rtol": PEAK_RTOL,
            "seed": args.seed,
            "grid": "benchmarks/make_fleet.py: four areas, three modes, every area observed",
            "timer": "time.perf_counter, gc disabled, best of repeats",
            "load_average_before": load_before,
        },
        "fleets": fleets,
        "load_average_after": list(os.getloadavg()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(summary(result))
    print(f"results written to {args.out}")
    failed = [s["jobs"] for s in fleets if not s["peak_check"]["passed"]]
    if failed:
        rows = [
            f"{s['jobs']} jobs {r['mode']}/{r['area']}: advisor {r['advisor_peak_mhz']:.6g}, "
            f"ivp {r['ivp_sampled_peak_mhz']:.6g} (refined {r['ivp_refined_peak_mhz']:.6g}) mHz"
            for s in fleets
            for r in s["peak_check"]["rows"]
            if not r["passed"]
        ]
        msg = "peak check failed (tolerance 0.5 %):\n" + "\n".join(rows)
        raise AssertionError(msg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
