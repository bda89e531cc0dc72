r"""Benchmark of the network model at scale: ``advisor modes`` against ANDES's own eigenanalysis,
and one job's network response over 1 000 periods, on WECC and NPCC (issue 16).

What is measured
----------------
Per case (``--cases``, default ANDES's ``wecc/wecc_full.xlsx`` and ``npcc/npcc.xlsx``), in one
process, interleaved, best of ``--repeats`` (default 3) after one untimed warm-up of each:

*ANDES.* Its own load and eigenanalysis: ``andes.load`` (setup), ``PFlow.run``, ``TDS.init``,
``EIG.run`` (its reduced state matrix, eigenvalues, eigenvectors and participation factors).

*advisor modes.* What ``advisor modes CASE`` computes: :func:`advisor.network.load_network`
(its in-memory cache cleared: read, power flow, initialise, linearise) and
:func:`advisor.network.electromechanical_modes` (the reduced eigen path of
:func:`advisor.network.modes.eigen`, then the modes' shapes, groups and regions). The ratio
``advisor / ANDES`` is the issue's goal (at most 3). The two commands as processes are timed
too (``--cli``, default on): ``advisor modes CASE --format json`` against a Python process
running the ANDES steps above, each with its interpreter start and imports.

``--blas-threads N`` sets ``OPENBLAS_NUM_THREADS`` (and ``OMP_``, ``MKL_``) before numpy loads,
for this process and the commands it times: on two cores shared with other work, OpenBLAS's
two threads wait on each other (the reduced eigen path of WECC took 1.4 s with one thread and
6-59 s with two beside three other engineers' jobs; ANDES's EIG slows alike).

*The dense path* (``--dense``): the QZ of the whole pencil once per case, its time and how far
the reduced path's eigenvalues are from it (every finite one, paired one to one).

*One job's response.* A job at ``--bus`` (default: the bus of the case's largest load) drawing
``--mean-mw`` (default 100) with a ``--swing-mw`` (100) square wave at duty ``--duty`` (0.8):
the model linearised with its mean draw added there (:func:`load_network` with ``loads_w``),
its eigensolution, then :func:`advisor.network.modal_response` at the bus (with its check
against direct solves) and every line n = 1..10 at each of ``--periods`` (1 000) periods
log-spaced over 1-10 s for every output (the bus's own frequency and the centres of inertia of
the coherent groups of the inter-area modes, :func:`advisor.network.lines.default_centres`),
reduced under the ``line`` rule: the screen's work for that job. Timed without the fixed costs
(best of repeats) and with them (load and eigen once). The partial fractions must agree with
direct sparse solves at 20 of the periods (200 line frequencies) to 1e-8 of each output's
largest response, or the run fails (pointwise, a line at 1e-5 of its output's peak is within
6e-8 of itself on NPCC, by the dense eigen path as by the reduced one).

How to run
----------
From the repository root, with ``advisor[network]`` installed::

    python benchmarks/bench_network_scale.py --blas-threads 1           # WECC and NPCC, 2-3 min
    python benchmarks/bench_network_scale.py --blas-threads 1 --dense   # the dense QZ too: +5 min

Results are written to ``benchmarks/results/network-scale.json`` and quoted in
``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import io
import json
import logging
import os
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

if "--blas-threads" in sys.argv[:-1]:  # before numpy loads OpenBLAS (its threads are fixed then)
    _n = sys.argv[sys.argv.index("--blas-threads") + 1]
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = _n

import numpy as np

from advisor.criterion import rule_deviation_per_gpu_hz
from advisor.forcing import harmonic_amplitude_w
from advisor.network import (
    electromechanical_modes,
    frequency_response,
    load_network,
    modal_response,
)
from advisor.network import model as network_model
from advisor.network.lines import default_centres, network_eigen
from advisor.network.modes import eigen

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
HARMONICS = 10

ANDES_STEPS = """
import logging, warnings, contextlib, io, sys
import andes
andes.config_logger(stream_level=logging.CRITICAL)
with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
    warnings.simplefilter("ignore")
    ss = andes.load(andes.get_case(sys.argv[1]), setup=True, no_output=True,
                    default_config=True)
    ss.PFlow.run()
    ss.TDS.init()
    ss.EIG.run()
"""


@contextlib.contextmanager
def _quiet():
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        yield


def _timed(fn):
    gc.collect()
    gc.disable()
    t0 = time.perf_counter()
    try:
        out = fn()
    finally:
        dt = time.perf_counter() - t0
        gc.enable()
    return dt, out


def _andes_run(case: str):
    """ANDES's own load and eigenanalysis; the system."""
    import andes

    andes.config_logger(stream_level=logging.CRITICAL)
    with _quiet():
        ss = andes.load(andes.get_case(case), setup=True, no_output=True, default_config=True)
        ss.PFlow.run()
        ss.TDS.init()
        ss.EIG.run()
    return ss


def _advisor_run(case: str) -> tuple[float, float, list]:
    """``advisor modes``'s work: load (cache cleared) and modes; (load s, modes s, modes)."""
    network_model._CACHE.clear()
    t_load, model = _timed(lambda: load_network(case))
    t_modes, modes = _timed(lambda: electromechanical_modes(model))
    return t_load, t_modes, modes


def _largest_load_bus(ss):
    p = np.asarray(ss.PQ.p0.v, float)
    bus = ss.PQ.bus.v[int(np.argmax(p))]
    return (bus.item() if hasattr(bus, "item") else bus), float(p.max() * ss.config.mva)


def _cli(argv: list[str], repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True, cwd=ROOT)
        best = min(best, time.perf_counter() - t0)
    return best


def _match(reference, got) -> float:
    """Largest relative distance of a one-to-one pairing of two sets of eigenvalues [-]."""
    from scipy.optimize import linear_sum_assignment

    ref, new = np.asarray(reference), np.asarray(got)
    cost = np.abs(ref[:, None] - new[None, :]) / np.maximum(np.abs(ref), 1.0)[:, None]
    i, j = linear_sum_assignment(cost)
    return float(cost[i, j].max()) if i.size else 0.0


def _response(case: str, bus, args, repeats: int) -> dict:
    """One job's network response over the periods (module docstring)."""
    network_model._CACHE.clear()
    t_load, model = _timed(lambda: load_network(case, loads_w={bus: args.mean_mw * 1e6}))
    t_eig, eig = _timed(lambda: network_eigen(model))
    centres, origin = default_centres(model)
    observe = [bus]
    periods = np.geomspace(1.0, 10.0, args.periods)
    n = np.arange(1, HARMONICS + 1)
    amp = harmonic_amplitude_w(n, args.duty, args.swing_mw * 1e6)

    def job():
        resp = modal_response(model, bus, observe, centres, eig=eig)
        h = np.abs(resp(n[None, :] / periods[:, None]))  # (P, N, Q)
        dev = rule_deviation_per_gpu_hz(np.moveaxis(h * amp[:, None], 1, -1), "line")
        return resp, h, dev

    times = []
    for _ in range(repeats):
        dt, (resp, h, dev) = _timed(job)
        times.append(dt)
    pick = np.unique(np.round(np.linspace(0, periods.size - 1, 20)).astype(int))
    f = (n[None, :] / periods[pick, None]).ravel()
    t_direct, (hb, ha) = _timed(lambda: frequency_response(model, bus, f, observe, centres))
    direct = np.abs(np.hstack([hb, ha])).reshape(pick.size, n.size, -1)
    # against each output's largest response: a line 1e-5 of its output's peak (above 3 Hz on
    # NPCC) carries the partial fractions' cancellation, 3e-8 of itself by either eigen path
    peak = direct.max(axis=(0, 1))
    agree = float(np.max(np.abs(h[pick] - direct) / peak))
    pointwise = float(np.max(np.abs(h[pick] - direct) / direct))
    if agree > 1e-8:
        raise AssertionError(f"{case}: partial fractions and direct solves differ by {agree:.3g}")
    job_s = min(times)
    return {
        "bus": bus,
        "mean_mw": args.mean_mw,
        "swing_mw": args.swing_mw,
        "duty": args.duty,
        "periods": int(periods.size),
        "lines_per_period": int(n.size),
        "outputs": ["bus " + str(bus), *centres],
        "outputs_origin": origin,
        "load_s": t_load,
        "eigen_s": t_eig,
        "job_s": job_s,
        "job_s_runs": times,
        "total_with_fixed_cost_s": t_load + t_eig + job_s,
        "modal_check_error": float(resp.check_error),
        "direct_solves": int(f.size),
        "direct_solves_s": t_direct,
        "modal_vs_direct_max_rel_to_output_peak": agree,
        "modal_vs_direct_max_rel_pointwise": pointwise,
        "largest_deviation_mhz": float(dev.max() * 1e3),
    }


def bench_case(case: str, args) -> dict:
    ss = _andes_run(case)  # warm-up (ANDES's generated code, the file cache)
    bus, load_mw = (args.bus, None) if args.bus is not None else _largest_load_bus(ss)
    _advisor_run(case)
    andes_runs, advisor_runs = [], []
    for _ in range(args.repeats):
        t, ss = _timed(lambda: _andes_run(case))
        andes_runs.append(t)
        t_load, t_modes, modes = _advisor_run(case)
        advisor_runs.append((t_load + t_modes, t_load, t_modes))
    best = min(advisor_runs)
    mu = np.asarray(ss.EIG.mu).ravel()
    f_andes = mu.imag / (2 * np.pi)
    off = [float(np.min(np.abs(f_andes - m.frequency_hz))) for m in modes]
    out = {
        "case": case,
        "states": int(ss.dae.n),
        "algebraic": int(ss.dae.m),
        "machines": int(ss.GENROU.n + ss.GENCLS.n),
        "andes_load_eig_s": min(andes_runs),
        "andes_runs_s": andes_runs,
        "advisor_modes_s": best[0],
        "advisor_load_s": best[1],
        "advisor_modes_only_s": best[2],
        "advisor_runs_s": [r[0] for r in advisor_runs],
        "ratio_advisor_over_andes": best[0] / min(andes_runs),
        "electromechanical_modes": len(modes),
        "inter_area_hz": [round(m.frequency_hz, 4) for m in modes if m.kind == "inter-area"],
        "andes_eig_nearest_frequency_max_off_hz": max(off) if off else None,
    }
    model = load_network(case)
    t_red, eig_r = _timed(lambda: eigen(model))
    out["eigen_reduced_s"] = t_red
    out["finite_eigenvalues"] = int(eig_r[0].size)
    if args.cli:
        exe = shutil.which("advisor") or str(Path(sys.executable).with_name("advisor"))
        out["cli_advisor_modes_s"] = _cli([exe, "modes", case, "--format", "json"], args.repeats)
        out["cli_andes_s"] = _cli([sys.executable, "-c", ANDES_STEPS, case], args.repeats)
        out["cli_ratio"] = out["cli_advisor_modes_s"] / out["cli_andes_s"]
    if args.dense:
        t_dense, eig_d = _timed(lambda: eigen(model, method="dense"))
        out["eigen_dense_s"] = t_dense
        out["dense_finite_eigenvalues"] = int(eig_d[0].size)
        out["reduced_vs_dense_max_rel"] = _match(eig_d[0], eig_r[0])
        out["dense_over_reduced"] = t_dense / t_red
    out["response"] = _response(case, bus, args, args.repeats)
    if load_mw is not None:
        out["response"]["bus_case_load_mw"] = load_mw
    return out


def main(argv=None) -> int:
    from machine import machine_facts

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["wecc/wecc_full.xlsx", "npcc/npcc.xlsx"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--periods", type=int, default=1000)
    ap.add_argument("--bus", default=None, help="the job's bus (default: the largest load's)")
    ap.add_argument("--mean-mw", type=float, default=100.0)
    ap.add_argument("--swing-mw", type=float, default=100.0)
    ap.add_argument("--duty", type=float, default=0.8)
    ap.add_argument("--dense", action="store_true", help="time the dense QZ once per case")
    ap.add_argument("--no-cli", dest="cli", action="store_false")
    ap.add_argument(
        "--blas-threads",
        default=None,
        help="OPENBLAS_NUM_THREADS (and OMP_, MKL_) for this process and the timed commands; "
        "default: as the environment says",
    )
    ap.add_argument("--out", default=str(HERE / "results" / "network-scale.json"))
    args = ap.parse_args(argv)
    if args.bus is not None and args.bus.isdigit():
        args.bus = int(args.bus)

    started = machine_facts()
    t0 = time.perf_counter()
    cases = [bench_case(c, args) for c in args.cases]
    out = {
        "benchmark": "network-scale",
        "cases": cases,
        "wall_s": time.perf_counter() - t0,
        "machine": started,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
        "load_average_at_end": list(os.getloadavg()),
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(cases, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
