r"""Benchmark of placement (issue 17, item 6): the optimiser choosing sites, against two baselines.

What is measured
----------------
For each fleet (default 30, 100 and 300 jobs) a synthetic case of schema v2 is built
(:func:`placement_fleet`): the jobs, schedules, priorities and ``min_gpus`` of
``bench_optimize.fleet_data`` (12 schedule options per job, the requested fleet's worst row
``--overload`` times the limit, default 3), on six sites (make_fleet's four, one per area, and two
more in the west and east areas with better power chains), each job with candidate sites: its
requested site and others drawn at random, 4 in all at 100 jobs (the goal's fleet) and 3-5 at
the other sizes. Every site holds :data:`GPU_SHARE` of the requested GPUs, three of them also
:data:`MW_SHARE` of the requested fleet's peak power at 700 W and 90 % efficiency, with a tenth of
that as base load: capacities that bind (the sites outside the modes fill up).

Each fleet is planned in the same run by:

- *the optimiser as a process*: ``advisor optimize CASE --format json --time-limit T`` (the
  console script beside this interpreter, this checkout first on ``PYTHONPATH``), timed from
  start to exit (``time.perf_counter``); it prices the remedies as the command does;
- *the optimiser as a library call*: ``advisor.optimize(case, time_limit_s=T, remedies=False)``
  in this process, timed around the call;
- *fixed sites* (baseline a): the same call on the case with ``sites`` removed, every job at its
  requested site (the capacities kept);
- *greedy placement* (baseline b): each job in turn, largest request first, goes to the
  candidate site with the most margin left (:func:`greedy_sites`): the least room, as a share,
  left on any of the rows it loads (the modes' rows at its requested schedule and size, from
  :class:`advisor.coefficients.Study`, and its site's capacities) once it is added, among the
  sites where it fits within the capacities whole (else among all); then the same call on the
  case with every job at its greedy site.

``T`` is ``--time-limit`` (default 10 s, the goal's budget) for every solve, so that the values
compare at one budget, and ``--gap`` (default none: the optimum's 1e-7) the proven relative gap
at which every solve may stop (``advisor optimize --gap``; the goal's run asks 0.001);
recorded are status, value, proven bound, gap, wall seconds and the
solver's seconds, and the two ratios: *value of placement* (plan / fixed sites) and *optimum over
greedy* (plan / greedy), with the ratio of the plan's proven bound to each baseline's value beside
them (what the true optimum can be at most). ``--unlimited N`` also plans the fleet of N jobs as
a library call with no time limit (the default aim, a gap of 1e-7), and records when it ends;
``--unlimited-cap S`` stops it after S seconds (recorded with its gap then).

Every plan is verified before anything is written (:func:`verify_plan`), independently of the
optimiser: each job at one of its candidate sites, its size within [min_gpus, gpus] and its
schedule one of its options; the objective recomputed from the plan table; each site's GPUs and
grid-side peak power (``n tdp / efficiency`` plus base load) within its capacities, summed here
from the case's fields; and ``advisor.screen`` of the plan written as a schema-v1 case (each job
requested at its planned site, schedule and size) finds every fleet row safe. A wrong plan
raises ``AssertionError``.

The goal (issue 17): 100 jobs x 4 sites x 12 options planned within 10 s on this machine with
a proven gap of at most 0.1 %; ``goal`` in the results says whether the process and the
library call met it.

How to run
----------
From the repository root::

    python benchmarks/bench_placement.py                 # 30, 100 and 300 jobs, 10 s each
    python benchmarks/bench_placement.py --quick         # 30 jobs, 5 s: a smoke run
    python benchmarks/bench_placement.py --unlimited 100 # and 100 jobs to the default gap
    python benchmarks/bench_placement.py --sizes 100 --gap 0.001 \
        --out benchmarks/results/placement-goal.json     # the goal: a proven 0.1 % gap

Results go to ``benchmarks/results/placement.json`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import copy
import datetime as dt
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from bench_optimize import EXTRA_OPTIONS, fleet_data, git_commit, run_advisor
from machine import machine_facts
from numpy.typing import NDArray

import advisor
from advisor.case import Case, case_from_dict
from advisor.coefficients import Study
from advisor.criterion import rule_deviation_per_gpu_hz
from advisor.optimizer.placement import placement

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "placement.json"
#: Fleets: (jobs, fewest and most candidate sites per job).
DEFAULT_FLEETS = ((30, 3, 5), (100, 4, 4), (300, 3, 5))
QUICK_FLEETS = ((30, 3, 5),)
#: The two sites added to make_fleet's four (one per area): (area, power-chain efficiency).
EXTRA_SITES = {"site4": ("west", 0.93), "site5": ("east", 0.95)}
#: Each site's capacity_gpus, as a share of the requested fleet's GPUs.
GPU_SHARE = 0.2
#: Sites with a capacity_mw, and its share of the requested fleet's peak power at
#: ``REF_TDP_W`` through ``REF_EFFICIENCY``; base load a tenth of it.
MW_SITES = ("site1", "site3", "site5")
MW_SHARE = 0.15
REF_TDP_W = 700.0
REF_EFFICIENCY = 0.9
#: A capacity holds at least this multiple of the smallest sizes requested at its site.
ROOM_FOR_MINIMUM = 1.1
#: Issue 17's goal.
GOAL = {"jobs": 100, "sites": 4, "wall_seconds": 10.0, "gap": 1e-3}
#: Relative tolerance of the recomputed objective.
OBJECTIVE_RTOL = 1e-9


# ---- the fleets ---------------------------------------------------------------------------------
def placement_fleet(
    n_jobs: int, fewest: int, most: int, seed: int = 0, overload: float = 3.0
) -> dict[str, Any]:
    """A schema-v2 fleet as plain data (module doc): sites with capacities, candidate sites.

    Parameters
    ----------
    n_jobs : int
        Number of jobs.
    fewest, most : int
        Candidate sites per job (its requested site included), drawn uniformly in this range.
    seed : int
        Seed of ``bench_optimize.fleet_data``; the candidates are drawn from ``(seed, 2)``.
    overload : float
        The requested fleet's worst row, as a multiple of the limit.
    """
    data = fleet_data(n_jobs, seed, overload)
    data["name"] = (
        f"placement benchmark: {n_jobs} jobs x {fewest}-{most} sites x "
        f"{1 + EXTRA_OPTIONS} options (seed {seed})"
    )
    data["schema_version"] = 2
    for name, (area, eta) in EXTRA_SITES.items():
        data["sites"][name] = {"area": area, "efficiency": eta}
    names = list(data["sites"])
    if most > len(names):
        msg = f"at most {len(names)} candidate sites, not {most}"
        raise ValueError(msg)
    total = sum(j["gpus"] for j in data["jobs"])
    peak_mw = total * REF_TDP_W / REF_EFFICIENCY / 1e6
    # the smallest sizes requested at each site must fit there (the fixed-site baseline has a
    # plan): a capacity is at least ROOM_FOR_MINIMUM times them
    least_gpus, least_mw = dict.fromkeys(names, 0.0), dict.fromkeys(names, 0.0)
    catalogue = case_from_dict(data)
    for job in data["jobs"]:
        least_gpus[job["site"]] += job["min_gpus"]
        least_mw[job["site"]] += job["min_gpus"] * catalogue.gpu(job["gpu_model"]).tdp_w / 0.9 / 1e6
    for name in names:
        data["sites"][name]["capacity_gpus"] = max(
            1, int(GPU_SHARE * total), math.ceil(ROOM_FOR_MINIMUM * least_gpus[name])
        )
    for name in MW_SITES:
        base = round(0.1 * MW_SHARE * peak_mw, 1)
        need = ROOM_FOR_MINIMUM * least_mw[name] / data["sites"][name]["efficiency"] * 0.9
        data["sites"][name]["capacity_mw"] = round(max(MW_SHARE * peak_mw, base + need), 1)
        data["sites"][name]["base_load_mw"] = base
    rng = np.random.default_rng([seed, 2])
    for job in data["jobs"]:
        k = int(rng.integers(fewest, most + 1))
        others = [str(s) for s in rng.permutation(names) if s != job["site"]]
        job["sites"] = [job["site"], *others[: k - 1]]
    return data


def fixed_at(data: dict[str, Any], sites: Sequence[str]) -> dict[str, Any]:
    """The fleet with every job requested at the given site and no candidates."""
    out = copy.deepcopy(data)
    for job, site in zip(out["jobs"], sites, strict=True):
        job["site"] = site
        job.pop("sites", None)
    return out


# ---- the greedy placement -----------------------------------------------------------------------
def per_gpu_rows(case: Case) -> tuple[NDArray, list[str]]:
    """Per-GPU deviation of every (job, candidate site) column at the job's requested schedule
    (Study of the placement's expanded fleet, the case's rule), shape (R, V) [Hz]; and the site
    of each column."""
    pl = placement(case)
    study = Study.from_case(pl.expanded)
    _, c = study.coefficients()
    return rule_deviation_per_gpu_hz(c, study.rule).reshape(-1, pl.owner.size), list(pl.site)


def greedy_sites(case: Case) -> list[str]:
    """Each job, largest request first, to the candidate site with the most margin (module doc).

    The margin of a site for job j is the smallest share left, once j is added at its requested
    schedule and size, on the mode rows j loads (``1 - load / limit``) and on the site's
    capacities (``1 - used / capacity``, GPUs and MW with the base load). Sites where j fits
    within every capacity come first; ties go to the earlier candidate (the request first).
    """
    per_gpu, site_of = per_gpu_rows(case)
    pl = placement(case)
    limit = case.max_deviation_mhz * 1e-3
    load = np.zeros(per_gpu.shape[0])
    gpus_at = dict.fromkeys(case.sites, 0.0)
    mw_at = {s: spec.base_load_mw or 0.0 for s, spec in case.sites.items()}
    chosen: list[str] = [""] * len(case.jobs)
    for j in sorted(range(len(case.jobs)), key=lambda k: -case.jobs[k].gpus):
        job = case.jobs[j]
        tdp = case.gpu(job.gpu_model).tdp_w
        best, best_key = None, None
        for v in pl.columns_of(j):
            s = site_of[v]
            spec = case.sites[s]
            after = load + per_gpu[:, v] * job.gpus
            on = per_gpu[:, v] > 0
            margins = list(1.0 - after[on] / limit)
            fits = True
            if spec.capacity_gpus is not None:
                left = 1.0 - (gpus_at[s] + job.gpus) / spec.capacity_gpus
                margins.append(left)
                fits &= left >= 0
            if spec.capacity_mw is not None:
                left = 1.0 - (mw_at[s] + job.gpus * tdp / spec.efficiency / 1e6) / spec.capacity_mw
                margins.append(left)
                fits &= left >= 0
            key = (fits, min(margins) if margins else math.inf)
            if best_key is None or key > best_key:
                best, best_key = v, key
        s = site_of[best]
        chosen[j] = s
        load += per_gpu[:, best] * job.gpus
        gpus_at[s] += job.gpus
        mw_at[s] += job.gpus * tdp / case.sites[s].efficiency / 1e6
    return chosen


# ---- verification -------------------------------------------------------------------------------
def verify_plan(data: dict[str, Any], plan: list[dict[str, Any]], objective: float) -> dict:
    """Check a plan independently of the optimiser (module doc); raise ``AssertionError``."""
    by_name = {row["job"]: row for row in plan}
    problems: list[str] = []
    value = 0.0
    placed = copy.deepcopy(data)
    kept = []
    gpus_at = dict.fromkeys(data["sites"], 0.0)
    watts_at = dict.fromkeys(data["sites"], 0.0)
    moved = 0
    case = case_from_dict(data)
    for job, loaded in zip(placed["jobs"], case.jobs, strict=True):
        row = by_name[job["name"]]
        n, site = int(row["n_gpu"]), row["site"]
        t, d = float(row["iteration_period_s"]), float(row["duty"])
        if site not in job.get("sites", [job["site"]]):
            problems.append(f"{job['name']}: site {site} is not a candidate")
        moved += site != job["site"]
        least = loaded.smallest_gpus
        if not least <= n <= job["gpus"]:
            problems.append(f"{job['name']}: {n} GPUs outside [{least}, {job['gpus']}]")
        choices = [(job["iteration_period_s"], job["duty"], 1.0)] + [
            (o["iteration_period_s"], o["duty"], o["throughput"])
            for o in (job.get("schedule") or {}).get("options", [])
        ]
        match = [c for c in choices if math.isclose(c[0], t) and math.isclose(c[1], d)]
        if not match:
            problems.append(f"{job['name']}: schedule T={t:g} s, d={d:g} is not one of its own")
            continue
        value += loaded.priority * n * min(1.0, match[0][2])
        gpus_at[site] += n
        tdp = case.gpu(loaded.gpu_model).tdp_w
        watts_at[site] += n * tdp / data["sites"][site]["efficiency"]
        if n > 0:
            job.update(site=site, gpus=n, iteration_period_s=t, duty=d)
            for key in ("sites", "schedule", "min_gpus"):
                job.pop(key, None)
            kept.append(job)
    if not math.isclose(value, objective, rel_tol=OBJECTIVE_RTOL):
        problems.append(f"objective {objective!r} != recomputed {value!r}")
    for name, spec in data["sites"].items():
        cap_g, cap_mw = spec.get("capacity_gpus"), spec.get("capacity_mw")
        if cap_g is not None and gpus_at[name] > cap_g:
            problems.append(f"site {name}: {gpus_at[name]:.0f} GPUs over {cap_g}")
        mw = watts_at[name] / 1e6 + (spec.get("base_load_mw") or 0.0)
        if cap_mw is not None and mw > cap_mw * (1 + 1e-9):
            problems.append(f"site {name}: {mw:.6f} MW over {cap_mw}")
    placed["jobs"] = kept
    worst = 0.0
    if kept:
        fleet = advisor.screen(case_from_dict(placed)).fleet
        for _, r in fleet[fleet["verdict"] != "safe"].iterrows():
            problems.append(f"fleet row {r['mode']}/{r['area']}: {r['deviation_mhz']:.6f} mHz")
        worst = float(fleet["deviation_mhz"].max()) / data["max_deviation_mhz"]
    if problems:
        raise AssertionError("the plan does not check out:\n  " + "\n  ".join(problems))
    shares = {
        name: {
            "gpu_share": None
            if spec.get("capacity_gpus") is None
            else gpus_at[name] / spec["capacity_gpus"],
            "mw_share": None
            if spec.get("capacity_mw") is None
            else (watts_at[name] / 1e6 + (spec.get("base_load_mw") or 0.0)) / spec["capacity_mw"],
        }
        for name, spec in data["sites"].items()
    }
    binding = sum(1 for s in shares.values() for v in s.values() if v is not None and v >= 1 - 1e-3)
    return {
        "objective_recomputed": value,
        "worst_row_fraction_of_limit": worst,
        "jobs_moved": moved,
        "capacity_shares": shares,
        "capacities_within_0.1pct_of_full": binding,
    }


# ---- one solve ----------------------------------------------------------------------------------
def plan_records(result: Any) -> list[dict[str, Any]]:
    """The plan table as records (what the command's JSON holds)."""
    return json.loads(result.plan.to_json(orient="records"))


def library_run(
    data: dict[str, Any], time_limit_s: float | None, gap: float | None = None
) -> dict[str, Any]:
    """``advisor.optimize`` of the fleet in this process, timed; its plan verified."""
    case = case_from_dict(data)
    start = time.perf_counter()
    result = advisor.optimize(case, time_limit_s=time_limit_s, remedies=False, gap=gap)
    wall = time.perf_counter() - start
    out = {
        "status": result.status,
        "objective": result.objective,
        "upper_bound": result.upper_bound,
        "gap": result.gap,
        "wall_seconds": wall,
        "solve_seconds": result.solve_seconds,
        "notes": list(result.notes),
        "verification": None,
    }
    if result.objective is not None and not result.plan.empty:
        out["verification"] = verify_plan(data, plan_records(result), result.objective)
    return out


def process_run(
    data: dict[str, Any], time_limit_s: float | None, folder: Path, gap: float | None = None
) -> dict:
    """``advisor optimize CASE --format json`` as a process, timed; its plan verified."""
    path = folder / f"placement{len(data['jobs'])}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False, width=100), encoding="utf-8")
    run = run_advisor(path, time_limit_s, gap=gap)
    got = run["output"]
    out = {
        "argv": run["argv"][1:],
        "exit_code": run["exit_code"],
        "status": got["status"],
        "objective": got["objective"],
        "upper_bound": got["upper_bound"],
        "gap": got["gap"],
        "wall_seconds": run["wall_seconds"],
        "solve_seconds": got["solve_seconds"],
        "notes": got["notes"],
        "verification": None,
    }
    if got["objective"] is not None and got["plan"]:
        out["verification"] = verify_plan(data, got["plan"], got["objective"])
    return out


def ratio(a: float | None, b: float | None) -> float | None:
    """a / b, None when either is missing or b is not positive."""
    return None if a is None or b is None or b <= 0 else a / b


def goal_met(run: dict[str, Any]) -> bool:
    """Whether a run of the goal's fleet met :data:`GOAL` (wall and proven gap)."""
    gap = run.get("gap")
    return bool(
        run.get("verification") is not None
        and run["wall_seconds"] <= GOAL["wall_seconds"]
        and gap is not None
        and gap <= GOAL["gap"]
    )


def bench_fleet(
    n_jobs: int, fewest: int, most: int, args: argparse.Namespace, folder: Path
) -> dict[str, Any]:
    """One fleet: the optimiser (process and library), fixed sites and greedy, verified."""
    data = placement_fleet(n_jobs, fewest, most, args.seed, args.overload)
    case = case_from_dict(data)
    limit = args.time_limit
    say = lambda what: print(f"{n_jobs} jobs: {what}", file=sys.stderr, flush=True)  # noqa: E731
    proc = process_run(data, limit, folder, args.gap)
    say(f"process {proc['status']}, gap {proc['gap']}, {proc['wall_seconds']:.1f} s")
    lib = library_run(data, limit, args.gap)
    say(f"library {lib['status']}, gap {lib['gap']}, {lib['wall_seconds']:.1f} s")
    fixed = library_run(fixed_at(data, [j.site for j in case.jobs]), limit, args.gap)
    say(f"fixed sites {fixed['status']}, {fixed['wall_seconds']:.1f} s")
    start = time.perf_counter()
    sites = greedy_sites(case)
    greedy_seconds = time.perf_counter() - start
    greedy = library_run(fixed_at(data, sites), limit, args.gap)
    greedy["placement_seconds"] = greedy_seconds
    greedy["jobs_moved"] = sum(s != j.site for s, j in zip(sites, case.jobs, strict=True))
    say(f"greedy {greedy['status']}, {greedy['wall_seconds']:.1f} s")
    candidates = [len(j.candidate_sites) for j in case.jobs]
    out = {
        "jobs": n_jobs,
        "candidate_sites": {
            "fewest": min(candidates),
            "most": max(candidates),
            "mean": float(np.mean(candidates)),
        },
        "options_per_job": 1 + EXTRA_OPTIONS,
        "columns": int(sum(candidates) * (1 + EXTRA_OPTIONS)),
        "sites": {name: dict(spec) for name, spec in data["sites"].items()},
        "gpus_requested": int(sum(j.gpus for j in case.jobs)),
        "requested_value": float(sum(j.priority * j.gpus for j in case.jobs)),
        "time_limit_s": limit,
        "gap_asked": args.gap,
        "process": proc,
        "library": lib,
        "fixed_sites": fixed,
        "greedy": greedy,
        "value_of_placement": ratio(lib["objective"], fixed["objective"]),
        "value_of_placement_at_most": ratio(lib["upper_bound"], fixed["objective"]),
        "optimum_over_greedy": ratio(lib["objective"], greedy["objective"]),
        "optimum_over_greedy_at_most": ratio(lib["upper_bound"], greedy["objective"]),
    }
    if n_jobs == GOAL["jobs"] and fewest == most == GOAL["sites"]:
        out["goal"] = {**GOAL, "process_met": goal_met(proc), "library_met": goal_met(lib)}
    return out


def unlimited_run(n_jobs: int, args: argparse.Namespace) -> dict[str, Any]:
    """The fleet of ``n_jobs`` (its default candidates) as a library call aiming at the default
    gap (1e-7), stopped at ``--unlimited-cap`` seconds if given (its status then says so)."""
    fewest, most = next(((f, m) for n, f, m in DEFAULT_FLEETS if n == n_jobs), (3, 5))
    data = placement_fleet(n_jobs, fewest, most, args.seed, args.overload)
    cap = args.unlimited_cap
    return {"jobs": n_jobs, "candidate_sites": [fewest, most], "time_limit_s": cap,
            **library_run(data, cap)}  # fmt: skip


# ---- reporting ----------------------------------------------------------------------------------
def _num(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def summary(result: dict[str, Any]) -> str:
    """The table of the run."""
    head = (
        f"{'jobs':>5} {'sites':>5} {'run':<11} {'status':<10} {'value':>13} {'gap':>8} "
        f"{'wall s':>7}"
    )
    lines = [head, "-" * len(head)]
    for f in result["fleets"]:
        sites = f"{f['candidate_sites']['fewest']}-{f['candidate_sites']['most']}"
        for key in ("process", "library", "fixed_sites", "greedy"):
            r = f[key]
            lines.append(
                f"{f['jobs']:>5} {sites:>5} {key:<11} {r['status']:<10} "
                f"{_num(r['objective'], '13,.0f')} {_num(r['gap'], '8.1e')} "
                f"{r['wall_seconds']:>7.2f}"
            )
        lines.append(
            f"      value of placement {_num(f['value_of_placement'], '.4f')} (at most "
            f"{_num(f['value_of_placement_at_most'], '.4f')}), optimum over greedy "
            f"{_num(f['optimum_over_greedy'], '.4f')} (at most "
            f"{_num(f['optimum_over_greedy_at_most'], '.4f')})"
        )
        if "goal" in f:
            g = f["goal"]
            lines.append(
                f"      goal ({g['wall_seconds']:g} s, gap <= {g['gap']:g}): process "
                f"{g['process_met']}, library {g['library_met']}"
            )
    for u in result["unlimited"]:
        lines.append(
            f"{u['jobs']} jobs, time limit {u['time_limit_s']}: {u['status']}, gap "
            f"{_num(u['gap'], '.1e')}, {u['wall_seconds']:.1f} s"
        )
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The options (module doc)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    p.add_argument("--quick", action="store_true", help="30 jobs only, 5 s per solve")
    p.add_argument("--sizes", type=int, nargs="*", default=None,
                   help="fleet sizes (jobs), default 30 100 300")  # fmt: skip
    p.add_argument("--time-limit", type=float, default=None,
                   help="time limit of every solve [s], default 10 (5 with --quick)")  # fmt: skip
    p.add_argument("--unlimited", type=int, nargs="*", default=[], metavar="JOBS",
                   help="also plan these sizes with no time limit (library call)")  # fmt: skip
    p.add_argument("--unlimited-cap", type=float, default=None, metavar="SECONDS",
                   help="stop the --unlimited runs after this long (default: never)")  # fmt: skip
    p.add_argument("--gap", type=float, default=None, metavar="SHARE",
                   help="stop every solve at this proven relative gap (advisor's --gap); "
                   "default the optimum's")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overload", type=float, default=3.0)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = p.parse_args(argv)
    fleets = QUICK_FLEETS if args.quick else DEFAULT_FLEETS
    if args.sizes is not None:
        known = {n: (f, m) for n, f, m in DEFAULT_FLEETS}
        fleets = tuple((n, *known.get(n, (3, 5))) for n in args.sizes)
    args.fleets = fleets
    if args.time_limit is None:
        args.time_limit = 5.0 if args.quick else 10.0
    if not args.time_limit > 0:
        p.error("--time-limit must be positive")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, write the JSON, print the table."""
    args = parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    commit = git_commit()
    facts = machine_facts()
    load_before = list(os.getloadavg())
    fleets = []
    with tempfile.TemporaryDirectory(prefix="bench-placement-") as tmp:
        for n, fewest, most in args.fleets:
            fleets.append(bench_fleet(n, fewest, most, args, Path(tmp)))
    unlimited = [unlimited_run(n, args) for n in args.unlimited]
    result = {
        "benchmark": "bench_placement",
        "timestamp_utc": started,
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "commit": commit,
        "machine": facts,
        "settings": {
            "fleets": [list(f) for f in args.fleets],
            "time_limit_s": args.time_limit,
            "gap": args.gap,
            "seed": args.seed,
            "overload": args.overload,
            "gpu_share": GPU_SHARE,
            "mw_sites": list(MW_SITES),
            "mw_share": MW_SHARE,
            "grid": "benchmarks/make_fleet.py: four areas, three modes, envelope rule, 50 mHz",
            "timer": "time.perf_counter around the process (start to exit) and each library "
            "call; one run each",
            "load_average_before": load_before,
        },
        "fleets": fleets,
        "unlimited": unlimited,
        "load_average_after": list(os.getloadavg()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(summary(result))
    print(f"results written to {args.out}")
    runs = [f[k] for f in fleets for k in ("process", "library", "fixed_sites", "greedy")]
    return 0 if all(r["verification"] is not None for r in runs + unlimited) else 1


if __name__ == "__main__":
    sys.exit(main())
