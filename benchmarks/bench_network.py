r"""Benchmark of the network screen: one job over 200 periods, network response against simulation.

What is measured
----------------
The case is ``cases/ieee39-network.yaml`` (ANDES's IEEE 39-bus dynamic model) and one job of it
(``--job``, default ``frontier`` at bus 12); ``--periods`` (default 200) iteration periods are
log-spaced over 1-10 s. Everything runs in one process, one core.

*Network response.* The fixed cost, once per model: :func:`advisor.network.lines.case_network`
(read, add the sites' mean draw, power flow, initialise, linearise) and
:func:`advisor.network.modes.eigen` (the eigensolve; the dense generalised one when the results
below were measured, now the reduced path of ``bench_network_scale.py``). Then, per job:
:func:`advisor.network.modal_response` (partial fractions over the modes at the job's bus, with
its check against direct solves) and the evaluation of every line n = 1..10 at every period and
every output (the observed buses and the centres of inertia the screen observes), reduced under
the case's rule: that is the screen's work for the job over the periods. The direct path, one
sparse LU solve of the pencil per line frequency (:func:`advisor.network.frequency_response`,
200 × 10 solves), is timed too. Best of
``--repeats`` (default 3) for the per-job parts, :func:`time.perf_counter`, gc off.

*Simulation.* :func:`advisor.network.validate.simulate_lines` at ``--simulate`` (default 3)
periods spread over the same grid: ANDES time-domain simulation of the job's square wave, 60 s
at 1/32 s each (load, power flow, initialise, run, fit). Its cost per period does not depend on
the period (fixed duration and step), so 200 periods cost 200 times the mean measured here; the
JSON records the measured runs and says the 200-period figure is that product. ``--simulate
200`` measures all of them (about 2.5 hours here).

*Ratio.* Simulating the periods over screening them with the network response: with the fixed
cost counted (load and eigensolve once) and without it (the per-job part alone).

*Check.* Before anything is written, the simulated lines at the periods run must agree with the
network response within 10 % on every line at least a tenth of its output's strongest (issue 5's
acceptance bound); the run raises otherwise.

How to run
----------
From the repository root, with ``advisor[network]`` installed::

    python benchmarks/bench_network.py
    python benchmarks/bench_network.py --simulate 2 --out /tmp/network.json

Results are written to ``benchmarks/results/network.json`` and quoted in
``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import gc
import json
import time
from pathlib import Path

import numpy as np

from advisor.case import load_case
from advisor.criterion import rule_deviation_per_gpu_hz
from advisor.forcing import harmonic_amplitude_w, swing_power_w
from advisor.network import frequency_response, modal_response
from advisor.network.lines import case_network, observed_outputs, site_loads_w
from advisor.network.modes import eigen
from advisor.network.validate import STRONG_LINE, simulate_lines

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _best(fn, repeats: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeats):
        gc.disable()
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        gc.enable()
        best = min(best, dt)
    return best, out


def main(argv=None) -> int:
    from machine import machine_facts

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default=str(ROOT / "cases" / "ieee39-network.yaml"))
    ap.add_argument("--job", default="frontier")
    ap.add_argument("--periods", type=int, default=200)
    ap.add_argument("--simulate", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "results" / "network.json"))
    args = ap.parse_args(argv)

    case = load_case(args.case)
    spec = next(j for j in case.jobs if j.name == args.job)
    bus = case.sites[spec.site].bus
    gpu = case.gpu(spec.gpu_model)
    swing = float(swing_power_w(spec.gpus, gpu.tdp_w, gpu.idle_w, case.sites[spec.site].efficiency))
    periods = np.geomspace(1.0, 10.0, args.periods)
    n = np.arange(1, case.harmonics + 1)
    observe = list(case.grid.observe_buses)

    t0 = time.perf_counter()
    model = case_network(case)  # the case's operating point, its sites' mean draw added
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    eig = eigen(model)
    t_eig = time.perf_counter() - t0
    areas = observed_outputs(case, model).centres
    amp = harmonic_amplitude_w(n, spec.requested_duty, swing)

    def by_modes():
        resp = modal_response(model, bus, observe, areas, eig=eig)
        h = np.abs(resp(n[None, :] / periods[:, None]))  # (P, N, Q)
        return rule_deviation_per_gpu_hz(np.moveaxis(h * amp[:, None], 1, -1), case.rule)

    def direct():
        f = (n[None, :] / periods[:, None]).ravel()
        hb, ha = frequency_response(model, bus, f, observe, areas)
        h = np.abs(np.hstack([hb, ha])).reshape(periods.size, n.size, -1)
        return rule_deviation_per_gpu_hz(np.moveaxis(h * amp[:, None], 1, -1), case.rule)

    t_modal, dev_modal = _best(by_modes, args.repeats)
    t_direct, dev_direct = _best(direct, max(1, args.repeats - 2))
    agree = float(np.max(np.abs(dev_modal - dev_direct) / np.abs(dev_direct)))
    if agree > 1e-8:
        raise AssertionError(f"partial fractions and direct solves differ by {agree:.3g}")

    pick = np.unique(np.round(np.linspace(0, periods.size - 1, args.simulate)).astype(int))
    runs = []
    for i in pick:
        t0 = time.perf_counter()
        df = simulate_lines(
            case.grid.case,
            bus,
            [float(periods[i])],
            spec.requested_duty,
            swing,
            harmonics=case.harmonics,
            observe_buses=observe,
            centres=areas,
            dyr=case.grid.dyr,
            model=model,
            loads_w=site_loads_w(case),
        )
        dt = time.perf_counter() - t0
        top = df.groupby("output")["network_mhz"].transform("max")
        strong = df[df["network_mhz"] >= STRONG_LINE * top]
        worst = float(np.max(np.abs(strong["ratio"] - 1.0)))
        runs.append({"iteration_period_s": float(periods[i]), "wall_s": dt, "worst": worst})
    per_period = float(np.mean([r["wall_s"] for r in runs]))
    sim_total = per_period * periods.size
    screen_total = t_load + t_eig + t_modal
    out = {
        "benchmark": "network",
        "case": args.case,
        "job": args.job,
        "bus": bus,
        "swing_w": swing,
        "periods": int(periods.size),
        "lines_per_period": int(n.size),
        "outputs": len(observe) + len(areas),
        "network": {
            "load_s": t_load,
            "eigen_s": t_eig,
            "modal_response_and_200_periods_s": t_modal,
            "direct_solves_s": t_direct,
            "direct_solves": int(periods.size * n.size),
            "modal_vs_direct_max_rel": agree,
        },
        "simulation": {
            "runs": runs,
            "per_period_s": per_period,
            "periods_simulated": len(runs),
            "total_s": sim_total,
            "total_is": "per_period_s x periods (measured runs above)"
            if len(runs) < periods.size
            else "measured",
        },
        "ratio_with_fixed_cost": sim_total / screen_total,
        "ratio_per_job": sim_total / t_modal,
        "ratio_direct_per_job": sim_total / t_direct,
        "machine": machine_facts(),
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(json.dumps({k: v for k, v in out.items() if k != "machine"}, indent=2))
    bad = [r for r in runs if r["worst"] > 0.10]
    if bad:
        raise AssertionError(f"simulation and network response differ by more than 10 %: {bad}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
