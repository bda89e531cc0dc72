r"""Benchmark of the time-domain simulation: simulated seconds per wall second, against solve_ivp.

What is measured
----------------
For each fleet size N (default 1, 10 and 100 jobs) the case is the synthetic fleet of
``benchmarks/make_fleet.py`` (``fleet_case(N, seed)``: four areas, three modes, every area
observed), built with :func:`advisor.case.case_from_dict`. Jobs are drawn one after another, so
N = 1 is the first job of the larger fleets. Each job is an ideal square wave from t = 0.

*Advisor.* ``advisor.simulate.simulate(case, duration_s=--duration)`` (default 600 simulated
seconds) is timed with :func:`time.perf_counter`, garbage collection off, best of ``--repeats``
(default 3). Its rate is ``duration / wall`` in simulated seconds per wall second. The figure
counts everything the call does: the input, every mode, the peaks, the crossings and, where the
start-up is flagged, the soft-start re-run (recorded as ``soft_start_rerun``).

*Reference.* The same ODE is integrated with :func:`scipy.integrate.solve_ivp` (``--method``,
default DOP853, rtol 1e-8). The ODE is the one in the module docstring of
:mod:`advisor.simulate`:

.. math::

    \ddot\delta_k + 2\zeta_k\omega_k\dot\delta_k + \omega_k^2\delta_k
    = \frac{\omega_s}{2E_{\mathrm{eq},k}} \sum_j b_{k,\mathrm{site}(j)} N_j\,
      \Delta P_j\, s_j(t).

All K modes are integrated together as one system of 2K states. The switching instants of
every job are computed here, independently of the package. The solver restarts at every one of
them and carries the state across, because the input is constant between two instants (as
``reference_peak`` in ``tests/test_simulate.py`` does). The duration is ``--ivp-duration``
(default 60 s), since solve_ivp is slow. ``atol`` is ``1e-12`` times each state's static
scale :math:`\max_t |F_k| / \omega_k^2` (displacement) or :math:`/\omega_k` (speed). Each
segment's dense output is sampled at ``--points`` (default 50) evenly spaced instants for the
peak of :math:`|\dot\delta_k|`. The timed part is building the input, integrating and
sampling, best of ``--ivp-repeats`` (default 3) after one short warm-up run. The rate is
``ivp duration / wall``.

*Ratio.* The ratio is the advisor's rate over solve_ivp's, for each N, both in the same process.
The two durations differ, and the advisor has a fixed cost per call. So the advisor is also
timed at the ivp duration, and that ratio is recorded too (``ratio_same_duration``).

*Peak check.* For every (mode, observed area) row, the reference peak
:math:`|b_{ko}| \max|\dot\delta_k| / 2\pi` must agree with the advisor's ``peak_mhz`` to
0.5 %. The advisor is run over the ivp duration for this. Rows that a mode does not reach
must be 0 in both. Sampling finds a value at or slightly below the true peak. The sampled peak
is therefore also refined: the best sample of each mode is polished by a bounded scalar search
on the dense output between its neighbouring samples, and the result recorded. The number of
segments of the reference input must equal the number of breakpoints the package builds
(:func:`advisor.simulate.job_breakpoints`). A failed check raises ``AssertionError`` after the
JSON is written.

How to run
----------
From the repository root, with the package installed::

    python benchmarks/bench_simulate.py
    python benchmarks/bench_simulate.py --jobs 1 10 --duration 300 --ivp-duration 30 \
        --out /tmp/simulate.json

Options: ``--jobs`` (default 1 10 100), ``--duration`` (advisor, default 600 s),
``--ivp-duration`` (default 60 s), ``--repeats`` (advisor, default 3), ``--ivp-repeats``
(default 3), ``--method`` (RK45 or DOP853, default DOP853), ``--points`` (samples per segment,
default 50), ``--seed`` (default 0), ``--out`` (default ``benchmarks/results/simulate.json``).
The JSON holds the machine facts, the settings and, for each N, the segment counts, the
advisor's and solve_ivp's wall times and rates, the ratio and the peak check row by row. A table
is printed.
"""

from __future__ import annotations

import argparse
import datetime as dt
import gc
import json
import math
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
from scipy.optimize import minimize_scalar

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
    """Time the advisor and solve_ivp on one fleet and check their peaks agree."""
    case = case_from_dict(fleet_case(n_jobs, args.seed))
    study = Study.from_case(case)
    k, o, _, _ = study.shape

    # the input the two sides see must be the same: same segments at both durations
    segments = {}
    for name, dur in (("advisor", args.duration), ("ivp", args.ivp_duration)):
        ours = int(switching_edges(case, dur).size - 1)
        theirs = package_segments(case, dur)
        if ours != theirs:
            msg = f"{n_jobs} jobs, {dur:g} s: {ours} reference segments, package has {theirs}"
            raise AssertionError(msg)
        segments[name] = ours

    def run_advisor(dur: float) -> Any:
        return simulate(case, duration_s=dur)

    wall, walls, res = best_of(lambda: run_advisor(args.duration), args.repeats)
    wall_short, walls_short, res_short = best_of(
        lambda: run_advisor(args.ivp_duration), args.repeats
    )

    def run_ivp() -> tuple[ModalInput, IvpRun]:
        inp = reference_input(case, args.ivp_duration)
        return inp, integrate(inp, args.method, args.points)

    warm = reference_input(case, min(args.ivp_duration, 5.0))
    integrate(warm, args.method, args.points)  # first calls pay for imports and caches
    ivp_wall, ivp_walls, (inp, run) = best_of(run_ivp, args.ivp_repeats)
    check = peak_check(case, inp, run, args.ivp_duration)

    adv_rate = args.duration / wall
    adv_rate_short = args.ivp_duration / wall_short
    ivp_rate = args.ivp_duration / ivp_wall
    return {
        "jobs": n_jobs,
        "modes": k,
        "observed_areas": o,
        "advisor": {
            "duration_s": args.duration,
            "segments": segments["advisor"],
            "wall_s": wall,
            "walls_s": walls,
            "sim_s_per_wall_s": adv_rate,
            "segments_per_wall_s": segments["advisor"] / wall,
            "soft_start_rerun": bool(res.results["soft_start_s"].notna().any()),
        },
        "advisor_at_ivp_duration": {
            "duration_s": args.ivp_duration,
            "segments": segments["ivp"],
            "wall_s": wall_short,
            "walls_s": walls_short,
            "sim_s_per_wall_s": adv_rate_short,
            "soft_start_rerun": bool(res_short.results["soft_start_s"].notna().any()),
        },
        "ivp": {
            "method": args.method,
            "rtol": IVP_RTOL,
            "atol_fraction_of_scale": IVP_ATOL_FRACTION,
            "points_per_segment": args.points,
            "duration_s": args.ivp_duration,
            "segments": segments["ivp"],
            "wall_s": ivp_wall,
            "walls_s": ivp_walls,
            "sim_s_per_wall_s": ivp_rate,
            "segments_per_wall_s": segments["ivp"] / ivp_wall,
            "rhs_evaluations": run.nfev,
            "steps": run.steps,
        },
        "ratio": adv_rate / ivp_rate,
        "ratio_same_duration": adv_rate_short / ivp_rate,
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
    """The table of rates and the peak check."""
    s0 = result["settings"]
    head = (
        f"{'jobs':>5} | {'segs':>6} {'advisor ms':>10} {'sim-s/s':>9} | {'segs':>5} "
        f"{'ivp s':>7} {'sim-s/s':>8} | {'ratio':>8} {'same T':>8} | "
        f"{'peak diff (sampled / refined)':>30}"
    )
    lines = [
        f"advisor over {s0['duration_s']:g} s, solve_ivp ({s0['method']}) over "
        f"{s0['ivp_duration_s']:g} s; ratio = advisor sim-s/s over solve_ivp's",
        head,
        "-" * len(head),
    ]
    for s in result["fleets"]:
        a, i, c = s["advisor"], s["ivp"], s["peak_check"]
        lines.append(
            f"{s['jobs']:>5} | {a['segments']:>6} {a['wall_s'] * 1e3:>10.2f} "
            f"{_rate(a['sim_s_per_wall_s']):>9} | {i['segments']:>5} {i['wall_s']:>7.2f} "
            f"{_rate(i['sim_s_per_wall_s']):>8} | {s['ratio']:>7.0f}x "
            f"{s['ratio_same_duration']:>7.0f}x | "
            f"{c['max_abs_rel_diff_sampled']:>10.1e} / {c['max_abs_rel_diff_refined']:.1e} "
            f"{'ok' if c['passed'] else 'FAILED'}"
        )
    return "\n".join(lines)


# ---- command line -----------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The options (see the module docstring)."""
    p = argparse.ArgumentParser(
        description="Time advisor.simulate in simulated seconds per wall second against "
        "scipy's solve_ivp on the same input, and check their peaks agree."
    )
    p.add_argument(
        "--jobs", type=int, nargs="+", default=list(DEFAULT_JOBS), help="fleet sizes (jobs)"
    )
    p.add_argument("--duration", type=float, default=600.0, help="advisor's simulated time [s]")
    p.add_argument(
        "--ivp-duration", type=float, default=60.0, help="solve_ivp's simulated time [s]"
    )
    p.add_argument("--repeats", type=int, default=3, help="advisor runs, best kept")
    p.add_argument("--ivp-repeats", type=int, default=3, help="solve_ivp runs, best kept")
    p.add_argument("--method", choices=("RK45", "DOP853"), default="DOP853")
    p.add_argument("--points", type=int, default=50, help="samples of each segment's speed")
    p.add_argument("--seed", type=int, default=0, help="seed of the fleets")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON results file")
    args = p.parse_args(argv)
    if min(args.jobs) < 1:
        p.error("--jobs must be at least 1")
    if not (args.duration > 0 and args.ivp_duration > 0):
        p.error("--duration and --ivp-duration must be positive")
    if min(args.repeats, args.ivp_repeats) < 1:
        p.error("--repeats and --ivp-repeats must be at least 1")
    if args.points < 2:
        p.error("--points must be at least 2")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, write the JSON, print the summary; raise if a peak check failed."""
    args = parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    facts = machine_facts()
    fleets = []
    for n in args.jobs:
        fleets.append(bench_fleet(n, args))
        s = fleets[-1]
        print(
            f"{n} jobs: advisor {_rate(s['advisor']['sim_s_per_wall_s'])} sim-s/s, solve_ivp "
            f"{_rate(s['ivp']['sim_s_per_wall_s'])} sim-s/s, ratio {s['ratio']:.0f}, peak "
            f"check {'ok' if s['peak_check']['passed'] else 'FAILED'}",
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
            "ivp_duration_s": args.ivp_duration,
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
        },
        "fleets": fleets,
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
