r"""Benchmark of the N*(T) map: the vectorised coefficient tensor against a plain Python loop.

What is measured
----------------
For each case (default the packaged ``ieee39`` and ``three-area``), a grid of iteration periods
log-spaced over the case's ``scan_periods_s`` and, at every period, the harmonic-extended
criterion :math:`N^*` under the case's rule for every mode × observed area × job. One
*evaluation* is one (period, mode, observed area, job) value of :math:`N^*`, whatever the number
of harmonics behind it.

vectorised
    ``Study.coefficients(iteration_period_s=T[:, None, None, None])``, then
    :func:`advisor.criterion.rule_deviation_per_gpu_hz` and :func:`advisor.criterion.n_star_gpus`:
    the library's own path, one call for the whole grid.
loop
    A plain Python loop over periods, modes, observed areas, jobs and harmonics that uses only
    :mod:`math` and the scalar formulae written out: the harmonic amplitude
    :math:`a_n = (2/\pi)\, s\, |\sin(n\pi d)| / n` and the paper's eq. (8),

    .. math::

        N^*_n = \frac{4\pi E_\mathrm{eq} \Delta f_\max
        \sqrt{(f_k^2 - f^2)^2 + (2\zeta_k f_k f)^2}}{|b_a b_o| f_s f a_n},
        \qquad f = n / T,

    evaluated per line as the per-GPU deviation :math:`c_n = \Delta f_\max / N^*_n` (the gain
    :math:`|b_a b_o| f_s f / (4\pi E_\mathrm{eq} \sqrt{\cdots})` times :math:`a_n`, so a site
    or observed area outside the mode gives :math:`c_n = 0`) and reduced as the rule says
    (``line``: :math:`N^* = \Delta f_\max / \max_n c_n = \min_n N^*_n`; ``envelope``:
    :math:`\Delta f_\max / \sum_n c_n`; ``inf`` where every :math:`c_n` is 0). A harmonic
    with :math:`|\sin(n\pi d)| <` ``SIN_VANISHED`` is absent and skipped, as in the library.
    The loop does the same work as the library, with no shortcut for a job that does not reach
    a mode. It runs on a coarser grid (default 2 000 periods, a subset of the vectorised grid);
    both are normalised to evaluations per second.
numpy
    What a user fluent in numpy would write: the same scalar formulae as one broadcast
    expression over the full (period, mode, observed area, job, harmonic) tensor, with no
    blocking and no factoring of the axes, then the rule's sum or max over harmonics. It runs
    on a subset of the grid holding at most ``NUMPY_MAX_ELEMENTS`` (30 million) elements of the
    five-axis tensor, about 240 MB per temporary (default up to 20 000 periods).

Before anything is reported the loop's and the numpy expression's values are checked against
the vectorised ones at their periods to ``rtol = 1e-12`` (``inf`` where a job does not reach a
mode must match exactly); a mismatch raises and the benchmark exits non-zero. Each path is
timed with
:func:`time.perf_counter`, garbage collection off, as the best of several repeats (default 5
for the vectorised map, 3 for the loop). The machine is shared and noisy, so the figure that
matters is the speed-up, vectorised evaluations per second over the loop's and over the
numpy expression's, both measured in the same process.

The other hot path, :func:`advisor.criterion.job_danger_bands`, is timed too (seconds per call,
best of 3).

How to run
----------
From the repository root, with the package installed::

    python benchmarks/bench_map.py
    python benchmarks/bench_map.py --case ieee39 --case path/to/case.yaml --out /tmp/map.json

Results go to ``benchmarks/results/map.json`` (machine facts, and per case the grid sizes,
evaluations per second both ways, the speed-up and the seconds), and a short summary is printed.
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
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from machine import machine_facts
from numpy.typing import NDArray

import advisor
from advisor.coefficients import Study
from advisor.criterion import job_danger_bands, n_star_gpus, rule_deviation_per_gpu_hz
from advisor.forcing import SIN_VANISHED

DEFAULT_CASES = ("ieee39", "three-area", str(Path(__file__).parent / "cases" / "fleet100.yaml"))
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "map.json"
#: Relative tolerance of the loop against the vectorised map.
RTOL = 1e-12
#: Largest (P, K, O, J, N) tensor of the one-expression numpy baseline [elements].
NUMPY_MAX_ELEMENTS = 30_000_000

R = TypeVar("R")


# ---- the two implementations ------------------------------------------------------------------
def period_grid(study: Study, count: int) -> NDArray:
    """``count`` periods log-spaced over the case's scan range [s]."""
    lo, hi = study.scan_periods_s
    return np.geomspace(lo, hi, count)


def vectorised_map(study: Study, periods_s: NDArray) -> NDArray:
    """N* of every (period, mode, observed area, job) through the library [GPUs].

    Returns
    -------
    numpy.ndarray
        Shape (P, K, O, J).
    """
    _, c = study.coefficients(iteration_period_s=periods_s[:, None, None, None])
    return n_star_gpus(study.limit_hz, rule_deviation_per_gpu_hz(c, study.rule))


def loop_map(study: Study, periods_s: Sequence[float]) -> list[float]:
    """The same map as :func:`vectorised_map`, as a plain Python loop over scalars [GPUs].

    Only :mod:`math` and Python floats: the arrays of ``study`` are turned into lists first.

    Returns
    -------
    list of float
        N* in C order over (P, K, O, J); ``inf`` where the job does not reach the mode.
    """
    grid, fleet = study.grid, study.fleet
    mode_frequency = grid.frequency_hz.tolist()
    damping = grid.damping_ratio.tolist()
    energy = grid.equivalent_energy_j.tolist()
    participation = grid.participation.tolist()
    nominal = float(grid.nominal_frequency_hz)
    swing = fleet.swing_w.tolist()
    duty = fleet.duty.tolist()
    site = fleet.area_index.tolist()
    observed = study.observed.tolist()
    harmonics = study.harmonics.tolist()
    limit = float(study.limit_hz)
    rule = study.rule
    if rule not in ("line", "envelope"):
        msg = f"unknown rule {rule!r}"
        raise ValueError(msg)
    line_rule = rule == "line"
    pi = math.pi
    n_jobs = len(swing)

    out: list[float] = []
    for t in periods_s:
        for k in range(len(mode_frequency)):
            fk, zeta, e_eq = mode_frequency[k], damping[k], energy[k]
            for o in observed:
                for j in range(n_jobs):
                    b = abs(participation[k][site[j]] * participation[k][o])  # 0 off the mode
                    largest = 0.0  # line: max_n c_n, so N* = min_n N*_n
                    total = 0.0  # envelope: sum_n c_n
                    for n in harmonics:
                        x = n * duty[j]
                        s = abs(math.sin(pi * (x - round(x))))
                        if s < SIN_VANISHED:  # a vanished harmonic is absent
                            continue
                        a_n = (2.0 / pi) * swing[j] * s / n
                        f = n / t
                        root = math.sqrt((fk * fk - f * f) ** 2 + (2.0 * zeta * fk * f) ** 2)
                        c_n = b * nominal * f / (4.0 * pi * e_eq * root) * a_n
                        largest = max(largest, c_n)
                        total += c_n
                    dev = largest if line_rule else total
                    out.append(limit / dev if dev > 0.0 else math.inf)
    return out


def numpy_map(study: Study, periods_s: NDArray) -> NDArray:
    """The same map as one broadcast numpy expression over (P, K, O, J, N), no blocking [GPUs].

    The amplitude :math:`a_n = (2/\\pi) s |\\sin(n\\pi d)|/n` (0 for a vanished harmonic),
    the gain of eq. (8) and the rule's reduction over harmonics, written as a user would.

    Returns
    -------
    numpy.ndarray
        Shape (P, K, O, J); ``inf`` where the job does not reach the mode.
    """
    g, fl = study.grid, study.fleet
    pi = np.pi
    n = study.harmonics.astype(float)  # (N,)
    x = n[None, :] * fl.duty[:, None]  # (J, N)
    sn = np.abs(np.sin(pi * (x - np.round(x))))
    a = np.where(sn < SIN_VANISHED, 0.0, (2.0 / pi) * fl.swing_w[:, None] * sn / n)  # (J, N)
    b = np.abs(g.participation[:, None, fl.area_index] * g.participation[:, study.observed, None])
    fk = g.frequency_hz[None, :, None, None, None]
    zeta = g.damping_ratio[None, :, None, None, None]
    e_eq = g.equivalent_energy_j[None, :, None, None, None]
    f = n / periods_s[:, None, None, None, None]  # (P, 1, 1, 1, N)
    c = (
        b[None, :, :, :, None]
        * g.nominal_frequency_hz
        * f
        / (4.0 * pi * e_eq * np.sqrt((fk**2 - f**2) ** 2 + (2.0 * zeta * fk * f) ** 2))
        * a[None, None, None, :, :]
    )
    dev = c.max(axis=-1) if study.rule == "line" else c.sum(axis=-1)
    with np.errstate(divide="ignore"):
        return np.where(dev > 0.0, study.limit_hz / dev, np.inf)


# ---- timing -----------------------------------------------------------------------------------
def best_of(fn: Callable[[], R], repeats: int) -> tuple[float, R]:
    """Best wall time of ``repeats`` calls of ``fn`` [s], and the last result."""
    best = math.inf
    result: Any = None
    enabled = gc.isenabled()
    for _ in range(repeats):
        result = None
        gc.collect()
        gc.disable()
        try:
            start = time.perf_counter()
            result = fn()
            elapsed = time.perf_counter() - start
        finally:
            if enabled:
                gc.enable()
        best = min(best, elapsed)
    return best, result


def loop_indices(n_periods: int, n_loop: int) -> NDArray:
    """Indices of ``n_loop`` periods spread evenly over a grid of ``n_periods`` (both ends)."""
    n_loop = min(n_loop, n_periods)
    idx = np.unique(np.round(np.linspace(0, n_periods - 1, n_loop)).astype(int))
    if idx.size != n_loop:
        msg = "loop periods are not distinct"
        raise RuntimeError(msg)
    return idx


def check(loop: NDArray, vectorised: NDArray) -> dict[str, Any]:
    """Raise unless the loop matches the vectorised map to :data:`RTOL`; return the figures."""
    if loop.shape != vectorised.shape:
        msg = f"shape mismatch: loop {loop.shape}, vectorised {vectorised.shape}"
        raise AssertionError(msg)
    np.testing.assert_array_equal(
        np.isinf(loop), np.isinf(vectorised), err_msg="inf (mode not reached) differs"
    )
    np.testing.assert_allclose(
        loop, vectorised, rtol=RTOL, atol=0.0, err_msg="loop and vectorised N* differ"
    )
    finite = np.isfinite(vectorised)
    rel = np.abs(loop[finite] - vectorised[finite]) / np.abs(vectorised[finite])
    return {
        "rtol": RTOL,
        "values_compared": int(loop.size),
        "finite": int(finite.sum()),
        "max_relative_difference": float(rel.max()) if rel.size else 0.0,
    }


def bench_case(ref: str, args: argparse.Namespace) -> dict[str, Any]:
    """Time and check one case."""
    case = advisor.load_case(ref)
    study = Study.from_case(case)
    k, o, j, n = study.shape
    rows = k * o * j

    periods = period_grid(study, args.periods)
    vec_s, vec = best_of(lambda: vectorised_map(study, periods), args.repeats)

    # the loop runs on fewer periods for a large fleet (at most ~200 000 line evaluations)
    idx = loop_indices(periods.size, min(args.loop_periods, max(10, 200_000 // (rows * n))))
    loop_periods = periods[idx].tolist()
    loop_s, loop_flat = best_of(lambda: loop_map(study, loop_periods), args.loop_repeats)
    loop = np.array(loop_flat, dtype=float).reshape(len(loop_periods), k, o, j)
    checked = check(loop, vec[idx])

    # the numpy expression on at most NUMPY_MAX_ELEMENTS of the (P, K, O, J, N) tensor
    n_np = min(args.numpy_periods, max(2, NUMPY_MAX_ELEMENTS // (rows * n)))
    np_idx = loop_indices(periods.size, min(n_np, periods.size))
    np_periods = periods[np_idx]
    np_s, np_map = best_of(lambda: numpy_map(study, np_periods), args.numpy_repeats)
    checked_np = check(np_map, vec[np_idx])

    bands_s, bands = best_of(lambda: job_danger_bands(study), args.band_repeats)

    vec_evals = periods.size * rows
    loop_evals = len(loop_periods) * rows
    vec_rate = vec_evals / vec_s
    loop_rate = loop_evals / loop_s
    np_evals = np_periods.size * rows
    np_rate = np_evals / np_s
    return {
        "case": ref,
        "name": case.name,
        "rule": study.rule,
        "shape": {"modes": k, "observed_areas": o, "jobs": j, "harmonics": n},
        "scan_periods_s": list(study.scan_periods_s),
        "vectorised": {
            "periods": int(periods.size),
            "evaluations": int(vec_evals),
            "repeats": args.repeats,
            "best_seconds": vec_s,
            "evals_per_second": vec_rate,
        },
        "loop": {
            "periods": len(loop_periods),
            "evaluations": int(loop_evals),
            "repeats": args.loop_repeats,
            "best_seconds": loop_s,
            "evals_per_second": loop_rate,
        },
        "numpy": {
            "periods": int(np_periods.size),
            "evaluations": int(np_evals),
            "tensor_elements": int(np_periods.size * rows * n),
            "repeats": args.numpy_repeats,
            "best_seconds": np_s,
            "evals_per_second": np_rate,
        },
        "speedup": vec_rate / loop_rate,
        "speedup_over_numpy": vec_rate / np_rate,
        "check": checked,
        "check_numpy": checked_np,
        "job_danger_bands": {
            "repeats": args.band_repeats,
            "seconds_per_call": bands_s,
            "rows": len(bands),
            "bands": sum(len(b) for b in bands),
        },
    }


# ---- command line -----------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The options (see the module docstring)."""
    p = argparse.ArgumentParser(
        description="Time the vectorised N*(T) map against a plain Python loop."
    )
    p.add_argument(
        "--case",
        action="append",
        metavar="NAME_OR_PATH",
        help=f"packaged case name or YAML path, repeatable (default: {', '.join(DEFAULT_CASES)})",
    )
    p.add_argument("--periods", type=int, default=20_000, help="vectorised grid size")
    p.add_argument("--loop-periods", type=int, default=2_000, help="loop grid size")
    p.add_argument(
        "--numpy-periods", type=int, default=20_000, help="numpy one-expression grid size (cap)"
    )
    p.add_argument("--repeats", type=int, default=5, help="repeats of the vectorised map")
    p.add_argument("--numpy-repeats", type=int, default=3, help="repeats of the numpy expression")
    p.add_argument("--loop-repeats", type=int, default=3, help="repeats of the loop")
    p.add_argument("--band-repeats", type=int, default=3, help="repeats of job_danger_bands")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON results file")
    args = p.parse_args(argv)
    if min(args.periods, args.loop_periods, args.numpy_periods) < 2:
        p.error("--periods, --loop-periods and --numpy-periods must be at least 2")
    if min(args.repeats, args.loop_repeats, args.numpy_repeats, args.band_repeats) < 1:
        p.error("repeats must be at least 1")
    args.case = args.case or list(DEFAULT_CASES)
    return args


def summary(result: dict[str, Any]) -> str:
    """A few lines per case."""
    lines = []
    for c in result["cases"]:
        s = c["shape"]
        v, lo, b, nu = c["vectorised"], c["loop"], c["job_danger_bands"], c["numpy"]
        lines += [
            f"{c['case']} ({c['rule']} rule; K={s['modes']} O={s['observed_areas']} "
            f"J={s['jobs']} N={s['harmonics']})",
            f"  vectorised {v['periods']:>7,} periods  {v['evals_per_second']:>14,.0f} evals/s"
            f"  ({v['best_seconds'] * 1e3:.1f} ms, best of {v['repeats']})",
            f"  loop       {lo['periods']:>7,} periods  {lo['evals_per_second']:>14,.0f} evals/s"
            f"  ({lo['best_seconds'] * 1e3:.1f} ms, best of {lo['repeats']})",
            f"  numpy      {nu['periods']:>7,} periods  {nu['evals_per_second']:>14,.0f} evals/s"
            f"  ({nu['best_seconds'] * 1e3:.1f} ms, best of {nu['repeats']})",
            f"  speed-up   {c['speedup']:,.0f}x over the loop (max rel. diff "
            f"{c['check']['max_relative_difference']:.1e} <= {c['check']['rtol']:.0e}), "
            f"{c['speedup_over_numpy']:,.1f}x over numpy (max rel. diff "
            f"{c['check_numpy']['max_relative_difference']:.1e})",
            f"  job_danger_bands {b['seconds_per_call'] * 1e3:.1f} ms per call "
            f"({b['bands']} bands over {b['rows']} rows, best of {b['repeats']})",
        ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, write the JSON, print the summary."""
    args = parse_args(argv)
    try:  # a wrong case name or file fails before any timing
        for ref in args.case:
            advisor.load_case(ref)
    except advisor.CaseError as err:
        print(f"bench_map: {err}", file=sys.stderr)
        return 2
    result = {
        "benchmark": "bench_map",
        "timestamp_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "machine": machine_facts(),
        "settings": {
            "periods": args.periods,
            "loop_periods": args.loop_periods,
            "repeats": args.repeats,
            "loop_repeats": args.loop_repeats,
            "numpy_periods": args.numpy_periods,
            "numpy_repeats": args.numpy_repeats,
            "numpy_max_elements": NUMPY_MAX_ELEMENTS,
            "band_repeats": args.band_repeats,
            "evaluation": "one N* value per (period, mode, observed area, job)",
            "timer": "time.perf_counter, gc disabled, best of repeats",
            "load_average_before": list(os.getloadavg()),
        },
        "cases": [bench_case(ref, args) for ref in args.case],
    }
    result["load_average_after"] = list(os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(summary(result))
    print(f"results written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
