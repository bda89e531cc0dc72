r"""Benchmark of plans robust over a year of hours (issue 18, item 3).

What is measured
----------------
The 30-job fleet of ``bench_optimize.fleet_data(30, seed, 3.0)`` (12 schedule options per job,
the request 3x the limit on make_fleet's four areas and three modes) and 8 760 hours drawn about
its modes (:func:`advisor.scenarios.monte_carlo`: lognormal damping, frequency and inertia with
sigmas ``--damping-sigma`` 0.15, ``--frequency-sigma`` 0.03, ``--energy-sigma`` 0.05, seeded),
planned in one run by

- the *nominal* plan: ``advisor.optimize(case, remedies=False)``, at the case's modes alone;
- the *robust* plan: ``advisor.optimizer.robust.optimize_robust(case, hours, remedies=False)``,
  safe in the case's modes and every hour (the cutting-plane loop of that module),

each timed around the call (``time.perf_counter``, one run each). Recorded: status, value,
proven bound and gap, wall seconds, the loop's rounds and the hours that entered its programme,
and the throughput given up for robustness (robust value / nominal value). The goal (issue 18):
the robust plan of a 30-job fleet over 8 760 hours within 60 s.

Both plans are then screened at every hour by the sweep (:func:`advisor.sweep.sweep_screen` of
the case requested as planned, the screen's own rule per hour, not the loop's rows): the robust
plan must be safe in every hour (else ``AssertionError``), and the nominal plan's hours over the
limit are counted (what robustness buys).

How to run
----------
From the repository root::

    python benchmarks/bench_robust.py            # 30 jobs, 8 760 hours
    python benchmarks/bench_robust.py --hours 500 --jobs 10   # a smoke run

Results go to ``benchmarks/results/robust.json`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench_optimize import fleet_data, git_commit
from machine import machine_facts

import advisor
from advisor.case import case_from_dict
from advisor.optimizer.robust import optimize_robust
from advisor.scenarios import monte_carlo
from advisor.simulate import planned_case
from advisor.sweep import sweep_screen

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "robust.json"
GOAL = {"jobs": 30, "hours": 8760, "wall_seconds": 60.0}


def hours_over(case, result, hours) -> int:
    """Hours in which the plan, requested as planned, is over the limit (the sweep's screen)."""
    swept = sweep_screen(planned_case(case, result), hours)
    return int((swept.fleet["verdict"] != "safe").sum())


def run(args: argparse.Namespace) -> dict[str, Any]:
    """The two plans of the fleet, timed and screened at every hour."""
    case = case_from_dict(fleet_data(args.jobs, args.seed, 3.0))
    hours = monte_carlo(case, args.hours, args.seed, damping_sigma=args.damping_sigma,
                        frequency_sigma=args.frequency_sigma,
                        energy_sigma=args.energy_sigma)  # fmt: skip
    start = time.perf_counter()
    nominal = advisor.optimize(case, remedies=False, gap=args.gap)
    nominal_s = time.perf_counter() - start
    start = time.perf_counter()
    robust = optimize_robust(case, hours, remedies=False, gap=args.gap)
    robust_s = time.perf_counter() - start
    if robust.plan.empty:
        msg = f"no robust plan: {robust.status}; {robust.notes}"
        raise AssertionError(msg)
    over_robust = hours_over(case, robust, hours)
    if over_robust:
        msg = f"the robust plan is over the limit in {over_robust} hours"
        raise AssertionError(msg)
    record = lambda r, s: {  # noqa: E731
        "status": r.status,
        "objective": r.objective,
        "upper_bound": r.upper_bound,
        "gap": r.gap,
        "wall_seconds": s,
    }
    out = {
        "jobs": args.jobs,
        "hours": args.hours,
        "hours_source": hours.source,
        "nominal": {
            **record(nominal, nominal_s),
            "hours_over_limit": hours_over(case, nominal, hours),
        },
        "robust": {**record(robust, robust_s), **robust.robust, "hours_over_limit": over_robust},
        "value_kept": robust.objective / nominal.objective,
        "throughput_given_up": 1.0 - robust.objective / nominal.objective,
    }
    if args.jobs == GOAL["jobs"] and args.hours == GOAL["hours"]:
        out["goal"] = {**GOAL, "met": robust_s <= GOAL["wall_seconds"]}
    return out


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The options (module doc)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    p.add_argument("--jobs", type=int, default=30)
    p.add_argument("--hours", type=int, default=8760)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--damping-sigma", type=float, default=0.15)
    p.add_argument("--frequency-sigma", type=float, default=0.03)
    p.add_argument("--energy-sigma", type=float, default=0.05)
    p.add_argument("--gap", type=float, default=None, help="advisor's --gap (default optimum)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, write the JSON, print a summary."""
    args = parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    load_before = list(os.getloadavg())
    result = {
        "benchmark": "bench_robust",
        "timestamp_utc": started,
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "commit": git_commit(),
        "machine": machine_facts(),
        "load_average_before": load_before,
        **run(args),
        "load_average_after": list(os.getloadavg()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    n, r = result["nominal"], result["robust"]
    print(f"{args.jobs} jobs, {args.hours} hours ({result['hours_source']})")
    print(f"  nominal {n['status']} {n['objective']:,.0f} in {n['wall_seconds']:.1f} s, "
          f"over the limit in {n['hours_over_limit']} hours")  # fmt: skip
    print(f"  robust  {r['status']} {r['objective']:,.0f} (bound {r['upper_bound']:,.0f}) in "
          f"{r['wall_seconds']:.1f} s, {r['rounds']} rounds, {r['hours_in_programme']} hours "
          f"in the programme, least margin {r['least_margin_mhz']:.4f} mHz")  # fmt: skip
    print(f"  throughput given up for robustness {100 * result['throughput_given_up']:.2f} %")
    if "goal" in result:
        print(f"  goal (60 s): {'met' if result['goal']['met'] else 'not met'}")
    print(f"results written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
